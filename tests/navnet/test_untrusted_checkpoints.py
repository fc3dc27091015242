"""A crafted ``OUT/last.pt`` is refused when NavNet training resumes, with nothing in it run."""

from __future__ import annotations

import pytest

from examples.navnet.model import CheckpointError
from examples.navnet.training.checked_run import run
from examples.navnet.training.config import TrainConfig
from tests.hostile import write_crafted_checkpoint


def test_a_crafted_last_checkpoint_is_refused_with_nothing_run(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    marker = tmp_path / "code-ran"
    write_crafted_checkpoint(out / "last.pt", marker, format="navnet-checkpoint", version=1)
    with pytest.raises(CheckpointError, match="never unpickled"):
        run(TrainConfig(task="grid", data=(tmp_path / "data",), out=out, resume=True, device="cpu"))
    assert not marker.exists(), "unpickling last.pt ran code"


def test_resume_refuses_a_changed_setting_not_declared_resumable(tmp_path):
    from examples.common.config_cli import ConfigError
    from examples.navnet.model import save_checkpoint
    from examples.navnet.training.checked_run import RESUMABLE

    out = tmp_path / "run"
    recorded = TrainConfig(task="grid", data=(tmp_path / "data",), out=out, resume=True, device="cpu")
    save_checkpoint(out / "last.pt", {"task": "grid", "config": {}, "model": {}, "train_config": recorded.to_dict()})
    other_data = TrainConfig(task="grid", data=(tmp_path / "elsewhere",), out=out, resume=True, device="cpu")
    with pytest.raises(ConfigError, match="other settings: --data"):
        run(other_data)
    assert "data" not in RESUMABLE and "epochs" in RESUMABLE
