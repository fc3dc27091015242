"""Turn a trained checkpoint into a shipped policy: weights file + model card, measured.

::

    python -m examples.navnet.pretrained.release --name A --checkpoint runs/ref/train/A-dagger/best.pt \\
        --recipe runs/ref/steps.json --val-envs 100 --test-envs 200 --workers 2

Steps:

1. write ``<name>.pt`` into the package folder: the checkpoint's task, config, weights and
   training history, without optimiser or RNG state (atomically; ``weights_only``-loadable);
2. read the datasets the run trained and validated on (their manifests: task, split, seed range,
   counts) and the recipe steps that led to the checkpoint (``--recipe``, the pipeline's
   ``steps.json``: each step's config and measured wall clock);
3. evaluate the shipped file with the given test-time settings (the options of
   :class:`~examples.navnet.model.TestTimeSettings`, the same as ``evaluate``'s) on
   ``--val-envs`` validation environments and ``--test-envs`` test environments, the
   clairvoyant expert beside it on the same episodes
   (:func:`~examples.navnet.evaluation.task_results.task_results`); the first
   ``--regression-envs`` validation episodes become the card's regression outcomes;
4. write ``<name>.json``, the :class:`~examples.navnet.pretrained.ModelCard`.

Choose the checkpoint and the settings on validation results only: this tool records the test
results, it does not select anything.

It takes the steps of :mod:`examples.common.release` (the release skeleton of VIN and
QMDP-net) one at a time: NavNet ships its own checkpoint format (the task and the training
history beside the weights), evaluates the shipped file from the folder before the card is
written, and records the recipe's steps rather than one training run's log. Its options are
those of every release (:class:`~examples.common.release.ReleaseTarget`: ``--name``,
``--folder``, ``--description``), the test-time settings and its own.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from examples.common.cards import write_card as write_json_card
from examples.common.cli import int_in, run_cli, workers_count
from examples.common.config_cli import build_parser as parser_of
from examples.common.config_cli import check_fields, option, parse_config
from examples.common.integrity import CheckpointError
from examples.common.release import ReleaseTarget, check_release, release_folder, write_release_card
from examples.common.splits import SPLIT_SIZE
from examples.navnet.evaluation.closed_loop import PolicySpec, held_out_seeds
from examples.navnet.evaluation.task_results import task_results
from examples.navnet.model import TestTimeSettings
from examples.navnet.model.checkpoint import (
    load_checkpoint,
    load_model,
    save_checkpoint,
    train_config_of,
)
from examples.navnet.pretrained import FOLDER, ModelCard

__all__ = ["ReleaseConfig", "build_parser", "dataset_summary", "main", "recipe_steps", "ship_weights",
           "training_record", "write_card"]

PROG = "python -m examples.navnet.pretrained.release"

#: Checkpoint entries a shipped file keeps (the rest is training state).
KEPT = ("task", "epoch", "config", "model", "history", "best_val_loss")
#: The training options a card records (as ``train_args``, the cards' name for them).
TRAIN_ARGS = ("epochs", "batch_size", "lr", "planning_steps", "belief_loss", "seed", "train_only", "mapping",
              "plan_on_seen_map", "lr_schedule")
_COUNTS = (("val_envs", int_in(1, SPLIT_SIZE)), ("test_envs", int_in(0, SPLIT_SIZE)),
           ("regression_envs", int_in(1, SPLIT_SIZE)), ("workers", workers_count))


@dataclass(frozen=True)
class ReleaseConfig(TestTimeSettings, ReleaseTarget):
    """Ship a trained NavNet checkpoint: weights file and measured model card."""

    name: str | None = option(None, "the shipped policy's name (pretrained.load(NAME))", required=True)
    # the package's folder as the default, so that the help names it
    folder: Path = option(FOLDER, "where to write the weights and the card", type=Path)
    checkpoint: Path | None = option(None, "the selected checkpoint (a train.py best.pt/last.pt)", type=Path,
                                        required=True)
    recipe: Path | None = option(None, "the pipeline's steps.json (each step's config and wall clock)", type=Path,
                                    required=True)
    val_envs: int = option(100, "validation environments to measure on", type=_COUNTS[0][1])
    test_envs: int = option(200, "test environments to measure on (Table I: 200; 0 = none)", type=_COUNTS[1][1])
    regression_envs: int = option(5, "first validation environments whose outcomes the card records for the "
                                     "regression test", type=_COUNTS[2][1])
    workers: int = option(2, "episode processes", type=_COUNTS[3][1])
    pictures_out: Path | None = option(None, "also write the test run's episode pictures here", type=Path)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_release(self, required=("name", "checkpoint", "recipe"),
                      paths=("checkpoint", "recipe", "folder", "pictures_out"))
        check_fields(self, numbers=_COUNTS)
        if self.regression_envs > self.val_envs:
            raise ValueError(f"--regression-envs ({self.regression_envs}) must be at most --val-envs ({self.val_envs})")


def ship_weights(checkpoint: Path, out: Path) -> dict:
    """Write the weights-only copy of ``checkpoint`` to ``out``; returns the checkpoint dict read."""
    data = load_checkpoint(checkpoint)
    save_checkpoint(out, {k: data[k] for k in KEPT if k in data})
    return data


def dataset_summary(root: Path) -> dict:
    """What a dataset directory holds, from its manifest (task, split, seeds, counts, learner)."""
    manifest = json.loads((Path(root) / "manifest.json").read_text())
    learner = manifest.get("learner") or None
    return {"path": Path(root).name, "task": manifest["task"], "split": manifest["split"],
            "seeds": [manifest["seeds"]["first"], manifest["seeds"]["end"]], "envs": manifest["envs"],
            "trajectories": manifest["trajectories"], "kept": manifest["counts"]["kept"],
            "steps": manifest["counts"]["steps"], "complete": bool(manifest.get("complete")),
            "learner_sha256": None if learner is None else learner.get("sha256")}


def recipe_steps(recipe: Path, checkpoint: Path) -> list[dict]:
    """The recipe's steps that led to ``checkpoint``, in the order they ran.

    That is the step that wrote it (its run directory, or the file itself for a calibration) and,
    recursively, every step that wrote a path the step's config reads: datasets (``data``,
    ``val_data``), the checkpoints it starts from (``init``, ``learner``, ...).
    """
    steps = json.loads(Path(recipe).read_text())["steps"]
    outputs = {Path(step["output"]).resolve(): k for k, step in enumerate(steps) if step.get("output")}

    def writer(path: Path, before: int):
        """The last step before ``before`` that wrote ``path`` or its directory."""
        found = [k for p, k in outputs.items() if p in (path, path.parent) and k < before]
        return max(found) if found else None

    target = Path(checkpoint).resolve()
    last = writer(target, len(steps))
    if last is None:
        raise ValueError(f"no step of {recipe} wrote {target}")
    needed, todo = set(), [last]
    while todo:
        k = todo.pop()
        if k in needed:
            continue
        needed.add(k)
        for arg in _paths_read(steps[k]):
            source = writer(Path(arg).resolve(), k)
            if source is not None:
                todo.append(source)
    return [steps[k] for k in sorted(needed)]


def _paths_read(step: dict) -> list[str]:
    """The paths a step's config names (every field but ``out``)."""

    def strings(value):
        if isinstance(value, list):
            return [s for v in value for s in strings(v)]
        return [value] if isinstance(value, str) else []

    return [s for name, v in step["config"].items() if name != "out" for s in strings(v) if "/" in s]


