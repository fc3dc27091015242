"""The whole NavNet experiment in one command: generate -> train (curriculum) -> evaluate.

::

    python -m examples.navnet.pipeline                      # small preset, minutes on 2 CPU cores
    python -m examples.navnet.pipeline --preset paper --out runs/paper   # the paper's data scale
    python -m examples.navnet.pipeline --nproc 2            # training in 2 processes (torchrun + DDP, gloo on CPU)
    python -m examples.navnet.pipeline --preset-file mine.toml   # a preset of your own (presets.load_preset)

Steps (each resumable: rerunning the same command skips finished work):

1. ``examples.navnet.generate`` for every stage (grid, A, B, C): training environments from the
   train seed range, validation environments from the validation seed range;
2. ``examples.navnet.train`` stage by stage: grid; A from grid; B from A; C with the planner and
   filter from A and the actor's visual block from B (paper footnote); after each stage of the
   preset's ``dagger_rounds`` (per stage) DAgger rounds (``generate --learner`` on the
   training environments, then fine-tuning on the demonstrations + every round's rollouts into
   ``OUT/train/<task>-dagger``, ``<task>-dagger2``, ...); the last round's network is the stage's
   result; with the preset's ``mapping_epochs`` (``--mapping-epochs``), Task C's result then
   gains the obstacle detector and occupancy mapping (``OUT/train/C-map``, trained on C's
   demonstrations and rollouts with the rest of the network frozen); with the preset's
   ``seen_map_epochs`` (``--seen-map-epochs``) its actor then learns from plans made on the
   furniture the demonstrations' cones saw (``OUT/train/C-seen``, ``train.py --plan-on-seen-map
   --train-only actor``); ``examples.navnet.calibrate`` bounds the detector's evidence per cone
   cell by what it reads right on C's validation demonstrations (``calibrated.pt`` beside the
   last of the two); with the preset's ``detector_rounds`` (``--detector-rounds``) that
   calibrated network drives rollouts on the training environments, and the detector alone is
   fine-tuned on the demonstrations plus the rollouts and calibrated again (``OUT/train/C-detector``);
3. ``examples.navnet.evaluate`` on held-out test environments for the A, B, C networks and the
   clairvoyant QMDP expert; prints the Table I layout and writes ``OUT/eval/results.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

from examples.common.cli import (MAX_WORKERS, epochs_count, int_in, non_negative_float, non_negative_int,
                                 planning_steps_count, positive_float, run_cli, threads_count, workers_count)
from examples.common.config_cli import ConfigError, config_to_dict, write_config
from examples.common.integrity import write_text_atomically
from examples.navnet.data.generate_dataset import MAX_ATTEMPTS, GenerateConfig, dataset_complete
from examples.navnet.data.generate_dataset import run as run_generate
from examples.navnet.evaluation.calibrated_checkpoint import CalibrateConfig, run as run_calibration
from examples.navnet.evaluate import EvaluateConfig, run as run_evaluation
from examples.common.splits import SPLIT_SIZE
from examples.navnet.presets import PRESETS, STAGES, Preset, get_preset, load_preset, rounds_count
from examples.navnet.training.config import TrainConfig, epochs_total
from examples.navnet.training.checked_run import run as run_train

__all__ = ["build_parser", "main", "preset_of", "run_pipeline", "stage_configs", "StepLog"]

#: Environments of a split; DAgger rollouts per environment (the attempts of one generation).
environments = int_in(1, SPLIT_SIZE)
rollouts_count = int_in(0, MAX_ATTEMPTS)


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(
        prog="python -m examples.navnet.pipeline",
        description="Generate demonstrations, train the NavNet curriculum (grid -> A -> B -> C) and evaluate (Table I).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--preset", choices=tuple(PRESETS), default="small", help="scale (see examples/navnet/presets.py)")
    p.add_argument("--preset-file", type=Path, default=None, metavar="FILE",
                   help="a JSON or TOML table of preset fields that changes --preset (examples/navnet/presets.py); "
                        "the options below override it")
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/navnet-<preset>)")
    p.add_argument("--stages", nargs="+", choices=STAGES, default=list(STAGES),
                   help="curriculum stages to run (later stages need the earlier checkpoints)")
    p.add_argument("--envs", type=environments, default=None,
                   help="override the preset's training environments (every stage)")
    p.add_argument("--test-envs", type=environments, default=None, help="override the preset's test environments")
    p.add_argument("--epochs", type=epochs_total, default=None, help="override the epochs of every stage")
    p.add_argument("--belief-loss", type=non_negative_float, default=None,
                   help="override the weight of the auxiliary localisation loss (0 = imitation only)")
    p.add_argument("--dagger-rollouts", type=rollouts_count, default=None,
                   help="override the DAgger rollouts per training environment (0 = no DAgger round)")
    p.add_argument("--dagger-rounds", nargs="+", type=_rounds_spec, default=None, metavar="[STAGE=]N",
                   help="override the DAgger rounds: N for every image stage, or STAGE=N for some (C=3); 0 = none")
    p.add_argument("--mapping-epochs", type=epochs_count, default=None,
                   help="override the epochs of Task C's obstacle detector (0 = no mapping: the paper's network)")
    p.add_argument("--seen-map-epochs", type=epochs_count, default=None,
                   help="override the epochs of Task C's actor on plans made on the seen furniture, after the "
                        "detector (0 = none)")
    p.add_argument("--detector-rounds", type=rounds_count, default=None,
                   help="override the rounds of Task C's detector on rollouts of the calibrated mapping network, "
                        "after the calibration (0 = none)")
    p.add_argument("--temperature", type=positive_float, default=None,
                   help="evaluate with actions sampled at this temperature (default: the argmax; choose it on --split val)")
    p.add_argument("--eval-planning-steps", type=planning_steps_count, default=None, metavar="K",
                   help="evaluate with K value-iteration steps (default: the K trained with; choose it on --split val)")
    p.add_argument("--detect-blocked", action="store_true",
                   help="evaluate with evaluate --detect-blocked (failed forward moves noticed from the camera)")
    p.add_argument("--block-obstacles", action="store_true",
                   help="evaluate with evaluate --block-obstacles (no plan through an occupied map cell)")
    p.add_argument("--nproc", type=int_in(1, MAX_WORKERS), default=1,
                   help="training processes (torchrun + DDP when > 1)")
    p.add_argument("--workers", type=workers_count, default=None, help="data-generation processes")
    p.add_argument("--threads", type=threads_count, default=None, help="torch threads per training process")
    p.add_argument("--seed", type=non_negative_int, default=0, help="training seed")
    p.add_argument("--device", default="auto", help="training device ('auto', 'cpu', 'cuda')")
    p.add_argument("--skip-eval", action="store_true", help="stop after training")
    p.add_argument("--no-progress", action="store_true", help="disable progress bars")
    return p


def _rounds_spec(text: str) -> tuple:
    """``N`` or ``STAGE=N`` of ``--dagger-rounds``."""
    stage, _, count = text.rpartition("=")
    if stage and stage not in STAGES[1:]:
        raise argparse.ArgumentTypeError(f"expected N or STAGE=N with STAGE one of {', '.join(STAGES[1:])}, got {text!r}")
    return (stage or None, rounds_count(count))


def _rounds_of(parser: argparse.ArgumentParser, specs: list) -> dict:
    """``{stage: rounds}`` from ``--dagger-rounds`` (one bare N sets every image stage)."""
    bare = [n for stage, n in specs if stage is None]
    if bare and len(specs) > 1:
        parser.error("--dagger-rounds: give one N for every stage, or STAGE=N pairs, not both")
    if bare:
        return {t: bare[0] for t in STAGES[1:]}
    return {t: n for t, n in specs}


def _data_dir(out: Path, task: str, split: str) -> Path:
    return out / "data" / f"{task}-{split}"


def stage_configs(preset: Preset, out: Path, *, stages: Sequence[str] = STAGES, threads: Optional[int] = None,
                  seed: int = 0, device: str = "auto", workers: Optional[int] = None,
                  progress: bool = True) -> dict[str, list]:
    """The typed config of every step, grouped by kind.

    Returns:
        ``{"generate": [GenerateConfig, ...], "train": [TrainConfig, ...], "dagger": {task: [{"generate":
        GenerateConfig, "train": TrainConfig}, ...]}, "mapping": [...], "seen_map": [...], "calibrate":
        [CalibrateConfig], "detector": [{"generate", "train", "calibrate"}, ...], "evaluate":
        [EvaluateConfig]}``: demonstrations, one training run per stage, the DAgger rounds of the
        stages that have them (rollouts of the previous network, then fine-tuning), Task C's
        detector, its actor on seen-map plans (empty without ``seen_map_epochs``) and the
        calibration (all three empty without ``mapping_epochs``), the detector rounds (rollouts of
        the calibrated mapping network, the detector alone fine-tuned, calibrated again; empty
        without ``detector_rounds``), and the evaluation.

    Example:
        >>> configs = stage_configs(get_preset("tiny"), Path("runs/t"), stages=("grid", "A", "B"))
        >>> str(configs["train"][1].init)
        'runs/t/train/grid/best.pt'
        >>> str(configs["train"][2].init)  # B starts from A after its DAgger round
        'runs/t/train/A-dagger/best.pt'
    """
    gen, train, evaluate, dagger, mapping, seen_map, calibrate, detector = [], [], [], {}, [], [], [], []
    calibrated = None  # Task C's evaluated checkpoint when it maps
    workers = workers or preset.generate_workers

    def generate_config(task: str, split: str, envs: int, trajectories: int, data: Path, **more) -> GenerateConfig:
        return GenerateConfig(task=task, envs=envs, trajectories=trajectories, split=split, out=data,
                              workers=workers, max_steps=preset.max_steps, envs_per_shard=max(1, min(50, envs)),
                              no_progress=not progress, **more)

    def train_config(task: str, data: list[Path], run: str, epochs: int, lr: float, **more) -> TrainConfig:
        return TrainConfig(task=task, data=tuple(data), val_data=_data_dir(out, task, "val"), out=out / "train" / run,
                           epochs=epochs, batch_size=preset.batch_size, lr=lr, planning_steps=preset.planning_steps,
                           width=preset.width, seed=seed, belief_loss=preset.belief_loss, device=device, resume=True,
                           no_progress=not progress, tbptt=preset.tbptt or None, threads=threads or None, **more)

    for task in stages:
        for split, envs in (("train", preset.envs_for(task)), ("val", preset.val_envs)):
            gen.append(generate_config(task, split, envs, preset.trajectories, _data_dir(out, task, split)))
    rounds = {t: preset.dagger_rounds.get(t, 0) if preset.dagger_rollouts > 0 else 0 for t in stages}
    round_name = lambda task, r: f"{task}-dagger" if r == 1 else f"{task}-dagger{r}"  # noqa: E731
    # The result of a stage: its network after the last DAgger round, if it has any.
    ckpt = lambda task: out / "train" / (round_name(task, rounds[task]) if rounds[task] else task) / "best.pt"  # noqa: E731
    for task in stages:
        demos = _data_dir(out, task, "train")
        starts = {}
        if task == "A" and "grid" in stages:
            starts["init"] = ckpt("grid")
        elif task == "B" and "A" in stages:
            starts["init"] = ckpt("A")
        elif task == "C":
            if "A" in stages:
                starts["init"] = ckpt("A")
            if "B" in stages:
                starts["init_actor_visual"] = ckpt("B")
        train.append(train_config(task, [demos], task, preset.epochs[task], preset.lr, **starts))
        if rounds[task]:
            # Each round: the previous network drives from new starts; fine-tuning starts from it,
            # on the demonstrations + the rollouts of every round so far (DAgger's aggregation).
            learner, data, dagger[task] = out / "train" / task / "best.pt", [demos], []
            for r in range(1, rounds[task] + 1):
                rollouts = out / "data" / round_name(task, r)
                data = [*data, rollouts]
                dagger[task].append({
                    "generate": generate_config(task, "train", preset.envs_for(task), preset.dagger_rollouts, rollouts,
                                                learner=learner, dagger_round=r),
                    "train": train_config(task, data, round_name(task, r), preset.dagger_epochs,
                                          preset.lr * preset.dagger_lr_scale, init=learner),
                })
                learner = out / "train" / round_name(task, r) / "best.pt"
        if task == "C" and preset.mapping_epochs:
            data = [demos, *(out / "data" / round_name(task, r) for r in range(1, rounds[task] + 1))]
            mapping.append(train_config(task, data, "C-map", preset.mapping_epochs, preset.lr, mapping=True,
                                        init=ckpt(task), train_only=("obstacle_detector",)))
            last = out / "train" / "C-map"
            if preset.seen_map_epochs:
                seen_map.append(train_config(task, data, "C-seen", preset.seen_map_epochs,
                                             preset.lr * preset.seen_map_lr_scale, mapping=True,
                                             plan_on_seen_map="final", init=last / "best.pt",
                                             train_only=("actor",), lr_schedule="cosine"))
                last = out / "train" / "C-seen"
            calibrated = last / "calibrated.pt"
            calibrate.append(CalibrateConfig(checkpoint=last / "best.pt", data=_data_dir(out, task, "val"),
                                             out=calibrated, threads=threads or None, no_progress=not progress))
            # Detector rounds: the calibrated mapping network drives, so the detector sees the
            # furniture close up where the robot meets it (demonstrations keep clear of it).
            for r in range(1, preset.detector_rounds + 1):
                name = "C-detector" if r == 1 else f"C-detector{r}"
                rollouts = out / "data" / name
                data = [*data, rollouts]
                run = out / "train" / name
                detector.append({
                    "generate": generate_config(task, "train", preset.envs_for(task), preset.dagger_rollouts,
                                                rollouts, learner=calibrated, dagger_round=rounds[task] + r,
                                                learner_temperature=preset.detector_temperature),
                    "train": train_config(task, data, name, preset.detector_epochs, preset.lr * preset.detector_lr_scale,
                                          mapping=True, init=calibrated, train_only=("obstacle_detector",),
                                          lr_schedule="cosine"),
                    "calibrate": CalibrateConfig(checkpoint=run / "best.pt", data=_data_dir(out, task, "val"),
                                                 out=run / "calibrated.pt", threads=threads or None,
                                                 no_progress=not progress),
                })
                calibrated = run / "calibrated.pt"
    evaluated = [t for t in stages if t != "grid"]
    if evaluated:
        evaluate.append(EvaluateConfig(
            checkpoint=tuple((task, calibrated if task == "C" and calibrated else ckpt(task)) for task in evaluated),
            envs=preset.test_envs, episodes_per_env=preset.episodes_per_env,
            max_steps=preset.eval_max_steps or preset.max_steps, pictures=preset.pictures, paper=True,
            out=out / "eval", no_progress=not progress, **preset.test_time.to_dict()))
    return {"generate": gen, "train": train, "dagger": dagger, "mapping": mapping, "seen_map": seen_map,
            "calibrate": calibrate, "detector": detector, "evaluate": evaluate}


class StepLog:
    """The wall clock of every pipeline step, kept in ``steps.json`` as the steps run.

    Each entry: ``{"kind", "config", "output", "seconds", "runs"}``, the config as plain data
    (:func:`~examples.common.config_cli.config_to_dict`). A step rerun later (a resumed or reused
    one) adds its time to the entry's, so ``seconds`` is what the step cost in all; the file is
    rewritten atomically after every step, so an interrupted pipeline keeps the times of the
    steps it finished. Model cards read it (``pretrained.release --recipe``).
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.steps: list[dict] = []
        if self.path.is_file():
            try:
                self.steps = list(json.loads(self.path.read_text())["steps"])
            except (json.JSONDecodeError, KeyError, TypeError):
                self.steps = []

    @contextlib.contextmanager
    def step(self, kind: str, config):
        start = time.perf_counter()
        try:
            yield
        finally:  # an interrupted step keeps the time it took too
            self._add(kind, config_to_dict(config), str(config.out), time.perf_counter() - start)

    def _add(self, kind: str, config: dict, output: str, seconds: float) -> None:
        entry = next((s for s in self.steps if s["kind"] == kind and s["output"] == output), None)
        if entry is None:
            entry = {"kind": kind, "config": config, "output": output, "seconds": 0.0, "runs": 0}
            self.steps.append(entry)
        entry.update(config=config, seconds=entry["seconds"] + seconds, runs=entry["runs"] + 1)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomically(self.path, json.dumps({"steps": self.steps}, indent=1) + "\n")


