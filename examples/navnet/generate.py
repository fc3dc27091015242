"""Generate a demonstration dataset with the clairvoyant QMDP expert.

Usage::

    python -m examples.navnet.generate --task A --envs 10000 --trajectories 5 --out data/navnet-A
    python -m examples.navnet.generate --task grid --envs 10000 --out data/navnet-grid --workers 2
    # split one generation over machines, then merge the parts into one dataset
    python -m examples.navnet.generate --task B --envs 10000 --out part0 --shard 0/2   # machine 0
    python -m examples.navnet.generate --task B --envs 10000 --out part1 --shard 1/2   # machine 1
    python -m examples.navnet.generate --merge data/navnet-B part0 part1
    # DAgger: a trained network drives, the expert labels every state it visits
    python -m examples.navnet.generate --task A --envs 1000 --trajectories 2 --learner runs/A/best.pt --out data/A-dagger

Per environment the expert attempts ``--trajectories`` episodes from random start poses;
only successful ones are kept (the dropped ones are counted in the manifest). Environments
are processed in fixed seed blocks of ``--envs-per-shard``, one shard file each, written
atomically: rerunning the same command after an interruption skips the complete shards and
regenerates only the missing ones, bit for bit as they would have been.

Every shard records the settings it was made with, and the manifest lists each shard's
SHA-256. A rerun first checks what the directory holds: a shard that is corrupted or
truncated (its checksum, or its zip CRC-32s where no manifest lists it) is regenerated; a
shard or manifest made with other settings is refused, however the directory got into that
state; temporary files of interrupted runs are removed.

With ``--learner`` the episodes are driven by a trained network instead (``data/dagger.py``): every
episode is kept, and the shards store the expert's action at each visited state as the label.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import math
import multiprocessing as mp
import os
import shutil
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Optional

import numpy as np

from examples.common.cli import non_negative_int, positive_float, positive_int, probability, run_cli
from examples.navnet import data
from examples.navnet.data.provenance import checkpoint_digest
from examples.common.integrity import DataError, check_zip, remove_temp_files, verify_file
from examples.navnet.world.episodes import ALL_TASKS, GRID_TASK, make_layout, sample_start, sampling_seed, task_maps
from examples.navnet.world.tasks import MAX_STEPS

__all__ = ["main", "build_parser", "generate_block", "code_version", "merge"]

#: Files whose content determines the generated data (hashed into the manifest).
SOURCE_FILES = (
    "examples/navnet/world/sensing.py",
    "examples/navnet/expert/clairvoyant.py",
    "examples/navnet/world/episodes.py",
    "examples/navnet/evaluation/rollout.py",
    "examples/navnet/data/shards.py",
    "examples/navnet/generate.py",
    "examples/navnet/world/grid.py",
    "examples/navnet/world/layout.py",
    "examples/navnet/world/tasks.py",
    "examples/navnet/world/scene.py",
    "examples/navnet/world/textures.py",
)
REPO_ROOT = Path(__file__).resolve().parents[2]
# Settings that must agree between a resumed run, the parts of a split run and a merge.
_CONFIG_KEYS = ("task", "split", "seed_offset", "envs", "trajectories", "envs_per_shard", "images", "max_steps", "expert",
                "learner", "code_version")
#: Seed stream of the learner rollouts' start poses (distinct from the demonstrations' starts);
#: DAgger round r draws from stream ``_LEARNER_STREAM + r - 1``, so every round sees new starts.
_LEARNER_STREAM = 0x646167


def code_version() -> dict:
    """``git describe`` of the checkout (if any), the package version and a hash of the sources."""
    digest = hashlib.sha256()
    core = sorted(p.relative_to(REPO_ROOT).as_posix() for p in (REPO_ROOT / "algoprior").glob("*.py"))
    for rel in (*SOURCE_FILES, *core):  # the expert's filter and planner live in algoprior
        p = REPO_ROOT / rel
        if p.is_file():
            digest.update(rel.encode() + b"\0" + p.read_bytes())
    try:
        describe = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=10
        ).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        describe = None
    try:
        from importlib.metadata import version

        package = version("algoprior")
    except Exception:  # not installed: running from a checkout
        package = None
    return {"git": describe, "package": package, "source_sha256": digest.hexdigest()[:16]}


# ------------------------------------------------------------------ workers


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)  # one process per core; no oversubscription


def _open_renderer(layout, task):
    from examples.navnet.world.scene import Scene

    return Scene(layout)  # the 3-D scene is the same in every task; only collisions differ


_LEARNERS: dict = {}


def _learner_model(path: str):
    """The learner network of ``path``, loaded once per worker process."""
    if path not in _LEARNERS:
        from examples.navnet.model import load_model

        _LEARNERS[path] = load_model(path)[0].eval()
    return _LEARNERS[path]


def generate_block(job: dict) -> dict:
    """Generate and write one shard: the environments of one seed block.

    Args:
        job: dict with "root", "index", "seeds" (list of int), "task", "trajectories",
            "max_steps", "images" (bool), "expert" (ExpertConfig fields), "learner"
            (None, or a dict with "checkpoint" and "expert_probability": DAgger rollouts) and
            optionally "settings" (the generation settings, recorded in the shard).

    Returns:
        The shard's metadata.
    """
    from examples.navnet.expert import ClairvoyantExpert, ExpertConfig
    from examples.navnet.evaluation.rollout import run_episode

    task = job["task"]
    expert = ClairvoyantExpert(ExpertConfig(**job["expert"]))
    if job.get("learner"):
        return _write_learner_block(job, expert)
    envs = []
    for seed in job["seeds"]:
        layout = make_layout(task, seed)
        floor, _ = task_maps(layout, task)
        kept = []
        for attempt in range(job["trajectories"]):
            rng = np.random.default_rng([seed, attempt])  # start pose: a function of (seed, attempt) only
            result = run_episode(layout, task, expert, sample_start(layout, task, rng), max_steps=job["max_steps"])
            if result.success:
                kept.append(
                    {"observations": result.observations, "actions": result.actions, "poses": result.poses, "attempt": attempt}
                )
        if kept and job["images"]:
            # Render only the kept trajectories, after the fact: the expert never looks at images.
            scene = _open_renderer(layout, task)
            try:
                for traj in kept:
                    traj["images"] = np.stack([scene.render(tuple(int(v) for v in p)) for p in traj["poses"]])
            finally:
                close = getattr(scene, "close", None)
                if close is not None:
                    close()
        envs.append({"seed": seed, "floor_map": floor, "goal": layout.goal, "trajectories": kept, "attempted": job["trajectories"]})
    block = (job["seeds"][0], job["seeds"][-1] + 1)
    return data.write_shard(job["root"], job["index"], envs, block=block, images=job["images"],
                            settings=job.get("settings"))


def _write_learner_block(job: dict, expert) -> dict:
    """One shard of DAgger rollouts: the learner drives, the expert labels every step."""
    from examples.navnet.data.dagger import ExpertLabelledPolicy
    from examples.navnet.model import NavNetPolicy
    from examples.navnet.evaluation.rollout import run_episode

    task, spec = job["task"], job["learner"]
    temperature = spec.get("temperature")  # None: the learner takes its argmax
    learner = NavNetPolicy(_learner_model(spec["checkpoint"]), sample=temperature is not None,
                           temperature=temperature or 1.0)
    sees_images = learner.model.config.observation == "image"
    stream = _LEARNER_STREAM + spec.get("round", 1) - 1
    envs = []
    for seed in job["seeds"]:
        layout = make_layout(task, seed)
        floor, _ = task_maps(layout, task)
        scene = _open_renderer(layout, task) if sees_images else None
        trajectories = []
        try:
            for attempt in range(job["trajectories"]):
                rng = np.random.default_rng([seed, attempt, stream])
                driver = ExpertLabelledPolicy(learner, expert, expert_probability=spec["expert_probability"],
                                              seed=[seed, attempt, stream])
                learner.reseed(sampling_seed(seed, attempt, stream))
                result = run_episode(layout, task, driver, sample_start(layout, task, rng), max_steps=job["max_steps"],
                                     render=scene.render if scene is not None else None)
                # Failed episodes are kept: their states are the ones the learner needs labels for.
                traj = {"observations": result.observations, "actions": result.actions, "poses": result.poses,
                        "labels": np.asarray(driver.labels, dtype=np.int64), "attempt": attempt,
                        "success": result.success}
                if job["images"]:
                    traj["images"] = result.images
                trajectories.append(traj)
        finally:
            if scene is not None and hasattr(scene, "close"):
                scene.close()
        envs.append({"seed": seed, "floor_map": floor, "goal": layout.goal, "trajectories": trajectories,
                     "attempted": job["trajectories"]})
    block = (job["seeds"][0], job["seeds"][-1] + 1)
    return data.write_shard(job["root"], job["index"], envs, block=block, images=job["images"],
                            settings=job.get("settings"))


# ------------------------------------------------------------------ CLI


def _shard_spec(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected I/N (e.g. 0/4), got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise argparse.ArgumentTypeError(f"expected I/N with 0 <= I < N, got {text!r}")
    return i, n


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser."""
    p = argparse.ArgumentParser(
        prog="python -m examples.navnet.generate",
        description="Generate NavNet demonstration datasets with the clairvoyant QMDP expert.",
        epilog="Rerun the same command to resume an interrupted generation. "
        "Merge --shard parts with: --merge OUT PART_DIR [PART_DIR ...].",
    )
    p.add_argument("--task", choices=ALL_TASKS, help="task: 'grid' (synthetic, observations only) or A, B, C")
    p.add_argument("--envs", type=positive_int, help="number of environments")
    p.add_argument("--trajectories", type=positive_int, default=5, help="expert attempts per environment (default 5)")
    p.add_argument("--out", type=Path, help="output dataset directory")
    p.add_argument("--workers", type=positive_int, default=1, help="worker processes (default 1)")
    p.add_argument("--shard", type=_shard_spec, default=(0, 1), metavar="I/N", help="generate part I of N (default 0/1)")
    p.add_argument("--split", choices=tuple(data.SPLIT_OFFSETS), default="train", help="seed range (default train)")
    p.add_argument(
        "--seed-offset", type=non_negative_int, default=0, help="first environment index inside the split's seed range"
    )
    p.add_argument("--envs-per-shard", type=positive_int, default=50, help="environments per shard file (default 50)")
    p.add_argument(
        "--images",
        choices=("auto", "store", "none"),
        default="auto",
        help="store rendered camera images (auto: store for A-C, none for grid)",
    )
    p.add_argument("--max-steps", type=positive_int, default=MAX_STEPS, help=f"episode step limit (default {MAX_STEPS})")
    p.add_argument(
        "--expert-sensing",
        choices=("collision", "floor"),
        default="collision",
        help="map of the expert's observation model: true occupancy (default) or the robot's floor map",
    )
    p.add_argument(
        "--learner",
        type=Path,
        metavar="CHECKPOINT",
        help="DAgger rollouts: this trained network drives, the expert labels every visited state "
        "(episodes are kept whether they succeed or not); train on these plus the demonstrations",
    )
    p.add_argument(
        "--expert-probability",
        type=probability,
        default=0.0,
        help="with --learner: probability that a step executes the expert's action instead (DAgger's beta; default 0)",
    )
    p.add_argument(
        "--dagger-round",
        type=positive_int,
        default=1,
        help="with --learner: DAgger round number; each round draws its own start poses (default 1)",
    )
    p.add_argument(
        "--learner-temperature",
        type=positive_float,
        default=None,
        help="with --learner: the learner samples its actions from softmax(logits / T) (default: its argmax)",
    )
    p.add_argument("--merge", nargs="+", type=Path, metavar="DIR", help="merge: OUT PART_DIR [PART_DIR ...] (other options ignored)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _check_writable(parser, out: Path) -> None:
    try:
        (out / data.SHARD_DIR).mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        parser.error(f"--out {out}: output directory is not writable ({err.strerror or err})")


def _config_of(manifest: dict) -> dict:
    config = {k: manifest.get(k) for k in _CONFIG_KEYS}
    # The data depend on the generating sources, not on the state of unrelated files
    # (``git describe --dirty``): compare the source hash only.
    config["code_version"] = (config["code_version"] or {}).get("source_sha256")
    return config


def _manifest_name(part: tuple[int, int]) -> str:
    return data.MANIFEST if part[1] == 1 else f"manifest-part-{part[0]}-of-{part[1]}.json"


def _write_part_manifest(root: Path, config: dict, part: tuple[int, int], blocks: list[int], metas: dict) -> dict:
    shards = {k: m for k, m in metas.items() if k in set(blocks)}
    # Parts sharing a directory must not overwrite each other's manifest: each writes its own.
    return data.write_manifest(
        root,
        {**config, "part": None if part[1] == 1 else list(part), "complete": len(shards) == len(blocks)},
        shards,
        name=_manifest_name(part),
    )


def _checked_shard(path: Path, sha256: Optional[str]) -> dict:
    """The metadata of an intact shard: checked against ``sha256`` if known, else by its zip CRC-32s.

    Raises:
        DataError: the shard is corrupted or truncated.
    """
    if sha256 is None:
        check_zip(path)
        return data.read_shard_meta(path)
    digest = verify_file(path, sha256=sha256)
    return {**data.read_shard_meta(path, checksum=False), "sha256": digest}


def _recorded_checksums(out: Path) -> dict[int, str]:
    """SHA-256 of each shard as the manifests in ``out`` list it (shards of one generation are identical)."""
    sums = {}
    for mf in sorted(out.glob("manifest*.json")):
        try:
            entries = json.loads(mf.read_text()).get("shards", [])
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            continue
        for entry in entries:
            if entry.get("sha256"):
                sums[int(entry["index"])] = entry["sha256"]
    return sums


def _check_existing(parser, out: Path, config: dict, part: tuple[int, int], blocks: list[int]) -> dict[int, dict]:
    """Check what ``out`` holds before any work; the metadata of this part's intact shards.

    Every manifest and every shard in ``out`` must record this generation's settings (else a
    usage error); this part's corrupted or truncated shards are removed (and regenerated), as
    are its temporary files.
    """
    settings = _config_of(config)
    for mf in sorted(out.glob("manifest*.json")):
        try:
            recorded = json.loads(mf.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            continue  # rewritten below
        if not isinstance(recorded, dict):
            continue
        old = _config_of(recorded)
        diff = sorted(k for k in _CONFIG_KEYS if old[k] != settings[k])
        if diff == ["code_version"] and recorded.get("complete") and mf.name == _manifest_name(part):
            parser.error(f"--out {out} already holds this generation, complete, made by other sources "
                         f"(source hash {old['code_version']}, now {settings['code_version']}): "
                         "use it as it is, or generate into a new directory")
        if diff:
            parser.error(f"--out {out} already holds a generation with other settings ({mf.name} differs in {diff}); "
                         "use a new directory")
    mine = set(blocks)
    remove_temp_files(out / data.SHARD_DIR, [data.shard_path(out, k).name for k in mine])
    sums = _recorded_checksums(out)
    metas = {}
    for index, path in data.shard_files(out).items():
        if index in mine:
            try:
                meta = _checked_shard(path, sums.get(index))
            except DataError as err:
                print(f"[generate] {err}: regenerating it", file=sys.stderr)
                path.unlink()
                continue
        else:
            try:
                meta = data.read_shard_meta(path, checksum=False)
            except DataError:
                continue  # another part's shard: that part checks and regenerates it
        differ = data.shard_settings_mismatch(meta.get("settings"), settings)
        if differ:
            why = ("records no generation settings (written by an older version)" if meta.get("settings") is None
                   else f"was generated with other settings (differ in {differ})")
            parser.error(f"--out {out}: {path} {why}; use a new directory")
        if index in mine:
            per = config["envs_per_shard"]
            block = [config["seeds"]["first"] + index * per, config["seeds"]["first"] + min(config["envs"], (index + 1) * per)]
            if meta.get("block") != block:
                parser.error(f"--out {out}: {path} holds the seeds {meta.get('block')}, not its block {block}; "
                             "use a new directory")
            metas[index] = meta
    return metas


def merge(out: Path, parts: list[Path]) -> dict:
    """Merge ``--shard`` parts into ``out`` and write its ``manifest.json``.

    Every part's manifest (``manifest.json`` or ``manifest-part-*.json``) must describe the same
    generation; shards are copied into ``out`` (a shard present twice must be identical).

    Returns:
        The merged manifest; ``manifest["complete"]`` says whether every seed block is present.
    """
    out = Path(out)
    (out / data.SHARD_DIR).mkdir(parents=True, exist_ok=True)
    configs = []
    for root in [out, *parts]:
        for mf in sorted(Path(root).glob("manifest*.json")):
            configs.append((mf, json.loads(mf.read_text())))
    if not configs:
        raise ValueError(f"no manifest found in {[str(p) for p in [out, *parts]]}")
    first_path, first = configs[0]
    keep = ("seeds",) + _CONFIG_KEYS
    config = {k: first.get(k) for k in keep}
    for mf, other in configs[1:]:
        diff = sorted(k for k in _CONFIG_KEYS if _config_of(other)[k] != _config_of(first)[k])
        if diff:
            raise ValueError(f"{mf} and {first_path} describe different generations (differ in {diff})")
    settings = _config_of(first)
    recorded = {}  # (root, index) -> SHA-256 the root's manifests list for the shard
    for mf, other in configs:
        for entry in other.get("shards", []):
            if entry.get("sha256"):
                recorded[(mf.parent.resolve(), int(entry["index"]))] = entry["sha256"]
    remove_temp_files(out / data.SHARD_DIR, "shard-*")  # left by killed runs; complete shards never have this name
    for root in dict.fromkeys([out, *parts]):
        for index, src in data.shard_files(root).items():
            meta = _checked_shard(src, recorded.get((Path(root).resolve(), index)))
            if meta.get("settings") is not None:
                differ = data.shard_settings_mismatch(meta["settings"], settings)
                if differ:
                    raise DataError(f"{src} was generated with other settings than {first_path} (differ in {differ})")
            if Path(root).resolve() == out.resolve():
                continue
            dst = data.shard_path(out, index)
            if dst.exists():
                if data.read_shard_meta(dst)["sha256"] != meta["sha256"]:
                    raise ValueError(f"shard {index} differs between {src} and {dst}")
                continue
            tmp = dst.with_name(f".{dst.name}.tmp-{os.getpid()}")
            try:
                shutil.copyfile(src, tmp)
                os.replace(tmp, dst)
            finally:
                tmp.unlink(missing_ok=True)
    n_blocks = math.ceil(config["envs"] / config["envs_per_shard"])
    shards = {k: m for k, m in data.complete_shards(out).items() if k < n_blocks}
    missing = sorted(set(range(n_blocks)) - set(shards))
    return data.write_manifest(out, {**config, "part": None, "complete": not missing, "missing_shards": missing}, shards)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI (returns the exit status)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.merge:
        if len(args.merge) < 1:
            parser.error("--merge needs OUT [PART_DIR ...]")
        try:
            manifest = merge(args.merge[0], args.merge[1:])
        except ValueError as err:
            parser.error(str(err))
        print(json.dumps({"out": str(args.merge[0]), "complete": manifest["complete"], **manifest["counts"]}))
        return 0
    for name in ("task", "envs", "out"):
        if getattr(args, name) is None:
            parser.error(f"--{name} is required (or use --merge)")
    if args.seed_offset + args.envs > data.SPLIT_SIZE:
        parser.error(f"--seed-offset + --envs must stay within the split's {data.SPLIT_SIZE} seeds")
    images = {"auto": args.task != GRID_TASK, "store": True, "none": False}[args.images]
    if images and args.task == GRID_TASK:
        parser.error("--images store: the synthetic grid task has no camera images")
    out: Path = args.out
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out} exists and is not a directory")
    _check_writable(parser, out)

    from examples.navnet.expert import ExpertConfig

    learner = None
    if args.learner is not None:
        from examples.navnet.model import CheckpointError, load_model

        if not args.learner.is_file():
            parser.error(f"--learner {args.learner}: no such checkpoint file")
        try:
            learner_task = load_model(args.learner)[1]["task"]
        except CheckpointError as err:
            parser.error(f"--learner: {err}")
        if learner_task != args.task:
            parser.error(f"--learner {args.learner} was trained for task {learner_task!r}, but --task is {args.task!r}")
        learner = {"checkpoint": str(args.learner.resolve()), "sha256": checkpoint_digest(args.learner),
                   "expert_probability": args.expert_probability, "round": args.dagger_round}
        if args.learner_temperature is not None:  # recorded only when set: older manifests stay comparable
            learner["temperature"] = args.learner_temperature
    elif args.expert_probability != 0.0:
        parser.error("--expert-probability applies to --learner rollouts only")
    elif args.dagger_round != 1:
        parser.error("--dagger-round applies to --learner rollouts only")
    elif args.learner_temperature is not None:
        parser.error("--learner-temperature applies to --learner rollouts only")

    first_seed = data.SPLIT_OFFSETS[args.split] + args.seed_offset
    config = {
        "task": args.task,
        "split": args.split,
        "seed_offset": args.seed_offset,
        "seeds": {"first": first_seed, "end": first_seed + args.envs},
        "envs": args.envs,
        "trajectories": args.trajectories,
        "envs_per_shard": args.envs_per_shard,
        "images": images,
        "max_steps": args.max_steps,
        "expert": asdict(ExpertConfig(sensing_map=args.expert_sensing)),
        "learner": learner,
        "code_version": code_version(),
    }
    n_blocks = math.ceil(args.envs / args.envs_per_shard)
    i, n = args.shard
    blocks = [k for k in range(n_blocks) if k % n == i]
    metas = _check_existing(parser, out, config, args.shard, blocks)
    todo = [k for k in blocks if k not in metas]
    _write_part_manifest(out, config, args.shard, blocks, metas)  # records the settings before any work
    settings = _config_of(config)
    jobs = [
        {
            "root": str(out),
            "index": k,
            "seeds": list(range(first_seed + k * args.envs_per_shard, first_seed + min(args.envs, (k + 1) * args.envs_per_shard))),
            "task": args.task,
            "trajectories": args.trajectories,
            "max_steps": args.max_steps,
            "images": images,
            "expert": config["expert"],
            "learner": learner,
            "settings": settings,
        }
        for k in todo
    ]
    from tqdm import tqdm

    bar = tqdm(total=len(blocks), initial=len(blocks) - len(todo), unit="shard", disable=args.no_progress, file=sys.stderr)
    kept = dropped = 0
    pool = None
    try:
        if args.workers == 1 or len(jobs) <= 1:
            _worker_init()
            results = map(generate_block, jobs)
        else:
            pool = mp.get_context("spawn").Pool(min(args.workers, len(jobs)), initializer=_worker_init)
            results = pool.imap_unordered(generate_block, jobs)
        for meta in results:
            metas[meta["index"]] = meta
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
        remove_temp_files(out / data.SHARD_DIR, [data.shard_path(out, k).name for k in todo])
        with contextlib.suppress(OSError):  # the disk may be full
            _write_part_manifest(out, config, args.shard, blocks, metas)  # the shards finished so far
        raise
    finally:
        bar.close()
    manifest = _write_part_manifest(out, config, args.shard, blocks, metas)
    print(json.dumps({"out": str(out), "part": f"{i}/{n}", "complete": manifest["complete"], **manifest["counts"]}))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, "python -m examples.navnet.generate"))
