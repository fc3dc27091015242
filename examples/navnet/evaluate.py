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
import math
import multiprocessing as mp
import os
import time
from pathlib import Path
from typing import Callable, NamedTuple, Optional, Sequence

import numpy as np
import torch

from examples.navnet.cli import device, non_negative_int, positive_float, positive_int, resolve_device, run_cli
from examples.navnet.data import SPLIT_OFFSETS, SPLIT_SIZE
from examples.navnet.episodes import ALL_TASKS, GRID_TASK, make_layout, sample_start, sampling_seed
from examples.navnet import pretrained
from examples.navnet.model import NavNetPolicy, load_model
from examples.navnet.rollout import EpisodeResult, run_episode, summarize
from examples.navnet.evaluation.ablations import ABLATIONS, with_ablations
from examples.navnet.episode_pictures import episode_frames, policy_frames, save_pictures
from examples.navnet.stats import paired_comparison, success_interval
from examples.navnet.table import PAPER_TABLE, format_paired, format_table
from examples.navnet.world.tasks import MAX_STEPS

__all__ = ["build_parser", "main", "evaluate", "evaluate_in_workers", "start_pose", "held_out_seeds", "format_table", "format_paired",
           "episode_frames", "PAPER_TABLE", "PolicySpec"]

def held_out_seeds(envs: int, offset: int = 0, split: str = "test") -> list[int]:
    """Seeds of held-out environments: the test split, or the validation split for model selection."""
    if envs < 1 or offset < 0 or offset + envs > SPLIT_SIZE:
        raise ValueError(f"envs must be >= 1 and offset >= 0 with offset + envs <= {SPLIT_SIZE}, got {envs}, {offset}")
    if split not in ("test", "val"):
        raise ValueError(f"split must be 'test' or 'val', got {split!r}")
    return [SPLIT_OFFSETS[split] + offset + k for k in range(envs)]


def start_pose(layout, task: str, seed: int, episode: int) -> tuple[int, int, int]:
    """The start pose of episode ``episode`` in environment ``seed`` (the same for every policy)."""
    rng = np.random.default_rng([int(seed), 0x74657374, int(episode)])
    return sample_start(layout, task, rng)


def _open_scene(layout, task):
    from examples.navnet.world.scene import Scene

    return Scene(layout)


def evaluate(make_policy: Callable[[], object], task: str, seeds: Sequence[int], *, episodes_per_env: int = 1,
             render: bool = True, max_steps: int = MAX_STEPS, progress: bool = True, desc: str = "",
             on_episode: Optional[Callable[[int, object, EpisodeResult, object], None]] = None,
             sample_seed: int = 0) -> list[EpisodeResult]:
    """Run a policy on every (environment, episode) pair.

    Args:
        make_policy: returns the policy (called once).
        task: "grid", "A", "B" or "C".
        seeds: environment seeds.
        episodes_per_env: start poses per environment.
        render: render camera images (needed by image-based networks).
        max_steps: step limit.
        progress: show a progress bar.
        desc: progress-bar label.
        on_episode: optional callback ``(index, layout, result, policy)`` after each episode.
        sample_seed: stream of :func:`sampling_seed`; a policy with a ``reseed`` method (a
            sampling :class:`NavNetPolicy`) is reseeded before every episode.

    Returns:
        One ``EpisodeResult`` per episode, environment-major.
    """
    from tqdm.auto import tqdm

    policy = make_policy()
    reseed = getattr(policy, "reseed", None)
    results = []
    total = len(seeds) * episodes_per_env
    bar = tqdm(total=total, desc=desc or task, unit="ep", disable=not progress, dynamic_ncols=True, leave=False)
    for seed in seeds:
        layout = make_layout(task, seed)
        scene = _open_scene(layout, task) if render and task != GRID_TASK else None
        try:
            for e in range(episodes_per_env):
                if reseed is not None:
                    reseed(sampling_seed(seed, e, sample_seed))
                result = run_episode(layout, task, policy, start_pose(layout, task, seed, e), max_steps=max_steps,
                                     render=scene.render if scene is not None else None)
                if on_episode is not None:
                    on_episode(len(results), layout, result, policy)
                results.append(result)
                bar.update(1)
        finally:
            if scene is not None and hasattr(scene, "close"):
                scene.close()
    bar.close()
    return results


# --------------------------------------------------------------------------- worker processes
class PolicySpec(NamedTuple):
    """What a worker process needs to build a NavNet policy (picklable, hashable)."""

    checkpoint: str
    device: str = "cpu"
    sample: bool = False
    temperature: float = 1.0
    record: bool = False
    true_cones: bool = False
    #: Value-iteration steps of the planner; None keeps the checkpoint's.
    planning_steps: Optional[int] = None
    sensor_likelihood: bool = False
    detect_blocked: bool = False
    #: Plan with the map's occupied cells as blocked states (``NavNetConfig.block_obstacles``).
    block_obstacles: bool = False
    #: Read out with the true pose instead of the filter's belief (``evaluation.ablations.TruePose``).
    true_pose: bool = False

    def load_model(self):
        """``(model, checkpoint dict)``, the planner with ``planning_steps`` and ``block_obstacles`` if set."""
        changes = {} if self.planning_steps is None else {"planning_steps": self.planning_steps}
        if self.block_obstacles:
            changes["block_obstacles"] = True
        return load_model(self.checkpoint, map_location=self.device, config_changes=changes or None)

    def policy(self, model=None):
        """The policy around ``model`` (loaded from the checkpoint if not given), in its ablations' wrappers."""
        policy = NavNetPolicy(self.load_model()[0] if model is None else model, self.device, sample=self.sample,
                              temperature=self.temperature, record=self.record, detect_blocked=self.detect_blocked)
        return with_ablations(policy, [name for name in ABLATIONS if getattr(self, name)])


