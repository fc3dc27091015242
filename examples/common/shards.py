"""Sharded, resumable datasets: the on-disk store that the examples share.

A dataset directory holds ``manifest.json`` and ``shards/shard-NNNNNN.npz``; shard ``k`` is a pure
function of its seed block, written atomically, so an interrupted generation resumes by skipping
the complete shards and parallel jobs write disjoint blocks. The manifest lists every shard with
its size, SHA-256 and generation settings, and says whether the dataset is ``"complete"``.

Nothing here knows what a shard holds beyond its ``meta`` member (JSON) with at least "index",
"block", "envs", "attempted", "kept", "dropped" and "steps", the counts the manifest sums. Each
example writes its own arrays: NavNet's trajectories (:mod:`examples.navnet.data.shards`), the
VIN's and QMDP-net's environments through :func:`write_arrays_shard`. Atomic writes and checksums
are :mod:`examples.common.integrity`'s, the split seeds :mod:`examples.common.splits`'.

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
import re
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Optional

import numpy as np
from tqdm import tqdm

from examples.common.integrity import (DataError, atomic_write, completeness_warning, remove_temp_files, sha256_file,
                                       verify_files)

__all__ = [
    "generate_in_blocks",
    "MANIFEST",
    "SHARD_DIR",
    "FORMAT_VERSION",
    "ZIP_LEVEL",
    "complete_shards",
    "read_json_manifest",
    "read_manifest",
    "read_shard_meta",
    "resume_plan",
    "save_npz",
    "seed_blocks",
    "shard_files",
    "shard_path",
    "shard_settings_mismatch",
    "verify_dataset",
    "write_arrays_shard",
    "write_manifest",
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


def save_npz(fh, arrays: dict) -> None:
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


def read_manifest(root, *, command: Optional[str] = None) -> dict:
    """Read ``root/manifest.json`` (FileNotFoundError / DataError with the path if missing or bad).

    ``command`` (a module, e.g. ``examples.navnet.generate``) is named in the error as the way
    to make the dataset, or to merge its parts.
    """
    path = Path(root) / MANIFEST
    if not path.is_file():
        if any(Path(root).glob("manifest-part-*.json")):
            how = f" (python -m {command} --merge {root} [PART_DIR ...])" if command else ""
            raise FileNotFoundError(f"no {MANIFEST} in {root}, only part manifests: merge the parts first{how}")
        how = f" (run {command})" if command else ""
        raise FileNotFoundError(f"no {MANIFEST} in {root}: not a dataset directory{how}")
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
    """The names of the settings of ``expected`` that a shard's recorded ``settings`` differ in (all if it has none).

    A setting that is itself a dict (a config) is compared field by field and its differing
    fields are named, since they are what a command line sets.

    Example:
        >>> shard_settings_mismatch({"gridworld": {"size": 8, "trajectories": 7}, "maps": 5},
        ...                         {"gridworld": {"size": 8, "trajectories": 3}, "maps": 5})
        ['trajectories']
    """
    if settings is None:
        return sorted(expected)
    differ = []
    for key, value in expected.items():
        found = settings.get(key)
        if isinstance(value, dict) and isinstance(found, dict):
            differ += [k for k in set(value) | set(found) if value.get(k) != found.get(k)]
        elif found != value:
            differ.append(key)
    return sorted(differ)


def verify_dataset(root, *, allow_incomplete: bool = False, command: Optional[str] = None) -> tuple[dict, list[str]]:
    """Check a dataset before reading it: complete, consistent, every shard intact.

    Args:
        root: dataset directory.
        allow_incomplete: accept a manifest that is not ``"complete"`` (with a warning).
        command: the module that makes such datasets, named when there is no manifest.

    Returns:
        ``(manifest, warnings)``; print the warnings.

    Raises:
        DataError: naming the bad file: the manifest is incomplete (unless allowed) or unreadable,
            a shard records other settings than the manifest, or a shard is missing, truncated
            or corrupted (its SHA-256, or for manifests without checksums its zip CRC-32s).
        FileNotFoundError: no manifest.
    """
    root = Path(root)
    manifest = read_manifest(root, command=command)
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


_META_KEYS = ("block", "envs", "attempted", "kept", "dropped", "steps")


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
        differ = shard_settings_mismatch(old, settings)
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
        save_npz(fh, {**arrays, "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)})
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
