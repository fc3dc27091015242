"""NavNet training and evaluation throughput (not a timed test).

Measures, per network variant (grid, A/B, C, ``C-ext``: Task C's actor with the plan
section and past image features, ``train.py --plan-window 5 --image-history``, and
``C-map``: Task C with the obstacle detector and occupancy mapping, ``train.py --mapping``):

* training throughput: trajectory-steps per second of forward + backward + Adam step (action
  cross-entropy plus the localisation loss, as ``train.py`` trains) on random batches of
  ``--batch-size`` trajectories of ``--steps`` steps, with the histogram filter in log space
  (the default) and in linear space, side by side;
* peak memory: CUDA peak allocation on a GPU; on the CPU the growth of the process's peak
  resident set size (``ru_maxrss``) over the measurement;
* detector-only training (with ``C-map``): ``train.py --train-only obstacle_detector`` as it
  runs now (the detector alone on the images) against a pass through the whole network with
  everything but the detector frozen, on the same batches, through train.py's own epoch functions;
* actor-only training on seen-map plans (with ``C-map``): ``train.py --train-only actor`` planning
  on the floor map, with ``--plan-on-seen-map final`` and with ``per-step`` (a plan per distinct
  map seen so far), side by side; with ``--seen-map-data DIR`` also how many distinct maps the
  trajectories of a Task C dataset see (how many plans ``per-step`` makes for them);
* evaluation: closed-loop episodes per second of an untrained network in the simulator on
  test environments (``--eval-envs``; 0 skips it), camera rendering included, and the time
  of one plan (f_R + K value-iteration steps for one environment), which a mapping network
  pays again at every change of its map (an untrained one never localises, so never re-plans).

Usage::

    python benchmarks/train.py --out benchmarks/train.json
    python benchmarks/train.py --tasks A --batch-size 32 --steps 40 --threads 2
"""

from __future__ import annotations

import argparse
import platform
import resource
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._report import emit  # noqa: E402

from examples.navnet.model import NavNet, NavNetPolicy, config_for_task  # noqa: E402
from examples.navnet.training.epochs import run_detector_epoch, run_epoch  # noqa: E402
from examples.navnet.training.curriculum import freeze_except  # noqa: E402
from examples.navnet.training.distributed import ProcessGroup  # noqa: E402
from examples.navnet.training.losses import belief_nll, cone_bce, masked_loss  # noqa: E402
from examples.navnet.model.mapping import seen_obstacles  # noqa: E402


#: Benchmark variants beyond the curriculum's tasks: (task, config overrides).
VARIANTS = {"C-ext": ("C", dict(plan_window=5, image_history=True)), "C-map": ("C", dict(mapping=True))}
#: Steps at which the seen-map benchmark's cones read furniture (new cells join the seen map).
SEEN_MAP_CHANGES = (0, 6, 13, 21, 30)


def _config(variant: str, **overrides):
    task, extra = VARIANTS.get(variant, (variant, {}))
    return config_for_task(task, **extra, **overrides)


def _batch(task: str, b: int, t: int, device: torch.device) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(0)
    floor = (torch.rand(b, 19, 19, generator=g) < 0.2).float()
    floor[:, 0] = floor[:, -1] = floor[:, :, 0] = floor[:, :, -1] = 1.0
    goal = torch.zeros(b, 19, 19)
    goal[:, 9, 9] = 1.0
    if task == "grid":
        obs = (torch.rand(b, t, 9, generator=g) < 0.5).float()
    else:
        obs = torch.randint(0, 256, (b, t, 60, 80, 3), generator=g, dtype=torch.uint8)
    actions = torch.randint(0, 4, (b, t), generator=g)
    mask = torch.ones(b, t, dtype=torch.bool)
    poses = torch.stack([torch.randint(1, 18, (b, t), generator=g), torch.randint(1, 18, (b, t), generator=g),
                         torch.randint(0, 4, (b, t), generator=g)], dim=-1)
    return tuple(x.to(device) for x in (floor, goal, obs, actions, mask, poses))


def _peak_rss_mb() -> float:
    scale = 1024.0 if sys.platform != "darwin" else 1024.0 * 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / scale


