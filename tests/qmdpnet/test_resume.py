"""Resuming QMDP-net training: a crafted ``last.pt`` is refused unread, and any changed setting is refused by name."""

from __future__ import annotations

import pytest

from examples.common.integrity import CheckpointError
from examples.qmdpnet import generate, train
from tests.hostile import write_crafted_checkpoint


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("qmdpnet-data")
    assert generate.main([str(d / "train"), "--split", "train", "--size", "6", "--envs", "4", "--trajectories", "2",
                          "--quiet"]) == 0
    assert generate.main([str(d / "val"), "--split", "val", "--size", "6", "--envs", "2", "--quiet"]) == 0
    return d


def _args(data, out, *extra):
    return [str(data / "train"), "--val", str(data / "val"), "--out", str(out), "--K", "2", "--hidden", "4",
            "--batch-size", "8", "--lim-epochs", "1", "--epochs", "0", "--quiet", *extra]


def test_a_crafted_last_checkpoint_is_refused_with_nothing_run(data, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    marker = tmp_path / "code-ran"
    write_crafted_checkpoint(out / "last.pt", marker, format="qmdpnet-training-checkpoint")
    with pytest.raises(CheckpointError, match="never unpickled"):
        train.main(_args(data, out))
    assert not marker.exists(), "unpickling last.pt ran code"


def test_resume_refuses_every_changed_setting(data, tmp_path):
    out = tmp_path / "run"
    assert train.main(_args(data, out)) == 0
    with pytest.raises(CheckpointError, match=r"--lim-traj-len 4 \(now 2\); --batch-size 8 \(now 3\); --lr 0.005 "
                                              r"\(now 0.5\); --seed 0 \(now 7\)"):
        train.main(_args(data, out, "--lr", "0.5", "--seed", "7", "--batch-size", "3", "--lim-traj-len", "2"))
    other = data / "val"  # another data directory is another training too
    with pytest.raises(CheckpointError, match="--train"):
        train.main([str(other)] + _args(data, out)[1:])
    assert train.main(_args(data, out, "--epochs", "1")) == 0  # training longer is a resume


def test_the_log_says_what_the_checkpoint_says_after_a_resume(data, tmp_path):
    import json

    out = tmp_path / "run"
    assert train.main(_args(data, out)) == 0
    log = out / "log.jsonl"
    # a run killed after writing its log line but before its checkpoint left one line too many
    log.write_text(log.read_text() * 2)
    assert train.main(_args(data, out, "--epochs", "1")) == 0
    assert [json.loads(line)["epoch"] for line in log.read_text().splitlines()] == [1, 2]
