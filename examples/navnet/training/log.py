"""A training run's log: the examples' ``log.jsonl`` and the learning curve ``curve.png`` (matplotlib).

The log is :func:`examples.common.runs.write_log`'s, the one VIN and QMDP-net write: one JSON
line per finished epoch, rewritten from the checkpoint's history. A quantity a run does not
measure (the cone loss without mapping, the action loss of a detector-only run) is NaN, which
Python's :mod:`json` writes and reads as ``NaN``, as it does in ``summary.json``.
"""

from __future__ import annotations

import math
from pathlib import Path

from examples.common import runs
from examples.common.integrity import atomic_write

__all__ = ["draw_curve", "write_log"]

#: The curve's panels: the name logged as ``train_<name>`` / ``val_<name>``, the y label, the title.
PANELS = (("loss", "cross-entropy", "action loss"), ("accuracy", "expert action accuracy", "accuracy"),
          ("belief_nll", "-log b_t(true pose)", "localisation"),
          ("cone_bce", "binary cross-entropy", "obstacle detector (cone readings)"))


def write_log(out: Path, history: list[dict]) -> None:
    """Write ``history`` (one dict per epoch) to ``out/log.jsonl`` and draw ``out/curve.png``, both atomically."""
    runs.write_log(out, history)
    draw_curve(out, history)


def _measured(values) -> bool:
    """Whether any of ``values`` is a number (not None or NaN)."""
    return any(v is not None and not math.isnan(v) for v in values)


def draw_curve(out: Path, history: list[dict]) -> None:
    """Draw ``out/curve.png``: one panel per quantity the run measured; nothing without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # plotting is optional
        return
    epochs = [r["epoch"] for r in history]
    # a detector-only run logs no action loss; a run without mapping no cone loss
    panels = [panel for panel in PANELS
              if _measured(r.get(f"{split}_{panel[0]}") for r in history for split in ("train", "val"))]
    if not panels:
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(4.3 * len(panels), 3.5), squeeze=False)
    for ax, (name, ylabel, title) in zip(axes[0], panels):
        for split, style in (("train", "-o"), ("val", "--s")):
            values = [r.get(f"{split}_{name}") for r in history]
            if _measured(values):
                ax.plot(epochs, values, style, label=split)
        ax.set(xlabel="epoch", ylabel=ylabel, title=title)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    with atomic_write(out / "curve.png") as fh:
        fig.savefig(fh, format="png", dpi=100)
    plt.close(fig)
