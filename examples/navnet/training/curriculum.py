"""Curriculum plumbing: start a network from an earlier stage's checkpoint, and choose what trains.

The paper trains grid -> A -> B -> C, each stage from the previous one's weights, and starts
Task C's planner and filter from Task A and its actor's visual block from Task B
(:func:`initialise_from`). :func:`freeze_except` and :func:`param_groups` decide which
parameters an optimiser sees, and at which learning rate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import torch

from examples.navnet.model import NavNet, load_checkpoint

__all__ = ["initialise_from", "freeze_except", "param_groups"]


def freeze_except(model: NavNet, modules: Sequence[str]) -> int:
    """Stop gradients to every parameter outside the named submodules; returns how many stay trainable.

    Raises:
        ValueError: if a name is not a submodule of ``model``.
    """
    known = dict(model.named_modules())
    for name in modules:
        if name not in known or name == "":
            top = sorted(n for n, _ in model.named_children())
            raise ValueError(f"--train-only: {name!r} is not a submodule of this network (top level: {top})")
    trainable = 0
    for key, param in model.named_parameters():
        param.requires_grad_(any(key.startswith(name + ".") for name in modules))
        trainable += param.numel() if param.requires_grad else 0
    return trainable


def initialise_from(model: NavNet, path: Path, *, actor_visual: bool = False) -> dict[str, int]:
    """Copy weights from a checkpoint into ``model`` (curriculum initialisation).

    Without ``actor_visual``: every parameter/buffer whose name and shape match, except the
    observation encoder and head when the source reads another observation type (cone vs
    image), and except the actor when its architecture differs. A history actor that adds
    the plan section or past image features to the source's (same ``history``) starts as the
    source's function: the new inputs come after the old ones in its fc layers, so the old
    weights fill the leading columns and the new columns start at zero ("widened"). With
    ``actor_visual``: the source's f_Z image CNN (``observation_encoder.*``) into
    ``actor.image_encoder.*`` (the paper's Task C footnote: the actor's visual block starts
    from Task B). A mapping network initialised from one without a detector starts its
    detector's image CNN from the source's actor image CNN (Task C), which already tells
    furniture ahead apart.

    Returns:
        ``{"loaded": n, "skipped": m}`` (plus ``"widened": k`` when layers were widened).
    """
    data = load_checkpoint(path)
    source = data["model"]
    src_config = data["config"]
    target = model.state_dict()
    updates: dict[str, torch.Tensor] = {}
    skipped = widened = 0
    if actor_visual:
        if model.config.actor != "history":
            raise ValueError("--init-actor-visual needs a network with the history actor (task C)")
        if src_config.get("observation") != "image":
            raise ValueError(f"--init-actor-visual: {path} has no image CNN (observation={src_config.get('observation')!r})")
        for key, value in source.items():
            if key.startswith("observation_encoder."):
                name = "actor.image_encoder." + key[len("observation_encoder."):]
                if name in target and target[name].shape == value.shape:
                    updates[name] = value
                else:
                    skipped += 1
        if not updates:
            raise ValueError(f"--init-actor-visual: no image-CNN weight of {path} fits the actor")
    else:
        same_obs = src_config.get("observation") == model.config.observation
        same_actor = src_config.get("actor") == model.config.actor
        for key, value in source.items():
            if not same_obs and key.startswith(("observation_encoder.", "observation_head.")):
                skipped += 1
                continue
            if not same_actor and key.startswith("actor."):
                skipped += 1
                continue
            if key in target and target[key].shape == value.shape:
                updates[key] = value
            elif key in _WIDENED_INPUTS and key in target and _widens(src_config, model.config):
                if target[key].shape[0] != value.shape[0] or target[key].shape[1] <= value.shape[1]:
                    skipped += 1
                    continue
                wide = torch.zeros_like(target[key])
                wide[:, : value.shape[1]] = value
                updates[key] = wide
                widened += 1
            else:
                skipped += 1
        if model.config.mapping and not any(k.startswith("obstacle_detector.") for k in source):
            for key, value in source.items():
                name = "obstacle_detector.encoder." + key[len("actor.image_encoder."):]
                if key.startswith("actor.image_encoder.") and name in target and target[name].shape == value.shape:
                    updates[name] = value
        if not updates:
            raise ValueError(f"--init: no weight of {path} fits this network")
    target.update(updates)
    model.load_state_dict(target)
    report = {"loaded": len(updates), "skipped": skipped}
    return {**report, "widened": widened} if widened else report


#: History-actor layers whose inputs the plan section and past image features extend (appended).
_WIDENED_INPUTS = ("actor.plan_fc.0.weight", "actor.head.0.weight")


def _widens(source: dict, config) -> bool:
    """True if ``config``'s history actor only appends inputs to the ``source`` config's."""
    return (config.actor == "history" and source.get("actor") == "history"
            and source.get("history") == config.history
            and source.get("plan_window", 0) in (0, config.plan_window)
            and (not source.get("image_history", False) or config.image_history))


def param_groups(model: NavNet, lr: float, transition_lr_scale: float = 1.0) -> list[dict]:
    """Adam parameter groups: the transition logits at ``lr * transition_lr_scale``, the rest at ``lr``
    (trainable parameters only, see :func:`freeze_except`)."""
    transition = [p for p in model.transition.parameters() if p.requires_grad]
    ids = {id(p) for p in transition}
    rest = [p for p in model.parameters() if p.requires_grad and id(p) not in ids]
    groups = [{"params": rest, "lr": lr, "name": "network"}] if rest else []
    if transition:
        groups.append({"params": transition, "lr": lr * transition_lr_scale, "name": "transition"})
    return groups
