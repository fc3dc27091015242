"""The training stage's typed config: one field per option, checked when made, recorded in checkpoints."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from test_train import TINY, grid_data  # noqa: F401 - grid_data is a fixture

from examples.common.config_cli import ConfigError, flag_of, parse_config
from examples.navnet import train
from examples.navnet.model import CheckpointError, load_checkpoint, train_config_of
from examples.navnet.training.checked_run import run
from examples.navnet.training.config import TrainConfig

#: The ``dest`` of every option of train.py before its options became TrainConfig's fields (the
#: pipeline builds TrainConfig from these names).
OPTIONS = ("task", "data", "val_data", "val_fraction", "out", "epochs", "batch_size", "lr", "transition_lr_scale",
           "weight_decay", "grad_clip", "lr_schedule", "lr_patience", "tbptt", "max_train_trajectories",
           "planning_steps", "gamma", "backward", "linear_filter", "belief_loss", "history", "plan_window",
           "image_history", "mapping", "map_threshold", "cone_loss", "plan_on_seen_map", "train_only", "width", "init",
           "init_actor_visual", "resume", "allow_incomplete", "seed", "threads", "workers", "cache", "device",
           "no_progress")
#: A tiny run's fields (TINY's options).
SMALL = dict(planning_steps=3, width=0.25, batch_size=3, threads=1, no_progress=True, device="cpu")


def test_every_option_is_a_field_with_help():
    assert tuple(field.name for field in dataclasses.fields(TrainConfig)) == OPTIONS
    text = train.build_parser().format_help()
    for field in dataclasses.fields(TrainConfig):
        assert field.metadata["help"] and flag_of(field.name) in text, field.name


def test_the_command_line_and_python_give_one_config():
    argv = ["--task", "C", "--data", "d/C", "d/C-dagger", "--out", "runs/C-map", "--mapping", "--map-threshold", "2",
            "--plan-on-seen-map", "--train-only", "actor", "--lr", "1", "--epochs", "3", "--init", "runs/C/best.pt"]
    parsed = parse_config(train.build_parser(), TrainConfig, argv)
    made = TrainConfig(task="C", data=["d/C", "d/C-dagger"], out="runs/C-map", mapping=True, map_threshold=2,
                       plan_on_seen_map="final", train_only=["actor"], lr=1, epochs=3, init="runs/C/best.pt")
    assert parsed == made and hash(parsed) == hash(made)
    assert made.data == (Path("d/C"), Path("d/C-dagger")) and made.init == Path("runs/C/best.pt")
    assert isinstance(made.lr, float) and isinstance(made.map_threshold, float)  # 1 is read as the option's 1.0
    assert made.network_config() == parsed.network_config()
    assert made.network_config().mapping and made.network_config().map_threshold == 2.0
    assert TrainConfig.from_dict(json.loads(json.dumps(made.to_dict()))) == made
    with pytest.raises(dataclasses.FrozenInstanceError):
        made.epochs = 4


BASE = dict(task="grid", data=("d",), out="r")


@pytest.mark.parametrize("changes, message", [
    (dict(task=None), r"^--task is required$"),
    (dict(data=None), r"^--data is required$"),
    (dict(out=None), r"^--out is required$"),
    (dict(data=()), r"--data: expected at least one dataset directory"),
    (dict(data=(3,)), r"--data: expected a path, got \(3,\)"),
    (dict(init=1.5), r"--init: expected a path, got 1.5"),
    (dict(task="D"), r"--task must be one of \['grid', 'A', 'B', 'C'\], got 'D'"),
    (dict(epochs=0), r"--epochs: expected an integer in \[1, 10000\], got 0"),
    (dict(batch_size=True), r"--batch-size: expected a number, got True"),
    (dict(lr="0.1"), r"--lr: expected a number, got '0.1'"),
    (dict(lr=float("inf")), r"--lr: expected a positive finite number, got inf"),
    (dict(val_fraction=1.0), r"--val-fraction: expected a number in \[0, 1\), got 1.0"),
    (dict(weight_decay=-1), r"--weight-decay: expected a non-negative finite number, got -1"),
    (dict(lr_patience=1.5), r"--lr-patience: expected an integer in \[0, 10000\], got '1.5'"),
    (dict(gamma=1.0), r"--gamma must be in \[0, 1\), got 1.0"),
    (dict(gamma=float("nan")), r"--gamma must be in \[0, 1\), got nan"),
    (dict(lr_schedule="step"), r"--lr-schedule must be one of \['plateau', 'cosine'\], got 'step'"),
    (dict(backward="exact"), r"--backward must be one of"),
    (dict(resume="yes"), r"--resume: expected True or False, got 'yes'"),
    (dict(train_only=()), r"--train-only: expected one or more submodule names"),
    (dict(device="gpu"), r"--device: expected 'auto', 'cpu', 'cuda' or 'cuda:N', got 'gpu'"),
    (dict(history=6), r"--history applies to --task C only"),
    (dict(task="A", init_actor_visual="B.pt"), r"--init-actor-visual applies to --task C only"),
    (dict(mapping=True), r"--mapping needs camera images"),
    (dict(task="C", map_threshold=2), r"--map-threshold applies with --mapping only"),
    (dict(task="C", plan_window=4), r"--plan-window must be odd \(the robot in the centre\), got 4"),
    (dict(task="C", mapping=True, train_only=("obstacle_detector",), cone_loss=0),
     r"the detector would have nothing to learn from"),
])
def test_a_bad_config_is_refused_when_made(changes, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig(**{**BASE, **changes})


def test_the_command_line_reports_a_refused_config_as_a_usage_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        train.main(["--task", "grid", "--data", "d", "--out", str(tmp_path / "r"), "--gamma", "1.5"])
    assert err.value.code == 2
    assert "--gamma must be in [0, 1), got 1.5" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_run_reports_what_the_files_lack_as_config_errors(grid_data, tmp_path):
    with pytest.raises(ConfigError, match=r"--init .*missing\.pt: no such checkpoint file"):
        run(TrainConfig(task="grid", data=(grid_data,), out=tmp_path / "r", init=tmp_path / "missing.pt"))
    with pytest.raises(ConfigError, match=r"--data .*nothing: no manifest\.json"):
        run(TrainConfig(task="grid", data=(tmp_path / "nothing",), out=tmp_path / "r"))
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match=r"--out .*file exists and is not a directory"):
        run(TrainConfig(task="grid", data=(grid_data,), out=tmp_path / "file"))
    assert not (tmp_path / "r").exists()


def test_main_and_run_train_the_same_weights(grid_data, tmp_path):
    by_argv = train.main(["--task", "grid", "--data", str(grid_data), "--out", str(tmp_path / "argv"), "--epochs", "2",
                          "--seed", "3", *TINY])
    config = TrainConfig(task="grid", data=(grid_data,), out=tmp_path / "python", epochs=2, seed=3, **SMALL)
    by_config = run(config)
    a, b = load_checkpoint(tmp_path / "argv" / "last.pt"), load_checkpoint(tmp_path / "python" / "last.pt")
    assert a["model"].keys() == b["model"].keys()
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    assert [r["train_loss"] for r in by_argv["history"]] == [r["train_loss"] for r in by_config["history"]]
    assert by_config["best_checkpoint"] == str(tmp_path / "python" / "best.pt")
    assert by_config["train_config"] == config.to_dict()


def test_the_recorded_config_round_trips(grid_data, tmp_path):
    out = tmp_path / "r"
    argv = ["--task", "grid", "--data", str(grid_data), "--out", str(out), "--epochs", "1", "--lr-schedule", "cosine",
            *TINY]
    train.main(argv)
    config = parse_config(train.build_parser(), TrainConfig, argv)
    for name in ("last.pt", "best.pt"):
        ckpt = load_checkpoint(out / name)
        assert "train_args" not in ckpt
        assert TrainConfig.from_dict(train_config_of(ckpt)) == config
    summary = json.loads((out / "summary.json").read_text())
    assert TrainConfig.from_dict(summary["train_config"]) == config


def test_resume_refuses_a_cosine_length_other_than_the_old_checkpoints(grid_data, tmp_path):
    out = tmp_path / "r"
    common = ["--task", "grid", "--data", str(grid_data), "--out", str(out), "--lr-schedule", "cosine", *TINY]
    train.main([*common, "--epochs", "1"])
    with pytest.raises(CheckpointError, match="anneals its learning rate over --epochs 1"):
        train.main([*common, "--epochs", "2", "--resume"])
