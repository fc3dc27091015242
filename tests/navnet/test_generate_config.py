"""Typed configs of the generate and calibrate stages: checked once, a command line per field, recorded in
their outputs; the pipeline's reuse check from a config; the shard store below the examples."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
import types
import zipfile
from pathlib import Path

import pytest
import torch
from small_worlds import SMALL
from test_train import make_dataset

from examples.common.config_cli import flag_of, parse_config
from examples.navnet import calibrate, data, generate
from examples.navnet.data.generate_dataset import GenerateConfig, dataset_complete, run
from examples.navnet.evaluation.calibrated_checkpoint import CalibrateConfig
from examples.navnet.model import NavNet, config_for_task, load_checkpoint, save_checkpoint

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[2]
ARGS = ["--task", "grid", "--envs", "3", "--trajectories", "2", "--envs-per-shard", "2", "--no-progress"]


def config_of(argv):
    return parse_config(generate.build_parser(), GenerateConfig, argv)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny grid dataset and its config."""
    out = tmp_path_factory.mktemp("finished") / "grid"
    assert generate.main([*ARGS, "--out", str(out)]) == 0
    return out, config_of([*ARGS, "--out", str(out)])


@pytest.fixture(scope="module")
def grid_learner(tmp_path_factory):
    torch.manual_seed(0)
    config = config_for_task("grid", planning_steps=3)
    path = tmp_path_factory.mktemp("learner") / "grid.pt"
    save_checkpoint(path, {"task": "grid", "config": config.to_dict(), "model": NavNet(config).state_dict()})
    return path


# ------------------------------------------------------------------ one field, one option


@pytest.mark.parametrize("module, config_class", [(generate, GenerateConfig), (calibrate, CalibrateConfig)])
def test_every_field_is_an_option_with_help(module, config_class):
    parser = module.build_parser()
    text = parser.format_help()
    dests = {a.dest for a in parser._actions}
    for field in dataclasses.fields(config_class):
        assert field.metadata["help"] and flag_of(field.name) in text and field.name in dests


def test_the_fields_are_the_options_of_before():
    """The pipeline builds GenerateConfig from the names of the options' destinations."""
    names = [f.name for f in dataclasses.fields(GenerateConfig)]
    assert names == ["task", "envs", "trajectories", "out", "workers", "shard", "split", "seed_offset",
                     "envs_per_shard", "images", "max_steps", "expert_sensing", "learner", "expert_probability",
                     "dagger_round", "learner_temperature", "merge", "no_progress"]
    assert [f.name for f in dataclasses.fields(CalibrateConfig)] == ["checkpoint", "data", "out", "threads",
                                                                     "allow_incomplete", "no_progress"]


def test_the_command_line_and_python_give_one_config():
    argv = ["--task", "B", "--envs", "20", "--out", "data/B", "--shard", "1/3", "--split", "val", "--seed-offset",
            "5", "--learner", "runs/B/best.pt", "--expert-probability", "0.25", "--dagger-round", "2",
            "--learner-temperature", "2", "--images", "none", "--expert-sensing", "floor", "--envs-per-shard", "10"]
    parsed = config_of(argv)
    made = GenerateConfig(task="B", envs=20, out="data/B", shard=[1, 3], split="val", seed_offset=5,
                          learner="runs/B/best.pt", expert_probability=0.25, dagger_round=2, learner_temperature=2,
                          images="none", expert_sensing="floor", envs_per_shard=10)
    assert parsed == made and hash(parsed) == hash(made)
    assert parsed.out == Path("data/B") and parsed.shard == (1, 3) and parsed.learner_temperature == 2.0
    assert isinstance(made.learner_temperature, float)  # recorded as the command line records it: 2.0
    assert parsed.first_seed == 1_000_005 and parsed.num_blocks == 2 and parsed.blocks() == [1]
    assert parsed.block_seeds(1) == list(range(1_000_015, 1_000_025))
    merged = config_of(["--merge", "out", "p0", "p1"])
    assert merged.merge == (Path("out"), Path("p0"), Path("p1")) and merged.task is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        parsed.envs = 3
    calibration = parse_config(calibrate.build_parser(), CalibrateConfig,
                               ["--checkpoint", "runs/C/best.pt", "--data", "runs/data/C-val", "--threads", "2"])
    assert calibration == CalibrateConfig(checkpoint="runs/C/best.pt", data="runs/data/C-val", threads=2)
    assert calibration.output == Path("runs/C/calibrated.pt")


GOOD = dict(task="grid", envs=3, out="x")