def bench_train(task: str, log_space: bool, args: argparse.Namespace, device: torch.device) -> dict:
    """One training step as train.py takes it: action cross-entropy + localisation loss (+ the
    detector's loss with mapping; the cone labels are random bits)."""
    torch.manual_seed(0)
    config = _config(task, planning_steps=args.planning_steps, backward=args.backward, log_space=log_space)
    model = NavNet(config).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    floor, goal, obs, actions, mask, poses = _batch(task, args.batch_size, args.steps, device)

    cones = (torch.rand(*actions.shape, 9, generator=torch.Generator().manual_seed(1)) < 0.3).float().to(device)

    def step() -> None:
        outputs = model(floor, goal, obs, actions, mask, return_beliefs=True, return_cone_logits=config.mapping)
        loss = masked_loss(outputs[0], actions, mask)[0] + belief_nll(outputs[1], poses, mask)
        if config.mapping:
            loss = loss + cone_bce(outputs[2], cones, mask)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    for _ in range(args.warmup):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    rss_before = _peak_rss_mb()
    start = time.perf_counter()
    for _ in range(args.repeats):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    seconds = (time.perf_counter() - start) / args.repeats
    steps = int(mask.sum())
    out = {
        "task": task, "filter": "log" if log_space else "linear", "batch_size": args.batch_size, "steps_per_trajectory": args.steps,
        "planning_steps": args.planning_steps, "backward": args.backward,
        "parameters": sum(p.numel() for p in model.parameters()),
        "seconds_per_batch": seconds, "train_steps_per_second": steps / seconds,
    }
    if device.type == "cuda":
        out["peak_memory_mb"] = torch.cuda.max_memory_allocated() / 2**20
    else:
        out["peak_rss_mb"] = _peak_rss_mb()
        out["peak_rss_growth_mb"] = _peak_rss_mb() - rss_before
    return out


