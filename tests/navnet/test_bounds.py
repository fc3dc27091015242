"""Upper bounds: no option, config file, preset file or model card makes NavNet run forever or over-allocate."""

from __future__ import annotations

import json

import pytest

from examples.common.cards import PretrainedError
from examples.common.config_cli import ConfigError
from examples.navnet import pretrained
from examples.navnet.evaluation import expert_evaluation
from examples.navnet.model import NavNetConfig
from examples.navnet.presets import PRESETS, load_preset
from examples.navnet.training.config import TrainConfig


@pytest.mark.parametrize("changes, message", [
    (dict(planning_steps=10**9), r"--planning-steps: expected an integer in \[1, 10000\]"),
    (dict(width=1e9), r"--width: expected a number in \(0, 4\]"),
    (dict(workers=10000), r"--workers: expected an integer in \[0, 64\]"),
    (dict(epochs=10**9), r"--epochs: expected an integer in \[1, 10000\]"),
    (dict(batch_size=10**9), r"--batch-size: expected an integer in \[1, 1024\]"),
    (dict(tbptt=10**9), r"--tbptt: expected an integer in \[1, 10000\]"),
    (dict(threads=10**4), r"--threads: expected an integer in \[1, 256\]"),
    (dict(task="C", history=10**9), r"--history: expected an integer in \[1, 100\]"),
    (dict(task="C", plan_window=10**9 + 1), r"--plan-window: expected an integer in \[0, 37\]"),
])
def test_a_train_config_out_of_bounds_is_refused_naming_its_flag(tmp_path, changes, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig(**{"task": "grid", "data": (tmp_path,), "out": tmp_path / "run", **changes})


@pytest.mark.parametrize("changes, message", [
    (dict(trajectories=10**9), r"--trajectories: expected an integer in \[1, 1000\]"),
    (dict(max_steps=10**9), r"--max-steps: expected an integer in \[1, 10000\]"),
    (dict(envs_per_shard=10**9), r"--envs-per-shard: expected an integer in \[1, 10000\]"),
])
def test_a_generate_config_out_of_bounds_is_refused_naming_its_flag(tmp_path, changes, message):
    from examples.navnet.data.generate_dataset import GenerateConfig

    with pytest.raises(ValueError, match=message):
        GenerateConfig(**{"task": "grid", "envs": 2, "out": tmp_path / "data", **changes})


@pytest.mark.parametrize("changes, message", [
    (dict(max_steps=10**9), r"--max-steps: expected an integer in \[1, 10000\]"),
    (dict(episodes_per_env=10**9), r"--episodes-per-env: expected an integer in \[1, 1000\]"),
    (dict(pictures=10**9), r"--pictures: expected an integer in \[0, 1000\]"),
])
def test_an_evaluate_config_out_of_bounds_is_refused_naming_its_flag(changes, message):
    from examples.navnet.evaluate import EvaluateConfig

    with pytest.raises(ValueError, match=message):
        EvaluateConfig(tasks=("A",), **changes)


@pytest.mark.parametrize("argv, message", [
    (["--epochs", "1000000000"], r"--epochs: expected an integer in \[1, 10000\]"),
    (["--nproc", "10000"], r"--nproc: expected an integer in \[1, 64\]"),
    (["--threads", "10000"], r"--threads: expected an integer in \[1, 256\]"),
    (["--dagger-rollouts", "1000000000"], r"--dagger-rollouts: expected an integer in \[0, 1000\]"),
    (["--dagger-rounds", "C=1000000000"], r"--dagger-rounds: expected an integer in \[0, 100\]"),
    (["--mapping-epochs", "1", "--detector-rounds", "1000000000"],
     r"--detector-rounds: expected an integer in \[0, 100\]"),
    (["--envs", "1000000000"], r"--envs: expected an integer in \[1, 1000000\]"),
])
def test_the_pipeline_refuses_counts_out_of_bounds_before_any_work(tmp_path, monkeypatch, capsys, argv, message):
    import re

    from examples.navnet import pipeline

    monkeypatch.setattr(pipeline, "run_pipeline", lambda *a, **k: pytest.fail("ran despite a bad argument"))
    with pytest.raises(SystemExit) as info:
        pipeline.main(["--preset", "tiny", "--out", str(tmp_path / "run"), *argv])
    assert info.value.code == 2 and re.search(message, capsys.readouterr().err)


def test_a_preset_file_a_stage_refuses_is_a_usage_error_before_any_work(tmp_path, monkeypatch, capsys):
    from examples.navnet import pipeline

    path = tmp_path / "preset.json"
    path.write_text(json.dumps({"epochs": {"grid": 10**9, "A": 1, "B": 1, "C": 1}}))
    monkeypatch.setattr(pipeline, "run_pipeline", lambda *a, **k: pytest.fail("ran despite a bad preset"))
    with pytest.raises(SystemExit) as info:
        pipeline.main(["--preset", "tiny", "--preset-file", str(path), "--out", str(tmp_path / "run")])
    assert info.value.code == 2 and "--epochs: expected an integer in [1, 10000]" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("changes, message", [
    (dict(map_channels=10**9), r"map_channels must be <= 1024"),
    (dict(observation="image", actor="history", history=10**9), r"history must be <= 100"),
    (dict(observation="image", actor="history", plan_window=10**9 + 1), r"plan_window must be <= 2 \* grid_size - 1"),
    (dict(image_shape=(10**6, 80, 3)), r"image_shape must be \(H, W, 3\) with H and W in \[1, 1024\]"),
    (dict(transition_kernel=10**9 + 1), r"transition_kernel must be a positive odd int <= 2 \* grid_size - 1"),
])
def test_a_network_config_asks_for_no_more_memory_than_a_machine_has(changes, message):
    with pytest.raises(ValueError, match=message):
        NavNetConfig(**changes)


def test_a_card_whose_network_would_not_fit_in_memory_is_refused(tmp_path):
    card = json.loads((pretrained.FOLDER / "grid.json").read_text())
    (tmp_path / "grid.pt").write_bytes((pretrained.FOLDER / "grid.pt").read_bytes())
    (tmp_path / "grid.json").write_text(json.dumps({**card, "config": {**card["config"], "map_channels": 10**9}}))
    with pytest.raises(PretrainedError, match=r"invalid network config: map_channels must be <= 1024"):
        pretrained.load("grid", folder=tmp_path)


@pytest.mark.parametrize("key, value", [("planning_steps", 10**9), ("width", 1e9), ("generate_workers", 10000)])
def test_a_preset_file_out_of_bounds_is_refused_naming_its_field(tmp_path, key, value):
    path = tmp_path / "preset.json"
    path.write_text(json.dumps({key: value}))
    with pytest.raises(ConfigError, match=f"--preset-file {path}: {key}: expected"):
        load_preset(path, PRESETS["tiny"])


def test_a_preset_files_test_time_k_out_of_bounds_is_refused_naming_it(tmp_path):
    path = tmp_path / "preset.json"
    path.write_text(json.dumps({"test_time": {"planning_steps": 10**9}}))
    with pytest.raises(ConfigError, match=f"--preset-file {path}: 'test_time': --planning-steps: expected"):
        load_preset(path, PRESETS["tiny"])


def test_a_network_config_plans_at_most_max_planning_steps():
    with pytest.raises(ValueError, match=r"planning_steps must be <= 10000"):
        NavNetConfig(planning_steps=10**12)


def test_a_card_that_plans_forever_is_refused(tmp_path):
    card = json.loads((pretrained.FOLDER / "grid.json").read_text())
    (tmp_path / "grid.pt").write_bytes((pretrained.FOLDER / "grid.pt").read_bytes())
    (tmp_path / "grid.json").write_text(json.dumps({**card, "evaluation": {**card["evaluation"],
                                                                           "planning_steps": 10**12}}))
    with pytest.raises(PretrainedError,
                       match=r"invalid evaluation settings: --planning-steps: expected an integer in \[1, 10000\]"):
        pretrained.load("grid", folder=tmp_path)


def test_the_expert_evaluation_starts_no_more_workers_than_environments(monkeypatch):
    started = []

    class _Pool:
        def __init__(self, processes):
            started.append(processes)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def map(self, fn, jobs, chunksize=1):
            return [fn(job) for job in jobs]

    class _Context:
        Pool = _Pool

    monkeypatch.setattr(expert_evaluation.mp, "get_context", lambda method: _Context())
    expert_evaluation.evaluate("grid", [0], {}, workers=8)
    assert started == [], "one environment needs no pool"
    expert_evaluation.evaluate("grid", [0, 1], {}, workers=8)
    assert started == [2]


_RELEASE = ["--name", "A", "--checkpoint", "c.pt", "--recipe", "steps.json"]


@pytest.mark.parametrize("module, argv, message", [
    ("pictures", ["--supersample", "1000"], r"--supersample: expected an integer in \[1, 16\], got 1000"),
    ("pictures", ["--views", "1000000"], r"--views: expected an integer in \[1, 16\], got 1000000"),
    ("world.benchmark", ["--frames", "1000000000"], r"--frames: expected an integer in \[1, 100000\]"),
    ("world.benchmark", ["--stats", "1000000000"], r"--stats: expected an integer in \[0, 100000\]"),
    ("pretrained.release", [*_RELEASE, "--workers", "10000"], r"--workers: expected an integer in \[1, 64\]"),
    ("pretrained.release", [*_RELEASE, "--val-envs", "99999999"], r"--val-envs: expected an integer in \[1, 1000000\]"),
])
def test_the_picture_timing_and_release_tools_are_bounded_too(tmp_path, monkeypatch, capsys, module, argv, message):
    import importlib
    import re

    monkeypatch.chdir(tmp_path)  # pictures' default --out is relative
    with pytest.raises(SystemExit) as info:
        importlib.import_module(f"examples.navnet.{module}").main(argv)
    assert info.value.code == 2 and re.search(message, capsys.readouterr().err)
    assert not any(tmp_path.iterdir()), "nothing is written before the options are checked"


def test_a_scene_renders_at_most_max_supersample_times_the_resolution():
    from examples.navnet.world.layout import generate_layout
    from examples.navnet.world.scene import MAX_SUPERSAMPLE, Scene

    with pytest.raises(ValueError, match=rf"supersample must be an int in \[1, {MAX_SUPERSAMPLE}\], got 1000"):
        Scene(generate_layout(0), supersample=1000)
