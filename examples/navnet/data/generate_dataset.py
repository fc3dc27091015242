"""The generation stage: its typed config and ``run(config)``, a demonstration dataset of the clairvoyant expert.

:class:`GenerateConfig` is the stage's one description: ``python -m examples.navnet.generate``
generates its command line from it (:mod:`examples.common.config_cli`), the pipeline builds it
in Python, and the dataset's manifest records it (``"config"``). It checks itself once, when
made; what needs the files (a writable output directory, a learner checkpoint of the right
task, a directory that holds no other generation) :func:`run` checks and reports as a
:class:`~examples.common.config_cli.ConfigError`. :func:`dataset_complete` tells whether a
config's dataset is already finished, so that it can be reused instead of generated.

Example:
    >>> config = GenerateConfig(task="grid", envs=120, split="val", out="data/grid-val")
    >>> config.first_seed, config.num_blocks, config.stores_images
    (1000000, 3, False)
    >>> GenerateConfig(task="A", envs=10, out="x", dagger_round=2)
    Traceback (most recent call last):
    ...
    ValueError: --dagger-round applies to --learner rollouts only
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import multiprocessing as mp
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from examples.common.cli import int_in, non_negative_int, positive_float, positive_int, probability, workers_count
from examples.common.config_cli import ConfigError, check_choice, check_field, config_to_dict, flag_of, option
from examples.common.integrity import remove_temp_files
from examples.common.shards import MANIFEST, SHARD_DIR, shard_path
from examples.common.splits import SPLIT_OFFSETS, SPLIT_SIZE
from examples.navnet.data.generation import generate_block, worker_init
from examples.navnet.data.manifests import check_existing, merge, settings_of, write_part_manifest
from examples.navnet.data.provenance import checkpoint_digest, code_version
from examples.navnet.data.shards import verify_dataset
from examples.navnet.world.episodes import ALL_TASKS, GRID_TASK
from examples.navnet.world.tasks import MAX_EPISODE_STEPS, MAX_STEPS

__all__ = ["EXPERT_SENSING", "IMAGES", "GenerateConfig", "dataset_complete", "run", "shard_spec"]

#: Attempts per environment, environments per shard (one shard is held in memory) and steps per episode.
MAX_ATTEMPTS = 1000
attempts_count = int_in(1, MAX_ATTEMPTS)
shard_size = int_in(1, 10_000)
steps_count = int_in(1, MAX_EPISODE_STEPS)

#: Values of ``images``: ``auto`` stores camera images for tasks A-C and none for the grid.
IMAGES = ("auto", "store", "none")
#: Values of ``expert_sensing``: the map of the expert's observation model.
EXPERT_SENSING = ("collision", "floor")
#: Fields that only apply to ``learner`` rollouts, with the value that means "unset".
_LEARNER_OPTIONS = (("expert_probability", 0.0), ("dagger_round", 1), ("learner_temperature", None))


def shard_spec(text: str) -> tuple[int, int]:
    """``I/N`` -> ``(I, N)``, part I of N (``0 <= I < N``)."""
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected I/N (e.g. 0/4), got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise argparse.ArgumentTypeError(f"expected I/N with 0 <= I < N, got {text!r}")
    return i, n


def _optional_path(value) -> Path | None:
    return None if value is None else Path(value)


@dataclass(frozen=True)
class GenerateConfig:
    """Generate NavNet demonstration datasets with the clairvoyant QMDP expert."""

    task: str | None = option(None, "task: 'grid' (synthetic, observations only) or A, B, C", choices=ALL_TASKS)
    envs: int | None = option(None, "number of environments", type=positive_int)
    trajectories: int = option(5, "expert attempts per environment", type=attempts_count)
    out: Path | None = option(None, "output dataset directory", type=Path)
    workers: int = option(1, "worker processes", type=workers_count)
    shard: tuple[int, int] = option((0, 1), "generate part I of N", type=shard_spec, metavar="I/N")
    split: str = option("train", "seed range", choices=tuple(SPLIT_OFFSETS))
    seed_offset: int = option(0, "first environment index inside the split's seed range", type=non_negative_int)
    envs_per_shard: int = option(50, "environments per shard file", type=shard_size)
    images: str = option("auto", "store rendered camera images (auto: store for A-C, none for grid)", choices=IMAGES)
    max_steps: int = option(MAX_STEPS, "episode step limit", type=steps_count)
    expert_sensing: str = option("collision", "map of the expert's observation model: true occupancy (collision) "
                                              "or the robot's floor map", choices=EXPERT_SENSING)
    learner: Path | None = option(
        None, "DAgger rollouts: this trained network drives, the expert labels every visited state "
              "(episodes are kept whether they succeed or not); train on these plus the demonstrations",
        type=Path, metavar="CHECKPOINT")
    expert_probability: float = option(
        0.0, "with --learner: probability that a step executes the expert's action instead (DAgger's beta)",
        type=probability)
    dagger_round: int = option(1, "with --learner: DAgger round number; each round draws its own start poses",
                               type=positive_int)
    learner_temperature: float | None = option(
        None, "with --learner: the learner samples its actions from softmax(logits / T) (default: its argmax)",
        type=positive_float)
    merge: tuple[Path, ...] | None = option(
        None, "merge: OUT PART_DIR [PART_DIR ...] (other options ignored)", nargs="+", type=Path, metavar="DIR")
    no_progress: bool = option(False, "no progress bar")

    def __post_init__(self) -> None:
        # Normalise what Python callers (and manifests read back) pass as strings, lists or ints.
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        set_("out", _optional_path(self.out))
        set_("learner", _optional_path(self.learner))
        if self.merge is not None:
            set_("merge", tuple(Path(p) for p in self.merge))
            if not self.merge:
                raise ValueError("--merge needs OUT [PART_DIR ...]")
        for name, parse in (("envs", positive_int), ("trajectories", attempts_count), ("workers", workers_count),
                            ("seed_offset", non_negative_int), ("envs_per_shard", shard_size),
                            ("max_steps", steps_count), ("expert_probability", probability),
                            ("dagger_round", positive_int), ("learner_temperature", positive_float)):
            set_(name, check_field(parse, getattr(self, name), name))
        for name, choices in (("task", ALL_TASKS), ("split", tuple(SPLIT_OFFSETS)), ("images", IMAGES),
                              ("expert_sensing", EXPERT_SENSING)):
            check_choice(getattr(self, name), choices, name)
        part = self.shard
        if (not isinstance(part, (tuple, list)) or len(part) != 2
                or any(isinstance(v, bool) or not isinstance(v, int) for v in part)):
            raise ValueError(f"--shard: expected (I, N), two integers, got {part!r}")
        set_("shard", (int(part[0]), int(part[1])))
        if self.shard[1] < 1 or not 0 <= self.shard[0] < self.shard[1]:
            raise ValueError(f"--shard: expected I/N with 0 <= I < N, got {self.shard[0]}/{self.shard[1]}")
        if not isinstance(self.no_progress, bool):
            raise ValueError(f"--no-progress: expected True or False, got {self.no_progress!r}")
        if self.merge is not None:
            return  # a merge reads the parts' settings; the other fields are ignored
        for name in ("task", "envs", "out"):
            if getattr(self, name) is None:
                raise ValueError(f"--{name} is required (or use --merge)")
        if self.seed_offset + self.envs > SPLIT_SIZE:
            raise ValueError(f"--seed-offset + --envs must stay within the split's {SPLIT_SIZE} seeds")
        if self.images == "store" and self.task == GRID_TASK:
            raise ValueError("--images store: the synthetic grid task has no camera images")
        if self.learner is None:
            for name, unset in _LEARNER_OPTIONS:
                if getattr(self, name) != unset:
                    raise ValueError(f"{flag_of(name)} applies to --learner rollouts only")

    @property
    def stores_images(self) -> bool:
        """Whether the shards store camera images (``images``, with ``auto`` resolved by the task)."""
        return {"auto": self.task != GRID_TASK, "store": True, "none": False}[self.images]

    @property
    def first_seed(self) -> int:
        """The seed of the first environment: ``seed_offset`` inside the split's range."""
        return SPLIT_OFFSETS[self.split] + self.seed_offset

    @property
    def num_blocks(self) -> int:
        """Seed blocks (shards) of the whole generation, over every ``shard`` part."""
        return math.ceil(self.envs / self.envs_per_shard)

    def blocks(self) -> list[int]:
        """The seed blocks of this part (``shard`` I/N: every N-th block from the I-th)."""
        i, n = self.shard
        return [k for k in range(self.num_blocks) if k % n == i]

    def block_seeds(self, index: int) -> list[int]:
        """The environment seeds of seed block ``index``."""
        per = self.envs_per_shard
        return list(range(self.first_seed + index * per, self.first_seed + min(self.envs, (index + 1) * per)))

    def to_dict(self) -> dict:
        """Plain JSON data (the manifest records it); ``GenerateConfig(**config.to_dict()) == config``."""
        return config_to_dict(self)


