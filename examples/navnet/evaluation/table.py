"""The paper's Table I layout: success, success without collisions, collisions, steps to goal.

:func:`format_table` prints NavNet and the QMDP expert per task (with the paper's numbers beside
them on request); :func:`format_paired` states NavNet against the expert on the same episodes.
"""

from __future__ import annotations

import math
from typing import Optional

from examples.navnet.world.episodes import GRID_TASK

__all__ = ["PAPER_TABLE", "format_table", "format_paired"]

#: The paper's Table I (percentages and steps), for side-by-side reports.
PAPER_TABLE = {
    "A": {"navnet": (97.5, 97.0, 1.5, 37.7), "expert": (81.1, None, 0.0, 32.8)},
    "B": {"navnet": (96.5, 95.5, 1.5, 34.4), "expert": (84.1, None, 0.0, 31.1)},
    "C": {"navnet": (91.5, 83.0, 14.5, 36.5), "expert": (62.6, None, 0.0, 32.1)},
}


def _pct(x: Optional[float]) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def _num(x: Optional[float]) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"


def format_table(results: dict, *, paper: bool = False) -> str:
    """Markdown table in the layout of Table I from ``{task: {"navnet": summary, "expert": summary}}``.

    Example:
        >>> s = {"success_rate": 0.5, "success_rate_no_collision": 0.5, "collision_rate": 0.0, "mean_steps": 30.0}
        >>> print(format_table({"A": {"navnet": s, "expert": s}}).splitlines()[2])
        | NavNet success rate | 50.0% |
    """
    tasks = list(results)
    header = "| | " + " | ".join(f"Task {t}" if t != GRID_TASK else "grid" for t in tasks) + " |"
    lines = [header, "|---" * (len(tasks) + 1) + "|"]
    rows = [
        ("NavNet success rate", "navnet", "success_rate", _pct, 0),
        ("(excluding collisions)", "navnet", "success_rate_no_collision", _pct, 1),
        ("NavNet collision rate", "navnet", "collision_rate", _pct, 2),
        ("NavNet steps to goal", "navnet", "mean_steps", _num, 3),
        ("QMDP success rate", "expert", "success_rate", _pct, 0),
        ("QMDP collision rate", "expert", "collision_rate", _pct, 2),
        ("QMDP steps to goal", "expert", "mean_steps", _num, 3),
    ]
    for label, who, key, fmt, col in rows:
        if not any(who in results[t] for t in tasks):
            continue
        cells = []
        for t in tasks:
            cell = fmt(results[t][who][key]) if who in results[t] else "-"
            if paper and t in PAPER_TABLE and PAPER_TABLE[t][who][col] is not None:
                ref = PAPER_TABLE[t][who][col]
                cell += f" (paper {ref:.1f}{'%' if fmt is _pct else ''})"
            cells.append(cell)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_paired(task: str, paired: dict) -> str:
    """One line: NavNet against the expert on the same episodes.

    Example:
        >>> print(format_paired("B", {"both": 190, "first_only": 6, "second_only": 3, "neither": 1, "p_value": 0.51}))
        Task B, same starts: both succeed 190, NavNet only 6, expert only 3, neither 1 (McNemar exact p = 0.51)
    """
    return (f"Task {task}, same starts: both succeed {paired['both']}, NavNet only {paired['first_only']}, "
            f"expert only {paired['second_only']}, neither {paired['neither']} "
            f"(McNemar exact p = {paired['p_value']:.2g})")
