"""Evaluate VINs with the paper's metrics, beside the paper's table.

``--pretrained`` runs the shipped networks (one per map size) on their test maps, drawn again
from the test seeds (the maps a generated test set holds); ``--weights`` runs a checkpoint on a
dataset directory. Per size it prints the per-step action accuracy, the success rate (the
goal reached without a move into an obstacle; the reference's step limit), the trajectory
difference against the shortest path and the paper's success, writes ``OUT/results.json`` and a
picture of rollouts per size (``OUT/rollouts-<size>.png``).

By distribution, path length and planner: ``--distribution`` runs the shipped networks on the
held-out maps (``--split``: test, or validation to choose settings on) of named map
distributions (``examples.vin.gridworld.DISTRIBUTIONS``), and
``--iterations`` / ``--tolerance`` / ``--gamma`` plan otherwise than trained: more updates, or
to a fixed point. Any of these (or ``--bins``) prints, per size, distribution and planner
(always the trained ``K`` beside the chosen one), the success rate per optimal path length
(moves), how many updates ran and how many maps' values stopped changing, and draws the
longest-path episodes planned both ways (``OUT/long-paths-<size>-<distribution>.png``).

Example::

    python -m examples.vin.evaluate --pretrained
    python -m examples.vin.evaluate --weights runs/vin/8/best.pt --data data/vin/8/test
    python -m examples.vin.evaluate --pretrained 28 --maps 200 --distribution project reference-test \
        --tolerance 1e-3 --iterations 1000
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from examples.common.checkpoints import read_network
from examples.common.cli import int_in, planning_steps_count, positive_float, run_cli, threads_count
from examples.common.config_cli import build_parser as parser_of
from examples.common.config_cli import check_choice, check_field, check_fields, flag_of, option, parse_config
from examples.common.integrity import write_text_atomically
from examples.vin import pretrained
from examples.vin.data import GridworldDataset, held_out
from examples.vin.gridworld import DISTRIBUTIONS, PAPER_SUCCESS, GridworldConfig
from examples.vin.metrics import LENGTH_BINS, episode_steps, measure, success_by_length
from examples.vin.model import VIN, Planner, VINConfig
from examples.vin.pictures import draw_rollouts

__all__ = ["EvaluateConfig", "load_checkpoint", "format_table", "format_length_table", "picture", "build_parser",
           "main", "MAX_HELD_OUT_MAPS"]

PROG = "python -m examples.vin.evaluate"
SPLITS = ("test", "val")
#: Maps drawn per size and distribution: each is held in memory with its demonstrations.
MAX_HELD_OUT_MAPS = 100_000
#: Path-length bins of ``--bins``.
MAX_BINS = 100

#: ``--gamma contracting``: the discount that makes the update contract at this rate (``lipschitz_bound``).
CONTRACTION_RATE = 0.99


def load_checkpoint(path) -> VIN:
    """A VIN from ``train.py``'s ``best.pt`` or a shipped weights file (``{"config", "state_dict"}``)."""
    return read_network(path, lambda config: VIN(VINConfig(**config)), name="VIN", kind="a VIN weights file")


