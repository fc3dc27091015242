"""Calibration of a mapping network's obstacle detector: its true and false readings per cone cell.

The occupancy map adds one reading's logit per cone cell, clipped. One clip for every cell
treats them alike, but they are not: a trained detector reads the cell straight ahead far more
reliably than a cell three ahead and to the side, and says "occupied" with more weight than
"free". :func:`detector_readings` runs the detector over a dataset's images and
:func:`calibrate` turns its readings into per-cell evidence limits, the log-likelihood ratios of
:func:`~examples.navnet.model.mapping.detector_evidence_limits` (``python -m
examples.navnet.calibrate`` writes them into a checkpoint's ``map_evidence``).
"""

from __future__ import annotations

import numpy as np
import torch

from examples.navnet.model.mapping import cone_cell_writable, detector_evidence_limits

__all__ = ["detector_readings", "calibrate"]


@torch.no_grad()
def detector_readings(model, dataset, *, progress: bool = True, batch: int = 256
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(logits, occupied, writable)``, each ``(S, 9)``, over every step of ``dataset``.

    ``occupied`` are the demonstrations' cone readings, ``writable`` the cone cells inside the
    grid and off the floor map's walls.
    """
    from tqdm.auto import tqdm

    logits, occupied, writable = [], [], []
    for k in tqdm(range(len(dataset)), desc="detector", unit="traj", disable=not progress, dynamic_ncols=True):
        item = dataset[k]
        images = torch.as_tensor(item["images"])
        logits.append(torch.cat([model.obstacle_detector(images[s:s + batch]) for s in range(0, len(images), batch)]).numpy())
        occupied.append(item["observations"] > 0.5)
        writable.append(cone_cell_writable(item["map"], item["poses"]))
    return np.concatenate(logits), np.concatenate(occupied), np.concatenate(writable)


def calibrate(logits: np.ndarray, occupied: np.ndarray, writable: np.ndarray) -> dict:
    """The evidence limits and, per cone cell, what they come from (JSON-ready)."""
    free, occ = detector_evidence_limits(logits, occupied, writable)
    said = logits > 0
    cells = []
    for e in range(logits.shape[1]):
        w, y, d = writable[:, e], occupied[:, e], said[:, e]
        cells.append({"readings": int(w.sum()), "occupied": int((y & w).sum()),
                      "true_positives": int((d & y & w).sum()), "false_positives": int((d & ~y & w).sum()),
                      "accuracy": float((d == y)[w].mean()) if w.any() else None,
                      "free_limit": free[e], "occupied_limit": occ[e]})
    return {"map_evidence": [list(free), list(occ)], "cells": cells}
