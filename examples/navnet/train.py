"""Train a NavNet from expert demonstrations (behaviour cloning through time).

Backpropagation through time over whole trajectories (optionally truncated), cross-entropy
between the predicted and the demonstrated actions on the real (unpadded) steps. One run
trains one curriculum stage; the next stage starts from its checkpoint::

    python -m examples.navnet.train --task grid --data data/grid --out runs/grid
    python -m examples.navnet.train --task A --data data/A --out runs/A --init runs/grid/best.pt
    python -m examples.navnet.train --task B --data data/B --out runs/B --init runs/A/best.pt
    python -m examples.navnet.train --task C --data data/C --out runs/C \\
        --init runs/A/best.pt --init-actor-visual runs/B/best.pt      # the paper's Task C init

DAgger: roll the trained network out with ``generate --learner``, then train on the union of
the demonstrations and the expert-labelled rollouts (the loss targets the expert's labels;
the network's filter is fed the actions that were executed)::

    python -m examples.navnet.generate --task A --envs 1000 --trajectories 2 --learner runs/A/best.pt --out data/A-dagger
    python -m examples.navnet.train --task A --data data/A data/A-dagger --out runs/A-dagger --init runs/A/best.pt

Task C with occupancy mapping (:mod:`examples.navnet.model.mapping`): add the obstacle
detector to a trained Task C network and train only it, on the demonstrations' cone readings::

    python -m examples.navnet.train --task C --mapping --data data/C --out runs/C-map \
        --init runs/C/best.pt --train-only obstacle_detector

Trained alone, the detector needs nothing but images and cone readings, so those epochs run
the detector only (the rest of the network is frozen, its loss columns stay empty) at about
2.6 times the speed of a pass through the whole network (``benchmarks/train.py --tasks C-map``).

Multi-process (DistributedDataParallel; gloo on CPU, nccl on GPU; only rank 0 writes)::

    torchrun --nproc_per_node 2 -m examples.navnet.train --task A --data data/A --out runs/A

Outputs in ``--out``: ``last.pt`` (every epoch, atomic), ``best.pt`` (lowest validation
loss; with ``--mapping`` plus ``--cone-loss`` times the detector's; the detector's alone
when only it trains), ``log.csv``,
``curve.png``, ``summary.json``. ``--resume`` continues from ``last.pt`` exactly (weights,
optimiser, scheduler, epoch, RNG states; the data order is a function of the seed and the epoch).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import random
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np
import torch
from torch.nn import functional as F
from torch.utils.data import ConcatDataset, DataLoader, Dataset, Subset
from torch.utils.data.distributed import DistributedSampler

from examples.common.cli import (check_output_dir, device, fraction, non_negative_float, non_negative_int, positive_float,
                                 positive_int, run_cli)
from examples.navnet.training.batches import batch_inputs
from examples.navnet.training.curriculum import freeze_except, initialise_from, param_groups
from examples.navnet.data import DataError, TrajectoryDataset, collate_trajectories, verify_dataset
from examples.navnet.training.distributed import ProcessGroup, default_threads
from examples.navnet.training.losses import belief_nll, cone_bce, masked_loss
from examples.navnet.model import (
    CheckpointError,
    NavNet,
    NavNetConfig,
    config_for_task,
    load_checkpoint,
    scale_widths as _scaled,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from examples.navnet.model.mapping import seen_obstacles
from examples.navnet.training.log import write_log

__all__ = ["build_parser", "main", "train", "split_by_seed", "trajectory_seeds", "batch_inputs", "model_config",
           "seed_everything", "CachedDataset", "TASKS"]

TASKS = ("grid", "A", "B", "C")
#: When ``--plan-on-seen-map`` plans on the seen furniture: once per trajectory, or at every step.
SEEN_MAPS = ("final", "per-step")
LOG_FIELDS = ("epoch", "train_loss", "train_accuracy", "val_loss", "val_accuracy", "train_belief_nll",
              "val_belief_nll", "train_cone_bce", "val_cone_bce", "lr", "epoch_seconds", "train_steps_per_second",
              "skipped_batches")


# --------------------------------------------------------------------------- arguments


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface (``--help`` lists every option)."""
    p = argparse.ArgumentParser(
        prog="python -m examples.navnet.train",
        description="Train one NavNet curriculum stage (grid, A, B or C) from expert demonstrations.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--task", required=True, choices=TASKS, help="curriculum stage / network variant")
    p.add_argument("--data", required=True, type=Path, nargs="+", metavar="DIR",
                   help="training dataset directories (examples.navnet.generate; several are concatenated, "
                        "e.g. demonstrations plus DAgger rollouts)")
    p.add_argument("--val-data", type=Path, default=None,
                   help="validation dataset directory; without it --val-fraction of the training environments are held out")
    p.add_argument("--val-fraction", type=fraction, default=0.1,
                   help="fraction of training environments (split by environment seed) used for validation")
    p.add_argument("--out", required=True, type=Path, help="run directory (checkpoints, logs)")
    p.add_argument("--epochs", type=positive_int, default=10, help="total number of epochs")
    p.add_argument("--batch-size", type=positive_int, default=16, help="trajectories per batch (per process)")
    p.add_argument("--lr", type=positive_float, default=1e-3, help="Adam learning rate")
    p.add_argument("--transition-lr-scale", type=positive_float, default=10.0,
                   help="learning-rate multiplier of the transition logits f_T (Adam moves every logit by about "
                        "lr per step, and a sharp motion model needs logit gaps of several units)")
    p.add_argument("--weight-decay", type=non_negative_float, default=0.0, help="Adam weight decay")
    p.add_argument("--grad-clip", type=non_negative_float, default=10.0, help="max gradient norm (0 = off)")
    p.add_argument("--lr-schedule", choices=("plateau", "cosine"), default="plateau",
                   help="plateau: halve the learning rate when validation stalls (--lr-patience); "
                        "cosine: anneal it from --lr to 0 over --epochs")
    p.add_argument("--lr-patience", type=non_negative_int, default=2,
                   help="plateau schedule: halve the learning rate after this many epochs without validation improvement")
    p.add_argument("--tbptt", type=positive_int, default=None,
                   help="truncate backpropagation through the belief every TBPTT steps (default: full BPTT)")
    p.add_argument("--max-train-trajectories", type=positive_int, default=None,
                   help="use only the first N training trajectories (after the split)")
    p.add_argument("--planning-steps", type=positive_int, default=None, help="K value-iteration steps")
    p.add_argument("--gamma", type=float, default=None, help="planning discount in [0, 1)")
    p.add_argument("--backward", choices=("unrolled", "checkpoint", "implicit"), default=None,
                   help="value-iteration backward mode")
    p.add_argument("--linear-filter", action="store_true",
                   help="run the histogram filter in linear space (faster; the default log space keeps gradients bounded)")
    p.add_argument("--belief-loss", type=non_negative_float, default=1.0,
                   help="weight of the auxiliary localisation loss, mean -log b_t(true pose) over the "
                        "demonstrations' poses (0 = imitation only, as in the paper)")
    p.add_argument("--history", type=positive_int, default=None,
                   help="Task C actor: steps of past action values and previous actions in pi_t (default 4, the paper's)")
    p.add_argument("--plan-window", type=non_negative_int, default=None, metavar="W",
                   help="Task C actor: also feed the egocentric W x W section of the plan around the robot "
                        "(odd W; default 0 = off, the paper's actor)")
    p.add_argument("--image-history", action="store_true",
                   help="Task C actor: also feed the image features of the past --history steps")
    p.add_argument("--mapping", action="store_true",
                   help="add the obstacle detector and occupancy mapping (re-planning in closed loop on what the "
                        "camera saw; an extension for Task C)")
    p.add_argument("--map-threshold", type=non_negative_float, default=None, metavar="LOG_ODDS",
                   help="with --mapping: log-odds above which a mapped cell is occupied for the planner (default 3)")
    p.add_argument("--cone-loss", type=non_negative_float, default=1.0,
                   help="with --mapping: weight of the detector's loss, binary cross-entropy against the "
                        "demonstrations' cone readings")
    p.add_argument("--plan-on-seen-map", nargs="?", const="final", default=None, choices=SEEN_MAPS, metavar="WHEN",
                   help="with --mapping: plan on the walls plus the furniture the demonstration's true cone readings "
                        "saw, so the actor learns from mapped plans (f_Z still reads the floor map): 'final' (the "
                        "default when WHEN is left out) plans once on what was seen over the whole trajectory (what "
                        "the closed-loop map holds by the end of an episode), 'per-step' at each step on what was seen "
                        "so far (the map the closed-loop policy plans on then)")
    p.add_argument("--train-only", nargs="+", default=None, metavar="MODULE",
                   help="train only these submodules (e.g. obstacle_detector, actor); the rest stays frozen")
    p.add_argument("--width", type=positive_float, default=1.0,
                   help="scale the channel counts of every CNN (0.5 = half as wide, faster)")
    p.add_argument("--init", type=Path, default=None,
                   help="initialise every matching weight from this checkpoint (previous curriculum stage)")
    p.add_argument("--init-actor-visual", type=Path, default=None,
                   help="Task C: initialise the actor's image CNN from this checkpoint's f_Z image CNN (Task B)")
    p.add_argument("--resume", action="store_true",
                   help="continue from OUT/last.pt if it exists, exactly; the training options must be the "
                        "checkpoint's (a changed one is refused and named), except --epochs (train longer)")
    p.add_argument("--allow-incomplete", action="store_true",
                   help="train on a dataset whose generation did not finish (its manifest is not complete), "
                        "with a warning; without it such a dataset is refused")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of weights, data order and splits")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="torch intra-op threads per process (default: cores / processes; 1 on machines with <= 4 cores)")
    p.add_argument("--workers", type=non_negative_int, default=0, help="DataLoader worker processes")
    p.add_argument("--cache", action="store_true",
                   help="keep decoded trajectories in memory after their first read (about 14 kB per image step)")
    p.add_argument("--device", type=device, default="auto",
                   help="'auto' (CUDA if available), 'cpu', 'cuda' (under torchrun: the local rank's GPU) or 'cuda:N'")
    p.add_argument("--no-progress", action="store_true", help="disable progress bars")
    return p