@pytest.mark.parametrize("changes, message", [
    (dict(envs=0), r"^--envs: expected a positive integer, got 0$"),
    (dict(envs=2.5), r"^--envs: expected a positive integer, got '2.5'$"),
    (dict(trajectories=True), r"^--trajectories: expected a number, got True$"),
    (dict(workers="2"), r"^--workers: expected a number, got '2'$"),
    (dict(seed_offset=-1), r"^--seed-offset: expected a non-negative integer"),
    (dict(envs_per_shard=0), r"^--envs-per-shard: expected an integer in \[1, 10000\]"),
    (dict(max_steps=0), r"^--max-steps: expected an integer in \[1, 10000\]"),
    (dict(learner="l.pt", expert_probability=1.5), r"^--expert-probability: expected a probability in \[0, 1\]"),
    (dict(learner="l.pt", dagger_round=0), r"^--dagger-round: expected a positive integer"),
    (dict(learner="l.pt", learner_temperature=0), r"^--learner-temperature: expected a positive finite number"),
    (dict(task="D"), r"^--task must be one of 'grid', 'A', 'B', 'C', got 'D'$"),
    (dict(split="dev"), r"^--split must be one of 'train', 'val', 'test', got 'dev'$"),
    (dict(images="some"), r"^--images must be one of"),
    (dict(expert_sensing="lidar"), r"^--expert-sensing must be one of"),
    (dict(shard=(2, 2)), r"^--shard: expected I/N with 0 <= I < N, got 2/2$"),
    (dict(shard="0/2"), r"^--shard: expected \(I, N\)"),
    (dict(no_progress=1), r"^--no-progress: expected True or False"),
    (dict(out=None), r"^--out is required \(or use --merge\)$"),
    (dict(envs=999_999, seed_offset=2), r"^--seed-offset \+ --envs must stay within the split's 1000000 seeds$"),
    (dict(images="store"), r"^--images store: the synthetic grid task has no camera images$"),
    (dict(expert_probability=0.5), r"^--expert-probability applies to --learner rollouts only$"),
    (dict(dagger_round=2), r"^--dagger-round applies to --learner rollouts only$"),
    (dict(learner_temperature=0.5), r"^--learner-temperature applies to --learner rollouts only$"),
    (dict(merge=()), r"^--merge needs OUT \[PART_DIR \.\.\.\]$"),
])
def test_a_bad_generate_config_is_refused_when_made(changes, message):
    with pytest.raises(ValueError, match=message):
        GenerateConfig(**{**GOOD, **changes})


@pytest.mark.parametrize("changes, message", [
    (dict(data=None), r"^--data is required$"),
    (dict(checkpoint=None), r"^--checkpoint is required$"),
    (dict(threads=0), r"^--threads: expected an integer in \[1, 256\], got 0$"),
    (dict(allow_incomplete="yes"), r"^--allow-incomplete: expected True or False"),
])
def test_a_bad_calibrate_config_is_refused_when_made(changes, message):
    with pytest.raises(ValueError, match=message):
        CalibrateConfig(**{"checkpoint": "c.pt", "data": "d", **changes})


def test_the_command_line_reports_a_refused_config_as_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        generate.main([*ARGS, "--dagger-round", "2", "--out", str(tmp_path / "o")])
    assert err.value.code == 2
    assert "--dagger-round applies to --learner rollouts only" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused before any work
    with pytest.raises(SystemExit) as err:
        calibrate.main(["--checkpoint", str(tmp_path / "c.pt")])
    assert err.value.code == 2
    assert "--data" in capsys.readouterr().err


# ------------------------------------------------------------------ run(config) is the command


def test_main_and_run_write_the_same_bytes(tmp_path, monkeypatch):
    # A zip stores each member's write time: with the clock stopped, two runs must agree byte for byte.
    monkeypatch.setattr(zipfile, "time", types.SimpleNamespace(time=lambda: 1.7e9, localtime=time.localtime))
    by_cli, by_config = tmp_path / "cli", tmp_path / "config"
    assert generate.main([*ARGS, "--split", "val", "--seed-offset", "3", "--out", str(by_cli)]) == 0
    manifest = run(GenerateConfig(task="grid", envs=3, trajectories=2, envs_per_shard=2, split="val", seed_offset=3,
                                  out=by_config, no_progress=True))
    files = sorted(p.name for p in (by_cli / data.SHARD_DIR).iterdir())
    assert files == ["shard-000000.npz", "shard-000001.npz"]
    assert files == sorted(p.name for p in (by_config / data.SHARD_DIR).iterdir())
    for name in files:
        assert (by_cli / data.SHARD_DIR / name).read_bytes() == (by_config / data.SHARD_DIR / name).read_bytes()
    assert manifest == data.read_manifest(by_config)
    assert [s["sha256"] for s in manifest["shards"]] == [s["sha256"] for s in data.read_manifest(by_cli)["shards"]]


def test_the_manifest_records_the_config(finished, tmp_path):
    out, config = finished
    manifest = data.read_manifest(out)
    assert manifest["config"] == config.to_dict() and json.dumps(manifest["config"])
    assert GenerateConfig(**manifest["config"]) == config
    # ... beside the top-level settings that the reuse check of older datasets reads
    assert {k: manifest[k] for k in ("task", "split", "envs", "trajectories", "max_steps", "complete", "learner")} == {
        "task": "grid", "split": "train", "envs": 3, "trajectories": 2, "max_steps": config.max_steps,
        "complete": True, "learner": None}
    # Parts record their own config, the merged dataset the merge's.
    parts = [tmp_path / "p0", tmp_path / "p1"]
    for i, part in enumerate(parts):
        assert generate.main([*ARGS, "--shard", f"{i}/2", "--out", str(part)]) == 0
        recorded = json.loads((part / f"manifest-part-{i}-of-2.json").read_text())["config"]
        assert GenerateConfig(**recorded) == config_of([*ARGS, "--shard", f"{i}/2", "--out", str(part)])
    argv = ["--merge", str(tmp_path / "merged"), *map(str, parts)]
    assert generate.main(argv) == 0
    assert GenerateConfig(**data.read_manifest(tmp_path / "merged")["config"]) == config_of(argv)


