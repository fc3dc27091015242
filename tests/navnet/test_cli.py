"""Command-line tools: help on every flag, ranges checked before any work, devices, resume options,
output directories, one-line errors."""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from examples.common import cli
from examples.common.devices import resolve_device
from examples.navnet import data, evaluate, evaluate_expert, train
from examples.navnet.evaluation import expert_evaluation
from examples.navnet.model import NavNet, config_for_task, save_checkpoint

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[2]
TINY = ["--planning-steps", "3", "--width", "0.25", "--batch-size", "3", "--threads", "1", "--no-progress",
        "--device", "cpu"]


@pytest.fixture(scope="module")
def grid_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("grid")
    rng = np.random.default_rng(0)
    envs = []
    for e in range(4):
        floor = np.zeros((19, 19), np.float32)
        floor[0] = floor[-1] = floor[:, 0] = floor[:, -1] = 1
        trajectories = [{"observations": np.zeros((4, 9), np.float32), "actions": rng.integers(0, 4, 4),
                         "poses": rng.integers(1, 18, (4, 3)) % [19, 19, 4], "attempt": 0}]
        envs.append({"seed": e, "floor_map": floor, "goal": (5, 5), "trajectories": trajectories, "attempted": 1})
    data.write_shard(root, 0, envs, block=(0, 4))
    data.write_manifest(root, {"task": "grid", "images": False, "envs_per_shard": 4})
    return root


@pytest.fixture
def no_cuda(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)


# ------------------------------------------------------------------ help


@pytest.mark.parametrize("module", ["generate", "train", "evaluate", "evaluate_expert", "calibrate", "diagnose",
                                    "pipeline"])
def test_every_flag_has_help(module):
    parser = importlib.import_module(f"examples.navnet.{module}").build_parser()
    bare = [a.option_strings for a in parser._actions
            if not isinstance(a, argparse._HelpAction) and not (a.help and a.help.strip())]
    assert bare == [], f"{module}: flags without help text: {bare}"


# ------------------------------------------------------------------ ranges, before any work


@pytest.mark.parametrize("argv, message", [
    (["--seed-offset", "-1000000"], "argument --seed-offset: expected a non-negative integer, got -1000000"),
    (["--envs", "99999999"], "--seed-offset 0 + --envs 99999999 must stay within the val split's 1000000 seeds"),
    (["--seed-offset", "999999", "--envs", "2"], "must stay within the val split"),
    (["--envs", "0"], "argument --envs: expected a positive integer, got 0"),
    (["--workers", "0"], "argument --workers: expected an integer in [1, 64], got 0"),
    (["--workers", "-1"], "argument --workers: expected an integer in [1, 64], got -1"),
    (["--workers", "10000"], "argument --workers: expected an integer in [1, 64], got 10000"),
    (["--attempt", "-1"], "argument --attempt: expected a non-negative integer"),
    (["--noise", "0.5"], "argument --noise: expected a number in (0, 0.5), got 0.5"),
    (["--gamma", "1"], "argument --gamma: expected a number in [0, 1), got 1.0"),
    (["--num-iterations", "0"], "argument --num-iterations: expected an integer in [1, 10000]"),
    (["--num-iterations", "1000000000"], "argument --num-iterations: expected an integer in [1, 10000]"),
    (["--step-cost", "nan"], "argument --step-cost: expected a non-negative finite number"),
    (["--allow-stay", "maybe"], "argument --allow-stay: expected true or false, got 'maybe'"),
])
def test_evaluate_expert_checks_every_range(argv, message, capsys, monkeypatch):
    monkeypatch.setattr(expert_evaluation, "evaluate", lambda *a, **k: pytest.fail("ran despite a bad argument"))
    with pytest.raises(SystemExit) as info:
        evaluate_expert.main(["--task", "A", "--split", "val", *argv])
    assert info.value.code == 2
    assert message in capsys.readouterr().err


def test_evaluate_expert_reports_the_seeds_it_ran(capsys, monkeypatch):
    monkeypatch.setattr(expert_evaluation, "evaluate", lambda task, seeds, config, **k: {"seeds_run": list(seeds)})
    evaluate_expert.main(["--task", "A", "--split", "val", "--seed-offset", "5", "--envs", "2",
                          "--allow-stay", "false"])
    out = capsys.readouterr().out
    assert '"seeds": [1000005, 1000007]' in out and '"seeds_run": [1000005, 1000006]' in out


