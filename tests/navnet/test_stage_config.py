"""Typed stage configs: EvaluateConfig checks itself, and its command line is generated from it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from examples.common.config_cli import build_parser, config_to_dict, flag_of, option, parse_config
from examples.navnet import evaluate
from examples.navnet.evaluate import EvaluateConfig
from examples.navnet.model import TestTimeSettings


def test_every_field_is_an_option_with_help():
    text = evaluate.build_parser().format_help()
    for field in dataclasses.fields(EvaluateConfig):
        assert field.metadata["help"] and flag_of(field.name) in text


def test_the_command_line_and_python_give_one_config():
    argv = ["--checkpoint", "A=runs/A/best.pt", "--checkpoint", "runs/B/best.pt", "--split", "val", "--seeds",
            "1000003", "1000007", "--sample", "--temperature", "0.5", "--pictures", "0", "--true-pose"]
    parsed = parse_config(evaluate.build_parser(), EvaluateConfig, argv)
    made = EvaluateConfig(checkpoint=[("A", "runs/A/best.pt"), ("", "runs/B/best.pt")], split="val",
                          seeds=[1000003, 1000007], sample=True, temperature=0.5, pictures=0, true_pose=True)
    assert parsed == made and hash(parsed) == hash(made)
    assert parsed.checkpoint == (("A", Path("runs/A/best.pt")), ("", Path("runs/B/best.pt")))
    assert parsed.environment_seeds() == [1000003, 1000007]
    assert TestTimeSettings.of(parsed) == TestTimeSettings(sample=True, temperature=0.5)  # what the policies get
    assert json.loads(json.dumps(parsed.to_dict()))["checkpoint"] == [["A", "runs/A/best.pt"], ["", "runs/B/best.pt"]]
    with pytest.raises(dataclasses.FrozenInstanceError):
        parsed.envs = 3


@pytest.mark.parametrize("changes, message", [
    (dict(tasks=("A",), envs=0), r"--envs: expected a positive integer, got 0"),
    (dict(tasks=("A",), temperature=0.5), r"--temperature and --sample-seed apply to sampled actions: add --sample"),
    (dict(tasks=("A",), seeds=(2000001,), envs=3), r"--seeds names the environments itself"),
    (dict(tasks=("A",), seeds=(5,)), r"--seeds 5: outside the test split's seeds"),
    (dict(tasks=("A",), seeds=(2000001, 2000001)), r"--seeds: each environment once"),
    (dict(tasks=("A",), envs=999_999, seed_offset=2), r"--envs / --seed-offset: envs must be >= 1"),
    (dict(pretrained=(), planning_steps=5), r"--pretrained runs each policy with its model card's settings: "
                                            r"leave out --planning-steps"),
    (dict(), r"give at least one --checkpoint, or --tasks for the expert alone"),
    (dict(tasks=("D",)), r"--tasks must name some of"),
    (dict(tasks=("A",), split="train"), r"--split must be 'test' or 'val'"),
    (dict(tasks=("A",), workers=True), r"--workers: expected a number, got True"),
])
def test_a_bad_config_is_refused_when_made(changes, message):
    with pytest.raises(ValueError, match=message):
        EvaluateConfig(**changes)


def test_the_command_line_reports_a_refused_config_as_a_usage_error(capsys):
    with pytest.raises(SystemExit) as err:
        evaluate.main(["--tasks", "A", "--seeds", "2000001", "--envs", "3"])
    assert err.value.code == 2
    assert "--seeds names the environments itself" in capsys.readouterr().err


def test_a_field_without_help_is_refused():
    with pytest.raises(ValueError, match="every config field needs a help text"):
        option(1, "")

    @dataclasses.dataclass(frozen=True)
    class Bare:
        count: int = 1

    with pytest.raises(TypeError, match=r"Bare.count is not declared with option\(\)"):
        build_parser(Bare, prog="bare")


def test_config_to_dict_is_plain_data():
    config = EvaluateConfig(tasks=("A", "B"), out=Path("runs/x"))
    data = config_to_dict(config)
    assert data["tasks"] == ["A", "B"] and data["out"] == "runs/x" and json.dumps(data)
