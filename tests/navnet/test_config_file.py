"""Configs in files: ``--config FILE`` under the command line, and write_config / load_config."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from test_train import TINY, grid_data  # noqa: F401 - a fixture

from examples.common.cli import positive_int
from examples.common.config_cli import (
    ConfigError,
    build_parser,
    check_field,
    load_config,
    option,
    parse_config,
    write_config,
)
from examples.navnet import evaluate, train
from examples.navnet.evaluate import EvaluateConfig
from examples.navnet.model import load_checkpoint
from examples.navnet.training.config import TrainConfig

REPO = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Greeting:
    name: str = option(None, "who to greet", required=True)
    times: int = option(1, "how often", type=positive_int)
    loud: bool = option(False, "shout")
    words: tuple = option((), "extra words", action="append")

    def __post_init__(self):
        object.__setattr__(self, "times", check_field(positive_int, self.times, "times"))


def greet(argv):
    return parse_config(build_parser(Greeting, prog="greet"), Greeting, argv)


def test_a_file_gives_the_fields_and_the_command_line_overrides_them(tmp_path):
    path = tmp_path / "greeting.json"
    path.write_text(json.dumps({"name": "file", "times": 2, "loud": True, "words": ["a", "b"]}))
    assert greet(["--config", str(path)]) == Greeting("file", 2, True, ("a", "b"))
    assert greet(["--config", str(path), "--times", "3", "--name", "cli", "--words", "c"]) == \
        Greeting("cli", 3, True, ("c",))
    assert greet(["--name", "cli"]) == Greeting("cli")  # no file: as before
    (tmp_path / "part.json").write_text(json.dumps({"times": 4}))
    assert greet(["--config", str(tmp_path / "part.json"), "--name", "x"]) == Greeting("x", 4)


def test_the_option_is_read_as_argparse_reads_it(tmp_path, capsys):
    path = tmp_path / "greeting.json"
    path.write_text(json.dumps({"name": "file"}))
    assert greet([f"--config={path}"]) == greet(["--conf", str(path)]) == Greeting("file")  # an abbreviation
    assert greet(["--words=--config", "--config", str(path)]) == Greeting("file", words=("--config",))
    with pytest.raises(SystemExit):  # --cone-loss or --config: argparse says so, nothing is read
        train.main(["--con", "0.5"])
    assert "ambiguous option: --con could match --cone-loss, --config" in capsys.readouterr().err


def test_toml_files_are_read(tmp_path):
    pytest.importorskip("tomllib")
    path = tmp_path / "greeting.toml"
    path.write_text('name = "toml"\ntimes = 5\nwords = ["w"]\n')
    assert greet(["--config", str(path)]) == Greeting("toml", 5, False, ("w",))


@pytest.mark.parametrize("text, message", [
    ('{"name": "x", "time": 2}', "unknown key 'time': Greeting has no such field (did you mean 'times'?)"),
    ('{"name": "x", "times": 0}', "--times: expected a positive integer, got 0"),
    ('{"name": "x", "times": "2"}', "--times: expected a number, got '2'"),
    ('{"name": ', "not valid JSON"),
    ('["name"]', "expected a table of field names and values, got list"),
    (None, "cannot be read"),
])
def test_a_bad_file_is_a_usage_error(tmp_path, capsys, text, message):
    path = tmp_path / "greeting.json"
    if text is not None:
        path.write_text(text)
    with pytest.raises(SystemExit) as info:
        greet(["--config", str(path)])
    assert info.value.code == 2
    assert message in capsys.readouterr().err


def test_a_required_option_is_still_required_without_the_file(tmp_path, capsys):
    (tmp_path / "part.json").write_text(json.dumps({"times": 4}))
    for argv in ([], ["--config", str(tmp_path / "part.json")]):
        with pytest.raises(SystemExit):
            greet(argv)
        assert "the following arguments are required: --name" in capsys.readouterr().err


def test_write_and_load_config_round_trip(tmp_path):
    config = TrainConfig(task="C", data=("d/C", "d/C-dagger"), out="runs/C", mapping=True, train_only=("actor",),
                         plan_on_seen_map="per-step", gamma=0.99)
    path = write_config(tmp_path / "run" / "train_config.json", config)
    assert load_config(path, TrainConfig) == config
    assert json.loads(path.read_text())["data"] == ["d/C", "d/C-dagger"]
    assert sorted(p.name for p in path.parent.iterdir()) == ["train_config.json"]  # no temporary file left
    evaluation = EvaluateConfig(checkpoint=(("A", Path("runs/A/best.pt")),), envs=3)
    assert load_config(write_config(tmp_path / "evaluate.json", evaluation), EvaluateConfig) == evaluation
    with pytest.raises(ValueError, match="write_config writes JSON"):
        write_config(tmp_path / "x.toml", config)
    path.write_text(json.dumps({"task": "C", "data": ["d"], "out": "o", "batch-size": 2}))
    with pytest.raises(ConfigError, match=r"unknown key 'batch-size'.*did you mean 'batch_size'"):
        load_config(path, TrainConfig)


def test_evaluate_reads_its_append_option_from_a_file(tmp_path):
    path = write_config(tmp_path / "evaluate.json", EvaluateConfig(checkpoint=(("A", "a.pt"), ("", "b.pt")), envs=3))
    parser = evaluate.build_parser()
    assert parse_config(parser, EvaluateConfig, ["--config", str(path)]).checkpoint == \
        (("A", Path("a.pt")), ("", Path("b.pt")))
    assert parse_config(parser, EvaluateConfig, ["--config", str(path), "--checkpoint", "c.pt"]).checkpoint == \
        (("", Path("c.pt")),)


def test_train_runs_from_a_config_file(grid_data, tmp_path):
    config = TrainConfig(task="grid", data=(grid_data,), out=tmp_path / "file", epochs=1, planning_steps=3, width=0.25,
                         batch_size=3, threads=1, no_progress=True, device="cpu")
    path = write_config(tmp_path / "train_config.json", config)
    train.main(["--config", str(path)])
    train.main(["--task", "grid", "--data", str(grid_data), "--out", str(tmp_path / "argv"), "--epochs", "1", *TINY])
    a, b = load_checkpoint(tmp_path / "file" / "last.pt"), load_checkpoint(tmp_path / "argv" / "last.pt")
    assert all((a["model"][k] == b["model"][k]).all() for k in a["model"])
    summary = train.main(["--config", str(path), "--epochs", "2", "--resume"])  # the command line overrides the file
    assert summary["resumed_from_epoch"] == 1 and summary["epochs"] == 2


@pytest.mark.slow
def test_torchrun_reads_the_config_file(grid_data, tmp_path):
    out = tmp_path / "ddp"
    path = write_config(tmp_path / "train_config.json", TrainConfig(
        task="grid", data=(grid_data,), out=out, epochs=1, planning_steps=3, width=0.25, batch_size=3, threads=1,
        no_progress=True, device="cpu"))
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "examples.navnet.train", "--config", str(path)]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads((out / "summary.json").read_text())["processes"] == 2
    assert load_checkpoint(out / "last.pt")["epoch"] == 1
