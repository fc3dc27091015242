"""Resuming VIN training: a crafted ``last.pt`` is refused unread, and a changed setting is named."""

from __future__ import annotations

import pytest

from examples.common.integrity import CheckpointError
from examples.vin import train
from tests.hostile import write_crafted_checkpoint


def _args(tiny_data, out, *extra):
    return [str(tiny_data / "train"), "--val", str(tiny_data / "val"), "--out", str(out), "--k", "4", "--l-h", "8",
            "--l-q", "4", "--lrs", "0.01", "--epochs-per-stage", "1", "--maps-per-batch", "6", "--quiet", *extra]


def test_a_crafted_last_checkpoint_is_refused_with_nothing_run(tiny_data, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    marker = tmp_path / "code-ran"
    write_crafted_checkpoint(out / "last.pt", marker, format="vin-training-checkpoint")
    with pytest.raises(CheckpointError, match="never unpickled"):
        train.main(_args(tiny_data, out))
    assert not marker.exists(), "unpickling last.pt ran code"


def test_resume_names_every_changed_setting(tiny_data, tmp_path):
    out = tmp_path / "run"
    assert train.main(_args(tiny_data, out)) == 0
    with pytest.raises(CheckpointError, match=r"--maps-per-batch 6 \(now 3\); --seed 0 \(now 7\)"):
        train.main(_args(tiny_data, out, "--seed", "7", "--maps-per-batch", "3"))
    assert train.main(_args(tiny_data, out, "--threads", "2")) == 0  # threads may change
    with pytest.raises(CheckpointError, match=r"--init reference \(now torch\); --val-maps None \(now 2\)"):
        train.main(_args(tiny_data, out, "--init", "torch", "--val-maps", "2"))


def test_resume_compares_every_field_but_the_resumable_ones(tiny_data, tmp_path):
    from dataclasses import fields

    from examples.vin.model import VINConfig

    config = train.TrainConfig(tiny_data / "train", val=tiny_data / "val", out=tmp_path / "run")
    compared = set(train._settings(config, VINConfig()))
    assert {f.name for f in fields(train.TrainConfig)} - compared == set(train.RESUMABLE)


def test_the_log_says_what_the_checkpoint_says_after_a_resume(tiny_data, tmp_path):
    import json

    out = tmp_path / "run"
    assert train.main(_args(tiny_data, out, "--lrs", "0.01,0.005", "--max-minutes", "1e-9")) == 0
    (out / "log.jsonl").unlink()  # a run killed after its checkpoint but before its log line
    assert train.main(_args(tiny_data, out, "--lrs", "0.01,0.005")) == 0
    assert [json.loads(line)["epoch"] for line in (out / "log.jsonl").read_text().splitlines()] == [1, 2]
