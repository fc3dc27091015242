"""Sharded, resumable demonstration datasets of the grid POMDP."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from examples.common.integrity import DataError
from examples.common.shards import shard_path
from examples.common.splits import split_seeds
from examples.qmdpnet.data import GridDataset, collate, episodes_of
from examples.qmdpnet.generate import generate, main
from examples.qmdpnet.pomdp import STAY, GridConfig, observation_index, sample_environment

CONFIG = GridConfig(size=6)


def _make(root, envs=6, per_shard=2, trajectories=2, config=CONFIG):
    return generate(root, config, split="train", envs=envs, trajectories=trajectories, envs_per_shard=per_shard,
                    progress=False)


def test_dataset_holds_the_expert_episodes(tmp_path):
    manifest = _make(tmp_path)
    assert manifest["complete"] and manifest["counts"]["envs"] == 6 and len(manifest["shards"]) == 3
    assert all(len(s["sha256"]) == 64 for s in manifest["shards"])
    ds = GridDataset(tmp_path)
    assert len(ds) == 12 and ds.config == CONFIG
    item = ds[3]
    env = sample_environment(item["seed"], CONFIG, 2)
    assert np.array_equal(item["grid"] > 0.5, env.grid)
    assert item["actions"][0] == STAY and len(item["actions"]) == len(item["observations"])
    assert item["b0"].sum() == env.b0[item["trajectory"]].sum()
    # the observation stored at step 0 is the start cell's noisy reading
    a = ds.arrays
    e = ds.episodes[3]
    assert tuple(a["positions"][a["starts"][e]]) == tuple(env.start[item["trajectory"]])
    episodes = episodes_of(ds)
    assert episodes["b0"].shape == (12, 6, 6) and torch.equal(episodes["seed"][3], torch.tensor(item["seed"]))


def test_resume_writes_only_missing_and_corrupt_shards(tmp_path):
    _make(tmp_path)
    first = {k: shard_path(tmp_path, k).read_bytes() for k in range(3)}
    shard_path(tmp_path, 1).unlink()
    shard_path(tmp_path, 2).write_bytes(first[2][:50])  # truncated
    stamp = shard_path(tmp_path, 0).stat().st_mtime_ns
    manifest = _make(tmp_path)
    assert shard_path(tmp_path, 0).stat().st_mtime_ns == stamp  # untouched
    assert all(shard_path(tmp_path, k).read_bytes() == first[k] for k in range(3))  # same bytes: pure functions
    assert manifest["complete"]


def test_other_settings_are_refused(tmp_path):
    _make(tmp_path)
    with pytest.raises(DataError, match="other settings"):
        _make(tmp_path, trajectories=3)
    with pytest.raises(DataError, match="other settings"):
        _make(tmp_path, config=GridConfig(size=6, p_move=1.0))


def test_corrupt_shard_is_named_when_read(tmp_path):
    _make(tmp_path)
    data = bytearray(shard_path(tmp_path, 1).read_bytes())
    data[-30] ^= 0xFF
    shard_path(tmp_path, 1).write_bytes(bytes(data))
    with pytest.raises(DataError, match="shard-000001"):
        GridDataset(tmp_path)


def test_incomplete_dataset_is_refused_unless_allowed(tmp_path):
    _make(tmp_path)
    path = tmp_path / "manifest.json"
    manifest = json.loads(path.read_text())
    path.write_text(json.dumps({**manifest, "complete": False}))
    with pytest.raises(DataError, match="incomplete"):
        GridDataset(tmp_path)
    assert len(GridDataset(tmp_path, allow_incomplete=True)) == 12


def test_splits_are_disjoint_and_checked():
    assert split_seeds("val", 3).start == 1_000_000 and split_seeds("test", 2, first=5)[0] == 2_000_005
    with pytest.raises(ValueError, match="split"):
        split_seeds("dev", 3)
    with pytest.raises(ValueError, match="range"):
        split_seeds("train", 2, first=999_999)


def test_collate_shifts_labels_and_limits():
    it = {"grid": np.zeros((4, 4), np.float32), "goal": np.zeros((4, 4), np.float32), "b0": np.ones((4, 4), np.float32),
          "actions": np.array([4, 0, 1, 2, 3, 0]), "observations": np.arange(6)}
    batch = collate([it], limit=4)
    assert batch["actions"].tolist() == [[4, 0, 1, 2]] and batch["labels"].tolist() == [[0, 1, 2, 3]]
    assert batch["observations"].tolist() == [[0, 1, 2, 3]]
    with pytest.raises(ValueError, match="decision"):
        collate([dict(it, actions=np.array([4]), observations=np.array([0]))])


def test_generate_cli(tmp_path, capsys):
    assert main([str(tmp_path / "d"), "--split", "val", "--size", "6", "--envs", "3", "--quiet"]) == 0
    assert "3 environments, 3 episodes" in capsys.readouterr().out
    assert GridDataset(tmp_path / "d").manifest["split"] == "val"


def test_observations_are_stored_as_indices(tmp_path):
    _make(tmp_path, envs=2, per_shard=2, trajectories=1)
    ds = GridDataset(tmp_path)
    assert ds.arrays["observations"].max() < 16
    assert int(observation_index(torch.tensor([True, True, True, True]))) == 15


def test_the_expert_fed_the_training_inputs_gives_the_labels(tmp_path):
    """No off-by-one: filtering (action t, observation t) from b0, the expert chooses label t (action t + 1)."""
    import algoprior as ap
    from examples.qmdpnet.expert import QMDPExpert
    from examples.qmdpnet.model import observation_bits

    config = GridConfig(size=7)
    generate(tmp_path, config, split="train", envs=6, trajectories=3, envs_per_shard=6, progress=False)
    ds = GridDataset(tmp_path)
    batch = collate([ds[i] for i in range(len(ds))])
    expert = QMDPExpert(config)
    with ap.validation(False):
        goal = torch.nonzero(batch["goal"])[:, 1:]
        expert.reset(batch["grid"] > 0.5, goal, batch["b0"])
        chosen = torch.stack([expert.act(batch["actions"][:, t], observation_bits(batch["observations"][:, t]) > 0.5)
                              for t in range(batch["actions"].shape[1])], 1)
    mask = batch["mask"]
    assert torch.equal(chosen[mask], batch["labels"][mask])
