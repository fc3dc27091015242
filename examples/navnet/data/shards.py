"""On-disk demonstration datasets: sharded, compressed, read lazily by a torch ``Dataset``.

Layout of a dataset directory (written by ``python -m examples.navnet.generate``)::

    DIR/manifest.json                 task, seeds, code version, counts, list of shards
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
  generation settings it was made with (``"settings"``; see ``generate.py``).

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
    >>> _ = write_manifest(root, {"task": "grid", "images": False, "envs_per_shard": 1})
    >>> from examples.navnet.data.dataset import TrajectoryDataset
    >>> ds = TrajectoryDataset(root)
    >>> len(ds), ds[0]["actions"].tolist(), ds[0]["seed"], "images" in ds[0]
    (1, [0, 1, 0], 7, False)
"""

from __future__ import annotations

import json
import os
import re
import zipfile
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from examples.common.integrity import DataError, atomic_write, completeness_warning, sha256_file, verify_files

__all__ = [
    "MANIFEST",
    "SHARD_DIR",
    "FORMAT_VERSION",
    "shard_path",
    "write_shard",
    "read_shard_meta",
    "shard_files",
    "complete_shards",
    "write_manifest",
    "read_manifest",
    "verify_dataset",
    "shard_settings_mismatch",
    "DataError",
]

MANIFEST = "manifest.json"
SHARD_DIR = "shards"
FORMAT_VERSION = 1
#: Deflate level of the shards. Measured on rendered frames: level 3 compresses a frame in
#: 0.17 ms to 3.3 kB, level 6 (numpy's default) in 0.42 ms to 2.8 kB; rendering costs 1-4 ms.
ZIP_LEVEL = 3
_SHARD_RE = re.compile(r"^shard-(\d{6})\.npz$")


def shard_path(root, index: int) -> Path:
    """Path of shard ``index`` under ``root``."""
    return Path(root) / SHARD_DIR / f"shard-{int(index):06d}.npz"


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
        _savez(fh, arrays)
    meta["bytes"] = path.stat().st_size
    meta["sha256"] = sha256_file(path)
    return meta


