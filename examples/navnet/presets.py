"""Scales of the end-to-end pipeline (``python -m examples.navnet.pipeline --preset NAME``).

=========  =================  ===========  ======  ==========  ==============================
preset     train envs x traj  val envs     epochs  test envs   meant for
=========  =================  ===========  ======  ==========  ==============================
tiny       2 x 1              1            1       1           tests (seconds)
small      12 x 5             3            4-10    10          the README command (minutes, 2 CPU cores)
medium     1000 x 5           100          6-10    200         several hours on 2 CPU cores
reference  1300 x 5 (grid     100          4-6     200         the recipe of the shipped weights
           2000 x 5)                                           (``examples/navnet/pretrained``)
paper      10000 x 5          500          10-15   200         the paper's data scale (days on a CPU)
=========  =================  ===========  ======  ==========  ==============================

The grid stage uses the same counts (its episodes are cheap: no rendering). After each image
stage (A, B, C) ``dagger_rounds[stage]`` DAgger rounds run: the latest network drives
``dagger_rollouts`` episodes per training environment, the expert labels them, and the network
is fine-tuned on the demonstrations plus every round's rollouts (``data/dagger.py``); the next stage
starts from the last fine-tuned one. With ``mapping_epochs`` the Task C network then gains
the obstacle detector and occupancy mapping (``train.py --mapping --train-only
obstacle_detector``, on C's demonstrations and rollouts); with ``seen_map_epochs`` its actor
then learns from plans made on the furniture the demonstrations saw (``train.py
--plan-on-seen-map --train-only actor``); with ``detector_rounds`` the calibrated network then
drives rollouts on which the detector is fine-tuned again, and the last calibrated network is
evaluated.

A preset can also live in a file (``pipeline --preset-file my.toml``): a JSON or TOML table of
:class:`Preset` fields that changes the named preset (:func:`load_preset`)::

    name = "mine"
    envs = 200
    epochs = {grid = 6, A = 5, B = 5, C = 4}
    dagger_rounds = {A = 1}
    test_time = {planning_steps = 120, block_obstacles = true}
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import numbers
from dataclasses import dataclass, field
from pathlib import Path

from examples.common.cli import int_in, planning_steps_count, workers_count
from examples.common.config_cli import ConfigError, read_config_file
from examples.navnet.model import TestTimeSettings
from examples.navnet.training.config import width_factor

__all__ = ["Preset", "PRESETS", "get_preset", "load_preset", "STAGES", "MAX_ROUNDS", "rounds_count"]

#: Curriculum order (paper Sec. V): synthetic grids, then Tasks A, B, C.
STAGES = ("grid", "A", "B", "C")
#: DAgger and detector rounds of a stage: each is a generation and a training step, all planned up front.
MAX_ROUNDS = 100
rounds_count = int_in(0, MAX_ROUNDS)
#: Number-valued fields bounded like the options they become (a preset file could ask for anything).
_BOUNDED = (("planning_steps", planning_steps_count), ("width", width_factor), ("generate_workers", workers_count),
            ("detector_rounds", rounds_count))


@dataclass(frozen=True)
class Preset:
    """Everything the pipeline needs to know about a scale.

    Attributes:
        name: preset name.
        envs: training environments per task.
        task_envs: training environments of particular stages, ``{stage: envs}``, in place of
            ``envs`` (demonstrations and DAgger rollouts alike).
        trajectories: expert attempts per environment (only successful ones are kept).
        val_envs: validation environments per task (the validation seed range).
        test_envs: held-out test environments for the closed-loop evaluation.
        epochs: training epochs per stage.
        batch_size: trajectories per batch.
        lr: Adam learning rate.
        planning_steps: K value-iteration steps of the network.
        width: channel multiplier of the CNNs.
        tbptt: truncated-BPTT window (None = full BPTT).
        belief_loss: weight of the auxiliary localisation loss (``train.py --belief-loss``;
            0 = imitation only, as in the paper).
        episodes_per_env: start poses per test environment.
        pictures: episodes per task drawn as GIF/PNG.
        generate_workers: processes for data generation.
        max_steps: episode step limit of the expert demonstrations.
        eval_max_steps: step limit of the evaluation episodes (default: ``max_steps``).
        test_time: how the networks plan and act in the evaluation
            (:class:`~examples.navnet.model.TestTimeSettings`: K, sampling, the obstacle rules;
            ``evaluate``'s options of the same names). Choose them on the validation split:
            every preset keeps the defaults (the K each network trained with, the argmax).
        dagger_rollouts: DAgger rollouts per training environment and round (0 = no DAgger:
            imitation of the demonstrations only).
        dagger_rounds: DAgger rounds after each stage, ``{stage: rounds}`` (absent or 0 = none;
            each round's network drives the next round).
        dagger_epochs: fine-tuning epochs on demonstrations + rollouts.
        dagger_lr_scale: learning rate of the fine-tuning, relative to ``lr``.
        mapping_epochs: epochs of training Task C's obstacle detector after C's last round
            (0 = no mapping: the paper's network).
        seen_map_epochs: epochs of Task C's actor, after the detector, on plans made on the walls
            plus the furniture the demonstrations' cones saw (``train.py --plan-on-seen-map
            --train-only actor``; needs ``mapping_epochs``; 0 = none).
        seen_map_lr_scale: the learning rate of those epochs relative to ``lr``, annealed to 0
            (``--lr-schedule cosine``).
        detector_rounds: rounds of Task C's obstacle detector after the calibration (needs
            ``mapping_epochs``; 0 = none): the calibrated mapping network drives
            ``dagger_rollouts`` episodes per training environment, the detector alone is
            fine-tuned on the demonstrations plus every round's rollouts, then calibrated again.
            Demonstrations keep clear of furniture; the rollouts show it close up, where a robot
            that missed it bumps into it.
        detector_epochs: epochs of each detector round.
        detector_lr_scale: their learning rate relative to ``lr``, annealed to 0 (cosine).
        detector_temperature: the driving network samples its actions at this temperature.
    """

    name: str
    envs: int
    trajectories: int
    val_envs: int
    test_envs: int
    epochs: dict = field(default_factory=dict)
    task_envs: dict = field(default_factory=dict)
    batch_size: int = 16
    lr: float = 1e-3
    planning_steps: int = 60
    width: float = 1.0
    tbptt: int | None = None
    belief_loss: float = 1.0
    episodes_per_env: int = 1
    pictures: int = 2
    generate_workers: int = 1
    max_steps: int = 100
    eval_max_steps: int | None = None
    test_time: TestTimeSettings = field(default_factory=TestTimeSettings)
    dagger_rollouts: int = 2
    dagger_rounds: dict = field(default_factory=lambda: {"A": 1, "B": 1, "C": 1})
    dagger_epochs: int = 2
    dagger_lr_scale: float = 0.5
    mapping_epochs: int = 0
    seen_map_epochs: int = 0
    seen_map_lr_scale: float = 0.25
    detector_rounds: int = 0
    detector_epochs: int = 8
    detector_lr_scale: float = 0.5
    detector_temperature: float = 0.5

    def __post_init__(self) -> None:
        for name, parse in _BOUNDED:
            value = getattr(self, name)
            if value is None or isinstance(value, bool) or not isinstance(value, numbers.Real):
                continue  # load_preset checks the kinds of a file's values
            try:
                parse(str(value))
            except argparse.ArgumentTypeError as err:
                raise ValueError(f"{name}: {err}") from None
        for stage, rounds in (self.dagger_rounds.items() if isinstance(self.dagger_rounds, dict) else ()):
            if isinstance(rounds, int) and not 0 <= rounds <= MAX_ROUNDS:
                raise ValueError(f"dagger_rounds: {stage}: expected an integer in [0, {MAX_ROUNDS}], got {rounds}")
        if self.detector_rounds and not self.mapping_epochs:
            raise ValueError("detector_rounds: needs mapping_epochs (a detector to fine-tune)")
        if self.detector_rounds and (self.detector_epochs < 1 or not self.detector_temperature > 0
                                     or not self.detector_lr_scale > 0 or self.dagger_rollouts < 1):
            raise ValueError("detector_rounds: needs detector_epochs >= 1, dagger_rollouts >= 1 and a positive "
                             f"detector_temperature and detector_lr_scale, got {self.detector_epochs}, "
                             f"{self.dagger_rollouts}, {self.detector_temperature}, {self.detector_lr_scale}")

    def envs_for(self, stage: str) -> int:
        """Training environments of ``stage``."""
        return self.task_envs.get(stage, self.envs)

    def replace(self, **changes) -> "Preset":
        return dataclasses.replace(self, **changes)


def _epochs(grid: int, a: int, b: int, c: int) -> dict:
    return {"grid": grid, "A": a, "B": b, "C": c}


PRESETS = {
    "tiny": Preset("tiny", envs=2, trajectories=1, val_envs=1, test_envs=1, epochs=_epochs(1, 1, 1, 1),
                   batch_size=4, planning_steps=8, width=0.25, pictures=1, eval_max_steps=15, dagger_rollouts=1,
                   dagger_epochs=1, mapping_epochs=1, seen_map_epochs=1, detector_rounds=1, detector_epochs=1),
    "small": Preset("small", envs=12, trajectories=5, val_envs=3, test_envs=10, epochs=_epochs(10, 6, 4, 4),
                    batch_size=16, planning_steps=40, width=0.5, pictures=2, generate_workers=2, mapping_epochs=2,
                    seen_map_epochs=1),
    # DAgger rounds per stage as selected on validation at 1,300 environments per task (README).
    "medium": Preset("medium", envs=1000, trajectories=5, val_envs=100, test_envs=200, epochs=_epochs(10, 8, 6, 6),
                     batch_size=16, planning_steps=60, width=1.0, generate_workers=2,
                     dagger_rounds={"A": 1, "B": 0, "C": 2}, mapping_epochs=3,
                     seen_map_epochs=1),
    # The recipe of the shipped weights: the README-era scale (1,300 environments per image task,
    # 2,000 synthetic grids), with A's one DAgger round; B and C start from A's round; Task C's
    # detector gets three rounds on rollouts of the calibrated network.
    "reference": Preset("reference", envs=1300, task_envs={"grid": 2000}, trajectories=5, val_envs=100,
                        test_envs=200, epochs=_epochs(6, 5, 5, 4), batch_size=16, planning_steps=60, width=1.0,
                        generate_workers=2, dagger_rounds={"A": 1, "B": 0, "C": 0}, mapping_epochs=3,
                        seen_map_epochs=1, detector_rounds=3),
    "paper": Preset("paper", envs=10000, trajectories=5, val_envs=500, test_envs=200, epochs=_epochs(15, 15, 10, 10),
                    batch_size=32, planning_steps=60, width=1.0, generate_workers=2,
                    dagger_rounds={"A": 1, "B": 0, "C": 2}, mapping_epochs=3,
                     seen_map_epochs=1),
}


def get_preset(name: str) -> Preset:
    """Look up a preset by name (ValueError naming the choices)."""
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {tuple(PRESETS)}, got {name!r}")
    return PRESETS[name]


#: Preset fields that map curriculum stages to values.
_PER_STAGE = ("epochs", "task_envs", "dagger_rounds")


def load_preset(path: Path | str, base: Preset) -> Preset:
    """``base`` with the fields of a JSON or TOML file changed (per-stage tables replace the base's).

    Raises:
        ConfigError: the file is unreadable, or names a field or stage that does not exist, or
            gives a field a value of another type; the message names the field.
    """
    data = read_config_file(path)
    fields = {f.name: f for f in dataclasses.fields(Preset)}
    changes = {}
    for key, value in data.items():
        where = f"--preset-file {path}: {key!r}"
        if key not in fields:
            close = difflib.get_close_matches(str(key), list(fields), n=1)
            raise ConfigError(f"{where} is no preset field" + (f" (did you mean {close[0]!r}?)" if close else ""))
        if key == "test_time":
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: expected a table of test-time settings, got {value!r}")
            unknown = set(value) - {f.name for f in dataclasses.fields(TestTimeSettings)}
            if unknown:
                raise ConfigError(f"{where}: {sorted(unknown)} are no test-time settings")
            try:  # the file changes the base's settings it names
                value = dataclasses.replace(base.test_time, **value)
            except ValueError as err:
                raise ConfigError(f"{where}: {err}") from None
        elif key in _PER_STAGE:
            if not isinstance(value, dict) or not set(value) <= set(STAGES):
                raise ConfigError(f"{where}: expected a table of stages {STAGES}, got {value!r}")
            if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value.values()):
                raise ConfigError(f"{where}: expected non-negative integers, got {value!r}")
        elif not _same_kind(value, getattr(base, key), fields[key].type):
            raise ConfigError(f"{where}: expected a value like {getattr(base, key)!r} ({fields[key].type}), "
                              f"got {value!r}")
        changes[key] = value
    if "epochs" in changes:
        changes["epochs"] = {**base.epochs, **changes["epochs"]}  # every stage keeps a count
    try:
        return base.replace(**changes)
    except ValueError as err:
        raise ConfigError(f"--preset-file {path}: {err}") from None


def _same_kind(value, default, annotation: str) -> bool:
    """Whether a file's ``value`` fits a field annotated ``annotation`` whose base value is ``default``."""
    if value is None:
        return "None" in annotation
    if "bool" in annotation:
        return isinstance(value, bool)
    if isinstance(value, bool):
        return False
    if "float" in annotation:
        return isinstance(value, numbers.Real)
    if "int" in annotation:
        return isinstance(value, int)
    if "str" in annotation:
        return isinstance(value, str)
    return isinstance(value, type(default))
