"""Environment seeds of the train, validation and test splits.

The splits' seed ranges are disjoint: training environments come from ``[0, 1e6)``,
validation from ``[1e6, 2e6)``, test from ``[2e6, 3e6)``; a dataset, an evaluation or a model
card names its environments by split and offset inside it.
"""

from __future__ import annotations

__all__ = ["SPLIT_OFFSETS", "SPLIT_SIZE"]

#: First environment seed of each split; a split spans ``SPLIT_SIZE`` seeds, so splits never overlap.
SPLIT_OFFSETS = {"train": 0, "val": 1_000_000, "test": 2_000_000}
SPLIT_SIZE = 1_000_000
