"""Expert demonstrations of the grid POMDP: generated in seed blocks, stored as shards, read into memory.

A dataset directory (written by ``python -m examples.qmdpnet.generate``) is the shared store of
:mod:`examples.common.shards`: ``manifest.json`` (kind ``"qmdpnet-grid"``, the POMDP's
:class:`~examples.qmdpnet.pomdp.GridConfig`, split, seeds) and ``shards/shard-NNNNNN.npz``. Shard
``k`` holds the environments of seed block ``k``, each with all its episodes (the expert's
failures too, flagged), as members

* ``env_seeds (E,) int64``, ``grids (E, N, N) uint8`` (1 = obstacle), ``goals (E, 2) int64``;
* per episode: ``traj_env (n,)`` index into the env arrays, ``traj_index (n,)``, ``b0 (n, N, N) uint8``
  (support of the uniform initial belief), ``start (n, 2)``, ``steps (n,)`` decisions,
  ``success (n,) uint8``, ``collisions (n,)``, ``offsets (n + 1,)`` into the step arrays
* ``actions (S,) uint8`` (step 0 of each episode is the initial stay), ``observations (S,) uint8``
  (observation index after each action), ``positions (S, 2) int16``; an episode has ``steps + 1``
  entries.

Training pairs: the input at step ``t`` is (action ``t``, observation ``t``), the label action
``t + 1`` (the expert's next decision).

Seeds of the splits are disjoint (:mod:`examples.common.splits`): training environments ``[0, 1e6)``,
validation ``[1e6, 2e6)``, test ``[2e6, 3e6)``.

Example:
    >>> import tempfile
    >>> from examples.qmdpnet.pomdp import GridConfig
    >>> root = tempfile.mkdtemp()
    >>> config = GridConfig(size=6)
    >>> meta = write_block(root, 0, range(4), config, trajectories=2)
    >>> _ = write_dataset_manifest(root, config, split="train", envs=4, trajectories=2, envs_per_shard=4)
    >>> ds = GridDataset(root)
    >>> ds.config == config, len(ds) == meta["kept"], ds.arrays["grids"].shape
    (True, True, (4, 6, 6))
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import torch

import algoprior as ap
from examples.common.shards import (
    read_json_manifest,
    shard_path,
    write_arrays_shard,
    write_manifest,
)
from examples.qmdpnet.expert import QMDPExpert
from examples.qmdpnet.pomdp import GridConfig, observation_index, sample_environment
from examples.qmdpnet.rollout import rollout, stack_episodes

__all__ = ["KIND", "write_block", "write_dataset_manifest", "GridDataset", "collate", "episodes_of", "dataset_settings"]

KIND = "qmdpnet-grid"


def dataset_settings(config: GridConfig, *, split: str, envs: int, trajectories: int, envs_per_shard: int,
                     first: int = 0) -> dict:
    """The settings a dataset is made with: recorded in its manifest and in every shard, checked on resume."""
    return {"kind": KIND, "pomdp": config.to_dict(), "split": split, "first": int(first), "envs": int(envs),
            "trajectories": int(trajectories), "envs_per_shard": int(envs_per_shard)}


def write_block(root, index: int, seeds: Sequence[int], config: GridConfig, trajectories: int,
                settings: dict | None = None) -> dict:
    """Draw the environments of ``seeds``, roll out the expert on all their episodes at once, write shard ``index``.

    Returns:
        The shard's metadata ("kept" counts every stored episode, "successes" the expert's).
    """
    seeds = [int(s) for s in seeds]
    envs = [sample_environment(s, config, trajectories) for s in seeds]
    episodes = stack_episodes(envs)
    with ap.validation(False):  # the true models are valid by construction
        out = rollout(QMDPExpert(config), episodes, config)
    steps = out["steps"].numpy()
    lengths = steps + 1
    keep = [np.arange(n + 1) for n in steps]
    rows = np.repeat(np.arange(len(steps)), lengths)
    cols = np.concatenate(keep)
    arrays = {
        "env_seeds": np.array(seeds, dtype=np.int64),
        "grids": np.stack([e.grid for e in envs]).astype(np.uint8),
        "goals": np.array([e.goal for e in envs], dtype=np.int64).reshape(-1, 2),
        "traj_env": episodes["env_index"].numpy(),
        "traj_index": episodes["trajectory"].numpy(),
        "b0": np.concatenate([e.b0 for e in envs]).astype(np.uint8),
        "start": episodes["start"].numpy(),
        "steps": steps.astype(np.int64),
        "success": out["success"].numpy().astype(np.uint8),
        "collisions": out["collisions"].numpy(),
        "offsets": np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        "actions": out["actions"].numpy()[rows, cols].astype(np.uint8),
        "observations": observation_index(out["observations"]).numpy()[rows, cols].astype(np.uint8),
        "positions": out["positions"].numpy()[rows, cols].astype(np.int16),
    }
    meta = {"block": [min(seeds), max(seeds) + 1], "envs": len(envs), "attempted": len(steps), "kept": len(steps),
            "dropped": 0, "steps": int(lengths.sum()), "successes": int(out["success"].sum())}
    return write_arrays_shard(root, index, arrays, meta, settings=settings)


def write_dataset_manifest(root, config: GridConfig, *, split: str, envs: int, trajectories: int,
                           envs_per_shard: int, first: int = 0, complete: bool = True, **extra) -> dict:
    """Write ``manifest.json`` from the settings and the shards present (``complete``: all of them are)."""
    Path(root).mkdir(parents=True, exist_ok=True)
    settings = dataset_settings(config, split=split, envs=envs, trajectories=trajectories,
                                envs_per_shard=envs_per_shard, first=first)
    return write_manifest(root, {**settings, "complete": bool(complete),
                                 "expert": "QMDPExpert(num_iterations=N*N)", **extra})


class GridDataset:
    """All episodes of a dataset directory, in memory (a 10,000-environment set is a few MB).

    The dataset is verified first (complete, every shard's SHA-256 as the manifest records it).

    Args:
        root: directory with ``manifest.json``.
        successful_only: keep only the episodes in which the expert reached the goal (the
            training set of demonstrations).
        limit: at most this many environments (the first ones by seed), e.g. a validation subset.
        allow_incomplete: read a dataset whose generation has not finished.

    Attributes:
        config: the :class:`~examples.qmdpnet.pomdp.GridConfig` of the data.
        arrays: the concatenated shard members; per-episode arrays are restricted to the kept episodes.
    """

    def __init__(self, root, *, successful_only: bool = False, limit: int | None = None,
                 allow_incomplete: bool = False) -> None:
        self.root = Path(root)
        self.manifest = read_json_manifest(self.root, KIND, allow_incomplete=allow_incomplete)
        self.config = GridConfig(**self.manifest["pomdp"])
        listed = [s["index"] for s in self.manifest["shards"]]
        parts = []
        for k in sorted(listed):
            with np.load(shard_path(self.root, k)) as z:
                parts.append({name: z[name] for name in z.files if name != "meta"})
        env_base = np.cumsum([0] + [len(p["env_seeds"]) for p in parts])[:-1]
        step_base = np.cumsum([0] + [p["offsets"][-1] for p in parts])[:-1]
        cat = lambda key: np.concatenate([p[key] for p in parts])  # noqa: E731
        a = {key: cat(key) for key in ("env_seeds", "grids", "goals", "b0", "start", "steps", "success",
                                       "collisions", "actions", "observations", "positions", "traj_index")}
        a["traj_env"] = np.concatenate([p["traj_env"] + b for p, b in zip(parts, env_base)])
        a["starts"] = np.concatenate([p["offsets"][:-1] + b for p, b in zip(parts, step_base)])
        keep = np.ones(len(a["steps"]), dtype=bool)
        if successful_only:
            keep &= a["success"].astype(bool)
        if limit is not None:
            order = np.argsort(a["env_seeds"], kind="stable")
            allowed = np.zeros(len(a["env_seeds"]), dtype=bool)
            allowed[order[:limit]] = True
            keep &= allowed[a["traj_env"]]
        self.episodes = np.flatnonzero(keep)
        self.arrays = a

    def __len__(self) -> int:
        return len(self.episodes)

    def __getitem__(self, i: int) -> dict:
        """Episode ``i``: "grid", "goal", "b0" float32 ``(N, N)``; "actions", "observations" int64 ``(T + 1,)``;
        "success" bool; "seed", "trajectory" int."""
        a = self.arrays
        e = int(self.episodes[i])
        env = int(a["traj_env"][e])
        lo = int(a["starts"][e])
        hi = lo + int(a["steps"][e]) + 1
        goal = np.zeros(a["grids"].shape[1:], np.float32)
        goal[tuple(a["goals"][env])] = 1.0
        return {
            "grid": a["grids"][env].astype(np.float32),
            "goal": goal,
            "b0": a["b0"][e].astype(np.float32),
            "actions": a["actions"][lo:hi].astype(np.int64),
            "observations": a["observations"][lo:hi].astype(np.int64),
            "success": bool(a["success"][e]),
            "seed": int(a["env_seeds"][env]),
            "trajectory": int(a["traj_index"][e]),
        }


def collate(items: Sequence[dict], limit: int | None = None) -> dict:
    """Training batch of episodes: inputs (action ``t``, observation ``t``), labels action ``t + 1``.

    Args:
        items: :class:`GridDataset` items (each with at least one decision).
        limit: keep only the first ``limit`` decisions of each episode (``lim_traj_len``).

    Returns:
        dict: "grid", "goal", "b0" float32 ``(B, N, N)``; "actions", "observations", "labels" int64
        ``(B, T)``; "mask" bool ``(B, T)`` (True on real steps).

    Example:
        >>> it = {"grid": np.zeros((4, 4), np.float32), "goal": np.zeros((4, 4), np.float32),
        ...       "b0": np.ones((4, 4), np.float32), "actions": np.array([4, 0, 1]), "observations": np.array([3, 5, 6])}
        >>> batch = collate([it, dict(it, actions=np.array([4, 2]), observations=np.array([1, 2]))])
        >>> batch["labels"].tolist(), batch["mask"].tolist()
        ([[0, 1], [2, 0]], [[True, True], [True, False]])
    """
    items = list(items)
    if not items:
        raise ValueError("items must hold at least one episode")
    lengths = [len(it["actions"]) - 1 for it in items]
    if min(lengths) < 1:
        raise ValueError("every episode needs at least one decision")
    if limit is not None:
        lengths = [min(n, int(limit)) for n in lengths]
    t = max(lengths)
    b = len(items)
    actions = torch.zeros((b, t), dtype=torch.long)
    observations = torch.zeros((b, t), dtype=torch.long)
    labels = torch.zeros((b, t), dtype=torch.long)
    for i, (it, n) in enumerate(zip(items, lengths)):
        actions[i, :n] = torch.as_tensor(it["actions"][:n])
        observations[i, :n] = torch.as_tensor(it["observations"][:n])
        labels[i, :n] = torch.as_tensor(it["actions"][1 : n + 1])
    stack = lambda key: torch.from_numpy(np.stack([it[key] for it in items]))  # noqa: E731
    return {"grid": stack("grid"), "goal": stack("goal"), "b0": stack("b0"), "actions": actions,
            "observations": observations, "labels": labels,
            "mask": torch.arange(t)[None] < torch.tensor(lengths)[:, None]}


def episodes_of(dataset: GridDataset) -> dict:
    """The dataset's episodes (failed ones too) re-drawn from their seeds, for closed-loop evaluation.

    Environments are pure functions of their seeds, so the episodes (grid, goal, ``b0``, start,
    noise) are exactly those of the stored expert run; the stored grids are checked against them.
    """
    a = dataset.arrays
    per_env: dict[int, list[int]] = {}
    for e in dataset.episodes:
        per_env.setdefault(int(a["traj_env"][e]), []).append(int(a["traj_index"][e]))
    trajectories = int(dataset.manifest["trajectories"])
    envs = []
    for env, which in per_env.items():
        drawn = sample_environment(int(a["env_seeds"][env]), dataset.config, trajectories)
        if not np.array_equal(drawn.grid, a["grids"][env].astype(bool)):
            raise ValueError(f"environment seed {int(a['env_seeds'][env])} no longer draws its stored grid")
        drawn.b0, drawn.start, drawn.noise = drawn.b0[which], drawn.start[which], drawn.noise[which]
        envs.append(drawn)
    return stack_episodes(envs)
