"""Dataset format, generation CLI, resume after interruption, ``--shard`` merge, bad arguments."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from examples.common.splits import SPLIT_OFFSETS, SPLIT_SIZE
from examples.navnet import data, generate
from examples.navnet.data import generate_dataset, generation
from examples.navnet.world.episodes import make_layout, sample_start
from examples.navnet.expert import ClairvoyantExpert
from examples.navnet.world.rollout import run_episode

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[2]
ARGS = ["--task", "grid", "--envs", "4", "--trajectories", "2", "--envs-per-shard", "1", "--no-progress"]


def shard_contents(root):
    """Every array of every shard (zip timestamps differ between runs; contents must not)."""
    out = {}
    for index in sorted(data.complete_shards(root)):
        with np.load(data.shard_path(root, index)) as z:
            out[index] = {k: z[k].copy() for k in z.files}
    return out


def assert_same_contents(a, b):
    assert sorted(a) == sorted(b)
    for index in a:
        assert sorted(a[index]) == sorted(b[index])
        for key in a[index]:
            np.testing.assert_array_equal(a[index][key], b[index][key], err_msg=f"shard {index} {key}")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("ref")
    assert generate.main([*ARGS, "--out", str(root)]) == 0
    return root


def test_round_trip_matches_the_expert(reference):
    manifest = data.read_manifest(reference)
    assert manifest["task"] == "grid" and manifest["complete"] and not manifest["images"]
    assert manifest["seeds"] == {"first": 0, "end": 4}
    counts = manifest["counts"]
    assert counts["envs"] == 4 and counts["attempted"] == 8 and counts["kept"] + counts["dropped"] == 8
    assert set(manifest["code_version"]) == {"git", "package", "source_sha256"}
    ds = data.TrajectoryDataset(reference)
    assert len(ds) == counts["kept"] > 0
    expert = ClairvoyantExpert()
    for item in ds:
        layout = make_layout("grid", item["seed"])
        start = sample_start(layout, "grid", np.random.default_rng([item["seed"], item["attempt"]]))
        res = run_episode(layout, "grid", expert, start)
        assert res.success
        np.testing.assert_array_equal(item["actions"], res.actions)
        np.testing.assert_array_equal(item["poses"], res.poses)
        np.testing.assert_array_equal(item["observations"], res.observations)
        assert item["observations"].dtype == np.float32 and item["actions"].dtype == np.int64
        assert item["map"].dtype == np.float32 and item["map"].shape == (19, 19)
        np.testing.assert_array_equal(item["map"], layout.walls.astype(np.float32))
        assert item["goal"][layout.goal] == 1 and item["goal"].sum() == 1
        assert "images" not in item and item["task"] == "grid"
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_collate_pads_and_masks(reference):
    ds = data.TrajectoryDataset(reference)
    items = [ds[i] for i in range(min(3, len(ds)))]
    batch = data.collate_trajectories(items)
    t_max = max(len(it["actions"]) for it in items)
    assert batch["actions"].shape == (len(items), t_max) and batch["actions"].dtype == torch.int64
    assert batch["observations"].shape == (len(items), t_max, 9)
    assert batch["map"].shape == batch["goal"].shape == (len(items), 19, 19)
    for b, it in enumerate(items):
        n = len(it["actions"])
        assert batch["mask"][b].sum() == n and batch["mask"][b, :n].all()
        assert torch.equal(batch["actions"][b, :n], torch.from_numpy(it["actions"]))
        assert (batch["actions"][b, n:] == 0).all()
    loader = torch.utils.data.DataLoader(ds, batch_size=2, collate_fn=data.collate_trajectories)
    assert sum(int(b["mask"].any(1).sum()) for b in loader) == len(ds)


def test_images_round_trip(tmp_path, monkeypatch):
    class FakeScene:  # stands in for the pybullet scene: the image encodes the pose
        def __init__(self, layout, task):
            pass

        def render(self, pose):
            return np.full((60, 80, 3), pose, dtype=np.uint8)

    monkeypatch.setattr(generation, "open_renderer", FakeScene)
    # Task "grid" has no camera; store images of a synthetic run to exercise the format.
    monkeypatch.setattr(generate_dataset, "GRID_TASK", "none")
    assert generate.main([*ARGS[:3], "2", *ARGS[4:], "--images", "store", "--out", str(tmp_path)]) == 0
    ds = data.TrajectoryDataset(tmp_path)
    assert ds.has_images and len(ds) > 0
    for item in ds:
        assert item["images"].shape == (len(item["actions"]), 60, 80, 3) and item["images"].dtype == np.uint8
        np.testing.assert_array_equal(item["images"][:, 0, 0, :], item["poses"].astype(np.uint8))
    batch = data.collate_trajectories([ds[0], ds[len(ds) - 1]])
    assert batch["images"].shape[:2] == batch["mask"].shape


def test_resume_after_partial_shards(tmp_path, reference):
    assert generate.main([*ARGS, "--out", str(tmp_path)]) == 0
    # Simulate an interrupted run: one shard missing, one half-written temporary file.
    data.shard_path(tmp_path, 1).unlink()
    tmp = data.shard_path(tmp_path, 2).with_name(".shard-000002.npz.tmp-99999")
    tmp.write_bytes(data.shard_path(tmp_path, 2).read_bytes()[:100])
    data.shard_path(tmp_path, 2).unlink()
    before = data.shard_path(tmp_path, 0).stat().st_mtime_ns
    assert generate.main([*ARGS, "--out", str(tmp_path)]) == 0
    assert data.shard_path(tmp_path, 0).stat().st_mtime_ns == before  # complete shards are skipped
    assert not tmp.exists()  # the interrupted run's temporary file is removed
    assert_same_contents(shard_contents(tmp_path), shard_contents(reference))
    assert data.read_manifest(tmp_path)["counts"] == data.read_manifest(reference)["counts"]


def test_resume_after_kill(tmp_path, reference):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [os.environ.get("PYTHONPATH"), str(REPO)]))}
    cmd = [sys.executable, "-m", "examples.navnet.generate", *ARGS, "--out", str(tmp_path)]
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        while not data.shard_path(tmp_path, 1).exists() and proc.poll() is None and time.time() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert len(data.complete_shards(tmp_path)) < 4  # the kill came before the end
    assert generate.main([*ARGS, "--out", str(tmp_path)]) == 0
    ds, ref = data.TrajectoryDataset(tmp_path), data.TrajectoryDataset(reference)
    assert len(ds) == len(ref)
    got = sorted((it["seed"], it["attempt"], it["actions"].tolist()) for it in ds)
    assert got == sorted((it["seed"], it["attempt"], it["actions"].tolist()) for it in ref)


def test_shard_parts_merge_into_one_dataset(tmp_path, reference):
    parts = [tmp_path / "p0", tmp_path / "p1"]
    for i, part in enumerate(parts):
        workers = ["--workers", "2"] if i == 0 else []  # parallel workers write the same shards
        assert generate.main([*ARGS, *workers, "--shard", f"{i}/2", "--out", str(part)]) == 0
        manifest = json.loads((part / f"manifest-part-{i}-of-2.json").read_text())
        assert manifest["part"] == [i, 2] and manifest["complete"]
        assert sorted(s["index"] for s in manifest["shards"]) == [k for k in range(4) if k % 2 == i]
    out = tmp_path / "merged"
    assert generate.main(["--merge", str(out), *map(str, parts)]) == 0
    merged = data.read_manifest(out)
    assert merged["complete"] and merged["counts"] == data.read_manifest(reference)["counts"]
    assert_same_contents(shard_contents(out), shard_contents(reference))
    # A part of another generation does not merge.
    other = tmp_path / "other"
    assert generate.main([*ARGS, "--envs", "1", "--trajectories", "1", "--out", str(other)]) == 0
    with pytest.raises(SystemExit):
        generate.main(["--merge", str(out), str(other)])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--task", "D", "--envs", "1", "--out", "x"], "invalid choice: 'D'"),
        (["--task", "A", "--envs", "0", "--out", "x"], "positive integer"),
        (["--task", "A", "--envs", "-3", "--out", "x"], "positive integer"),
        (["--task", "A", "--envs", "1", "--out", "x", "--shard", "2/2"], "0 <= I < N"),
        (["--task", "A", "--envs", "1"], "--out is required"),
        (["--task", "grid", "--envs", "1", "--out", "x", "--images", "store"], "no camera images"),
        (["--task", "A", "--envs", "1000001", "--out", "x"], "within the split"),
    ],
)
def test_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit) as err:
        generate.main(argv)
    assert err.value.code == 2
    assert message in capsys.readouterr().err


def test_unwritable_output(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(SystemExit):
        generate.main(["--task", "grid", "--envs", "1", "--out", str(blocker / "sub")])
    assert "not writable" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        generate.main(["--task", "grid", "--envs", "1", "--out", str(blocker)])
    assert "not a directory" in capsys.readouterr().err


def test_resume_with_other_settings_is_refused(tmp_path, capsys):
    assert generate.main([*ARGS, "--out", str(tmp_path)]) == 0
    with pytest.raises(SystemExit):
        generate.main([*ARGS, "--trajectories", "3", "--out", str(tmp_path)])
    assert "other settings" in capsys.readouterr().err


def test_complete_dataset_from_other_sources_is_named_as_such(tmp_path, capsys, monkeypatch):
    assert generate.main([*ARGS, "--out", str(tmp_path)]) == 0
    monkeypatch.setattr(generate_dataset, "code_version", lambda: {"git": None, "package": None, "source_sha256": "0" * 16})
    with pytest.raises(SystemExit):
        generate.main([*ARGS, "--out", str(tmp_path)])
    assert "already holds this generation, complete, made by other sources" in capsys.readouterr().err


def test_dataset_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest.json"):
        data.TrajectoryDataset(tmp_path)
    with pytest.raises(ValueError, match="at least one"):
        data.collate_trajectories([])
    assert SPLIT_OFFSETS["val"] - SPLIT_OFFSETS["train"] >= SPLIT_SIZE
    assert SPLIT_OFFSETS["test"] - SPLIT_OFFSETS["val"] >= SPLIT_SIZE
