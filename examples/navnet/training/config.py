"""The training stage's typed config, :class:`TrainConfig`: one NavNet curriculum stage from demonstrations.

:class:`TrainConfig` is the stage's one description: ``python -m examples.navnet.train``
generates its command line from it (:mod:`examples.common.config_cli`; a field's name is its
option's, ``batch_size`` for ``--batch-size``), the pipeline can build it in Python or hand it
to ``torchrun`` as a file (``--config FILE``), and the checkpoints and ``summary.json`` record it.
It checks itself once, when made; what needs the files or the machine is checked by
:func:`examples.navnet.training.checked_run.run`.

Example:
    >>> config = TrainConfig(task="A", data=["data/A", "data/A-dagger"], out="runs/A-dagger", epochs=2)
    >>> config.data, config.out, config.lr
    ((PosixPath('data/A'), PosixPath('data/A-dagger')), PosixPath('runs/A-dagger'), 0.001)
    >>> config.network_config().observation
    'image'
    >>> TrainConfig(task="grid", data=["data/grid"], out="runs/grid", mapping=True)
    Traceback (most recent call last):
    ...
    ValueError: --mapping needs camera images (--task A, B or C)
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional

from examples.common.cli import (MAX_EPOCHS, MAX_WORKERS, check_discount, device as checked_device, epochs_count,
                                 float_in, fraction, int_in, non_negative_float, non_negative_int,
                                 planning_steps_count, positive_float, positive_int, threads_count)
from examples.common.config_cli import check_field, config_from_dict, config_to_dict, flag_of, option
from examples.navnet.model import MAX_HISTORY, NavNetConfig, config_for_task, scale_widths
from examples.navnet.world.grid import GRID_SIZE
from examples.navnet.world.tasks import MAX_EPISODE_STEPS

__all__ = ["TrainConfig", "TASKS", "SEEN_MAPS", "LR_SCHEDULES", "BACKWARDS", "MAX_WIDTH", "MAX_BATCH_SIZE", "width_factor",
           "loader_workers"]

TASKS = ("grid", "A", "B", "C")
#: When ``plan_on_seen_map`` plans on the seen furniture: once per trajectory, or at every step.
SEEN_MAPS = ("final", "per-step")
LR_SCHEDULES = ("plateau", "cosine")
BACKWARDS = ("unrolled", "checkpoint", "implicit")
#: Largest ``width``: the CNNs' channel counts times 4 hold 16 times the weights of the paper's network.
MAX_WIDTH = 4.0
#: ``width``: a number in (0, MAX_WIDTH].
width_factor = float_in(0.0, MAX_WIDTH, open_low=True)
#: DataLoader worker processes: 0 (load in the training process) to MAX_WORKERS.
loader_workers = int_in(0, MAX_WORKERS)
#: Trajectories per batch: each brings up to a hundred camera images through the network.
MAX_BATCH_SIZE = 1024
#: Epochs of a run: an integer in [1, MAX_EPOCHS].
epochs_total = int_in(1, MAX_EPOCHS)
#: ``batch_size``: an integer in [1, MAX_BATCH_SIZE].
batch_count = int_in(1, MAX_BATCH_SIZE)
#: ``tbptt``: steps of an episode, at most MAX_EPISODE_STEPS.
tbptt_steps = int_in(1, MAX_EPISODE_STEPS)
#: ``history``: steps of the history actor, at most MAX_HISTORY.
history_steps = int_in(1, MAX_HISTORY)
#: ``plan_window``: 0 (off) to the widest window that still shows map cells (2 x 19 - 1).
window_width = int_in(0, 2 * GRID_SIZE - 1)
#: Number-valued fields and the command line's parser of each (which ``__post_init__`` applies too).
_NUMBERS = (("val_fraction", fraction), ("epochs", epochs_total), ("batch_size", batch_count),
            ("lr", positive_float), ("transition_lr_scale", positive_float), ("weight_decay", non_negative_float),
            ("grad_clip", non_negative_float), ("lr_patience", epochs_count), ("tbptt", tbptt_steps),
            ("max_train_trajectories", positive_int), ("planning_steps", planning_steps_count), ("gamma", float),
            ("belief_loss", non_negative_float), ("history", history_steps), ("plan_window", window_width),
            ("map_threshold", non_negative_float), ("cone_loss", non_negative_float), ("width", width_factor),
            ("seed", non_negative_int), ("threads", threads_count), ("workers", loader_workers))
_CHOICES = (("task", TASKS), ("lr_schedule", LR_SCHEDULES), ("backward", BACKWARDS + (None,)),
            ("plan_on_seen_map", SEEN_MAPS + (None,)))
_SWITCHES = ("linear_filter", "image_history", "mapping", "resume", "allow_incomplete", "cache", "no_progress")


@dataclass(frozen=True)
class TrainConfig:
    """Train one NavNet curriculum stage (grid, A, B or C) from expert demonstrations."""

    task: Optional[str] = option(None, "curriculum stage / network variant", required=True, choices=TASKS)
    data: Optional[tuple[Path, ...]] = option(
        None, "training dataset directories (examples.navnet.generate; several are concatenated, "
              "e.g. demonstrations plus DAgger rollouts)", required=True, type=Path, nargs="+", metavar="DIR")
    val_data: Optional[Path] = option(
        None, "validation dataset directory; without it --val-fraction of the training environments are held out",
        type=Path)
    val_fraction: float = option(0.1, "fraction of training environments (split by environment seed) used for "
                                      "validation", type=fraction)
    out: Optional[Path] = option(None, "run directory (checkpoints, logs)", required=True, type=Path)
    epochs: int = option(10, "total number of epochs", type=epochs_total)
    batch_size: int = option(16, "trajectories per batch (per process)", type=batch_count)
    lr: float = option(1e-3, "Adam learning rate", type=positive_float)
    transition_lr_scale: float = option(
        10.0, "learning-rate multiplier of the transition logits f_T (Adam moves every logit by about "
              "lr per step, and a sharp motion model needs logit gaps of several units)", type=positive_float)
    weight_decay: float = option(0.0, "Adam weight decay", type=non_negative_float)
    grad_clip: float = option(10.0, "max gradient norm (0 = off)", type=non_negative_float)
    lr_schedule: str = option("plateau", "plateau: halve the learning rate when validation stalls (--lr-patience); "
                                         "cosine: anneal it from --lr to 0 over --epochs", choices=LR_SCHEDULES)
    lr_patience: int = option(2, "plateau schedule: halve the learning rate after this many epochs without "
                                 "validation improvement", type=epochs_count)
    tbptt: Optional[int] = option(None, "truncate backpropagation through the belief every TBPTT steps "
                                        "(default: full BPTT)", type=tbptt_steps)
    max_train_trajectories: Optional[int] = option(
        None, "use only the first N training trajectories (after the split)", type=positive_int)
    planning_steps: Optional[int] = option(None, "K value-iteration steps", type=planning_steps_count)
    gamma: Optional[float] = option(None, "planning discount in [0, 1)", type=float)
    backward: Optional[str] = option(None, "value-iteration backward mode", choices=BACKWARDS)
    linear_filter: bool = option(False, "run the histogram filter in linear space (faster; the default log space "
                                        "keeps gradients bounded)")
    belief_loss: float = option(1.0, "weight of the auxiliary localisation loss, mean -log b_t(true pose) over the "
                                     "demonstrations' poses (0 = imitation only, as in the paper)",
                                type=non_negative_float)
    history: Optional[int] = option(None, "Task C actor: steps of past action values and previous actions in pi_t "
                                          "(default 4, the paper's)", type=history_steps)
    plan_window: Optional[int] = option(None, "Task C actor: also feed the egocentric W x W section of the plan "
                                              "around the robot (odd W; default 0 = off, the paper's actor)",
                                        type=window_width, metavar="W")
    image_history: bool = option(False, "Task C actor: also feed the image features of the past --history steps")
    mapping: bool = option(False, "add the obstacle detector and occupancy mapping (re-planning in closed loop on "
                                  "what the camera saw; an extension for Task C)")
    map_threshold: Optional[float] = option(None, "with --mapping: log-odds above which a mapped cell is occupied "
                                                  "for the planner (default 3)",
                                            type=non_negative_float, metavar="LOG_ODDS")
    cone_loss: float = option(1.0, "with --mapping: weight of the detector's loss, binary cross-entropy against the "
                                   "demonstrations' cone readings", type=non_negative_float)
    plan_on_seen_map: Optional[str] = option(
        None, "with --mapping: plan on the walls plus the furniture the demonstration's true cone readings "
              "saw, so the actor learns from mapped plans (f_Z still reads the floor map): 'final' (the "
              "default when WHEN is left out) plans once on what was seen over the whole trajectory (what "
              "the closed-loop map holds by the end of an episode), 'per-step' at each step on what was seen "
              "so far (the map the closed-loop policy plans on then)",
        nargs="?", const="final", choices=SEEN_MAPS, metavar="WHEN")
    train_only: Optional[tuple[str, ...]] = option(
        None, "train only these submodules (e.g. obstacle_detector, actor); the rest stays frozen",
        nargs="+", metavar="MODULE")
    width: float = option(1.0, f"scale the channel counts of every CNN (0.5 = half as wide, faster; at most "
                               f"{MAX_WIDTH:g})", type=width_factor)
    init: Optional[Path] = option(None, "initialise every matching weight from this checkpoint (previous "
                                        "curriculum stage)", type=Path)
    init_actor_visual: Optional[Path] = option(None, "Task C: initialise the actor's image CNN from this "
                                                     "checkpoint's f_Z image CNN (Task B)", type=Path)
    resume: bool = option(False, "continue from OUT/last.pt if it exists, exactly; the training options must be "
                                 "the checkpoint's (a changed one is refused and named), except --epochs "
                                 "(train longer)")
    allow_incomplete: bool = option(False, "train on a dataset whose generation did not finish (its manifest is "
                                           "not complete), with a warning; without it such a dataset is refused")
    seed: int = option(0, "seed of weights, data order and splits", type=non_negative_int)
    threads: Optional[int] = option(None, "torch intra-op threads per process (default: cores / processes; 1 on "
                                          "machines with <= 4 cores)", type=threads_count)
    workers: int = option(0, "DataLoader worker processes", type=loader_workers)
    cache: bool = option(False, "keep decoded trajectories in memory after their first read (about 14 kB per "
                                "image step)")
    device: str = option("auto", "'auto' (CUDA if available), 'cpu', 'cuda' (under torchrun: the local rank's GPU) "
                                 "or 'cuda:N'", type=checked_device)
    no_progress: bool = option(False, "disable progress bars")

    def __post_init__(self) -> None:
        self._normalise()
        for name in ("task", "data", "out"):
            if getattr(self, name) is None:
                raise ValueError(f"{flag_of(name)} is required")
        if not self.data:
            raise ValueError("--data: expected at least one dataset directory")
        for name in ("data", "val_data", "out", "init", "init_actor_visual"):
            value = getattr(self, name)
            if not all(isinstance(p, Path) for p in (value if name == "data" else (value,)) if p is not None):
                raise ValueError(f"{flag_of(name)}: expected a path, got {value!r}")
        for name, parse in _NUMBERS:
            object.__setattr__(self, name, check_field(parse, getattr(self, name), name))
        if self.gamma is not None:  # the discount check of NavNetConfig and the expert, naming the flag
            check_discount(self.gamma, flag_of("gamma"))
        for name, allowed in _CHOICES:
            if getattr(self, name) not in allowed:
                raise ValueError(f"{flag_of(name)} must be one of {[a for a in allowed if a is not None]}, "
                                 f"got {getattr(self, name)!r}")
        for name in _SWITCHES:
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{flag_of(name)}: expected True or False, got {getattr(self, name)!r}")
        if self.train_only is not None and not (self.train_only and all(isinstance(m, str) and m
                                                                        for m in self.train_only)):
            raise ValueError(f"--train-only: expected one or more submodule names, got {list(self.train_only)}")
        device = self.device if isinstance(self.device, str) else ""
        if not (device in ("auto", "cpu", "cuda") or (device.startswith("cuda:") and device[5:].isdigit())):
            raise ValueError(f"--device: expected 'auto', 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")
        self._check_combinations()

    def _normalise(self) -> None:
        """Paths as :class:`~pathlib.Path` and lists as tuples, whatever Python callers pass (the dataclass stays hashable)."""
        def path(value: Any) -> Any:
            return Path(value) if isinstance(value, (str, os.PathLike)) else value

        if isinstance(self.data, (str, os.PathLike)):
            object.__setattr__(self, "data", (self.data,))
        if self.data is not None:
            object.__setattr__(self, "data", tuple(path(p) for p in self.data))
        for name in ("val_data", "out", "init", "init_actor_visual"):
            object.__setattr__(self, name, path(getattr(self, name)))
        if isinstance(self.train_only, str):
            object.__setattr__(self, "train_only", (self.train_only,))
        if self.train_only is not None:
            object.__setattr__(self, "train_only", tuple(self.train_only))

    def _check_combinations(self) -> None:
        """Options that apply to some tasks or with other options only."""
        detector_only = self.train_only is not None and set(self.train_only) == {"obstacle_detector"}
        if self.init_actor_visual is not None and self.task != "C":
            raise ValueError("--init-actor-visual applies to --task C only (the history actor)")
        for name, given in (("history", self.history is not None), ("plan_window", bool(self.plan_window)),
                            ("image_history", self.image_history)):
            if given and self.task != "C":
                raise ValueError(f"{flag_of(name)} applies to --task C only (the history actor)")
        if self.mapping and self.task == "grid":
            raise ValueError("--mapping needs camera images (--task A, B or C)")
        if self.map_threshold is not None and not self.mapping:
            raise ValueError("--map-threshold applies with --mapping only")
        if self.plan_on_seen_map and not self.mapping:
            raise ValueError("--plan-on-seen-map applies with --mapping only (only a mapping network re-plans on a map)")
        if self.plan_on_seen_map and detector_only:
            raise ValueError("--plan-on-seen-map with --train-only obstacle_detector: a detector-only run makes no plan")
        if self.mapping and detector_only and self.cone_loss == 0:
            raise ValueError("--cone-loss 0 with --train-only obstacle_detector: the detector would have nothing to "
                             "learn from")
        if self.plan_window and self.plan_window % 2 == 0:
            raise ValueError(f"--plan-window must be odd (the robot in the centre), got {self.plan_window}")

    def network_config(self) -> NavNetConfig:
        """The network the options describe: the task's variant with the given changes, scaled by ``width``."""
        given = {name: getattr(self, name) for name in ("planning_steps", "gamma", "backward", "history", "plan_window")}
        overrides: dict[str, Any] = {name: value for name, value in given.items() if value is not None}
        if self.linear_filter:
            overrides["log_space"] = False
        if self.image_history:
            overrides["image_history"] = True
        if self.mapping:
            overrides["mapping"] = True
            if self.map_threshold is not None:
                overrides["map_threshold"] = float(self.map_threshold)
        return scale_widths(config_for_task(self.task, **overrides), self.width)

    def to_dict(self) -> dict:
        """Plain JSON data (the checkpoints and ``summary.json`` record it)."""
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "TrainConfig":
        """The config of :meth:`to_dict`'s data, e.g. a checkpoint's ``train_config``; absent fields take their defaults.

        Raises:
            ConfigError: a key that is no field. ``ValueError``: a value the config refuses.
        """
        return config_from_dict(cls, data)