@pytest.mark.parametrize("argv, message", [
    (["--weight-decay", "-1"], "argument --weight-decay: expected a non-negative finite number"),
    (["--grad-clip", "nan"], "argument --grad-clip: expected a non-negative finite number"),
    (["--width", "0"], "argument --width: expected a number in (0, 4], got 0.0"),
    (["--width", "1e9"], "argument --width: expected a number in (0, 4], got 1000000000.0"),
    (["--planning-steps", "1000000000"], "argument --planning-steps: expected an integer in [1, 10000]"),
])
def test_train_checks_ranges(grid_data, tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as info:
        train.main(["--task", "grid", "--data", str(grid_data), "--out", str(tmp_path / "r"), *argv])
    assert info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------------------ devices


def test_missing_cuda_is_named_unavailable(no_cuda):
    for text in ("cuda", "cuda:1"):
        with pytest.raises(argparse.ArgumentTypeError, match=f"device '{text}' is unavailable"):
            cli.device(text)
    with pytest.raises(argparse.ArgumentTypeError, match="expected 'auto', 'cpu', 'cuda' or 'cuda:N', got 'gpu'"):
        cli.device("gpu")
    assert cli.device("auto") == "auto" and resolve_device("auto") == "cpu"


def test_evaluate_says_the_device_is_unavailable_before_reading_checkpoints(tmp_path, capsys, no_cuda):
    with pytest.raises(SystemExit) as info:
        evaluate.main(["--checkpoint", f"A={tmp_path / 'best.pt'}", "--device", "cuda", "--envs", "1"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --device: device 'cuda' is unavailable" in err and "readable checkpoint" not in err


def test_evaluate_accepts_device_auto(tmp_path, capsys, no_cuda):
    torch.manual_seed(0)
    config = config_for_task("grid", planning_steps=3)
    path = tmp_path / "grid.pt"
    save_checkpoint(path, {"task": "grid", "config": config.to_dict(), "model": NavNet(config).state_dict()})
    out = evaluate.main(["--checkpoint", str(path), "--device", "auto", "--envs", "1", "--max-steps", "3",
                         "--no-expert", "--no-progress"])
    assert out["tasks"]["grid"]["navnet"]["episodes"] == 1


def test_train_says_the_device_is_unavailable(grid_data, tmp_path, capsys, no_cuda):
    with pytest.raises(SystemExit):
        train.main(["--task", "grid", "--data", str(grid_data), "--out", str(tmp_path / "r"), "--device", "cuda:0"])
    assert "argument --device: device 'cuda:0' is unavailable" in capsys.readouterr().err


# ------------------------------------------------------------------ train: resume options, output directory


def test_resume_with_other_options_is_refused_and_named(grid_data, tmp_path, capsys):
    common = ["--task", "grid", "--data", str(grid_data), "--out", str(tmp_path / "r"), *TINY]
    train.main([*common, "--epochs", "1"])
    with pytest.raises(SystemExit) as info:
        train.main([*common, "--epochs", "2", "--resume", "--lr", "0.5", "--batch-size", "2"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "was trained with other settings: --batch-size 3 (now 2); --lr 0.001 (now 0.5)." in err
    summary = train.main([*common, "--epochs", "2", "--resume"])  # the same options (and more epochs) resume
    assert summary["resumed_from_epoch"] == 1


def test_out_that_is_a_file_is_a_usage_error(grid_data, tmp_path, capsys):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    with pytest.raises(SystemExit):
        train.main(["--task", "grid", "--data", str(grid_data), "--out", str(blocker / "out")])
    assert f"--out {blocker / 'out'}: {blocker} is a file, not a directory" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--task", "grid", "--data", str(grid_data), "--out", str(blocker)])
    assert f"--out {blocker} exists and is not a directory" in capsys.readouterr().err


# ------------------------------------------------------------------ one-line errors


def test_bad_checkpoint_is_one_line_without_traceback(tmp_path):
    junk = tmp_path / "best.pt"
    junk.write_bytes(b"not a checkpoint")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [os.environ.get("PYTHONPATH"), str(REPO)])),
           "OMP_NUM_THREADS": "1"}
    result = subprocess.run([sys.executable, "-m", "examples.navnet.evaluate", "--checkpoint", f"A={junk}",
                             "--envs", "1", "--no-progress"], cwd=REPO, env=env, capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == cli.EXIT_FAILURE
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("python -m examples.navnet.evaluate: error: ")
    assert "not a readable checkpoint" in lines[0]