# ------------------------------------------------------------------ dataset_complete


def test_a_finished_dataset_is_complete_for_its_config_only(finished):
    out, config = finished
    assert dataset_complete(config)
    assert dataset_complete(dataclasses.replace(config, workers=2, no_progress=False))  # how, not what
    for changes in (dict(envs=4), dict(trajectories=3), dict(split="val"), dict(max_steps=50)):
        assert not dataset_complete(dataclasses.replace(config, **changes)), changes
    assert not dataset_complete(dataclasses.replace(config, out=out.parent / "elsewhere"))


def test_a_dataset_from_before_configs_is_still_complete(finished, tmp_path):
    out, config = finished
    old = tmp_path / "old"
    (old / data.SHARD_DIR).mkdir(parents=True)
    for path in data.shard_files(out).values():
        (old / data.SHARD_DIR / path.name).write_bytes(path.read_bytes())
    manifest = data.read_manifest(out)
    record = {k: v for k, v in manifest.items() if k not in ("format_version", "counts", "shards", "config")}
    data.write_manifest(old, record)
    assert "config" not in data.read_manifest(old)
    assert dataset_complete(dataclasses.replace(config, out=old))


def test_an_unfinished_or_corrupted_dataset_is_not_complete(finished, tmp_path, capsys):
    out, config = finished
    copy = tmp_path / "copy"
    assert generate.main([*ARGS, "--out", str(copy)]) == 0
    config = dataclasses.replace(config, out=copy)
    assert dataset_complete(config)
    manifest = json.loads((copy / data.MANIFEST).read_text())
    (copy / data.MANIFEST).write_text(json.dumps({**manifest, "complete": False}))
    assert not dataset_complete(config)
    (copy / data.MANIFEST).write_text(json.dumps(manifest))
    path = data.shard_path(copy, 1)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    assert not dataset_complete(config, prefix="[pipeline]")
    assert "[pipeline] " in (err := capsys.readouterr().err) and "shard-000001.npz is corrupted" in err
    assert generate.main([*ARGS, "--out", str(copy)]) == 0 and dataset_complete(config)  # regenerated
    (copy / data.MANIFEST).write_text("{not json")
    assert not dataset_complete(config)


def test_rollouts_are_complete_for_the_learner_that_drove_them(finished, grid_learner, tmp_path):
    out, demonstrations = finished
    rollouts = tmp_path / "rollouts"
    argv = [*ARGS, "--learner", str(grid_learner), "--out", str(rollouts)]
    assert generate.main(argv) == 0
    config = config_of(argv)
    assert dataset_complete(config)
    assert GenerateConfig(**data.read_manifest(rollouts)["config"]) == config
    other = tmp_path / "other.pt"
    torch.manual_seed(1)
    net = NavNet(config_for_task("grid", planning_steps=3))
    save_checkpoint(other, {"task": "grid", "config": net.config.to_dict(), "model": net.state_dict()})
    assert not dataset_complete(dataclasses.replace(config, learner=other))  # another network
    assert not dataset_complete(dataclasses.replace(config, learner=tmp_path / "missing.pt"))
    assert not dataset_complete(dataclasses.replace(demonstrations, out=rollouts))  # rollouts are no demonstrations
    assert not dataset_complete(dataclasses.replace(config, out=out))  # demonstrations are no rollouts


# ------------------------------------------------------------------ calibrate


def test_the_calibrated_checkpoint_records_the_config(tmp_path):
    torch.manual_seed(0)
    net = NavNet(config_for_task("C", **SMALL, mapping=True))
    save_checkpoint(tmp_path / "C.pt", {"task": "C", "epoch": 1, "config": net.config.to_dict(),
                                        "model": net.state_dict()})
    demos = make_dataset(tmp_path / "C-val", "C", envs=1, trajs=1)
    config = CalibrateConfig(checkpoint=tmp_path / "C.pt", data=demos, out=tmp_path / "cal.pt", no_progress=True)
    from examples.navnet.evaluation.calibrated_checkpoint import run as run_calibration

    result = run_calibration(config)
    recorded = load_checkpoint(tmp_path / "cal.pt")["calibration"]
    assert recorded["config"] == config.to_dict() and CalibrateConfig(**recorded["config"]) == config
    assert recorded["cells"] == result["cells"]


# ------------------------------------------------------------------ layering


def test_the_shared_store_does_not_import_navnet():
    code = ("import sys, examples.common.shards, examples.vin.generate, examples.qmdpnet.generate; "
            "print(sorted(m for m in sys.modules if m.startswith('examples.navnet')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    assert out.stdout.strip() == "[]"
