"""Sharded, resumable datasets: the on-disk store that the examples share.

A dataset directory holds ``manifest.json`` and ``shards/shard-NNNNNN.npz``; shard ``k`` is a pure
function of its seed block, written atomically, so an interrupted generation resumes by skipping
the complete shards and parallel jobs write disjoint blocks. The manifest lists every shard with
its size, SHA-256 and generation settings, and says whether the dataset is ``"complete"``.

The implementation is NavNet's, re-exported here unchanged: the shard naming, the scan of
complete shards, the manifest and :func:`verify_dataset` come from :mod:`examples.navnet.data`,
atomic writes and checksums from :mod:`examples.common.integrity`. This module adds what a
dataset of other contents needs: a writer of a shard of arbitrary arrays, the resume plan
(which shards are missing or unreadable) and the seed block arithmetic.

Every shard carries a ``meta`` member (JSON) with at least "index", "block", "envs",
"attempted", "kept", "dropped" and "steps", the counts the manifest sums.

Example:
    >>> import tempfile, numpy as np
    >>> root = tempfile.mkdtemp()
    >>> meta = {"block": [0, 2], "envs": 2, "attempted": 2, "kept": 2, "dropped": 0, "steps": 5}
    >>> _ = write_arrays_shard(root, 0, {"x": np.arange(3)}, meta, settings={"kind": "demo"})
    >>> resume_plan(root, 3, {"kind": "demo"})
    [1, 2]
    >>> write_manifest(root, {"kind": "demo", "complete": False})["counts"]["steps"]
    5
    >>> seed_blocks(first=100, count=5, per_shard=2)
    [(0, 100, 102), (1, 102, 104), (2, 104, 105)]
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from examples.navnet.data.shards import (  # the one implementation of the store
    MANIFEST,
    SHARD_DIR,
    _savez,
    read_shard_meta,
    shard_files,
    shard_path,
    shard_settings_mismatch,
    verify_dataset,
    write_manifest,
)
from examples.common.integrity import DataError, atomic_write, remove_temp_files, sha256_file
from examples.navnet.data.splits import SPLIT_OFFSETS, SPLIT_SIZE

__all__ = [
    "generate_in_blocks",
    "split_seeds",
    "MANIFEST",
    "SHARD_DIR",
    "SPLIT_OFFSETS",
    "SPLIT_SIZE",
    "DataError",
    "read_json_manifest",
    "read_shard_meta",
    "resume_plan",
    "seed_blocks",
    "shard_path",
    "verify_dataset",
    "write_arrays_shard",
    "write_manifest",
]

_META_KEYS = ("block", "envs", "attempted", "kept", "dropped", "steps")


def split_seeds(split: str, count: int, first: int = 0) -> range:
    """Seeds ``first .. first + count - 1`` of ``split`` ("train", "val" or "test"); the splits' ranges are disjoint."""
    if split not in SPLIT_OFFSETS:
        raise ValueError(f"split must be one of {sorted(SPLIT_OFFSETS)}, got {split!r}")
    if count < 0 or first < 0 or first + count > SPLIT_SIZE:
        raise ValueError(f"seeds first={first}, count={count} leave the split's range of {SPLIT_SIZE}")
    return range(SPLIT_OFFSETS[split] + first, SPLIT_OFFSETS[split] + first + count)