def format_table(rows: list[dict]) -> str:
    """Markdown table: size, K, episodes, accuracy, success (paper), reached, collisions, traj. diff."""
    lines = ["| map | K | episodes | action accuracy | success | paper's success | reached | collisions | traj. diff |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        paper = PAPER_SUCCESS.get(r["size"])
        lines.append(
            f"| {r['size']}x{r['size']} | {r['k']} | {r['episodes']} | {100 * r['accuracy']:.2f} % | "
            f"**{100 * r['success']:.2f} %** | {'' if paper is None else f'{100 * paper:.1f} %'} | "
            f"{100 * r['reached']:.2f} % | {100 * r['collision_rate']:.2f} % | {r['traj_diff']:.3f} |")
    return "\n".join(lines)


def picture(path, data: GridworldDataset, result: dict, count: int = 8, title: str = "") -> Path:
    """Rollouts of the first ``count`` episodes (first demonstration of distinct maps) as a PNG."""
    first = [int(np.flatnonzero(data.traj_env == e)[0]) for e in range(min(count, len(data)))]
    rank = np.empty(len(data.traj_env), dtype=np.int64)
    rank[np.argsort(data.traj_env, kind="stable")] = np.arange(len(data.traj_env))  # measure()'s episode order
    sample_start = np.cumsum(data.steps) - data.steps  # each trajectory's samples are contiguous
    optimal = [np.vstack([data.positions[sample_start[t]:sample_start[t] + data.steps[t]],
                          data.goals[data.traj_env[t]][None]]) for t in first]
    envs = data.traj_env[first]
    return draw_rollouts(path, data.grids[envs], data.goals[envs], optimal,
                         [result["paths"][rank[t]] for t in first],
                         [result["episode_success"][rank[t]] for t in first], title=title)


def format_length_table(rows: list[dict]) -> str:
    """Markdown table: map, distribution, planner, updates, converged maps, success overall and per path-length bin."""
    labels = list(rows[0]["by_length"])
    lines = ["| map | maps | planning | updates | values stopped changing | episodes | success | "
             + " | ".join(f"{b} moves" for b in labels) + " |",
             "|---" * (7 + len(labels)) + "|"]
    for r in rows:
        plan = r.get("planning")
        if plan is None or r["tolerance"] is None:
            updates, stopped = str(r["updates"]), "-"
        else:
            updates = f"{plan['updates_mean']:.0f} (max {plan['updates_max']})"
            stopped = f"{100 * plan['converged']:.1f} %"
        cells = [f"{100 * b['success']:.1f} % ({b['episodes']})" if b["success"] is not None else "-"
                 for b in r["by_length"].values()]
        lines.append(f"| {r['size']}x{r['size']} | {r['distribution']} | {r['planner']} | {updates} | {stopped} | "
                     f"{r['episodes']} | **{100 * r['success']:.2f} %** | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def long_path_picture(path, data: GridworldDataset, results: list[tuple[str, dict]], count: int = 2,
                      title: str = "") -> Path:
    """The longest optimal paths of ``count`` maps (one per map), each planned by every ``(label, result)``."""
    order = np.argsort(data.traj_env, kind="stable")  # measure()'s episode order
    longest = _longest_episodes(data.traj_env[order], episode_steps(data), count)
    sample_start = np.cumsum(data.steps) - data.steps
    grids, goals, optimal, predicted, success, labels = [], [], [], [], [], []
    for episode in longest:
        t = order[episode]
        env = data.traj_env[t]
        for label, result in results:
            grids.append(data.grids[env])
            goals.append(data.goals[env])
            optimal.append(np.vstack([data.positions[sample_start[t]:sample_start[t] + data.steps[t]],
                                      data.goals[env][None]]))
            predicted.append(result["paths"][episode])
            success.append(result["episode_success"][episode])
            labels.append(label)
    return draw_rollouts(path, np.stack(grids), np.stack(goals), optimal, predicted, success, title=title,
                         labels=labels, columns=len(results))


def _longest_episodes(episode_map: np.ndarray, steps: np.ndarray, count: int) -> list[int]:
    """Episodes with the longest optimal paths, one per map: chosen by length alone, never by outcome."""
    chosen, maps = [], set()
    for episode in np.argsort(-steps, kind="stable"):
        if episode_map[episode] not in maps:
            chosen.append(int(episode))
            maps.add(episode_map[episode])
        if len(chosen) == count:
            break
    return chosen


def _length_row(net: VIN, data: GridworldDataset, distribution: str, planner: Planner | None,
                edges) -> tuple[dict, dict]:
    """The row (success overall and per path-length bin) and :func:`measure`'s result of ``net``
    planning as ``planner`` says (None: as trained)."""
    start = time.time()
    result = measure(net, data, keep_paths=True, planner=planner)
    size, k = data.config.size, net.config.k
    row = {"size": size, "distribution": distribution, "k": k,
           "planner": "K = %d (trained)" % k if planner is None else planner.describe(k),
           "updates": k if planner is None else planner.updates(k),
           "tolerance": None if planner is None else planner.tolerance,
           "gamma": 1.0 if planner is None else planner.gamma,
           **{key: v for key, v in result.items() if key not in ("paths", "episode_success")},
           "by_length": success_by_length(result["episode_success"], episode_steps(data), edges),
           "seconds": round(time.time() - start, 1)}
    return row, result


def _planner_for(net: VIN, args) -> Planner | None:
    """The planner the flags ask for (None: only the trained K); ``--gamma contracting`` from the net's kernel."""
    if args.iterations is None and args.tolerance is None and args.gamma is None:
        return None
    gamma = args.gamma if args.gamma is not None else 1.0
    if gamma == "contracting":
        gamma = min(1.0, CONTRACTION_RATE / net.lipschitz_bound())
    return Planner(iterations=args.iterations, tolerance=args.tolerance, gamma=gamma)


def _by_length(net: VIN, data: GridworldDataset, distribution: str, split: str, args, out: Path) -> list[dict]:
    """The rows of one network on one distribution: the trained K, then the flags' planner if any."""
    edges = args.bins or LENGTH_BINS
    trained, trained_result = _length_row(net, data, distribution, None, edges)
    rows, results = [trained], [(f"K = {net.config.k}", trained_result)]
    planner = _planner_for(net, args)
    if planner is not None:
        row, result = _length_row(net, data, distribution, planner, edges)
        if args.gamma == "contracting":
            row["lipschitz_bound"] = net.lipschitz_bound()
        rows.append(row)
        label = "fixed point" if planner.tolerance is not None else f"K = {planner.updates(net.config.k)}"
        results.append((label + ("" if planner.gamma == 1 else f", gamma {planner.gamma:.3g}"), result))
    size = data.config.size
    rows[-1]["picture"] = str(long_path_picture(
        out / f"long-paths-{size}-{distribution}.png", data, results,
        title=f"VIN {size}x{size}, {distribution} {split} maps: the longest optimal paths"))
    return rows


def _row(size: int, net: VIN, data: GridworldDataset, out: Path | None, label: str, split: str = "test") -> dict:
    start = time.time()
    with torch.no_grad():
        result = measure(net, data, keep_paths=out is not None)
    row = {"size": size, "k": net.config.k, **{k: v for k, v in result.items() if k not in ("paths",
                                                                                           "episode_success")}}
    row["seconds"] = round(time.time() - start, 1)
    if out is not None:
        row["picture"] = str(picture(out / f"rollouts-{size}.png", data, result,
                                     title=f"VIN on {size}x{size} {split} maps ({label})"))
    return row


def _gamma(text: str):
    """``--gamma``: a discount in (0, 1], or the word "contracting"."""
    if text == "contracting":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1] or 'contracting', got {text!r}") from None
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1] or 'contracting', got {value}")
    return value