def _evaluate(weights: Path, task: str, settings: TestTimeSettings, split: str, envs: int, workers: int,
              out: Path | None, pictures: int) -> dict:
    """The shipped file with the card's test-time settings, and the expert, on ``envs`` environments of ``split``."""
    torch.set_num_threads(1)
    spec = PolicySpec(str(weights), settings=settings, record=out is not None and pictures > 0)
    model, checkpoint = spec.load_model()
    seeds = held_out_seeds(envs, 0, split)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    entry, _ = task_results(task, seeds, (spec, model, checkpoint), workers=workers, pictures=pictures,
                            out_dir=out, progress=False)
    return {"seeds": [seeds[0], seeds[-1] + 1], "tasks": {task: entry}}


def _result(entry: dict, split: str, seeds: list) -> dict:
    keep = ("episodes", "success_rate", "success_ci95", "success_rate_no_collision", "collision_rate", "mean_steps",
            "outcomes")
    out = {"split": split, "seeds": seeds}
    for who in ("navnet", "expert"):
        if who in entry:
            out[who] = {k: entry[who][k] for k in keep}
    if "paired" in entry:
        out["paired"] = entry["paired"]
    return out


def training_record(data: dict, steps: list[dict]) -> dict:
    """The card's ``training``: the checkpoint's epoch and validation loss, its training options and data
    (their manifests), and the recipe ``steps`` that led to it with their wall clock."""
    trained = train_config_of(data)
    return {"epochs": int(data.get("epoch", 0)), "best_val_loss": data.get("best_val_loss"),
            "train_args": {k: trained.get(k) for k in TRAIN_ARGS if k in trained},
            "data": [dataset_summary(Path(d)) for d in trained.get("data", [])],
            "val_data": [dataset_summary(Path(trained["val_data"]))] if trained.get("val_data") else [],
            "stages": steps, "seconds": sum(float(s.get("seconds") or 0.0) for s in steps)}