def generate_in_blocks(root, settings: dict, seeds: range, per_shard: int, write_block: Callable[[int, range], object],
                       write_manifest: Callable[..., dict], *, progress: bool = True, desc: str = "shards") -> dict:
    """Write (or complete) a dataset of ``seeds`` in blocks of ``per_shard``; returns its manifest.

    ``write_block(index, seeds)`` writes one shard; ``write_manifest(complete=..., **extra)`` the
    manifest, rewritten after every shard so that an interrupted run says what it holds. A rerun
    skips the complete shards.

    Raises:
        DataError: ``root`` already holds a dataset (or shards) made with other ``settings``.
    """
    root = Path(root)
    manifest_path = root / MANIFEST
    if manifest_path.is_file():
        old = json.loads(manifest_path.read_text())
        differ = [k for k, v in settings.items() if old.get(k) != v]
        if differ:
            raise DataError(f"{root} holds a dataset with other settings ({', '.join(differ)}); use a new directory")
    blocks = seed_blocks(seeds.start, len(seeds), per_shard)
    todo = set(resume_plan(root, len(blocks), settings))
    write_manifest(complete=not todo)
    start = time.time()
    for index, lo, hi in tqdm([b for b in blocks if b[0] in todo], desc=desc, disable=not progress,
                              initial=len(blocks) - len(todo), total=len(blocks)):
        write_block(index, range(lo, hi))
        todo.discard(index)
        write_manifest(complete=not todo)
    return write_manifest(complete=True, seconds_this_run=round(time.time() - start, 1))


def seed_blocks(first: int, count: int, per_shard: int) -> list[tuple[int, int, int]]:
    """``(shard index, first seed, end seed)`` of each block of ``count`` seeds from ``first``."""
    if count < 1 or per_shard < 1:
        raise ValueError(f"count and per_shard must be >= 1, got {count} and {per_shard}")
    return [(k, first + lo, first + min(lo + per_shard, count)) for k, lo in enumerate(range(0, count, per_shard))]


def resume_plan(root, num_shards: int, settings: dict) -> list[int]:
    """Indices in ``[0, num_shards)`` that a (re)run must write: missing, unreadable or truncated shards.

    Temporary files of a killed run are removed first, and so are shards that cannot be read
    (the run writes them again); a readable shard made with other ``settings`` is refused
    (DataError naming it), since it belongs to another dataset.
    """
    folder = Path(root) / SHARD_DIR
    remove_temp_files(folder)
    present = shard_files(root)
    todo = []
    for k in range(num_shards):
        if k not in present:
            todo.append(k)
            continue
        try:
            meta = read_shard_meta(present[k], checksum=False)
        except DataError:
            present[k].unlink()  # truncated or corrupted: removed here, written again by the run
            todo.append(k)
            continue
        differ = shard_settings_mismatch(meta.get("settings"), settings)
        if differ:
            raise DataError(f"{present[k]} was generated with other settings (differ in {differ}); "
                            "use a new directory")
    return todo


def write_arrays_shard(root, index: int, arrays: dict, meta: dict, *, settings: dict | None = None) -> dict:
    """Write shard ``index`` of ``arrays`` with ``meta`` atomically.

    Args:
        root: dataset directory.
        index: shard index.
        arrays: name -> numpy array (no "meta").
        meta: JSON-able dict with at least "block", "envs", "attempted", "kept", "dropped", "steps".
        settings: the generation settings (JSON-able), stored in the metadata and checked on resume.

    Returns:
        The metadata as the manifest lists it (with "index", "bytes" and "sha256").
    """
    missing = [k for k in _META_KEYS if k not in meta]
    if missing:
        raise ValueError(f"meta lacks {', '.join(missing)}")
    if "meta" in arrays:
        raise ValueError("arrays must not hold a member named 'meta'")
    meta = {**meta, "index": int(index), **({"settings": settings} if settings is not None else {})}
    path = shard_path(root, index)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as fh:
        _savez(fh, {**arrays, "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)})
    return {**meta, "bytes": path.stat().st_size, "sha256": sha256_file(path)}


def read_json_manifest(root, kind: str, *, allow_incomplete: bool = False) -> dict:
    """Verify the dataset ``root`` (:func:`verify_dataset`: complete, every shard's SHA-256) and check its "kind"."""
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"no {MANIFEST} in {root}: not a dataset directory")
    try:
        found = json.loads(path.read_text()).get("kind")
    except (json.JSONDecodeError, AttributeError) as err:
        raise DataError(f"{path} is not a JSON manifest: {err}") from None
    if found != kind:
        raise DataError(f"{path} is a dataset of kind {found!r}, expected {kind!r}")
    manifest, _ = verify_dataset(root, allow_incomplete=allow_incomplete)
    return manifest