def _median_seconds(run, batch, args: argparse.Namespace) -> float:
    """Median wall time of ``run([batch])`` over ``--repeats``, after ``--warmup`` batches."""
    run([batch] * args.warmup)
    times = []
    for _ in range(args.repeats):
        tic = time.perf_counter()
        run([batch])
        times.append(time.perf_counter() - tic)
    return sorted(times)[len(times) // 2]


def bench_detector(args: argparse.Namespace, device: torch.device) -> list[dict]:
    """``--train-only obstacle_detector`` epochs: the detector alone vs the whole frozen network."""
    torch.manual_seed(0)
    config = _config("C-map", planning_steps=args.planning_steps, backward=args.backward)
    model = NavNet(config).to(device)
    freeze_except(model, ["obstacle_detector"])
    floor, goal, obs, actions, mask, poses = _batch("C", args.batch_size, args.steps, device)
    cones = (torch.rand(*actions.shape, 9, generator=torch.Generator().manual_seed(1)) < 0.3).float()
    batch = {"map": floor, "goal": goal, "images": obs, "actions": actions, "labels": actions, "mask": mask,
             "poses": poses, "observations": cones}
    common = dict(grad_clip=10.0, device=device, progress=False, desc="bench", dist_=ProcessGroup(str(device)))
    runs = {
        "whole network forward": lambda batches: run_epoch(
            model, batches, config, optimizer=torch.optim.Adam(model.obstacle_detector.parameters(), 1e-3),
            belief_loss=1.0, cone_loss=1.0, **common),
        "detector alone": lambda batches: run_detector_epoch(
            model.obstacle_detector, batches, config, optimizer=torch.optim.Adam(model.obstacle_detector.parameters(), 1e-3),
            **common),
    }
    rows = []
    for name, run in runs.items():
        seconds = _median_seconds(run, batch, args)
        rows.append({"task": "C-map", "trains": "obstacle_detector", "runs": name, "batch_size": args.batch_size,
                     "steps_per_trajectory": args.steps, "seconds_per_batch_median": seconds,
                     "train_steps_per_second": int(mask.sum()) / seconds})
    rows[1]["speedup"] = rows[0]["seconds_per_batch_median"] / rows[1]["seconds_per_batch_median"]
    return rows


def bench_seen_map(args: argparse.Namespace, device: torch.device) -> list[dict]:
    """``--train-only actor`` epochs planning on the floor map, on the seen map (``--plan-on-seen-map
    final``) and on the map seen so far at each step (``per-step``), through train.py's epoch function.

    The cones read occupied cells at ``SEEN_MAP_CHANGES`` steps per trajectory, so the seen map of a
    trajectory takes up to 5 distinct values (Task C demonstrations of 100 training environments,
    ``--seen-map-data``: 4.7 on average, median 4, at most 13).
    """
    torch.manual_seed(0)
    config = _config("C-map", planning_steps=args.planning_steps, backward=args.backward)
    model = NavNet(config).to(device)
    freeze_except(model, ["actor"])
    floor, goal, obs, actions, mask, poses = _batch("C", args.batch_size, args.steps, device)
    cones = torch.zeros(*actions.shape, 9)
    steps = [t for t in SEEN_MAP_CHANGES if t < args.steps]
    cones[:, steps] = (torch.rand(args.batch_size, len(steps), 9, generator=torch.Generator().manual_seed(1)) < 0.3).float()
    cones = cones.to(device)
    batch = {"map": floor, "goal": goal, "images": obs, "actions": actions, "labels": actions, "mask": mask,
             "poses": poses, "observations": cones}
    per_step = seen_obstacles(floor, goal, poses, cones, mask, per_step=True)  # all goals alike: maps tell plans apart
    plans = {None: args.batch_size, "final": args.batch_size, "per-step": len(torch.unique(per_step.flatten(0, 1), dim=0))}
    common = dict(grad_clip=10.0, device=device, progress=False, desc="bench", dist_=ProcessGroup(str(device)))
    rows = []
    for when, plan_count in plans.items():
        optimizer = torch.optim.Adam(model.actor.parameters(), 1e-3)
        seconds = _median_seconds(lambda batches: run_epoch(
            model, batches, config, optimizer=optimizer, belief_loss=1.0, cone_loss=1.0, plan_on_seen_map=when,
            **common), batch, args)
        rows.append({"task": "C-map", "trains": "actor", "plan_on_seen_map": when or "off (floor map)",
                     "plans_per_batch": plan_count, "batch_size": args.batch_size, "steps_per_trajectory": args.steps,
                     "seconds_per_batch_median": seconds, "train_steps_per_second": int(mask.sum()) / seconds})
    for row in rows[1:]:
        row["time_vs_floor_map"] = row["seconds_per_batch_median"] / rows[0]["seconds_per_batch_median"]
    return rows


def seen_map_counts(root: Path) -> dict:
    """Distinct per-step seen maps per trajectory of a Task C dataset: the plans ``per-step`` makes."""
    from examples.navnet.data import TrajectoryDataset, collate_trajectories

    counts, steps = [], []
    for batch in torch.utils.data.DataLoader(TrajectoryDataset(root), batch_size=16, collate_fn=collate_trajectories):
        mask = batch["mask"]
        maps = seen_obstacles(batch["map"], batch["goal"], batch["poses"], batch["observations"], mask, per_step=True)
        for k, n in enumerate(mask.sum(1).tolist()):
            counts.append(len(torch.unique(maps[k, :n].flatten(1), dim=0)))
            steps.append(n)
    counts_t = torch.tensor(counts, dtype=torch.float64)
    return {"data": str(root), "trajectories": len(counts), "mean_steps": sum(steps) / len(steps),
            "distinct_maps_mean": float(counts_t.mean()), "distinct_maps_median": float(counts_t.median()),
            "distinct_maps_max": int(counts_t.max())}


def bench_eval(task: str, args: argparse.Namespace) -> dict:
    from examples.navnet.evaluation.closed_loop import evaluate, held_out_seeds

    model = NavNet(_config(task, planning_steps=args.planning_steps))
    seeds = held_out_seeds(args.eval_envs)
    start = time.perf_counter()
    world_task = VARIANTS.get(task, (task,))[0]
    results = evaluate(lambda: NavNetPolicy(model), world_task, seeds, render=task != "grid", progress=False)
    seconds = time.perf_counter() - start
    steps = sum(r.steps for r in results)
    floor, goal = _batch(world_task, 1, 1, torch.device("cpu"))[:2]
    with torch.no_grad():
        model.plan(floor, goal)  # warm-up
        times = []
        for _ in range(5):
            tic = time.perf_counter()
            model.plan(floor, goal)
            times.append(time.perf_counter() - tic)
    return {"task": task, "episodes": len(results), "episodes_per_second": len(results) / seconds,
            "env_steps_per_second": steps / seconds, "mean_episode_steps": steps / len(results),
            "plan_ms_median": 1000 * sorted(times)[len(times) // 2]}


def main() -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", default=["grid", "A", "C"], choices=["grid", "A", "B", "C", *VARIANTS])
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--steps", type=int, default=40, help="steps per trajectory")
    p.add_argument("--planning-steps", type=int, default=60)
    p.add_argument("--backward", default="unrolled", choices=["unrolled", "checkpoint", "implicit"])
    p.add_argument("--warmup", type=int, default=1)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--eval-envs", type=int, default=3, help="test environments for the evaluation speed (0 = skip)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument("--seen-map-data", type=Path, default=None, metavar="DIR",
                   help="a Task C dataset (generate --task C): count the distinct per-step seen maps of its trajectories")
    p.add_argument("--out", type=Path, default=None, help="write the JSON here as well")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    report = {
        "torch": torch.__version__, "python": platform.python_version(), "machine": platform.machine(),
        "device": str(device), "threads": args.threads,
        "train": [bench_train(t, log, args, device) for t in args.tasks for log in (True, False)],
        "detector_training": bench_detector(args, device) if "C-map" in args.tasks else [],
        "seen_map_training": bench_seen_map(args, device) if "C-map" in args.tasks else [],
        "seen_maps_per_trajectory": seen_map_counts(args.seen_map_data) if args.seen_map_data else None,
        "eval": [bench_eval(t, args) for t in args.tasks if t != "B"] if args.eval_envs > 0 else [],
    }
    emit(report, args.out)
    return report


if __name__ == "__main__":
    main()
