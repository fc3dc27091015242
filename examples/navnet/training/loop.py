"""The training loop of one run: the network, optimiser and schedule, the epochs, checkpoints and the log.

:func:`train` runs a checked :class:`~examples.navnet.training.config.TrainConfig` in this process
(one of ``torchrun``'s, or the only one). Every epoch writes ``last.pt`` (and ``best.pt`` when the
monitored loss improved) with the weights, the optimiser, the scheduler, the RNG states, the
history and the config, so ``resume`` continues exactly: the data order is a function of the
seed and the epoch.

The best epoch is chosen as VIN's and QMDP-net's are, by :func:`examples.common.epochs.record_epoch`:
the first with the lowest monitored loss (a NaN or infinite loss is never the best), and the
files are written in the order of :func:`examples.common.epochs.save_epoch` (``best.pt``, then
``last.pt``, then ``log.jsonl`` and ``curve.png``), so a run killed between two writes resumes to
the same files. Each epoch's row is :func:`examples.common.epochs.epoch_row`'s, VIN's and
QMDP-net's layout, with the training throughput and the skipped batches beside it.
"""

from __future__ import annotations

import functools
import json
import math
import random
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from examples.common import epochs as bookkeeping
from examples.common.checkpoints import rng_state, set_rng_state
from examples.common.integrity import write_text_atomically
from examples.navnet.model import (CheckpointError, NavNet, NavNetConfig, load_checkpoint, save_checkpoint,
                                   train_config_of)
from examples.navnet.training.curriculum import freeze_except, initialise_from, param_groups
from examples.navnet.training.datasets import loaders
from examples.navnet.training.distributed import ProcessGroup, default_threads
from examples.navnet.training.epochs import progress_bar, run_detector_epoch, run_epoch
from examples.navnet.training.log import write_log

if TYPE_CHECKING:
    from examples.navnet.training.config import TrainConfig

__all__ = ["train", "seed_everything", "LOSSES"]

#: What an epoch measures, logged as ``train_<name>`` and ``val_<name>``.
LOSSES = ("loss", "accuracy", "belief_nll", "cone_bce")


def seed_everything(seed: int) -> None:
    """Seed Python, numpy and torch."""
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def train(config: "TrainConfig") -> dict:
    """Train as ``config`` says (its files already checked: :func:`~examples.navnet.training.checked_run.run`); the summary.

    The summary is also written to ``OUT/summary.json``; it records the config
    (``train_config``), the network's (``config``), every epoch's row (``history``) and the
    path of ``best.pt`` (``best_checkpoint``; None if no epoch had a finite monitored loss).
    """
    wall = time.perf_counter()
    dist_ = ProcessGroup(config.device)
    ended_well = False
    try:
        summary = _train(config, dist_, wall)
        ended_well = True
        return summary
    finally:
        dist_.close(together=ended_well)


def _resume_from(last: Path, config: "TrainConfig", network: NavNetConfig, model, optimizer, scheduler,
                 device) -> tuple[int, list[dict], float]:
    """Load ``last`` into the model, optimiser, scheduler and the RNGs; ``(epoch, history, best validation loss)``.

    Raises:
        CheckpointError: the checkpoint is another task's or network's, or its learning-rate schedule differs.
    """
    ckpt = load_checkpoint(last, map_location=device)
    if ckpt["task"] != config.task or NavNetConfig.from_dict(dict(ckpt["config"])) != network:
        raise CheckpointError(f"{last} was written for another task or network (task {ckpt['task']!r}); "
                              f"refusing to resume with --task {config.task!r} and these network options")
    written = train_config_of(ckpt)
    written_schedule = written.get("lr_schedule")
    if written_schedule != config.lr_schedule:
        raise CheckpointError(f"{last} was trained with --lr-schedule {written_schedule}; refusing to resume "
                              f"with --lr-schedule {config.lr_schedule}")
    if config.lr_schedule == "cosine" and written.get("epochs") != config.epochs:
        raise CheckpointError(f"{last} anneals its learning rate over --epochs {written.get('epochs')}; "
                              f"resume with that, not --epochs {config.epochs} (a cosine schedule is fixed at the start)")
    model.load_state_dict(ckpt["model"])
    optimizer.load_state_dict(ckpt["optimizer"])
    scheduler.load_state_dict(ckpt["scheduler"])
    set_rng_state(ckpt["rng"])
    return int(ckpt["epoch"]), [dict(r) for r in ckpt.get("history", [])], float(ckpt.get("best_val_loss", float("inf")))


