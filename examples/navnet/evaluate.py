"""Closed-loop evaluation on held-out environments, in the layout of the paper's Table I.

Each trained network (and the clairvoyant QMDP expert) drives the robot in the simulator on
test environments (seeds ``data.SPLIT_OFFSETS["test"] + [offset, offset + envs)``, never
used for training or validation), from the same start poses for every policy::

    python -m examples.navnet.evaluate --checkpoint A=runs/A/best.pt --checkpoint B=runs/B/best.pt \\
        --checkpoint C=runs/C/best.pt --envs 200 --out results/

Outputs in ``--out``: ``results.json`` (every metric and setting, each episode's outcome, the
success rates' 95 % Wilson intervals and, per task, NavNet against the expert on the same
episodes with McNemar's exact test; ``stats.py``), ``table.md`` (also printed), and episode
pictures ``episode_<task>_<k>.gif`` / ``.png`` (camera view, map with the path, belief heatmap).

``--seeds`` runs chosen environments instead, for instance an earlier run's failures again,
with pictures or an ablation (the start poses and action seeds are those of the full run)::

    python -m examples.navnet.evaluate --split val --seeds 1000309 1000964 --checkpoint C=runs/C-map/calibrated.pt \
        --true-cones --no-expert --pictures 2 --out failures/
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Optional, Sequence

import torch

from examples.common.cli import device, non_negative_int, positive_float, positive_int, resolve_device, run_cli
from examples.common.stats import paired_comparison
from examples.navnet import pretrained
from examples.navnet.data.splits import SPLIT_OFFSETS, SPLIT_SIZE
from examples.navnet.evaluation.closed_loop import (PolicySpec, episode_metrics, evaluate, evaluate_in_workers,
                                                    held_out_seeds, json_safe, start_pose)
from examples.navnet.evaluation.pictures import episode_frames, policy_frames, save_pictures
from examples.navnet.evaluation.table import PAPER_TABLE, format_paired, format_table
from examples.navnet.world.episodes import ALL_TASKS
from examples.navnet.world.tasks import MAX_STEPS

__all__ = ["build_parser", "main", "evaluate", "evaluate_in_workers", "start_pose", "held_out_seeds", "format_table", "format_paired",
           "episode_frames", "PAPER_TABLE", "PolicySpec"]


# The closed-loop runs themselves are :mod:`examples.navnet.evaluation.closed_loop`'s; this is the command.
def _checkpoint_spec(text: str) -> tuple[str, Path]:
    if "=" in text:
        task, path = text.split("=", 1)
    else:
        task, path = "", text
    if task and task not in ALL_TASKS:
        raise argparse.ArgumentTypeError(f"task must be one of {ALL_TASKS}, got {task!r} in {text!r}")
    return task, Path(path)


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(
        prog="python -m examples.navnet.evaluate",
        description="Closed-loop evaluation of NavNet checkpoints and the clairvoyant QMDP expert (Table I).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--checkpoint", action="append", type=_checkpoint_spec, default=[], metavar="[TASK=]PATH",
                   help="a trained network (repeat for several tasks); TASK defaults to the checkpoint's task")
    p.add_argument("--pretrained", nargs="*", default=None, metavar="NAME",
                   help="the shipped policies (examples/navnet/pretrained; with no NAME, the one named after each task), "
                        "each with its model card's test-time settings; Table I on the 200 test environments "
                        "with the expert and the paper beside them, pictures in --out (default runs/pretrained)")
    p.add_argument("--tasks", nargs="+", choices=ALL_TASKS, default=None,
                   help="tasks to evaluate (default: those of the checkpoints; the expert alone needs this)")
    p.add_argument("--envs", type=positive_int, default=None, help="number of held-out environments (default 200)")
    p.add_argument("--split", choices=("test", "val"), default="test",
                   help="environments to run on: the held-out test split, or the validation split "
                        "(closed-loop model selection without touching the test seeds)")
    p.add_argument("--seed-offset", type=non_negative_int, default=None,
                   help="first environment inside the split's seed range (default 0)")
    p.add_argument("--seeds", type=non_negative_int, nargs="+", default=None, metavar="SEED",
                   help="run exactly these environments of the split instead of --envs from --seed-offset, e.g. "
                        "the failures of an earlier run (results.json lists every episode's seed); results.json "
                        "then lists them under 'seeds' instead of the range [first, end)")
    p.add_argument("--episodes-per-env", type=positive_int, default=1, help="start poses per environment")
    p.add_argument("--max-steps", type=positive_int, default=MAX_STEPS, help="episode step limit")
    p.add_argument("--no-expert", action="store_true", help="skip the clairvoyant QMDP expert")
    p.add_argument("--pictures", type=non_negative_int, default=2, help="episodes per task drawn as GIF + PNG")
    p.add_argument("--sample", action="store_true", help="sample actions instead of the argmax")
    p.add_argument("--temperature", type=positive_float, default=None,
                   help="with --sample: actions from softmax(logits / TEMPERATURE); lower is greedier (default 1)")
    p.add_argument("--sample-seed", type=non_negative_int, default=None,
                   help="with --sample: stream of the per-episode action seeds (default 0)")
    p.add_argument("--planning-steps", type=positive_int, default=None, metavar="K",
                   help="value-iteration steps of every network's planner (default: each checkpoint's own K); "
                        "a goal more than K steps away gets no value (the expert plans with 120)")
    p.add_argument("--true-cones", action="store_true",
                   help="ablation for mapping networks: write the map from the true cone readings instead of the "
                        "obstacle detector (a perfect detector; privileged)")
    p.add_argument("--sensor-likelihood", action="store_true",
                   help="ablation for image networks: the filter uses the cone sensor's likelihood on the floor map "
                        "(the expert's observation model) instead of f_Z on the camera image (privileged)")
    p.add_argument("--true-pose", action="store_true",
                   help="ablation: every network reads out its plan (and maps) with the true pose instead of its "
                        "filter's belief (a perfect localiser; privileged)")
    p.add_argument("--block-obstacles", action="store_true",
                   help="every network's planner holds the value of the map's occupied cells at the lowest free "
                        "value, so no plan leads through an obstacle (NavNetConfig.block_obstacles)")
    p.add_argument("--detect-blocked", action="store_true",
                   help="image networks notice failed forward moves from the camera (an unchanged image): they do "
                        "not repeat the move, and mapping networks mark the cell ahead as occupied")
    p.add_argument("--paper", action="store_true", help="show the paper's numbers beside ours in the table")
    p.add_argument("--out", type=Path, default=None, help="output directory (results.json, table.md, pictures)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads")
    p.add_argument("--workers", type=positive_int, default=1,
                   help="episode processes (one environment per job; each loads the checkpoint once)")
    p.add_argument("--device", type=device, default="cpu",
                   help="torch device of the networks: 'cpu', 'cuda', 'cuda:N' or 'auto' (CUDA if available)")
    p.add_argument("--no-progress", action="store_true", help="disable progress bars")
    return p


def _seeds(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[int]:
    """The environments to run: ``--seeds`` as given, or ``--envs`` from ``--seed-offset`` in the split."""
    if args.seeds is None:
        try:
            return held_out_seeds(200 if args.envs is None else args.envs, args.seed_offset or 0, args.split)
        except ValueError as err:
            parser.error(f"--envs / --seed-offset: {err}")
    if args.envs is not None or args.seed_offset is not None:
        parser.error("--seeds names the environments itself: leave out --envs and --seed-offset")
    first = SPLIT_OFFSETS[args.split]
    outside = [s for s in args.seeds if not first <= s < first + SPLIT_SIZE]
    if outside:
        parser.error(f"--seeds {' '.join(map(str, outside))}: outside the {args.split} split's seeds "
                     f"[{first}, {first + SPLIT_SIZE})")
    if len(set(args.seeds)) != len(args.seeds):
        parser.error("--seeds: each environment once (use --episodes-per-env for more episodes)")
    return list(args.seeds)


#: Flags whose setting a model card fixes: with --pretrained each policy runs as its card says.
_CARD_SETTINGS = ("--checkpoint", "--sample", "--temperature", "--sample-seed", "--planning-steps", "--block-obstacles",
                  "--detect-blocked", "--true-cones", "--sensor-likelihood", "--true-pose")


def _pretrained_cards(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list:
    """The model cards of ``--pretrained`` (verified files), with its defaults applied to ``args``."""
    if args.pretrained is None:
        return []
    given = [flag for flag in _CARD_SETTINGS
             if getattr(args, flag[2:].replace("-", "_")) not in (None, False, [])]
    if given:
        parser.error(f"--pretrained runs each policy with its model card's settings: leave out {', '.join(given)}")
    names = args.pretrained or pretrained.table_names()
    if not names:
        parser.error("--pretrained: no policy ships in examples/navnet/pretrained")
    try:
        cards = [pretrained.verify(name) for name in dict.fromkeys(names)]
    except pretrained.PretrainedError as err:
        parser.error(f"--pretrained: {err}")
    tasks = [c.task for c in cards]
    if len(set(tasks)) != len(tasks):
        parser.error(f"--pretrained: two policies for one task ({', '.join(f'{c.name}: {c.task}' for c in cards)}); "
                     "name one per task")
    args.paper = True
    if args.out is None:
        args.out = Path("runs/pretrained")
    return cards


def main(argv: Optional[Sequence[str]] = None) -> dict:
    """Entry point; returns the results dict (also written to OUT/results.json)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    cards = _pretrained_cards(parser, args)
    if not args.sample and (args.temperature is not None or args.sample_seed is not None):
        parser.error("--temperature and --sample-seed apply to sampled actions: add --sample")
    args.temperature = 1.0 if args.temperature is None else args.temperature
    args.sample_seed = 0 if args.sample_seed is None else args.sample_seed
    seeds = _seeds(parser, args)  # before loading any checkpoint: a bad range fails at once
    args.device = resolve_device(args.device)  # 'auto' -> cuda or cpu (an unavailable device failed in parsing)
    torch.set_num_threads(args.threads)
    wall = time.perf_counter()
    record = args.out is not None and args.pictures > 0
    models, specs = {}, []
    for task, path in args.checkpoint:
        if not path.is_file():
            parser.error(f"--checkpoint {path}: no such file")
        spec = PolicySpec(str(path), args.device, args.sample, args.temperature, record, args.true_cones,
                          args.planning_steps, args.sensor_likelihood, args.detect_blocked, args.block_obstacles,
                          args.true_pose)
        specs.append((task, spec))
    specs += [(card.task, pretrained.policy_spec(card.name, device=args.device, record=record)) for card in cards]
    for task, spec in specs:
        model, ckpt = spec.load_model()
        path = Path(spec.checkpoint)
        task = task or ckpt["task"]
        if task in models:
            parser.error(f"two checkpoints for task {task}")
        if args.true_cones and not model.config.mapping:
            parser.error(f"--true-cones: {path} is not a mapping network (train.py --mapping)")
        if args.detect_blocked and model.config.observation != "image":
            parser.error(f"--detect-blocked: {path} reads {model.config.observation!r} observations, not camera images")
        models[task] = (model, path, ckpt, spec)
    tasks = args.tasks or [t for t in ALL_TASKS if t in models]  # table columns in curriculum order
    if not tasks:
        parser.error("give at least one --checkpoint, or --tasks for the expert alone")
    missing = [t for t in tasks if t not in models]
    if missing and args.no_expert:
        parser.error(f"no checkpoint for tasks {missing} and --no-expert: nothing to evaluate there")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    progress = not args.no_progress
    out: dict = {
        "split": args.split, "seeds": list(seeds) if args.seeds else [seeds[0], seeds[-1] + 1], "envs": len(seeds),
        "episodes_per_env": args.episodes_per_env,
        "max_steps": args.max_steps, "workers": args.workers,
        "true_cones": args.true_cones, "sensor_likelihood": args.sensor_likelihood, "true_pose": args.true_pose,
        "detect_blocked": args.detect_blocked, "block_obstacles": args.block_obstacles,
        "planning_steps": args.planning_steps,
        "actions": ({"sample": True, "temperature": args.temperature, "sample_seed": args.sample_seed}
                    if args.sample else {"sample": False}),
        "tasks": {}, "checkpoints": {t: str(m[1]) for t, m in models.items()},
        "pretrained": {c.task: {"name": c.name, "sha256": c.sha256, "evaluation": c.evaluation.to_dict()}
                       for c in cards},
        "pictures": {},
    }
    for task in tasks:
        entry: dict = {}
        if task in models:
            model, path, ckpt, spec = models[task]
            pictures = []

            def on_episode(k, layout, result, policy, task=task, pictures=pictures):
                if args.out is None or k >= args.pictures:
                    return
                pictures.extend(save_pictures(args.out, f"episode_{task}_{k}", policy_frames(layout, task, result, policy)))

            render = model.config.observation == "image"
            card = next((c for c in cards if c.task == task), None)
            sample_seed = card.evaluation.sample_seed if card is not None else args.sample_seed
            start = time.perf_counter()
            if args.workers > 1:
                results, frames = evaluate_in_workers(
                    spec, task, seeds, workers=args.workers,
                    episodes_per_env=args.episodes_per_env, render=render, max_steps=args.max_steps,
                    pictures=args.pictures if args.out is not None else 0, progress=progress, desc=f"NavNet {task}",
                    sample_seed=sample_seed)
                for k in sorted(frames):
                    pictures.extend(save_pictures(args.out, f"episode_{task}_{k}", frames[k]))
            else:
                make = lambda model=model, spec=spec: spec.policy(model)  # noqa: E731
                results = evaluate(make, task, seeds, episodes_per_env=args.episodes_per_env, render=render,
                                   max_steps=args.max_steps, progress=progress, desc=f"NavNet {task}",
                                   on_episode=on_episode, sample_seed=sample_seed)
            seconds = time.perf_counter() - start
            entry["navnet"] = dict(episode_metrics(results, seeds, args.episodes_per_env), seconds=seconds,
                                   episodes_per_second=len(results) / seconds, checkpoint=str(path),
                                   planning_steps=model.config.planning_steps,
                                   trained_epochs=int(ckpt.get("epoch", 0)))
            out["pictures"][task] = pictures
        if not args.no_expert:
            from examples.navnet.expert import ClairvoyantExpert

            start = time.perf_counter()
            if args.workers > 1:
                results, _ = evaluate_in_workers(None, task, seeds, workers=args.workers,
                                                 episodes_per_env=args.episodes_per_env, render=False,
                                                 max_steps=args.max_steps, progress=progress, desc=f"QMDP {task}")
            else:
                results = evaluate(ClairvoyantExpert, task, seeds, episodes_per_env=args.episodes_per_env,
                                   render=False, max_steps=args.max_steps, progress=progress, desc=f"QMDP {task}")
            seconds = time.perf_counter() - start
            entry["expert"] = dict(episode_metrics(results, seeds, args.episodes_per_env), seconds=seconds,
                                   episodes_per_second=len(results) / seconds)
        if "navnet" in entry and "expert" in entry:  # same environments and start poses: compare pairwise
            entry["paired"] = paired_comparison([o["success"] for o in entry["navnet"]["outcomes"]],
                                                [o["success"] for o in entry["expert"]["outcomes"]])
        out["tasks"][task] = entry
    out["wall_seconds"] = time.perf_counter() - wall
    table = format_table(out["tasks"], paper=args.paper)
    out["table_markdown"] = table
    print(table)
    for task, entry in out["tasks"].items():
        if "paired" in entry:
            print(format_paired(task, entry["paired"]))
    if args.out is not None:
        (args.out / "table.md").write_text(table + "\n")
        tmp = args.out / ".results.json.tmp"
        tmp.write_text(json.dumps(json_safe(out), indent=1, allow_nan=False) + "\n")
        os.replace(tmp, args.out / "results.json")
    return out


if __name__ == "__main__":
    raise SystemExit(run_cli(main, "python -m examples.navnet.evaluate"))