def _check_writable(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a directory")
    try:
        (out / SHARD_DIR).mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise ConfigError(f"--out {out}: output directory is not writable ({err.strerror or err})") from None


def _learner_record(config: GenerateConfig) -> dict | None:
    """What the manifest records about the learner checkpoint (None without one), checked on the way."""
    if config.learner is None:
        return None
    from examples.navnet.model import CheckpointError, load_model

    if not config.learner.is_file():
        raise ConfigError(f"--learner {config.learner}: no such checkpoint file")
    try:
        learner_task = load_model(config.learner)[1]["task"]
    except CheckpointError as err:
        raise ConfigError(f"--learner: {err}") from None
    if learner_task != config.task:
        raise ConfigError(f"--learner {config.learner} was trained for task {learner_task!r}, but --task is "
                          f"{config.task!r}")
    learner = {"checkpoint": str(config.learner.resolve()), "sha256": checkpoint_digest(config.learner),
               "expert_probability": config.expert_probability, "round": config.dagger_round}
    if config.learner_temperature is not None:  # recorded only when set: older manifests stay comparable
        learner["temperature"] = config.learner_temperature
    return learner


def _record(config: GenerateConfig, learner: dict | None) -> dict:
    """The manifest's description of the generation: its settings, seeds and code version, and the config."""
    from examples.navnet.expert import ExpertConfig

    return {
        "task": config.task,
        "split": config.split,
        "seed_offset": config.seed_offset,
        "seeds": {"first": config.first_seed, "end": config.first_seed + config.envs},
        "envs": config.envs,
        "trajectories": config.trajectories,
        "envs_per_shard": config.envs_per_shard,
        "images": config.stores_images,
        "max_steps": config.max_steps,
        "expert": asdict(ExpertConfig(sensing_map=config.expert_sensing)),
        "learner": learner,
        "code_version": code_version(),
        "config": config.to_dict(),
    }


def _run_merge(config: GenerateConfig) -> dict:
    out, *parts = config.merge
    try:
        manifest = merge(out, parts, config=config.to_dict())
    except ValueError as err:  # parts that do not make one dataset: a usage error, as before
        raise ConfigError(str(err)) from err
    print(json.dumps({"out": str(out), "complete": manifest["complete"], **manifest["counts"]}))
    return manifest


def run(config: GenerateConfig) -> dict:
    """Generate (or complete, or with ``merge`` merge) the dataset of ``config``; its manifest.

    Writes ``config.out`` (shards and manifest) and prints one line of JSON: the output, the
    part, whether it is complete, and the counts. Rerunning a config resumes it: complete
    shards are kept, missing or damaged ones written again, bit for bit as they would have been.

    Raises:
        ConfigError: the output directory is not writable or holds another generation, or the
            learner checkpoint is missing, unreadable or of another task; with ``merge``, parts
            that do not make one dataset.
    """
    if config.merge is not None:
        return _run_merge(config)
    out = config.out
    _check_writable(out)
    learner = _learner_record(config)
    record = _record(config, learner)
    blocks = config.blocks()
    metas = check_existing(out, record, config.shard, blocks)
    todo = [k for k in blocks if k not in metas]
    write_part_manifest(out, record, config.shard, blocks, metas)  # records the settings before any work
    settings = settings_of(record)
    jobs = [{"root": str(out), "index": k, "seeds": config.block_seeds(k), "task": config.task,
             "trajectories": config.trajectories, "max_steps": config.max_steps, "images": config.stores_images,
             "expert": record["expert"], "learner": learner, "settings": settings}
            for k in todo]
    from tqdm import tqdm

    bar = tqdm(total=len(blocks), initial=len(blocks) - len(todo), unit="shard", disable=config.no_progress,
               file=sys.stderr)
    kept = dropped = 0
    pool = None
    try:
        if config.workers == 1 or len(jobs) <= 1:
            worker_init()
            results = map(generate_block, jobs)
        else:
            pool = mp.get_context("spawn").Pool(min(config.workers, len(jobs)), initializer=worker_init)
            results = pool.imap_unordered(generate_block, jobs)
        for meta in results:
            metas[meta["index"]] = meta
            # listed at once, so that a run killed without warning (kill -9, power loss) leaves a
            # manifest of the shards it wrote, which --allow-incomplete can use
            write_part_manifest(out, record, config.shard, blocks, metas)
            kept += meta["kept"]
            dropped += meta["dropped"]
            bar.update(1)
            bar.set_postfix(kept=kept, dropped=dropped)
        if pool is not None:
            pool.close()
            pool.join()
    except BaseException:
        if pool is not None:
            pool.terminate()  # on an error or Ctrl-C: complete shards stay, the rest is redone on resume
            pool.join()
        # a killed worker leaves its temporary file behind
        remove_temp_files(out / SHARD_DIR, [shard_path(out, k).name for k in todo])
        with contextlib.suppress(OSError):  # the disk may be full
            write_part_manifest(out, record, config.shard, blocks, metas)  # the shards finished so far
        raise
    finally:
        bar.close()
    manifest = write_part_manifest(out, record, config.shard, blocks, metas)
    i, n = config.shard
    print(json.dumps({"out": str(out), "part": f"{i}/{n}", "complete": manifest["complete"], **manifest["counts"]}))
    return manifest


def dataset_complete(config: GenerateConfig, *, prefix: str = "[generate]") -> bool:
    """True when the dataset of ``config`` already finished (same task, split and scale), intact.

    A finished dataset is reused even if the code changed since (the manifest records its
    code version); an unfinished one is for :func:`run`, which resumes it. The check reads the
    manifest's top-level settings, which datasets made before configs were recorded have too.
    A corrupted or truncated shard makes it unfinished (``run`` regenerates the shard), said on
    stderr after ``prefix``. Rollouts (``learner``) count only if the same checkpoint drove them.
    """
    if config.out is None:
        return False  # a merge: nothing to reuse
    path = config.out / MANIFEST
    if not path.is_file():
        return False
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError:
        return False
    want = {"task": config.task, "split": config.split, "envs": config.envs, "trajectories": config.trajectories,
            "max_steps": config.max_steps}
    if not (isinstance(manifest, dict) and manifest.get("complete")
            and all(manifest.get(k) == v for k, v in want.items())):
        return False
    try:
        verify_dataset(config.out)
    except ValueError as err:
        print(f"{prefix} {err}: generating again", file=sys.stderr)
        return False
    if config.learner is not None:
        recorded = (manifest.get("learner") or {}).get("sha256")
        return config.learner.is_file() and recorded == checkpoint_digest(config.learner)
    return manifest.get("learner") is None