def _progress(epoch: int, history: list[dict], best_val_loss: float) -> dict:
    """The run's progress as :mod:`examples.common.epochs` keeps it, from what ``last.pt`` holds.

    The best record holds the lowest monitored loss so far (none while every epoch's was NaN or
    infinite); the checkpoint keeps it as ``best_val_loss``, not the epoch it came from. The
    run's wall clock is the last row's ``elapsed`` (zero in a history logged before rows had one).
    """
    best = {"epoch": None, "key": [best_val_loss], "val": {}} if best_val_loss < math.inf else None
    seconds = float(history[-1].get("elapsed", 0.0)) if history else 0.0
    return {**bookkeeping.new_state(), "epoch": epoch, "history": history, "best": best, "seconds": seconds}


def _best_val_loss(state: dict) -> float:
    """The lowest monitored loss so far (infinity before any finite one): ``best_val_loss`` of the checkpoints."""
    return state["best"]["key"][0] if state["best"] is not None else float("inf")


def _epoch_row(epoch: int, lr: float, tr: dict, va: dict, elapsed: float) -> dict:
    """The log row of an epoch from its training and validation results (:func:`examples.common.epochs.epoch_row`)."""
    seconds = tr["seconds"]
    return bookkeeping.epoch_row(
        epoch, lr, {k: tr[k] for k in LOSSES}, {k: va[k] for k in LOSSES}, train_seconds=seconds,
        val_seconds=va.get("seconds", 0.0), elapsed=elapsed,
        train_steps_per_second=tr["steps"] / seconds if seconds > 0 else float("nan"), skipped_batches=tr["skipped"])


