"""The tiny pipeline's datasets and first losses, pinned: a change of behaviour shows up here.

The pins were measured before NavNet was re-housed into packages by role with one step function
(issue 22), with ``python -m examples.navnet.pipeline --preset tiny --threads 1 --device cpu``,
and must not move under refactoring. The datasets are pinned by their integer and float arrays
(maps, goals, seeds, cone readings, actions, poses, expert labels); the camera images and the
``meta`` member (paths, code version) are left out, so the pins hold on any machine that
computes the expert's plans alike. The losses are compared to 1e-5 relative: a reordered sum
changes their last bits (the step-by-step forward moves them by about 1e-7), a change of
behaviour by far more.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from examples.common.runs import read_log
from examples.navnet import pipeline

#: Digest of each dataset's shard (see :func:`shard_digest`).
DATASETS = {"A-dagger": "d97c284184ec1c1a", "A-train": "a146598dd7d3bb67", "A-val": "7158b70f62b51580",
            "grid-train": "3c7da54fb74b9e2b", "grid-val": "b3ac70be8a2bb614"}
#: The first (only) epoch of each training run.
LOSSES = {
    "grid": {"train_loss": 1.3862839937210083, "val_loss": 1.3848474025726318, "train_accuracy": 0.0,
             "val_accuracy": 0.8181818181818182, "train_belief_nll": 7.095308780670166,
             "val_belief_nll": 7.14454460144043},
    "A": {"train_loss": 1.3847867250442505, "val_loss": 1.3834567070007324, "train_accuracy": 0.84375,
          "val_accuracy": 0.8095238095238095, "train_belief_nll": 7.340775489807129,
          "val_belief_nll": 7.159539222717285},
    "A-dagger": {"train_loss": 1.3871866464614868, "val_loss": 1.3837766647338867,
                 "train_accuracy": 0.20454545454545456, "val_accuracy": 0.8095238095238095,
                 "train_belief_nll": 7.017475605010986, "val_belief_nll": 7.162672996520996},
}


def shard_digest(path) -> str:
    """First 16 hex digits of the SHA-256 of a shard's arrays (names, dtypes, shapes, bytes), without
    the images and ``meta``."""
    digest = hashlib.sha256()
    with np.load(path) as z:
        for name in sorted(z.files):
            if name == "meta" or name.startswith("images_"):
                continue
            array = np.ascontiguousarray(z[name])
            digest.update(f"{name}{array.dtype}{array.shape}".encode())
            digest.update(array.tobytes())
    return digest.hexdigest()[:16]


@pytest.mark.slow
def test_tiny_pipeline_gives_the_pinned_datasets_and_losses(tmp_path):
    out = tmp_path / "run"
    pipeline.main(["--preset", "tiny", "--out", str(out), "--stages", "grid", "A", "--skip-eval", "--no-progress",
                   "--threads", "1", "--device", "cpu"])
    got = {d.name: shard_digest(d / "shards" / "shard-000000.npz") for d in sorted((out / "data").iterdir())}
    assert got == DATASETS
    for run, pinned in LOSSES.items():
        (row,) = read_log(out / "train" / run)
        assert {k: row[k] for k in pinned} == pytest.approx(pinned, rel=1e-5, abs=0)
