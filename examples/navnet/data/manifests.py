"""A generation's manifests on disk: what a rerun may keep, the manifests of ``--shard`` parts, and their merge.

A generation is described by its settings (:data:`SETTING_KEYS`: task, seeds, scale, expert,
learner and the source hash); every manifest and every shard in its directory records them.
Before any work a rerun checks the directory (:func:`check_existing`): shards of this
generation that are intact are kept, corrupted or truncated ones removed (the run writes them
again), and anything made with other settings is refused. Parts of a split generation
(``--shard I/N``) write their own part manifests, and :func:`merge` joins them into one dataset.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
from pathlib import Path
from typing import Optional

from examples.common.config_cli import ConfigError
from examples.common.integrity import DataError, atomic_write, check_zip, remove_temp_files, verify_file
from examples.common.shards import (
    MANIFEST,
    SHARD_DIR,
    complete_shards,
    read_shard_meta,
    shard_files,
    shard_path,
    shard_settings_mismatch,
    write_manifest,
)

__all__ = ["SETTING_KEYS", "settings_of", "manifest_name", "write_part_manifest", "check_existing", "merge"]

#: Settings that must agree between a resumed run, the parts of a split run and a merge.
SETTING_KEYS = ("task", "split", "seed_offset", "envs", "trajectories", "envs_per_shard", "images", "max_steps",
                "expert", "learner", "code_version")


def settings_of(manifest: dict) -> dict:
    """The generation settings a manifest records (each shard records the same)."""
    settings = {k: manifest.get(k) for k in SETTING_KEYS}
    # The data depend on the generating sources, not on the state of unrelated files
    # (``git describe --dirty``): compare the source hash only.
    settings["code_version"] = (settings["code_version"] or {}).get("source_sha256")
    return settings


def manifest_name(part: tuple[int, int]) -> str:
    """``manifest.json`` of a whole generation, ``manifest-part-I-of-N.json`` of part I of N."""
    return MANIFEST if part[1] == 1 else f"manifest-part-{part[0]}-of-{part[1]}.json"


def write_part_manifest(root: Path, record: dict, part: tuple[int, int], blocks: list[int], metas: dict) -> dict:
    """The manifest of part ``part`` (its seed ``blocks``), listing the shards of ``metas`` written so far."""
    shards = {k: m for k, m in metas.items() if k in set(blocks)}
    # Parts sharing a directory must not overwrite each other's manifest: each writes its own.
    return write_manifest(
        root,
        {**record, "part": None if part[1] == 1 else list(part), "complete": len(shards) == len(blocks)},
        shards,
        name=manifest_name(part),
    )


def _checked_shard(path: Path, sha256: Optional[str]) -> dict:
    """The metadata of an intact shard: checked against ``sha256`` if known, else by its zip CRC-32s.

    Raises:
        DataError: the shard is corrupted or truncated.
    """
    if sha256 is None:
        check_zip(path)
        return read_shard_meta(path)
    digest = verify_file(path, sha256=sha256)
    return {**read_shard_meta(path, checksum=False), "sha256": digest}


def _recorded_checksums(out: Path) -> dict[int, str]:
    """SHA-256 of each shard as the manifests in ``out`` list it (shards of one generation are identical)."""
    sums = {}
    for mf in sorted(out.glob("manifest*.json")):
        try:
            entries = json.loads(mf.read_text()).get("shards", [])
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            continue
        for entry in entries:
            if entry.get("sha256"):
                sums[int(entry["index"])] = entry["sha256"]
    return sums


def check_existing(out: Path, record: dict, part: tuple[int, int], blocks: list[int]) -> dict[int, dict]:
    """Check what ``out`` holds before any work; the metadata of this part's intact shards.

    Args:
        out: the dataset directory.
        record: the manifest's description of this generation (its settings, ``"seeds"``, ...).
        part: ``(I, N)`` of ``--shard``.
        blocks: the seed blocks of this part.

    Every manifest and every shard in ``out`` must record this generation's settings; this
    part's corrupted or truncated shards are removed (and regenerated), as are its temporary files.

    Raises:
        ConfigError: ``out`` holds a generation (or a shard) with other settings.
    """
    settings = settings_of(record)
    for mf in sorted(out.glob("manifest*.json")):
        try:
            recorded = json.loads(mf.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            continue  # rewritten by the run
        if not isinstance(recorded, dict):
            continue
        old = settings_of(recorded)
        diff = sorted(k for k in SETTING_KEYS if old[k] != settings[k])
        if diff == ["code_version"] and recorded.get("complete") and mf.name == manifest_name(part):
            raise ConfigError(f"--out {out} already holds this generation, complete, made by other sources "
                              f"(source hash {old['code_version']}, now {settings['code_version']}): "
                              "use it as it is, or generate into a new directory")
        if diff:
            raise ConfigError(f"--out {out} already holds a generation with other settings ({mf.name} differs in "
                              f"{diff}); use a new directory")
    mine = set(blocks)
    remove_temp_files(out / SHARD_DIR, [shard_path(out, k).name for k in mine])
    sums = _recorded_checksums(out)
    metas = {}
    for index, path in shard_files(out).items():
        if index in mine:
            try:
                meta = _checked_shard(path, sums.get(index))
            except DataError as err:
                print(f"[generate] {err}: regenerating it", file=sys.stderr)
                path.unlink()
                continue
        else:
            try:
                meta = read_shard_meta(path, checksum=False)
            except DataError:
                continue  # another part's shard: that part checks and regenerates it
        differ = shard_settings_mismatch(meta.get("settings"), settings)
        if differ:
            why = ("records no generation settings (written by an older version)" if meta.get("settings") is None
                   else f"was generated with other settings (differ in {differ})")
            raise ConfigError(f"--out {out}: {path} {why}; use a new directory")
        if index in mine:
            per, first = record["envs_per_shard"], record["seeds"]["first"]
            block = [first + index * per, first + min(record["envs"], (index + 1) * per)]
            if meta.get("block") != block:
                raise ConfigError(f"--out {out}: {path} holds the seeds {meta.get('block')}, not its block {block}; "
                                  "use a new directory")
            metas[index] = meta
    return metas


def merge(out: Path, parts: list[Path], *, config: Optional[dict] = None) -> dict:
    """Merge ``--shard`` parts into ``out`` and write its ``manifest.json``.

    Every part's manifest (``manifest.json`` or ``manifest-part-*.json``) must describe the same
    generation; shards are copied into ``out`` (a shard present twice must be identical).

    Args:
        out: the merged dataset's directory.
        parts: the parts' directories.
        config: the merge's own config (plain data), recorded in the manifest as ``"config"``.

    Returns:
        The merged manifest; ``manifest["complete"]`` says whether every seed block is present.

    Raises:
        ValueError: no manifest, parts of different generations, a shard that differs between
            two parts; DataError (a ValueError) for a corrupted shard or one of other settings.
    """
    out = Path(out)
    (out / SHARD_DIR).mkdir(parents=True, exist_ok=True)
    manifests = []
    for root in [out, *parts]:
        for mf in sorted(Path(root).glob("manifest*.json")):
            manifests.append((mf, json.loads(mf.read_text())))
    if not manifests:
        raise ValueError(f"no manifest found in {[str(p) for p in [out, *parts]]}")
    first_path, first = manifests[0]
    record = {k: first.get(k) for k in ("seeds",) + SETTING_KEYS}
    if config is not None:
        record["config"] = config
    for mf, other in manifests[1:]:
        diff = sorted(k for k in SETTING_KEYS if settings_of(other)[k] != settings_of(first)[k])
        if diff:
            raise ValueError(f"{mf} and {first_path} describe different generations (differ in {diff})")
    settings = settings_of(first)
    recorded = {}  # (root, index) -> SHA-256 the root's manifests list for the shard
    for mf, other in manifests:
        for entry in other.get("shards", []):
            if entry.get("sha256"):
                recorded[(mf.parent.resolve(), int(entry["index"]))] = entry["sha256"]
    remove_temp_files(out / SHARD_DIR, "shard-*")  # left by killed runs; complete shards never have this name
    for root in dict.fromkeys([out, *parts]):
        for index, src in shard_files(root).items():
            meta = _checked_shard(src, recorded.get((Path(root).resolve(), index)))
            if meta.get("settings") is not None:
                differ = shard_settings_mismatch(meta["settings"], settings)
                if differ:
                    raise DataError(f"{src} was generated with other settings than {first_path} (differ in {differ})")
            if Path(root).resolve() == out.resolve():
                continue
            dst = shard_path(out, index)
            if dst.exists():
                if read_shard_meta(dst)["sha256"] != meta["sha256"]:
                    raise ValueError(f"shard {index} differs between {src} and {dst}")
                continue
            with open(src, "rb") as source, atomic_write(dst) as target:
                shutil.copyfileobj(source, target)
    n_blocks = math.ceil(record["envs"] / record["envs_per_shard"])
    shards = {k: m for k, m in complete_shards(out).items() if k < n_blocks}
    missing = sorted(set(range(n_blocks)) - set(shards))
    return write_manifest(out, {**record, "part": None, "complete": not missing, "missing_shards": missing}, shards)