# --------------------------------------------------------------------------- helpers
def seed_everything(seed: int) -> None:
    """Seed Python, numpy and torch."""
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def trajectory_seeds(dataset) -> np.ndarray:
    """Environment seed of every trajectory, read from the shards' small index arrays (no images).

    ``dataset`` is a ``TrajectoryDataset`` or a ``ConcatDataset`` of them.
    """
    if isinstance(dataset, ConcatDataset):
        parts = [trajectory_seeds(d) for d in dataset.datasets]
        return np.concatenate(parts) if parts else np.zeros(0, np.int64)
    seeds = []
    for shard in dataset.manifest["shards"]:
        with np.load(dataset.root / shard["file"]) as z:
            seeds.append(np.asarray(z["env_seeds"])[np.asarray(z["traj_env"])])
    return np.concatenate(seeds) if seeds else np.zeros(0, np.int64)


def open_datasets(roots: Sequence[Path], task: str, option: str = "--data"):
    """The trajectories of one or more dataset directories, checked to hold ``task``."""
    parts = []
    for root in roots:
        ds = TrajectoryDataset(root)
        if ds.task != task:
            raise DataError(f"{option} {root} holds task {ds.task!r} demonstrations, but --task is {task!r}")
        if parts and ds.has_images != parts[0].has_images:
            raise DataError(f"{option} {root} {'stores' if ds.has_images else 'lacks'} camera images, unlike {roots[0]}")
        parts.append(ds)
    return parts[0] if len(parts) == 1 else ConcatDataset(parts)


