"""What a dataset records about where it came from: the code that made it, the learner checkpoint of a DAgger dataset.

Example:
    >>> sorted(code_version())
    ['git', 'package', 'source_sha256']
"""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

__all__ = ["checkpoint_digest", "code_version", "SOURCE_FILES"]

#: Files whose content determines the generated data (hashed into the manifest), with every
#: ``algoprior/*.py`` (the expert's filter and planner).
SOURCE_FILES = (
    "examples/navnet/world/sensing.py",
    "examples/navnet/expert/clairvoyant.py",
    "examples/navnet/world/episodes.py",
    "examples/navnet/world/rollout.py",
    "examples/common/shards.py",
    "examples/navnet/data/shards.py",
    "examples/navnet/data/generate_dataset.py",
    "examples/navnet/data/generation.py",
    "examples/navnet/data/dagger.py",
    "examples/navnet/world/grid.py",
    "examples/navnet/world/layout.py",
    "examples/navnet/world/tasks.py",
    "examples/navnet/world/scene.py",
    "examples/navnet/world/textures.py",
)
REPO_ROOT = Path(__file__).resolve().parents[3]


def code_version() -> dict:
    """``git describe`` of the checkout (if any), the package version and a hash of the sources."""
    digest = hashlib.sha256()
    core = sorted(p.relative_to(REPO_ROOT).as_posix() for p in (REPO_ROOT / "algoprior").glob("*.py"))
    for rel in (*SOURCE_FILES, *core):
        p = REPO_ROOT / rel
        if p.is_file():
            digest.update(rel.encode() + b"\0" + p.read_bytes())
    try:
        describe = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=10
        ).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        describe = None
    try:
        from importlib.metadata import version

        package = version("algoprior")
    except Exception:  # not installed: running from a checkout
        package = None
    return {"git": describe, "package": package, "source_sha256": digest.hexdigest()[:16]}


def checkpoint_digest(path: Path) -> str:
    """First 16 hex digits of the SHA-256 of a file (identifies the learner of a rollout dataset).

    ``generate --learner`` records it in the dataset's manifest; the pipeline compares it with
    the checkpoint on disk to tell whether a DAgger dataset is still the one its learner makes.
    """
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()[:16]
