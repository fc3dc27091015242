"""Offline replay of DAgger rollouts reproduces the closed-loop actions of the driving network."""

from __future__ import annotations

import pytest
import torch

from examples.navnet import diagnose, generate
from examples.navnet.model import NavNet, config_for_task, save_checkpoint

ARGS = ["--task", "grid", "--envs", "4", "--trajectories", "2", "--envs-per-shard", "2", "--max-steps", "12",
        "--no-progress"]


@pytest.fixture(scope="module")
def rollouts(tmp_path_factory):
    torch.manual_seed(3)
    root = tmp_path_factory.mktemp("diagnose")
    config = config_for_task("grid", planning_steps=3)
    ckpt = root / "grid.pt"
    save_checkpoint(ckpt, {"task": "grid", "config": config.to_dict(), "model": NavNet(config).state_dict()})
    assert generate.main([*ARGS, "--learner", str(ckpt), "--out", str(root / "rollouts")]) == 0
    assert generate.main([*ARGS, "--out", str(root / "demos")]) == 0
    return ckpt, root


def test_replay_reproduces_the_driven_actions(rollouts, capsys):
    ckpt, root = rollouts
    result = diagnose.main(["--checkpoint", str(ckpt), "--data", str(root / "rollouts"), "--episodes", "8",
                            "--tail", "5"])
    assert sum(r["episodes"] for r in result.values()) == 8  # all rollouts, whatever their outcome
    for stats in result.values():
        assert stats["replay_agreement"] == 1.0  # teacher forcing == the closed-loop episode
        for key in ("belief_on_true_pose", "mode_is_true_pose", "agrees_with_expert", "revisited_poses"):
            assert 0.0 <= stats[key] <= 1.0
    assert '"replay_agreement": 1.0' in capsys.readouterr().out


def test_bad_arguments(rollouts, tmp_path, capsys):
    ckpt, root = rollouts
    for argv, message in (
        (["--checkpoint", str(ckpt), "--data", str(root / "demos")], "carry no labels"),
        (["--checkpoint", str(ckpt), "--data", str(tmp_path)], "not a dataset directory"),
        (["--checkpoint", str(tmp_path / "none.pt"), "--data", str(root / "rollouts")], "--checkpoint"),
    ):
        with pytest.raises(SystemExit):
            diagnose.main(argv)
        assert message in capsys.readouterr().err


def test_main_and_run_give_the_same_statistics(rollouts, capsys):
    from examples.navnet.evaluation.diagnosis import DiagnoseConfig, run

    ckpt, root = rollouts
    by_argv = diagnose.main(["--checkpoint", str(ckpt), "--data", str(root / "rollouts"), "--episodes", "3",
                             "--tail", "4"])
    by_config = run(DiagnoseConfig(checkpoint=ckpt, data=root / "rollouts", episodes=3, tail=4))
    assert by_argv == by_config
    printed = capsys.readouterr().out
    assert printed.count('"replay_agreement"') == 2 * len(by_config)  # both printed the statistics


def test_run_reports_what_the_files_lack_as_config_errors(rollouts, tmp_path):
    from examples.common.config_cli import ConfigError
    from examples.navnet.evaluation.diagnosis import DiagnoseConfig, run

    ckpt, root = rollouts
    with pytest.raises(ConfigError, match=r"--data .*demos: expert demonstrations carry no labels"):
        run(DiagnoseConfig(checkpoint=ckpt, data=root / "demos"))
    with pytest.raises(ConfigError, match=r"^--checkpoint: "):
        run(DiagnoseConfig(checkpoint=tmp_path / "none.pt", data=root / "rollouts"))
