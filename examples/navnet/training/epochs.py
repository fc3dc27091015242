"""One pass over a training run's batches: the whole network, or the obstacle detector alone.

:func:`run_epoch` trains (with an optimiser) or validates (without) the network on the
imitation loss plus the auxiliary belief and cone losses; :func:`run_detector_epoch` is what it
computes for the detector when nothing else trains, without the filter, the planner or the actor.
Both return the epoch's mean losses over the real (unpadded) steps, summed over all processes.
"""

from __future__ import annotations

import math
import time

import torch
from torch.nn import functional as F

from examples.navnet.model.mapping import seen_obstacles
from examples.navnet.training.batches import batch_inputs
from examples.navnet.training.losses import belief_nll, cone_bce, masked_loss

__all__ = ["run_epoch", "run_detector_epoch", "clipped_step", "progress_bar"]


def progress_bar(iterable, enabled: bool, **kwargs):
    """``iterable`` behind a tqdm progress bar, if ``enabled``."""
    if not enabled:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, dynamic_ncols=True, leave=False, **kwargs)


def clipped_step(optimizer, objective: torch.Tensor, parameters, grad_clip: float) -> bool:
    """Backpropagate ``objective``, clip the gradient norm, step; False (no step) if the norm is not finite."""
    objective.backward()
    norm = torch.nn.utils.clip_grad_norm_(parameters, grad_clip if grad_clip > 0 else math.inf)
    # DDP has already averaged the gradients, so every process takes the same branch.
    if not torch.isfinite(norm):
        return False
    optimizer.step()
    return True


def run_epoch(model, loader, config, *, optimizer=None, grad_clip=0.0, tbptt=None, belief_loss=0.0, cone_loss=0.0,
              plan_on_seen_map=None, device, progress, desc, dist_):
    """One epoch of ``model`` over ``loader``: trains with ``optimizer``, else evaluates; the mean losses.

    The objective is the action cross-entropy plus ``belief_loss`` times the belief NLL (and, for a
    mapping network, ``cone_loss`` times the detector's BCE); a step whose gradient norm is not
    finite is skipped and counted. ``plan_on_seen_map`` (``"final"`` or ``"per-step"``) plans on
    the furniture the demonstrations' cones saw instead of the floor map.
    """
    training = optimizer is not None
    model.train(training)
    total_loss = total_correct = total_steps = total_nll = total_bce = 0.0
    skipped = 0
    start = time.perf_counter()
    bar = progress_bar(loader, progress, desc=desc, unit="batch")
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
                skipped += not clipped_step(optimizer, objective, model.parameters(), grad_clip)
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


def run_detector_epoch(detector, loader, config, *, optimizer=None, grad_clip=0.0, device, progress, desc, dist_):
    """One epoch of the obstacle detector alone: its cone BCE on every real step's image.

    What :func:`run_epoch` computes for the detector when nothing else trains (its gradient
    comes from the cone loss only), without running the filter, the planner or the actor;
    the action and belief entries are NaN.
    """
    training = optimizer is not None
    detector.train(training)
    total_bce = total_steps = 0.0
    skipped = 0
    start = time.perf_counter()
    bar = progress_bar(loader, progress, desc=desc, unit="batch")
    with torch.set_grad_enabled(training):
        for batch in bar:
            _, _, obs, _, mask = batch_inputs(batch, config)
            mask = mask.to(device)
            images, cones = obs.to(device)[mask], batch["observations"].to(device)[mask]
            bce = F.binary_cross_entropy_with_logits(detector(images), cones)
            if training:
                optimizer.zero_grad(set_to_none=True)
                skipped += not clipped_step(optimizer, bce, detector.parameters(), grad_clip)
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