def _bins(text: str) -> tuple[int, ...]:
    """``--bins``: increasing lower bin edges from 0, e.g. "0,10,20"."""
    try:
        edges = tuple(int(t) for t in text.split(","))
    except ValueError:
        edges = ()
    if not edges or edges[0] != 0 or any(b <= a for a, b in zip(edges, edges[1:])) or len(edges) > MAX_BINS:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_BINS} increasing integers from 0 separated by commas "
                                         f"(e.g. 0,10,20,30,40), got {text!r}")
    return edges


def _names(value, name: str, allowed: Sequence[str] | None = None):
    """A tuple of names (None stays None), each one of ``allowed`` if given; else a ValueError naming the flag."""
    if value is None:
        return None
    if isinstance(value, str) or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{flag_of(name)}: expected a list of names, got {value!r}")
    for v in value if allowed is not None else ():
        check_choice(v, allowed, name)
    return tuple(value)


@dataclass(frozen=True)
class EvaluateConfig:
    """Evaluate VINs with the paper's metrics."""

    pretrained: tuple[str, ...] | None = option(
        None, "shipped networks to run (default all: 8 16 28) on their test maps", nargs="*", metavar="NAME")
    weights: Path | None = option(None, "a checkpoint (train.py's best.pt) instead of --pretrained", type=Path)
    data: Path | None = option(None, "with --weights: the dataset directory to evaluate on", type=Path)
    maps: int = option(1000, "with --pretrained: maps per size and distribution", type=int_in(1, MAX_HELD_OUT_MAPS))
    split: str = option("test", "with --pretrained: the maps of the test seeds (default) or of the validation seeds, "
                                "to choose planner settings on", choices=SPLITS)
    out: Path = option(Path("runs/vin-pretrained"), "results.json and pictures", type=Path)
    threads: int = option(1, "torch threads", type=threads_count)
    distribution: tuple[str, ...] | None = option(
        None, "with --pretrained: the map distributions whose held-out maps to run on, of "
              f"{', '.join(DISTRIBUTIONS)} (prints success by path length)", nargs="+", choices=DISTRIBUTIONS,
        metavar="NAME")
    iterations: int | None = option(None, "plan with this many value-iteration updates instead of the trained K "
                                          "(with --tolerance: at most this many, default 1000)",
                                    type=planning_steps_count)
    tolerance: float | None = option(None, "plan to a fixed point: until no value changes by more than this in an "
                                           "update", type=positive_float)
    gamma: float | str | None = option(
        None, "discount on the learned kernel, in (0, 1] (default 1, as trained), or 'contracting': "
              f"{CONTRACTION_RATE} over the kernel's largest sum of |w| (an update that contracts)", type=_gamma)
    bins: tuple[int, ...] | None = option(None, "lower edges of the optimal path-length bins in moves (default "
                                                "0,10,20,30,40)", type=_bins)

    def __post_init__(self) -> None:
        check_fields(self, required=("out",), paths=("weights", "data", "out"),
                     numbers=(("maps", int_in(1, MAX_HELD_OUT_MAPS)), ("threads", threads_count),
                              ("iterations", planning_steps_count), ("tolerance", positive_float)),
                     choices=(("split", SPLITS),))
        object.__setattr__(self, "pretrained", _names(self.pretrained, "pretrained"))
        object.__setattr__(self, "distribution", _names(self.distribution, "distribution", DISTRIBUTIONS))
        if self.gamma is not None:
            text = self.gamma if isinstance(self.gamma, str) else str(check_field(float, self.gamma, "gamma"))
            object.__setattr__(self, "gamma", _parsed(_gamma, text, "gamma"))
        if self.bins is not None:
            text = self.bins if isinstance(self.bins, str) else ",".join(map(str, self.bins))
            object.__setattr__(self, "bins", _parsed(_bins, text, "bins"))
        if (self.pretrained is None) == (self.weights is None):
            raise ValueError("give either --pretrained [NAME ...] or --weights FILE --data DIR")
        if self.weights is not None and self.data is None:
            raise ValueError("--weights needs --data (a dataset directory)")
        if self.distribution is not None and self.weights is not None:
            raise ValueError("--distribution applies to --pretrained (a --data directory holds its own maps)")


