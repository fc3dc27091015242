"""Environment seeds of the train, validation and test splits, shared by every example.

The splits' seed ranges are disjoint: training environments come from ``[0, 1e6)``,
validation from ``[1e6, 2e6)``, test from ``[2e6, 3e6)``; a dataset, an evaluation or a model
card names its environments by split and offset inside it.

Example:
    >>> split_seeds("val", 3, first=5)
    range(1000005, 1000008)
"""

from __future__ import annotations

__all__ = ["SPLIT_OFFSETS", "SPLIT_SIZE", "split_seeds"]

#: First environment seed of each split; a split spans ``SPLIT_SIZE`` seeds, so splits never overlap.
SPLIT_OFFSETS = {"train": 0, "val": 1_000_000, "test": 2_000_000}
SPLIT_SIZE = 1_000_000


def split_seeds(split: str, count: int, first: int = 0) -> range:
    """Seeds ``first .. first + count - 1`` of ``split`` ("train", "val" or "test"); the splits' ranges are disjoint."""
    if split not in SPLIT_OFFSETS:
        raise ValueError(f"split must be one of {sorted(SPLIT_OFFSETS)}, got {split!r}")
    if count < 0 or first < 0 or first + count > SPLIT_SIZE:
        raise ValueError(f"seeds first={first}, count={count} leave the split's range of {SPLIT_SIZE}")
    return range(SPLIT_OFFSETS[split] + first, SPLIT_OFFSETS[split] + first + count)
