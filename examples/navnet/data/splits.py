"""Environment seeds of the train, validation and test splits (those of :mod:`examples.common.splits`).

The splits' seed ranges are disjoint: training environments come from ``[0, 1e6)``,
validation from ``[1e6, 2e6)``, test from ``[2e6, 3e6)``; a dataset, an evaluation or a model
card names its environments by split and offset inside it. Every example draws from the same
ranges, so the definition lives in :mod:`examples.common.splits`.
"""

from __future__ import annotations

from examples.common.splits import SPLIT_OFFSETS, SPLIT_SIZE

__all__ = ["SPLIT_OFFSETS", "SPLIT_SIZE"]