def write_card(path: Path, card: ModelCard) -> None:
    """Write ``card`` to ``path`` atomically."""
    write_json_card(path, card.to_dict())


def build_parser():
    """The command line: one option per field of :class:`ReleaseConfig`."""
    return parser_of(ReleaseConfig, prog=PROG, description=ReleaseConfig.__doc__)


def main(argv: Sequence[str] | None = None) -> ModelCard:
    parser = build_parser()
    args = parse_config(parser, ReleaseConfig, argv)
    if not args.checkpoint.is_file():
        parser.error(f"--checkpoint {args.checkpoint}: no such file")
    settings = TestTimeSettings.of(args)
    try:
        steps = recipe_steps(args.recipe, args.checkpoint)
    except (OSError, ValueError, KeyError) as err:
        parser.error(f"--recipe: {err}")
    folder = release_folder(args, FOLDER)
    weights = folder / f"{args.name}.pt"
    try:
        data = ship_weights(args.checkpoint, weights)
    except (CheckpointError, FileNotFoundError) as err:
        parser.error(f"--checkpoint: {err}")
    task = data["task"]
    training = training_record(data, steps)
    model, _ = load_model(weights)
    results = {}
    val = _evaluate(weights, task, settings, "val", args.val_envs, args.workers, None, 0)
    results["val"] = _result(val["tasks"][task], "val", val["seeds"])
    if args.test_envs:
        test = _evaluate(weights, task, settings, "test", args.test_envs, args.workers, args.pictures_out,
                         2 if args.pictures_out else 0)
        results["test"] = _result(test["tasks"][task], "test", test["seeds"])
    regression = {"split": "val", "envs": args.regression_envs, "episodes_per_env": 1,
                  "outcomes": results["val"]["navnet"]["outcomes"][: args.regression_envs]}
    card = write_release_card(args, folder, ModelCard, weights, network_config=data["config"],
                              parameters=sum(p.numel() for p in model.parameters()), training=training,
                              results=results, regression=regression, task=task, evaluation=settings)
    for split, r in results.items():
        nav, exp = r["navnet"], r.get("expert", {})
        print(f"[release] {args.name} {split}: NavNet {100 * nav['success_rate']:.1f} % "
              f"(expert {100 * exp.get('success_rate', float('nan')):.1f} %) on {nav['episodes']} episodes",
              file=sys.stderr)
    return card


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG))