def _parsed(parse, text: str, name: str):
    """``parse(text)``, its error as a ValueError naming the flag."""
    try:
        return parse(text)
    except argparse.ArgumentTypeError as err:
        raise ValueError(f"{flag_of(name)}: {err}") from None


def build_parser() -> argparse.ArgumentParser:
    return parser_of(EvaluateConfig, prog=PROG, description=__doc__.split("\n")[0])


def _wants_lengths(args) -> bool:
    """Whether a flag asks for the table by path length (else the default table, as it always was)."""
    return any(getattr(args, name) is not None for name in ("distribution", "iterations", "tolerance", "gamma", "bins"))


def main(argv=None) -> int:
    parser = build_parser()
    args = parse_config(parser, EvaluateConfig, argv)
    torch.set_num_threads(args.threads)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    if _wants_lengths(args):
        rows = _length_rows(args, parser, out)
        print(format_length_table(rows))
    else:
        rows = _default_rows(args, parser, out)
        print(format_table(rows))
    write_text_atomically(out / "results.json", json.dumps(rows, indent=1) + "\n")
    print(f"\nwrote {out / 'results.json'} and the pictures in {out}")
    return 0


def _shipped_names(args, parser) -> list[str]:
    names = args.pretrained or pretrained.list()
    if not names:
        parser.error("no shipped VIN weights in " + str(pretrained.FOLDER))
    return names


def _default_rows(args, parser, out: Path) -> list[dict]:
    """The paper's metrics per size, as trained, on the project's test maps (or ``--data``)."""
    if args.weights is not None:
        data = GridworldDataset(args.data)
        return [_row(data.config.size, load_checkpoint(args.weights), data, out, Path(args.weights).name,
                     data.manifest.get("split", "?"))]
    rows = []
    for name in _shipped_names(args, parser):
        card = pretrained.verify(name)
        config = card.gridworld_config
        data = held_out(config, args.maps, split=args.split)
        rows.append(_row(config.size, pretrained.load(name), data, out, f"shipped {name!r}", args.split))
    return rows


def _length_rows(args, parser, out: Path) -> list[dict]:
    """Success by path length per size, distribution and planner."""
    if args.weights is not None:
        data = GridworldDataset(args.data)
        return _by_length(load_checkpoint(args.weights), data, Path(args.data).name, data.manifest.get("split", "?"),
                          args, out)
    rows = []
    for name in _shipped_names(args, parser):
        card = pretrained.verify(name)
        net, size = pretrained.load(name), card.gridworld_config.size
        for distribution in args.distribution or ["project"]:
            config = GridworldConfig.named(distribution, size, trajectories=card.gridworld_config.trajectories)
            rows += _by_length(net, held_out(config, args.maps, split=args.split), distribution, args.split, args, out)
    return rows


if __name__ == "__main__":
    raise SystemExit(run_cli(main, PROG))
