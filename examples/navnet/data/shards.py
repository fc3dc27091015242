"""On-disk demonstration datasets: sharded, compressed, read lazily by a torch ``Dataset``.

Layout of a dataset directory (written by ``python -m examples.navnet.generate``)::

    DIR/manifest.json                 task, seeds, code version, the config, counts, list of shards
    DIR/shards/shard-000042.npz       the environments of seed block 42

Shard ``k`` holds environments ``k * envs_per_shard ... (k + 1) * envs_per_shard - 1``
(offset by ``seed_offset``), so a shard is a pure function of its block: an interrupted run
resumes by skipping complete shards, and ``--shard I/N`` jobs write disjoint blocks that merge
into one dataset. A shard is a ``.npz`` zip (deflate, level ``ZIP_LEVEL``) with members

* ``env_seeds (E,) int64``, ``env_maps (E, M, N) uint8`` floor maps, ``env_goals (E, 2) int64``;
* per kept trajectory: ``traj_env (n,)`` index into the env arrays, ``traj_attempt (n,)``,
  ``offsets (n + 1,)`` into the step arrays ``observations (S, 9) uint8``,
  ``actions (S,) uint8``, ``poses (S, 3) int16``;
* ``labels (S,) uint8``, only in datasets of learner rollouts (``generate --learner``): the
  expert's action at each visited state, the training target, where ``actions`` holds the
  actions the robot executed (the filter's input); without it the labels are the actions;
* ``images_<t> (T, 60, 80, 3) uint8``, one member per trajectory (only when images are stored):
  zip members decompress independently, so reading one trajectory never inflates the shard;
* ``meta``: JSON with the shard's counts (attempted, kept, dropped), its seed block and the
  generation settings it was made with (``"settings"``; see :mod:`examples.navnet.data.manifests`).

The store itself (shard names, manifests, checksums, resuming) is the examples' shared one,
:mod:`examples.common.shards`; this module adds NavNet's shard of trajectories
(:func:`write_shard`) and names ``examples.navnet.generate`` where a dataset is missing.

The manifest lists every shard with its size, its SHA-256 and its settings. Before reading a
dataset, the tools call :func:`verify_dataset`: it refuses a dataset whose manifest is not
``"complete"`` (unless allowed), shards whose settings disagree with the manifest, and any
shard that is missing, truncated or corrupted, naming the file (:mod:`examples.common.integrity`).
Manifests written before checksums were recorded are still read: their shards are checked by
their zip members' CRC-32s instead (every member inflated once, slower than hashing).

Images are stored rather than re-rendered from seeds and poses. Measured with
``benchmarks/world.py --envs 20`` (Task A, CPU time of one core): reading a stored trajectory
costs about 1.5 ms, re-rendering it about 100 ms (scene construction ~60 ms plus ~30 frames at
2-2.5 ms), so re-rendering would cost about 1.2 core-hours per training epoch at the paper's
scale (45k kept trajectories), every epoch about two thirds of the ~1.9 core-hours that
generating the whole dataset costs once, to save about 5 GB
of disk (about 105 kB per trajectory with images, 0.1 kB without). Datasets written with
``--images none`` keep seeds and poses, from which ``world.scene.Scene`` reproduces the images
exactly.

Example:
    >>> import tempfile, numpy as np
    >>> root = tempfile.mkdtemp()
    >>> traj = dict(observations=np.zeros((3, 9), np.float32), actions=np.array([0, 1, 0]),
    ...             poses=np.array([[1, 1, 0], [1, 2, 0], [1, 2, 1]]), attempt=0)
    >>> env = dict(seed=7, floor_map=np.zeros((19, 19), np.float32), goal=(1, 3), trajectories=[traj], attempted=1)
    >>> _ = write_shard(root, 0, [env], block=(7, 8))
    >>> from examples.common.shards import write_manifest
    >>> _ = write_manifest(root, {"task": "grid", "images": False, "envs_per_shard": 1})
    >>> from examples.navnet.data.dataset import TrajectoryDataset
    >>> ds = TrajectoryDataset(root)
    >>> len(ds), ds[0]["actions"].tolist(), ds[0]["seed"], "images" in ds[0]
    (1, [0, 1, 0], 7, False)
"""

from __future__ import annotations

import json
from typing import Optional, Sequence

import numpy as np

from examples.common import shards as store
from examples.common.integrity import atomic_write, sha256_file
from examples.common.shards import save_npz as _savez
from examples.common.shards import shard_path

__all__ = ["write_shard", "read_manifest", "verify_dataset"]

#: The command that writes NavNet datasets (named where a dataset is missing or only in parts).
GENERATE = "examples.navnet.generate"