def _generate(config: GenerateConfig, what: str) -> None:
    """Generate a dataset unless the same one already finished."""
    if dataset_complete(config, prefix="[pipeline]"):
        print(f"[pipeline] reuse the finished {what} {config.out}", file=sys.stderr)
        return
    print(f"[pipeline] generate {what} {config.out}", file=sys.stderr)
    run_generate(config)


def _train(config: TrainConfig, nproc: int) -> None:
    """One training run, in this process or in ``nproc`` torchrun workers reading the config from a file."""
    if nproc == 1:
        run_train(config)
        return
    config_file = write_config(config.out / "train_config.json", config)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(nproc),
           "-m", "examples.navnet.train", "--config", str(config_file)]
    # Run from this process's working directory, like `python -m examples.navnet.pipeline` itself:
    # the workers import the same checkout, and the config's relative paths mean the same files.
    subprocess.run(cmd, check=True)


def run_pipeline(preset: Preset, out: Path, *, stages: Sequence[str] = STAGES, nproc: int = 1,
                 threads: Optional[int] = None, seed: int = 0, device: str = "auto", workers: Optional[int] = None,
                 progress: bool = True, evaluate: bool = True) -> dict:
    """Run every step; returns ``{"seconds": {...}, "results": evaluate's dict or None}``."""
    configs = stage_configs(preset, out, stages=stages, threads=threads, seed=seed, device=device, workers=workers,
                            progress=progress)
    steps = StepLog(out / "steps.json")
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    for config in configs["generate"]:
        with steps.step("generate", config):
            _generate(config, "dataset")
    seconds["generate"] = time.perf_counter() - start
    start = time.perf_counter()
    for task, config in zip(stages, configs["train"]):
        print(f"[pipeline] train {task} into {config.out}", file=sys.stderr)
        with steps.step("train", config):
            _train(config, nproc)
        for rollouts in configs["dagger"].get(task, []):
            with steps.step("dagger-generate", rollouts["generate"]):
                _generate(rollouts["generate"], "DAgger rollouts")
            print(f"[pipeline] DAgger fine-tuning into {rollouts['train'].out}", file=sys.stderr)
            with steps.step("dagger-train", rollouts["train"]):
                _train(rollouts["train"], nproc)
        if task == "C":
            for kind, what in (("mapping", "Task C mapping"), ("seen_map", "Task C's actor on seen-map plans")):
                for config in configs[kind]:
                    print(f"[pipeline] {what}: train into {config.out}", file=sys.stderr)
                    with steps.step(kind.replace("_", "-"), config):
                        _train(config, nproc)
            for config in configs["calibrate"]:
                print(f"[pipeline] Task C mapping: calibrate into {config.out}", file=sys.stderr)
                with steps.step("calibrate", config):
                    run_calibration(config)
            for r, step in enumerate(configs["detector"], 1):
                with steps.step("detector-generate", step["generate"]):
                    _generate(step["generate"], f"Task C detector round {r} rollouts")
                print(f"[pipeline] Task C detector round {r}: train into {step['train'].out}", file=sys.stderr)
                with steps.step("detector", step["train"]):
                    _train(step["train"], nproc)
                with steps.step("calibrate", step["calibrate"]):
                    run_calibration(step["calibrate"])
    seconds["train"] = time.perf_counter() - start
    results = None
    if evaluate and configs["evaluate"]:
        start = time.perf_counter()
        for config in configs["evaluate"]:
            print(f"[pipeline] evaluate {json.dumps(config.to_dict())}", file=sys.stderr)
            results = run_evaluation(config)
        seconds["evaluate"] = time.perf_counter() - start
    seconds["total"] = sum(seconds.values())
    summary = {"preset": preset.name, "stages": list(stages), "nproc": nproc, "seconds": seconds,
               "configs": _plain(configs)}
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomically(out / "pipeline.json", json.dumps(summary, indent=1) + "\n")
    summary["results"] = results
    return summary