def split_by_seed(seeds: np.ndarray, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Split trajectory indices into (train, val) so that no environment lies in both.

    Example:
        >>> tr, va = split_by_seed(np.array([0, 0, 1, 1, 2, 2, 3, 3]), 0.25, seed=0)
        >>> len(va), len(set(np.array([0, 0, 1, 1, 2, 2, 3, 3])[va]))
        (2, 1)
    """
    envs = np.unique(seeds)
    n_val = int(round(fraction * len(envs)))
    if fraction > 0 and n_val == 0 and len(envs) > 1:
        n_val = 1
    rng = np.random.default_rng([seed, 0x76616C])
    val_envs = set(rng.permutation(envs)[:n_val].tolist())
    is_val = np.array([s in val_envs for s in seeds.tolist()], dtype=bool)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def model_config(args: argparse.Namespace) -> NavNetConfig:
    """The network config implied by the command line."""
    given = {name: getattr(args, name) for name in ("planning_steps", "gamma", "backward", "history", "plan_window")}
    overrides: dict[str, Any] = {name: value for name, value in given.items() if value is not None}
    if args.linear_filter:
        overrides["log_space"] = False
    if args.image_history:
        overrides["image_history"] = True
    if args.mapping:
        overrides["mapping"] = True
        if args.map_threshold is not None:
            overrides["map_threshold"] = float(args.map_threshold)
    return _scaled(config_for_task(args.task, **overrides), args.width)


class CachedDataset(Dataset):
    """Memoise ``dataset[i]``: each trajectory is read and decompressed once per process."""

    def __init__(self, dataset) -> None:
        self.dataset = dataset
        self._items: dict[int, dict] = {}

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> dict:
        if index not in self._items:
            self._items[index] = self.dataset[index]
        return self._items[index]


def _plain(value):
    """Paths (and lists of paths) as strings: checkpoints hold plain data only."""
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return str(value) if isinstance(value, Path) else value


def _to(batch: dict, device: torch.device) -> dict:
    return {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}


def _progress(iterable, enabled: bool, **kwargs):
    if not enabled:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, dynamic_ncols=True, leave=False, **kwargs)


# --------------------------------------------------------------------------- training
def _clipped_step(optimizer, objective: torch.Tensor, parameters, grad_clip: float) -> bool:
    """Backpropagate ``objective``, clip the gradient norm, step; False (no step) if the norm is not finite."""
    objective.backward()
    norm = torch.nn.utils.clip_grad_norm_(parameters, grad_clip if grad_clip > 0 else math.inf)
    # DDP has already averaged the gradients, so every process takes the same branch.
    if not torch.isfinite(norm):
        return False
    optimizer.step()
    return True


def _run_epoch(model, loader, config, *, optimizer=None, grad_clip=0.0, tbptt=None, belief_loss=0.0, cone_loss=0.0,
               plan_on_seen_map=None, device, progress, desc, dist_):
    training = optimizer is not None
    model.train(training)
    total_loss = total_correct = total_steps = total_nll = total_bce = 0.0
    skipped = 0
    start = time.perf_counter()
    bar = _progress(loader, progress, desc=desc, unit="batch")
    with torch.set_grad_enabled(training):
        for batch in bar:
            floor, goal, obs, actions, mask = (t.to(device) for t in batch_inputs(batch, config))
            poses = batch["poses"].to(device)
            cones = batch["observations"].to(device) if config.mapping else None  # the cone readings
            extra = {"return_cone_logits": True} if config.mapping else {}
            if plan_on_seen_map:
                extra["plan_map"] = seen_obstacles(floor, goal, poses, cones, mask, per_step=plan_on_seen_map == "per-step")
            outputs = model(floor, goal, obs, actions, mask, tbptt=tbptt if training else None,
                            return_beliefs=True, **extra)
            logits, beliefs = outputs[:2]
            # The target is the expert's action: the executed one in demonstrations, the
            # expert's label in DAgger rollouts (where the network drove).
            labels = batch.get("labels", batch["actions"]).to(device)
            loss, correct, steps = masked_loss(logits, labels, mask)
            nll = belief_nll(beliefs, poses, mask)
            bce = cone_bce(outputs[2], cones, mask) if config.mapping else None
            if training:
                optimizer.zero_grad(set_to_none=True)
                objective = loss + belief_loss * nll if belief_loss > 0 else loss
                if bce is not None and cone_loss > 0:
                    objective = objective + cone_loss * bce
                skipped += not _clipped_step(optimizer, objective, model.parameters(), grad_clip)
            n = float(steps)
            total_loss += float(loss.detach()) * n
            total_nll += float(nll.detach()) * n
            total_bce += float(bce.detach()) * n if bce is not None else math.nan
            total_correct += float(correct)
            total_steps += n
            if progress:
                bar.set_postfix(loss=f"{total_loss / max(total_steps, 1):.3f}",
                                acc=f"{total_correct / max(total_steps, 1):.3f}")
    elapsed = time.perf_counter() - start
    total_loss, total_correct, total_steps, total_nll, total_bce = dist_.sum(
        total_loss, total_correct, total_steps, total_nll, total_bce)
    if total_steps == 0:
        return dict(loss=float("nan"), accuracy=float("nan"), belief_nll=float("nan"), cone_bce=float("nan"),
                    seconds=elapsed, steps=0.0, skipped=skipped)
    return dict(loss=total_loss / total_steps, accuracy=total_correct / total_steps,
                belief_nll=total_nll / total_steps, cone_bce=total_bce / total_steps, seconds=elapsed,
                steps=total_steps, skipped=skipped)


def _run_detector_epoch(detector, loader, config, *, optimizer=None, grad_clip=0.0, device, progress, desc, dist_):
    """One epoch of the obstacle detector alone: its cone BCE on every real step's image.

    What ``_run_epoch`` computes for the detector when nothing else trains (its gradient
    comes from the cone loss only), without running the filter, the planner or the actor;
    the action and belief entries are NaN.
    """
    training = optimizer is not None
    detector.train(training)
    total_bce = total_steps = 0.0
    skipped = 0
    start = time.perf_counter()
    bar = _progress(loader, progress, desc=desc, unit="batch")
    with torch.set_grad_enabled(training):
        for batch in bar:
            _, _, obs, _, mask = batch_inputs(batch, config)
            mask = mask.to(device)
            images, cones = obs.to(device)[mask], batch["observations"].to(device)[mask]
            bce = F.binary_cross_entropy_with_logits(detector(images), cones)
            if training:
                optimizer.zero_grad(set_to_none=True)
                skipped += not _clipped_step(optimizer, bce, detector.parameters(), grad_clip)
            n = float(mask.sum())
            total_bce += float(bce.detach()) * n
            total_steps += n
            if progress:
                bar.set_postfix(bce=f"{total_bce / max(total_steps, 1):.4f}")
    elapsed = time.perf_counter() - start
    total_bce, total_steps = dist_.sum(total_bce, total_steps)
    nan = float("nan")
    return dict(loss=nan, accuracy=nan, belief_nll=nan, cone_bce=total_bce / total_steps if total_steps else nan,
                seconds=elapsed, steps=total_steps, skipped=skipped)


def train(args: argparse.Namespace) -> dict:
    """Run training as configured by parsed ``args``; returns the summary dict (also written to OUT/summary.json)."""
    wall = time.perf_counter()
    dist_ = ProcessGroup(args.device)
    try:
        return _train(args, dist_, wall)
    finally:
        dist_.close()


def _loaders(args: argparse.Namespace, dist_: ProcessGroup):
    """``(train_set, val_set, train_sampler, train_loader, val_loader or None)``; validation environments are
    unseen: ``--val-data``, or a split by environment seed."""
    dataset = open_datasets(args.data, args.task)
    if args.val_data is not None:
        val_set = open_datasets([args.val_data], args.task, "--val-data")
        train_idx = np.arange(len(dataset))
    else:
        train_idx, val_idx = split_by_seed(trajectory_seeds(dataset), args.val_fraction, args.seed)
        val_set = Subset(dataset, val_idx.tolist())
    if args.max_train_trajectories is not None:
        train_idx = train_idx[: args.max_train_trajectories]
    train_set = Subset(dataset, train_idx.tolist())
    if args.cache:
        train_set, val_set = CachedDataset(train_set), CachedDataset(val_set)
    if len(dataset) == 0:
        raise DataError(f"no trajectories in {' '.join(map(str, args.data))}: its shards kept none")
    if len(train_set) == 0:
        raise DataError(f"no training trajectories in {' '.join(map(str, args.data))} after the validation split "
                        f"({len(dataset)} trajectories of {len(np.unique(trajectory_seeds(dataset)))} environments, "
                        f"--val-fraction {args.val_fraction})")

    sampler = DistributedSampler(train_set, num_replicas=dist_.world, rank=dist_.rank, shuffle=True, seed=args.seed)
    loader_kwargs = dict(batch_size=args.batch_size, collate_fn=collate_trajectories, num_workers=args.workers,
                         persistent_workers=args.workers > 0)
    train_loader = DataLoader(train_set, sampler=sampler, **loader_kwargs)
    val_loader = None
    if len(val_set) > 0:
        # Every validation trajectory exactly once over all processes (a DistributedSampler
        # would pad with duplicates); validation runs on the bare model, so the processes
        # need not see the same number of batches.
        val_loader = DataLoader(Subset(val_set, range(dist_.rank, len(val_set), dist_.world)), **loader_kwargs)
    return train_set, val_set, sampler, train_loader, val_loader


def _resume_from(last: Path, args: argparse.Namespace, config: NavNetConfig, model, optimizer, scheduler,
                 device) -> tuple[int, list[dict], float]:
    """Load ``last`` into the model, optimiser, scheduler and the RNGs; ``(epoch, history, best validation loss)``.

    Raises:
        CheckpointError: the checkpoint is another task's or network's, or its learning-rate schedule differs.
    """
    ckpt = load_checkpoint(last, map_location=device)
    if ckpt["task"] != args.task or NavNetConfig.from_dict(dict(ckpt["config"])) != config:
        raise CheckpointError(f"{last} was written for another task or network (task {ckpt['task']!r}); "
                              f"refusing to resume with --task {args.task!r} and these network options")
    written_schedule = ckpt.get("train_args", {}).get("lr_schedule", "plateau")
    if written_schedule != args.lr_schedule:
        raise CheckpointError(f"{last} was trained with --lr-schedule {written_schedule}; refusing to resume "
                              f"with --lr-schedule {args.lr_schedule}")
    if args.lr_schedule == "cosine" and ckpt["train_args"]["epochs"] != args.epochs:
        raise CheckpointError(f"{last} anneals its learning rate over --epochs {ckpt['train_args']['epochs']}; "
                              f"resume with that, not --epochs {args.epochs} (a cosine schedule is fixed at the start)")
    model.load_state_dict(ckpt["model"])
    optimizer.load_state_dict(ckpt["optimizer"])
    scheduler.load_state_dict(ckpt["scheduler"])
    set_rng_state(ckpt["rng"])
    return int(ckpt["epoch"]), [dict(r) for r in ckpt.get("history", [])], float(ckpt.get("best_val_loss", float("inf")))


def _train(args: argparse.Namespace, dist_: ProcessGroup, wall: float) -> dict:
    threads = args.threads or default_threads(dist_.world)
    torch.set_num_threads(threads)
    device = dist_.device
    out: Path = args.out
    if dist_.main:
        out.mkdir(parents=True, exist_ok=True)
    progress = dist_.main and not args.no_progress
    if args.gamma is not None and not 0.0 <= args.gamma < 1.0:
        raise ValueError(f"--gamma must be in [0, 1), got {args.gamma}")

    train_set, val_set, sampler, train_loader, val_loader = _loaders(args, dist_)

    # Model, optimiser, scheduler.
    seed_everything(args.seed)
    config = model_config(args)
    model = NavNet(config).to(device)
    if args.train_only:
        freeze_except(model, args.train_only)
    optimizer = torch.optim.Adam(param_groups(model, args.lr, args.transition_lr_scale), lr=args.lr,
                                 weight_decay=args.weight_decay)
    if args.lr_schedule == "cosine":
        scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=args.epochs)
    else:
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer, factor=0.5, patience=args.lr_patience)
    # Only the detector trains: run it alone (the frozen rest cannot change its loss).
    detector_only = config.mapping and set(args.train_only or ()) == {"obstacle_detector"}
    history: list[dict] = []
    start_epoch, best_val, init_report = 0, float("inf"), {}
    last = out / "last.pt"
    resumed = False
    if args.resume and last.is_file():
        start_epoch, history, best_val = _resume_from(last, args, config, model, optimizer, scheduler, device)
        resumed = True
    else:
        if args.init is not None:
            init_report["init"] = initialise_from(model, args.init)
        if args.init_actor_visual is not None:
            init_report["init_actor_visual"] = initialise_from(model, args.init_actor_visual, actor_visual=True)
    if dist_.main and init_report:
        print(f"[train] initialised from checkpoints: {init_report}", file=sys.stderr)
    if dist_.main and resumed:
        print(f"[train] resumed {last} at epoch {start_epoch}", file=sys.stderr)

    net = model.obstacle_detector if detector_only else model
    if dist_.enabled:
        ids = [device.index] if device.type == "cuda" else None
        net = torch.nn.parallel.DistributedDataParallel(net, device_ids=ids)
    if detector_only:
        run_epoch = functools.partial(_run_detector_epoch, grad_clip=args.grad_clip)
        val_net = model.obstacle_detector
    else:
        run_epoch = functools.partial(_run_epoch, grad_clip=args.grad_clip, tbptt=args.tbptt,
                                      belief_loss=args.belief_loss, cone_loss=args.cone_loss,
                                      plan_on_seen_map=args.plan_on_seen_map)
        val_net = model

    epochs = _progress(range(start_epoch, args.epochs), progress, desc=f"task {args.task}", unit="epoch",
                       initial=start_epoch, total=args.epochs)
    for epoch in epochs:
        sampler.set_epoch(epoch)
        tr = run_epoch(net, train_loader, config, optimizer=optimizer, device=device, progress=progress,
                       desc=f"epoch {epoch + 1}", dist_=dist_)
        nan = float("nan")
        va = (run_epoch(val_net, val_loader, config, device=device, progress=False, desc="val", dist_=dist_)
              if val_loader is not None else dict(loss=nan, accuracy=nan, belief_nll=nan, cone_bce=nan))
        train_loss, val_loss, val_acc, skipped = tr["loss"], va["loss"], va["accuracy"], tr["skipped"]
        if detector_only:
            monitored = va["cone_bce"] if val_loader is not None else tr["cone_bce"]
        else:
            monitored = val_loss if not math.isnan(val_loss) else train_loss
            if config.mapping:  # the detector's loss counts too
                monitored += args.cone_loss * (va["cone_bce"] if not math.isnan(val_loss) else tr["cone_bce"])
        if args.lr_schedule == "cosine":
            scheduler.step()
        else:
            scheduler.step(monitored)
        seconds = tr["seconds"]
        row = {"epoch": epoch + 1, "train_loss": train_loss, "train_accuracy": tr["accuracy"], "val_loss": val_loss,
               "val_accuracy": val_acc, "train_belief_nll": tr["belief_nll"], "val_belief_nll": va["belief_nll"],
               "train_cone_bce": tr["cone_bce"], "val_cone_bce": va["cone_bce"],
               "lr": optimizer.param_groups[0]["lr"], "epoch_seconds": seconds,
               "train_steps_per_second": tr["steps"] / seconds if seconds > 0 else nan,
               "skipped_batches": skipped}
        history.append(row)
        improved = monitored < best_val
        best_val = min(best_val, monitored)
        if dist_.main:
            payload = {
                "task": args.task, "epoch": epoch + 1, "config": config.to_dict(), "model": model.state_dict(),
                "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(), "rng": rng_state(),
                "history": history, "best_val_loss": best_val,
                "train_args": {k: _plain(v) for k, v in vars(args).items()},
            }
            save_checkpoint(last, payload)
            if improved:
                save_checkpoint(out / "best.pt", payload)
            write_log(out, history, LOG_FIELDS)
            if progress:
                epochs.set_postfix(train=f"{train_loss:.3f}", val=f"{val_loss:.3f}", acc=f"{val_acc:.3f}")
            scores = (f"detector only: train cone bce {tr['cone_bce']:.4f} | val cone bce {va['cone_bce']:.4f}"
                      if detector_only else
                      f"train loss {train_loss:.4f} acc {tr['accuracy']:.3f} | val loss {val_loss:.4f} "
                      f"acc {val_acc:.3f} belief nll {va['belief_nll']:.3f}"
                      + (f" cone bce {va['cone_bce']:.4f}" if config.mapping else ""))
            print(f"[train] task {args.task} epoch {epoch + 1}/{args.epochs}: {scores} | "
                  f"{row['train_steps_per_second']:.0f} steps/s"
                  + (f" | {skipped} batches skipped (non-finite gradient)" if skipped else ""), file=sys.stderr)
        dist_.barrier()

    summary = {
        "task": args.task, "epochs": args.epochs, "train_trajectories": len(train_set),
        "val_trajectories": len(val_set), "processes": dist_.world, "threads_per_process": threads,
        "device": str(device), "best_val_loss": best_val, "final": history[-1] if history else None,
        "wall_seconds": time.perf_counter() - wall, "config": config.to_dict(), "init": init_report,
        "resumed_from_epoch": start_epoch if resumed else None,
    }
    if dist_.main:
        tmp = out / ".summary.json.tmp"
        tmp.write_text(json.dumps(summary, indent=1) + "\n")
        os.replace(tmp, out / "summary.json")
    return summary


#: Options a resumed run must share with its checkpoint (the network's own are compared through its config).
RESUME_OPTIONS = ("lr", "transition_lr_scale", "weight_decay", "grad_clip", "lr_patience", "tbptt", "batch_size",
                  "max_train_trajectories", "belief_loss", "cone_loss", "plan_on_seen_map", "train_only", "seed",
                  "val_fraction")


def _check_resume(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse ``--resume`` with training options other than the checkpoint's (naming each).

    A resumed run restores the optimiser (its learning rate and weight decay), the scheduler
    and the RNGs, so it can only continue the same training; changed options would be
    silently kept or silently mixed.
    """
    last = args.out / "last.pt"
    if not (args.resume and last.is_file()):
        return
    written = load_checkpoint(last, map_location="cpu").get("train_args", {})
    given = {k: _plain(v) for k, v in vars(args).items()}
    changed = [k for k in RESUME_OPTIONS if k in written and _plain(written[k]) != given[k]]
    if changed:
        flag = lambda k: "--" + k.replace("_", "-")  # noqa: E731
        parser.error(f"--resume: {last} was trained with "
                     + ", ".join(f"{flag(k)} {written[k]}" for k in changed)
                     + "; this command gives " + ", ".join(f"{flag(k)} {given[k]}" for k in changed)
                     + ". A resumed run continues the same training: repeat its options, or start a new run "
                       "in another --out (--init can start it from these weights)")


def _check_data(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Verify every dataset before any work: complete (or allowed), consistent, every shard's checksum."""
    main_rank = os.environ.get("RANK", "0") == "0"
    kept = 0
    for name in ("data", "val_data"):
        paths = getattr(args, name)
        for path in (paths if isinstance(paths, list) else [paths]):
            if path is None:
                continue
            flag = f"--{name.replace('_', '-')}"
            if not (path / "manifest.json").is_file():
                parser.error(f"{flag} {path}: no manifest.json (generate it with examples.navnet.generate)")
            manifest, warnings = verify_dataset(path, allow_incomplete=args.allow_incomplete)
            if main_rank:
                for warning in warnings:
                    print(f"[train] warning: {warning}", file=sys.stderr)
            if name == "data":
                kept += int(manifest.get("counts", {}).get("kept", 0))
    if kept == 0:
        raise DataError(f"no trajectories in --data {' '.join(map(str, args.data))}: "
                        "its manifests list no shards or no kept trajectories")


def main(argv: Optional[Sequence[str]] = None) -> dict:
    """Entry point: parse ``argv``, check the arguments and the data, and train.

    Raises:
        DataError: a dataset is incomplete (without ``--allow-incomplete``), inconsistent or
            has a missing, truncated or corrupted shard (named).
        CheckpointError: ``--resume`` finds an unreadable or unrelated ``last.pt``.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    check_output_dir(parser, "--out", args.out)
    for name in ("init", "init_actor_visual"):
        path = getattr(args, name)
        if path is not None and not path.is_file():
            parser.error(f"--{name.replace('_', '-')} {path}: no such checkpoint file")
    if args.init_actor_visual is not None and args.task != "C":
        parser.error("--init-actor-visual applies to --task C only (the history actor)")
    for flag, given in (("--history", args.history is not None), ("--plan-window", bool(args.plan_window)),
                        ("--image-history", args.image_history)):
        if given and args.task != "C":
            parser.error(f"{flag} applies to --task C only (the history actor)")
    if args.mapping and args.task == "grid":
        parser.error("--mapping needs camera images (--task A, B or C)")
    if args.map_threshold is not None and not args.mapping:
        parser.error("--map-threshold applies with --mapping only")
    if args.plan_on_seen_map and not args.mapping:
        parser.error("--plan-on-seen-map applies with --mapping only (only a mapping network re-plans on a map)")
    if args.plan_on_seen_map and args.train_only and set(args.train_only) == {"obstacle_detector"}:
        parser.error("--plan-on-seen-map with --train-only obstacle_detector: a detector-only run makes no plan")
    if args.mapping and args.train_only and set(args.train_only) == {"obstacle_detector"} and args.cone_loss == 0:
        parser.error("--cone-loss 0 with --train-only obstacle_detector: the detector would have nothing to learn from")
    if args.plan_window and args.plan_window % 2 == 0:
        parser.error(f"--plan-window must be odd (the robot in the centre), got {args.plan_window}")
    if args.gamma is not None and not 0.0 <= args.gamma < 1.0:
        parser.error(f"--gamma must be in [0, 1), got {args.gamma}")
    _check_resume(parser, args)
    _check_data(parser, args)
    return train(args)


if __name__ == "__main__":
    sys.exit(run_cli(main, "python -m examples.navnet.train"))
