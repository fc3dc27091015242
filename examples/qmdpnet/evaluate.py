"""Evaluate QMDP-net and the QMDP expert on the same held-out episodes, as in QMDP-net's Table 1.

Both policies drive every test episode from the same initial belief, start and goal, and meet the
same move failures and observation bit flips (the episode's noise is drawn from its seed), so the
comparison is paired: McNemar's exact test on the episodes only one of them solves
(:func:`examples.common.stats.paired_comparison`), and Wilson intervals for each success rate.

The test episodes are pure functions of their seeds (the test split's first ``--envs`` seeds),
so no dataset is needed; ``--data DIR`` evaluates on the episodes of a generated dataset instead
(and checks that the expert reproduces the outcomes stored there).

Example::

    python -m examples.qmdpnet.evaluate --pretrained                 # every shipped policy
    python -m examples.qmdpnet.evaluate --weights runs/qmdpnet/grid10/best.pt --size 10
    python -m examples.qmdpnet.evaluate --pretrained --pictures 4 --out runs/qmdpnet/pictures

``--pictures K`` draws the first ``K`` episodes: ``<name>_episode_<seed>.gif`` (one frame per
decision: the map with the network's path so far | the network's belief | the expert's whole
path on the same episode) and a ``.png`` of the last frame.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

import algoprior as ap
from examples.common.cli import int_in, planning_steps_count, run_cli, threads_count
from examples.common.config_cli import build_parser as parser_of
from examples.common.config_cli import check_fields, option, parse_config
from examples.common.integrity import DataError, write_text_atomically
from examples.common.splits import split_seeds
from examples.common.stats import paired_comparison, success_interval
from examples.qmdpnet.data import GridDataset, episodes_of
from examples.qmdpnet.expert import QMDPExpert
from examples.qmdpnet.generate import grid_size, move_probability, observation_accuracy
from examples.qmdpnet.model import NetPolicy, QMDPNet
from examples.qmdpnet.pomdp import GridConfig, sample_environment
from examples.qmdpnet.rollout import rollout, stack_episodes, summarise

__all__ = ["EvaluateConfig", "PAPER_TABLE", "held_out_episodes", "compare", "task_name", "format_report",
           "episode_pictures", "build_parser", "main", "MAX_HELD_OUT_ENVS"]

PROG = "python -m examples.qmdpnet.evaluate"
SPLITS = ("val", "test")
#: Episodes drawn from a split's seeds: each is held in memory, its map and noise included.
MAX_HELD_OUT_ENVS = 100_000
#: Episodes drawn (``--pictures``): a GIF and a PNG each.
MAX_PICTURES = 1000

#: QMDP-net's Table 1 (success %) for the grid tasks as the earlier docs quoted it. Not
#: verified against the paper, nor which task variant (``p_move``, ``p_obs``) the paper's row is:
#: printed beside both variants with that caveat. None where the issue gives no figure.
PAPER_TABLE = {
    10: {"qmdpnet": 99.8, "expert": 99.5},
    18: {"qmdpnet": 99.0, "expert": 97.9},
}


def held_out_episodes(config: GridConfig, envs: int, split: str = "test", trajectories: int = 1) -> dict:
    """The episodes of the first ``envs`` seeds of ``split`` (as ``generate`` draws them), stacked."""
    return stack_episodes([sample_environment(s, config, trajectories) for s in split_seeds(split, envs)])


def compare(net: QMDPNet, episodes: dict, config: GridConfig, *, expert_iterations: int | None = None) -> dict:
    """Run the network and the expert on ``episodes``; summaries, intervals and the paired test.

    Returns:
        dict: "qmdpnet" and "expert" summaries (:func:`~examples.qmdpnet.rollout.summarise`, each with a
        95 % Wilson "success_interval"), "paired" (McNemar: first = QMDP-net, second = the expert),
        "steps_both" (mean steps of each on the episodes both solve), "outcomes" (per-episode success
        of each, in episode order, and the episode seeds).
    """
    with ap.validation(False):
        t0 = time.time()
        ours = rollout(NetPolicy(net.eval()), episodes, config)
        t1 = time.time()
        theirs = rollout(QMDPExpert(config, expert_iterations), episodes, config)
        t2 = time.time()
    out = {}
    for name, r, secs in (("qmdpnet", ours, t1 - t0), ("expert", theirs, t2 - t1)):
        s = summarise(r)
        s["success_interval"] = success_interval(s["successes"], s["episodes"])
        s["seconds"] = round(secs, 1)
        out[name] = s
    out["paired"] = paired_comparison(ours["success"].tolist(), theirs["success"].tolist())
    both = ours["success"] & theirs["success"]
    out["steps_both"] = {
        "episodes": int(both.sum()),
        "qmdpnet": float(ours["steps"][both].double().mean()) if bool(both.any()) else float("nan"),
        "expert": float(theirs["steps"][both].double().mean()) if bool(both.any()) else float("nan"),
    }
    out["outcomes"] = {"seed": episodes["seed"].tolist(), "trajectory": episodes["trajectory"].tolist(),
                       "qmdpnet": ours["success"].tolist(), "expert": theirs["success"].tolist()}
    return out


class _RecordingPolicy(NetPolicy):
    """:class:`NetPolicy` that keeps every belief (``b0``, then the belief at each decision)."""

    def reset(self, grid, goal, b0, env_index=None) -> None:
        super().reset(grid, goal, b0, env_index)
        self.beliefs = [self.belief[:, 0].clone()]

    def act(self, last_action, observation):
        action = super().act(last_action, observation)
        self.beliefs.append(self.belief[:, 0].clone())
        return action


def episode_pictures(net: QMDPNet, episodes: dict, config: GridConfig, count: int, out, name: str = "qmdpnet",
                     cell: int = 16) -> list[str]:
    """Pictures of the first ``count`` episodes (module docstring); returns the files written in ``out``."""
    from examples.common.pictures import belief_panel, grid_panel, save_pictures, side_by_side

    count = min(int(count), len(episodes["seed"]))
    sub = {k: v[:count] for k, v in episodes.items()}
    policy = _RecordingPolicy(net.eval())
    with ap.validation(False):
        ours = rollout(policy, sub, config)
        theirs = rollout(QMDPExpert(config), sub, config)
    beliefs = torch.stack(policy.beliefs, 1).numpy()  # (B, T + 1, N, N)
    files = []
    for e in range(count):
        grid = sub["grid"][e].numpy()
        goal = tuple(int(x) for x in sub["goal"][e])
        steps = int(ours["steps"][e])
        path = [tuple(int(x) for x in p) for p in ours["positions"][e, : steps + 1]]
        expert_path = [tuple(int(x) for x in p) for p in theirs["positions"][e, : int(theirs["steps"][e]) + 1]]
        expert = grid_panel(grid, goal, expert_path, cell)
        frames = [side_by_side([grid_panel(grid, goal, path[:t], cell), belief_panel(beliefs[e, t], cell, path[t - 1]),
                                expert]) for t in range(1, steps + 1)]
        outcome = "success" if bool(ours["success"][e]) else "failure"
        files += save_pictures(Path(out), f"{name}_episode_{int(sub['seed'][e])}_{outcome}", frames)
    return files


def _pct(x: float) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f} %"


def task_name(config: GridConfig) -> str:
    """``"grid 10x10 deterministic"`` or ``"grid 10x10, p_move 0.8, p_obs 0.9"``.

    Example:
        >>> task_name(GridConfig(size=10, p_move=1.0, p_obs=1.0))
        'grid 10x10 deterministic'
    """
    n = config.size
    if config.p_move == 1.0 and config.p_obs == 1.0:
        return f"grid {n}x{n} deterministic"
    return f"grid {n}x{n}, p_move {config.p_move:g}, p_obs {config.p_obs:g}"


def format_report(result: dict, config: GridConfig, title: str = "") -> str:
    """Markdown: Table 1 rows for QMDP-net and the expert, each metric both ways (see
    :func:`~examples.qmdpnet.rollout.summarise`), the paper's success beside them, then the paired test.

    Columns: success with its 95 % Wilson interval; the paper's figure (unverified, see
    ``PAPER_TABLE``); mean steps of the successful episodes, decisions / with the first stay;
    collision rate over all episodes / over the successful ones.

    Example:
        >>> s = {"episodes": 10, "successes": 9, "success_rate": 0.9, "mean_steps": 12.0, "mean_steps_with_stay": 13.0,
        ...      "collision_rate": 0.1, "collision_rate_successes": 0.0, "success_interval": (0.6, 0.98)}
        >>> r = {"qmdpnet": s, "expert": s, "paired": {"both": 9, "first_only": 0, "second_only": 0, "neither": 1,
        ...      "p_value": 1.0}, "steps_both": {"episodes": 9, "qmdpnet": 12.0, "expert": 12.0}}
        >>> print(format_report(r, GridConfig(size=10)).splitlines()[2])
        | QMDP-net | 90.0 % (60.0-98.0) | 99.8 % * | 12.0 / 13.0 | 10.0 % / 0.0 % |
    """
    paper = PAPER_TABLE.get(config.size, {})
    lines = [f"{title}| {task_name(config)} | success (95 % CI) | paper success | steps / with first stay | "
             f"collisions: all / successes |", "|---|---|---|---|---|"]
    for name, key in (("QMDP-net", "qmdpnet"), ("QMDP expert", "expert")):
        s = result[key]
        lo, hi = s["success_interval"]
        ref = paper.get(key)
        lines.append(f"| {name} | {_pct(s['success_rate'])} ({100 * lo:.1f}-{100 * hi:.1f}) | "
                     f"{'-' if ref is None else f'{ref:.1f} % *'} | {s['mean_steps']:.1f} / {s['mean_steps_with_stay']:.1f} | "
                     f"{_pct(s['collision_rate'])} / {_pct(s['collision_rate_successes'])} |")
    p, b = result["paired"], result["steps_both"]
    lines.append("")
    if paper:
        lines.append("* Table 1 of the paper for this grid size as the earlier docs quoted it, not verified against the paper "
                     "(nor which p_move, p_obs its row is).")
    lines.append(f"Same episodes: both succeed {p['both']}, QMDP-net only {p['first_only']}, expert only "
                 f"{p['second_only']}, neither {p['neither']} (McNemar exact p = {p['p_value']:.3g}); on the "
                 f"{b['episodes']} both solve, steps {b['qmdpnet']:.2f} (QMDP-net) vs {b['expert']:.2f} (expert).")
    return "\n".join(lines)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and math.isnan(x):
        return None
    return x


@dataclass(frozen=True)
class EvaluateConfig:
    """Evaluate QMDP-net and the QMDP expert on the same held-out episodes."""

    pretrained: tuple[str, ...] | None = option(None, "shipped policies (none named: all)", nargs="*",
                                                metavar="NAME")
    weights: Path | None = option(None, "a checkpoint (train.py's best.pt)", type=Path)
    size: int | None = option(None, "grid size for --weights (default 10)", type=grid_size)
    p_move: float = option(GridConfig.p_move, "with --weights: move success probability", type=move_probability)
    p_obs: float = option(GridConfig.p_obs, "with --weights: observation bit accuracy", type=observation_accuracy)
    split: str = option("test", "the split whose seeds are drawn", choices=SPLITS)
    envs: int = option(500, "environments of the split (one episode each)", type=int_in(1, MAX_HELD_OUT_ENVS))
    data: Path | None = option(None, "evaluate on the episodes of this dataset directory instead", type=Path)
    K: int | None = option(None, "planner steps at test time (default: the trained K)", type=planning_steps_count)
    json: Path | None = option(None, "write the results here", type=Path)
    pictures: int = option(0, "draw the first K episodes (module docstring)", type=int_in(0, MAX_PICTURES))
    out: Path = option(Path("runs/qmdpnet/pictures"), "folder of the pictures", type=Path)
    threads: int = option(1, "torch threads", type=threads_count)

    def __post_init__(self) -> None:
        check_fields(self, required=("out",), paths=("weights", "data", "json", "out"), choices=(("split", SPLITS),),
                     numbers=(("size", grid_size), ("p_move", move_probability), ("p_obs", observation_accuracy),
                              ("envs", int_in(1, MAX_HELD_OUT_ENVS)), ("K", planning_steps_count),
                              ("pictures", int_in(0, MAX_PICTURES)), ("threads", threads_count)))
        if self.pretrained is not None:
            if isinstance(self.pretrained, str) or not all(isinstance(n, str) for n in self.pretrained):
                raise ValueError(f"--pretrained: expected a list of names, got {self.pretrained!r}")
            object.__setattr__(self, "pretrained", tuple(self.pretrained))
        if (self.pretrained is None) == (self.weights is None):
            raise ValueError("give either --pretrained [NAME ...] or --weights FILE")


def build_parser() -> argparse.ArgumentParser:
    return parser_of(EvaluateConfig, prog=PROG, description=__doc__.split("\n")[0])


def main(argv=None) -> int:
    from examples.qmdpnet import pretrained
    from examples.qmdpnet.train import load_weights

    parser = build_parser()
    args = parse_config(parser, EvaluateConfig, argv)
    torch.set_num_threads(args.threads)
    runs = []
    if args.weights:
        config = GridConfig(size=args.size or 10, p_move=args.p_move, p_obs=args.p_obs)
        runs.append((args.weights.name, load_weights(args.weights), config))
    else:
        names = args.pretrained or pretrained.list()
        if not names:
            parser.error(f"no shipped policies in {pretrained.FOLDER}")
        for name in names:
            card = pretrained.card(name)
            runs.append((name, pretrained.load(name), GridConfig(**card.pomdp)))
    results = {}
    for name, net, config in runs:
        if args.K is not None:
            net.planner.num_iterations = args.K
        if args.data:
            data = GridDataset(args.data)
            if data.config != config:
                raise DataError(f"--data {args.data} is of {data.config}, the policy {name} of {config}")
            episodes = episodes_of(data)
            where = f"{args.data} ({len(data)} episodes)"
        else:
            episodes = held_out_episodes(config, args.envs, args.split)
            where = f"{args.split} seeds {split_seeds(args.split, args.envs).start}..+{args.envs}"
        result = compare(net, episodes, config)
        if args.data:
            stored = data.arrays["success"][data.episodes].astype(bool)
            result["expert_reproduces_dataset"] = bool(np.array_equal(stored, np.array(result["outcomes"]["expert"])))
        print(format_report(result, config, title=f"{name}, {where}\n\n"))
        print()
        if args.pictures:
            written = episode_pictures(net, episodes, config, args.pictures, args.out, name=Path(name).stem)
            print(f"pictures: {len(written)} files in {args.out}")
        results[name] = result
    if args.json:
        write_text_atomically(args.json, json.dumps(_jsonable(results), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main, PROG))
