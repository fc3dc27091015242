"""What a dataset records about where it came from: here, the learner checkpoint of a DAgger dataset."""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["checkpoint_digest"]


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