_POLICIES: dict = {}


def _worker_policy(spec: Optional[PolicySpec]):
    """The policy of a worker: the expert (``spec`` None) or the NavNet ``spec`` describes."""
    if spec is None:
        from examples.navnet.expert import ClairvoyantExpert

        return ClairvoyantExpert()
    if spec not in _POLICIES:  # load the network once per worker process
        _POLICIES[spec] = spec.policy()
    return _POLICIES[spec]


def _evaluate_env(job: dict) -> tuple[int, list[EpisodeResult], dict[int, list[np.ndarray]]]:
    """Every episode of one environment, in a worker; camera images are dropped except in pictures.

    Returns:
        ``(index of the environment's first episode, results, {episode index: frames})``.
    """
    torch.set_num_threads(1)
    policy = _worker_policy(job["policy"])
    frames: dict[int, list[np.ndarray]] = {}

    def keep(k, layout, result, policy):
        if k + job["first"] < job["pictures"]:
            frames[k + job["first"]] = policy_frames(layout, job["task"], result, policy)

    results = evaluate(lambda: policy, job["task"], [job["seed"]], episodes_per_env=job["episodes_per_env"],
                       render=job["render"], max_steps=job["max_steps"], progress=False, on_episode=keep,
                       sample_seed=job["sample_seed"])
    for r in results:
        r.images = None  # not needed by the metrics; keeps the transfer small
    return job["first"], results, frames


def evaluate_in_workers(policy: Optional[PolicySpec], task: str, seeds: Sequence[int], *, workers: int,
                        episodes_per_env: int = 1, render: bool = True, max_steps: int = MAX_STEPS,
                        pictures: int = 0, progress: bool = True, desc: str = "", sample_seed: int = 0,
                        ) -> tuple[list[EpisodeResult], dict[int, list[np.ndarray]]]:
    """``evaluate`` spread over ``workers`` processes, one environment per job.

    Args:
        policy: None for the clairvoyant expert, or a ``PolicySpec`` for a NavNet (each worker
            loads the checkpoint once).
        pictures: draw the first ``pictures`` episodes (``record`` must be True for beliefs).

    Returns:
        ``(results in the order of `evaluate`, {episode index: frames})``. Camera images are
        not returned. The results equal ``evaluate``'s, sampled actions included (they are
        seeded per episode).
    """
    from tqdm.auto import tqdm

    jobs = [{"policy": policy, "task": task, "seed": int(seed), "first": k * episodes_per_env,
             "episodes_per_env": episodes_per_env, "render": render, "max_steps": max_steps, "pictures": pictures,
             "sample_seed": sample_seed}
            for k, seed in enumerate(seeds)]
    bar = tqdm(total=len(jobs) * episodes_per_env, desc=desc or task, unit="ep", disable=not progress,
               dynamic_ncols=True, leave=False)
    chunks, frames = {}, {}
    with mp.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
        for first, results, pics in pool.imap_unordered(_evaluate_env, jobs):
            chunks[first] = results
            frames.update(pics)
            bar.update(len(results))
        pool.close()  # a clean shutdown: leaving the block alone terminates the workers
        pool.join()
    bar.close()
    return [r for first in sorted(chunks) for r in chunks[first]], frames


# --------------------------------------------------------------------------- results
def _metrics(results: Sequence[EpisodeResult], seeds: Sequence[int], episodes_per_env: int) -> dict:
    """Table I metrics, the success rate's 95 % interval and every episode's outcome."""
    metrics = summarize(results)
    metrics["success_ci95"] = list(success_interval(sum(r.success for r in results), len(results)))
    metrics["outcomes"] = [
        {"seed": int(seeds[k // episodes_per_env]), "episode": k % episodes_per_env, "success": bool(r.success),
         "collisions": int(r.collisions), "steps": int(r.steps)}
        for k, r in enumerate(results)
    ]
    return metrics


def _json_safe(value):
    """NaN/inf -> None (strict JSON), recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


# --------------------------------------------------------------------------- CLI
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
            entry["navnet"] = dict(_metrics(results, seeds, args.episodes_per_env), seconds=seconds,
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
            entry["expert"] = dict(_metrics(results, seeds, args.episodes_per_env), seconds=seconds,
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
        tmp.write_text(json.dumps(_json_safe(out), indent=1, allow_nan=False) + "\n")
        os.replace(tmp, args.out / "results.json")
    return out


if __name__ == "__main__":
    raise SystemExit(run_cli(main, "python -m examples.navnet.evaluate"))