def write_shard(root, index: int, envs: Sequence[dict], *, block: tuple[int, int], images: bool = False,
                settings: Optional[dict] = None) -> dict:
    """Write one shard atomically (temporary file, then ``os.replace``; the temporary file is removed on failure).

    Args:
        root: dataset directory.
        index: shard index.
        envs: one dict per environment of the block: "seed", "floor_map" (M, N), "goal" (i, j),
            "attempted" (int) and "trajectories": list of dicts with "observations" (T, 9),
            "actions" (T,), "poses" (T, 3), "attempt" and, if ``images``, "images" (T, H, W, 3).
        block: ``(first_seed, end_seed)`` of the block (for the shard's metadata).
        images: store the trajectories' images.
        settings: the generation settings the shard was made with (JSON-ready), stored in its
            metadata so that a shard can be checked against a later run's settings.

    Returns:
        The shard's metadata dict, with its size ``"bytes"`` and ``"sha256"``.
    """
    path = shard_path(root, index)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    trajs = [(e, t) for e, env in enumerate(envs) for t in env["trajectories"]]
    lengths = [len(t["actions"]) for _, t in trajs]
    arrays["env_seeds"] = np.array([env["seed"] for env in envs], dtype=np.int64)
    m = np.asarray(envs[0]["floor_map"]).shape if envs else (0, 0)
    arrays["env_maps"] = np.array([np.asarray(env["floor_map"]) > 0.5 for env in envs], dtype=np.uint8).reshape(-1, *m)
    arrays["env_goals"] = np.array([env["goal"] for env in envs], dtype=np.int64).reshape(-1, 2)
    arrays["traj_env"] = np.array([e for e, _ in trajs], dtype=np.int64)
    arrays["traj_attempt"] = np.array([t["attempt"] for _, t in trajs], dtype=np.int64)
    arrays["offsets"] = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    cat = lambda key, shape, dtype: (  # noqa: E731
        np.concatenate([np.asarray(t[key]) for _, t in trajs]).astype(dtype) if trajs else np.zeros(shape, dtype)
    )
    arrays["observations"] = cat("observations", (0, 9), np.uint8)
    arrays["actions"] = cat("actions", (0,), np.uint8)
    arrays["poses"] = cat("poses", (0, 3), np.int16)
    labelled = ["labels" in t for _, t in trajs]
    if any(labelled):
        if not all(labelled):
            raise ValueError("either all trajectories or none must carry labels")
        arrays["labels"] = cat("labels", (0,), np.uint8)
    if images:
        for k, (_, t) in enumerate(trajs):
            arrays[f"images_{k}"] = np.asarray(t["images"], dtype=np.uint8)
    attempted = int(sum(env["attempted"] for env in envs))
    meta = {
        "index": int(index),
        "block": [int(block[0]), int(block[1])],
        "envs": len(envs),
        "attempted": attempted,
        "kept": len(trajs),
        "dropped": attempted - len(trajs),
        "steps": int(sum(lengths)),
        "images": bool(images),
    }
    successes = [t["success"] for _, t in trajs if "success" in t]
    if successes:  # learner rollouts keep failed episodes too; count how the driver did
        meta["successes"] = int(sum(bool(v) for v in successes))
    if settings is not None:
        meta["settings"] = settings
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with atomic_write(path) as fh:  # a shard either exists complete or not at all
        _savez(fh, arrays)  # looked up here, so a test can make the disk full
    meta["bytes"] = path.stat().st_size
    meta["sha256"] = sha256_file(path)
    return meta



def read_manifest(root) -> dict:
    """Read ``root/manifest.json`` (FileNotFoundError / ValueError with the path if missing or bad)."""
    return store.read_manifest(root, command=GENERATE)


def verify_dataset(root, *, allow_incomplete: bool = False) -> tuple[dict, list[str]]:
    """Check a dataset before reading it: complete, consistent, every shard intact.

    :func:`examples.common.shards.verify_dataset`, naming ``examples.navnet.generate`` when
    ``root`` holds no manifest.

    Args:
        root: dataset directory.
        allow_incomplete: accept a manifest that is not ``"complete"`` (with a warning).

    Returns:
        ``(manifest, warnings)``; print the warnings.

    Raises:
        DataError: naming the bad file: the manifest is incomplete (unless allowed) or unreadable,
            a shard records other settings than the manifest, or a shard is missing, truncated
            or corrupted (its SHA-256, or for manifests without checksums its zip CRC-32s).
        FileNotFoundError: no manifest.
    """
    return store.verify_dataset(root, allow_incomplete=allow_incomplete, command=GENERATE)