def _train(config: "TrainConfig", dist_: ProcessGroup, wall: float) -> dict:
    threads = config.threads or default_threads(dist_.world)
    torch.set_num_threads(threads)
    device = dist_.device
    out: Path = config.out
    if dist_.main:
        out.mkdir(parents=True, exist_ok=True)
    progress = dist_.main and not config.no_progress

    train_set, val_set, sampler, train_loader, val_loader = loaders(config, dist_)

    # Model, optimiser, scheduler.
    seed_everything(config.seed)
    network = config.network_config()
    model = NavNet(network).to(device)
    if config.train_only:
        freeze_except(model, config.train_only)
    optimizer = torch.optim.Adam(param_groups(model, config.lr, config.transition_lr_scale), lr=config.lr,
                                 weight_decay=config.weight_decay)
    if config.lr_schedule == "cosine":
        scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=config.epochs)
    else:
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer, factor=0.5, patience=config.lr_patience)
    # Only the detector trains: run it alone (the frozen rest cannot change its loss).
    detector_only = network.mapping and set(config.train_only or ()) == {"obstacle_detector"}
    history: list[dict] = []
    start_epoch, best_val, init_report = 0, float("inf"), {}
    last = out / "last.pt"
    resumed = False
    if config.resume and last.is_file():
        start_epoch, history, best_val = _resume_from(last, config, network, model, optimizer, scheduler, device)
        resumed = True
    else:
        if config.init is not None:
            init_report["init"] = initialise_from(model, config.init)
        if config.init_actor_visual is not None:
            init_report["init_actor_visual"] = initialise_from(model, config.init_actor_visual, actor_visual=True)
    state = _progress(start_epoch, history, best_val)
    seconds_before = state["seconds"]  # the wall clock of the processes this run resumes
    if dist_.main and init_report:
        print(f"[train] initialised from checkpoints: {init_report}", file=sys.stderr)
    if dist_.main and resumed:
        print(f"[train] resumed {last} at epoch {start_epoch}", file=sys.stderr)

    net = model.obstacle_detector if detector_only else model
    if dist_.enabled:
        ids = [device.index] if device.type == "cuda" else None
        net = torch.nn.parallel.DistributedDataParallel(net, device_ids=ids)
    if detector_only:
        one_epoch = functools.partial(run_detector_epoch, grad_clip=config.grad_clip)
        val_net = model.obstacle_detector
    else:
        one_epoch = functools.partial(run_epoch, grad_clip=config.grad_clip, tbptt=config.tbptt,
                                      belief_loss=config.belief_loss, cone_loss=config.cone_loss,
                                      plan_on_seen_map=config.plan_on_seen_map)
        val_net = model

    epochs = progress_bar(range(start_epoch, config.epochs), progress, desc=f"task {config.task}", unit="epoch",
                          initial=start_epoch, total=config.epochs)
    for epoch in epochs:
        sampler.set_epoch(epoch)
        tr = one_epoch(net, train_loader, network, optimizer=optimizer, device=device, progress=progress,
                       desc=f"epoch {epoch + 1}", dist_=dist_)
        nan = float("nan")
        va = (one_epoch(val_net, val_loader, network, device=device, progress=False, desc="val", dist_=dist_)
              if val_loader is not None else dict(loss=nan, accuracy=nan, belief_nll=nan, cone_bce=nan))
        train_loss, val_loss, val_acc, skipped = tr["loss"], va["loss"], va["accuracy"], tr["skipped"]
        if detector_only:
            monitored = va["cone_bce"] if val_loader is not None else tr["cone_bce"]
        else:
            monitored = val_loss if not math.isnan(val_loss) else train_loss
            if network.mapping:  # the detector's loss counts too
                monitored += config.cone_loss * (va["cone_bce"] if not math.isnan(val_loss) else tr["cone_bce"])
        if config.lr_schedule == "cosine":
            scheduler.step()
        else:
            scheduler.step(monitored)
        state["seconds"] = seconds_before + time.perf_counter() - wall
        row = _epoch_row(epoch + 1, optimizer.param_groups[0]["lr"], tr, va, state["seconds"])
        improved = bookkeeping.record_epoch(state, row, key=(monitored,), lower=True)
        history, best_val = state["history"], _best_val_loss(state)
        if dist_.main:
            payload = {
                "task": config.task, "epoch": epoch + 1, "config": network.to_dict(), "model": model.state_dict(),
                "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(), "rng": rng_state(),
                "history": history, "best_val_loss": best_val,
                "train_config": config.to_dict(),
            }
            bookkeeping.save_epoch(improved, best=functools.partial(save_checkpoint, out / "best.pt", payload),
                                   last=functools.partial(save_checkpoint, last, payload),
                                   log=functools.partial(write_log, out, history))
            if progress:
                epochs.set_postfix(train=f"{train_loss:.3f}", val=f"{val_loss:.3f}", acc=f"{val_acc:.3f}")
            scores = (f"detector only: train cone bce {tr['cone_bce']:.4f} | val cone bce {va['cone_bce']:.4f}"
                      if detector_only else
                      f"train loss {train_loss:.4f} acc {tr['accuracy']:.3f} | val loss {val_loss:.4f} "
                      f"acc {val_acc:.3f} belief nll {va['belief_nll']:.3f}"
                      + (f" cone bce {va['cone_bce']:.4f}" if network.mapping else ""))
            print(f"[train] task {config.task} epoch {epoch + 1}/{config.epochs}: {scores} | "
                  f"{row['train_steps_per_second']:.0f} steps/s"
                  + (f" | {skipped} batches skipped (non-finite gradient)" if skipped else ""), file=sys.stderr)
        dist_.barrier()

    summary = {
        "task": config.task, "epochs": config.epochs, "train_trajectories": len(train_set),
        "val_trajectories": len(val_set), "processes": dist_.world, "threads_per_process": threads,
        "device": str(device), "best_val_loss": best_val, "final": history[-1] if history else None,
        "wall_seconds": time.perf_counter() - wall, "config": network.to_dict(), "init": init_report,
        "resumed_from_epoch": start_epoch if resumed else None, "train_config": config.to_dict(), "history": history,
        "best_checkpoint": str(out / "best.pt") if (out / "best.pt").is_file() else None,
    }
    if dist_.main:
        write_text_atomically(out / "summary.json", json.dumps(summary, indent=1) + "\n")
    return summary