def _savez(fh, arrays: dict) -> None:
    """``numpy.savez_compressed`` with a chosen deflate level (``np.load`` reads it as usual)."""
    with zipfile.ZipFile(fh, mode="w", compression=zipfile.ZIP_DEFLATED, compresslevel=ZIP_LEVEL, allowZip64=True) as zf:
        for name, value in arrays.items():
            with zf.open(name + ".npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


def read_shard_meta(path, *, checksum: bool = True) -> dict:
    """The metadata of a shard file, with its size ``"bytes"`` and (if ``checksum``) its ``"sha256"``.

    Only the small ``meta`` member is read (and the file hashed): use
    :func:`~examples.common.integrity.check_zip` to check every member.

    Raises:
        DataError (a ValueError): the file is not a readable shard.
    """
    try:
        with np.load(path) as z:
            meta = json.loads(bytes(z["meta"]).decode())
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise DataError(f"{path} is not a readable shard ({type(err).__name__}: {err})") from None
    meta["bytes"] = Path(path).stat().st_size
    if checksum:
        meta["sha256"] = sha256_file(path)
    return meta


def shard_files(root) -> dict[int, Path]:
    """Path of every shard file under ``root`` keyed by index (temporary files ignored)."""
    folder = Path(root) / SHARD_DIR
    if not folder.is_dir():
        return {}
    return {int(m.group(1)): p for p in sorted(folder.iterdir()) if (m := _SHARD_RE.match(p.name))}


def complete_shards(root) -> dict[int, dict]:
    """Metadata of every shard file under ``root`` keyed by index (temporary files ignored; each file hashed)."""
    return {k: read_shard_meta(p) for k, p in shard_files(root).items()}


def write_manifest(root, config: dict, shards: dict[int, dict] | None = None, *, name: str = MANIFEST) -> dict:
    """Write ``manifest.json`` (atomically) from ``config`` and the shards present.

    Args:
        root: dataset directory.
        config: generation settings (task, seeds, code version, ...), stored verbatim; its
            ``"complete"`` says whether every shard of the dataset is present (default True:
            the manifest lists the shards of a dataset written by hand).
        shards: shard metadata by index (default: scan ``root``); each shard's ``"sha256"`` and
            ``"settings"`` (when its metadata has them) are listed with it.
        name: file name (parts of a split generation write their own part manifests).

    Returns:
        The manifest dict.
    """
    shards = complete_shards(root) if shards is None else shards
    metas = [shards[k] for k in sorted(shards)]
    manifest = {
        "format_version": FORMAT_VERSION,
        "complete": True,
        **config,
        "counts": {
            key: int(sum(m[key] for m in metas)) for key in ("envs", "attempted", "kept", "dropped", "steps", "bytes")
        },
        **({"successes": int(sum(m.get("successes", 0) for m in metas))} if any("successes" in m for m in metas) else {}),
        "shards": [
            {"file": shard_path("", m["index"]).as_posix(),
             **{k: m[k] for k in ("index", "block", "envs", "kept", "dropped", "steps", "bytes")},
             **{k: m[k] for k in ("sha256", "settings") if k in m}}
            for m in metas
        ],
    }
    with atomic_write(Path(root) / name, "w") as fh:
        fh.write(json.dumps(manifest, indent=1) + "\n")
    return manifest


def read_manifest(root) -> dict:
    """Read ``root/manifest.json`` (FileNotFoundError / ValueError with the path if missing or bad)."""
    path = Path(root) / MANIFEST
    if not path.is_file():
        if any(Path(root).glob("manifest-part-*.json")):
            raise FileNotFoundError(
                f"no {MANIFEST} in {root}, only part manifests: merge the parts first "
                f"(python -m examples.navnet.generate --merge {root} [PART_DIR ...])"
            )
        raise FileNotFoundError(f"no {MANIFEST} in {root}: not a dataset directory (run examples.navnet.generate)")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DataError(f"{path} is not valid JSON: {err}") from None
    if not isinstance(manifest, dict) or manifest.get("format_version") != FORMAT_VERSION:
        version = manifest.get("format_version") if isinstance(manifest, dict) else None
        raise DataError(f"{path}: format_version {version!r}, expected {FORMAT_VERSION}")
    return manifest


def _claimed(manifest: dict, key: str):
    """The manifest's value of a shard setting (the code version is compared by its source hash)."""
    value = manifest.get(key)
    return (value or {}).get("source_sha256") if key == "code_version" and isinstance(value, dict) else value


def shard_settings_mismatch(settings: Optional[dict], expected: dict) -> list[str]:
    """The keys of ``expected`` on which a shard's recorded ``settings`` differ (all of them if it has none)."""
    if settings is None:
        return sorted(expected)
    return sorted(k for k in expected if settings.get(k) != expected[k])


def verify_dataset(root, *, allow_incomplete: bool = False) -> tuple[dict, list[str]]:
    """Check a dataset before reading it: complete, consistent, every shard intact.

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
    root = Path(root)
    manifest = read_manifest(root)
    warnings = []
    warning = completeness_warning(manifest, root, allow_incomplete=allow_incomplete)
    if warning:
        warnings.append(warning)
    entries = manifest.get("shards", [])
    for entry in entries:
        settings = entry.get("settings")
        if settings is not None:
            differ = [k for k in sorted(settings) if k in manifest and settings[k] != _claimed(manifest, k)]
            if differ:
                raise DataError(f"{root / entry['file']} was generated with other settings than {root / MANIFEST} "
                                f"describes (differ in {differ}): regenerate the dataset into a new directory")
    if any(e.get("sha256") is None for e in entries):
        warnings.append(f"{root / MANIFEST} records no shard checksums (an older dataset): checked its shards' "
                        "zip CRC-32s instead")
    verify_files(root, entries)
    return manifest, warnings