def _plain(configs):
    """:func:`stage_configs`'s result as plain JSON data."""
    if isinstance(configs, dict):
        return {key: _plain(value) for key, value in configs.items()}
    if isinstance(configs, list):
        return [_plain(value) for value in configs]
    return config_to_dict(configs)


def preset_of(parser: argparse.ArgumentParser, args: argparse.Namespace) -> Preset:
    """The named preset with the command line's overrides applied."""
    preset = get_preset(args.preset)
    if args.preset_file is not None:
        try:
            preset = load_preset(args.preset_file, preset)
        except ConfigError as err:
            parser.error(str(err))
    changes = {}
    if args.envs is not None:  # one count for every stage
        changes["envs"], changes["task_envs"] = args.envs, {}
    if args.test_envs is not None:
        changes["test_envs"] = args.test_envs
    test_time = {}
    if args.temperature is not None:
        test_time.update(sample=True, temperature=args.temperature)
    if args.eval_planning_steps is not None:
        test_time["planning_steps"] = args.eval_planning_steps
    if args.detect_blocked:
        test_time["detect_blocked"] = True
    if args.block_obstacles:
        test_time["block_obstacles"] = True
    if test_time:
        changes["test_time"] = dataclasses.replace(preset.test_time, **test_time)
    if args.epochs is not None:
        changes["epochs"] = {t: args.epochs for t in STAGES}
    if args.belief_loss is not None:
        changes["belief_loss"] = args.belief_loss
    if args.dagger_rollouts is not None:
        changes["dagger_rollouts"] = args.dagger_rollouts
    if args.mapping_epochs is not None:
        changes["mapping_epochs"] = args.mapping_epochs
    if args.seen_map_epochs is not None:
        changes["seen_map_epochs"] = args.seen_map_epochs
        if args.seen_map_epochs and changes.get("mapping_epochs", preset.mapping_epochs) == 0:
            parser.error("--seen-map-epochs needs Task C's mapping (--mapping-epochs > 0): only a mapping network "
                         "plans on what it has seen")
    mapping = changes.get("mapping_epochs", preset.mapping_epochs) > 0
    if args.detector_rounds is not None:
        if args.detector_rounds and not mapping:
            parser.error("--detector-rounds needs Task C's mapping (--mapping-epochs > 0): a detector to fine-tune")
        changes["detector_rounds"] = args.detector_rounds
    elif not mapping:
        changes["detector_rounds"] = 0  # no detector, no detector rounds
    if args.dagger_rounds is not None:
        changes["dagger_rounds"] = {**preset.dagger_rounds, **_rounds_of(parser, args.dagger_rounds)}
    try:
        return preset.replace(**changes)
    except ValueError as err:
        parser.error(str(err))
        raise  # unreachable: parser.error exits


def main(argv: Optional[Sequence[str]] = None) -> dict:
    """Entry point."""
    parser = build_parser()
    args = parser.parse_args(argv)
    preset = preset_of(parser, args)
    stages = [t for t in STAGES if t in args.stages]
    out = args.out or Path("runs") / f"navnet-{preset.name}"
    try:  # every step's config, before any work: a value a stage refuses is a usage error
        stage_configs(preset, out, stages=stages, threads=args.threads, seed=args.seed, device=args.device,
                      workers=args.workers)
    except ValueError as err:
        parser.error(str(err))
    summary = run_pipeline(preset, out, stages=stages, nproc=args.nproc, threads=args.threads, seed=args.seed,
                           device=args.device, workers=args.workers, progress=not args.no_progress,
                           evaluate=not args.skip_eval)
    s = summary["seconds"]
    print(f"[pipeline] preset {preset.name}: generate {s['generate']:.0f} s, train {s['train']:.0f} s, "
          f"evaluate {s.get('evaluate', 0):.0f} s, total {s['total']:.0f} s; outputs in {out}", file=sys.stderr)
    return summary


if __name__ == "__main__":
    sys.exit(run_cli(main, "python -m examples.navnet.pipeline"))
