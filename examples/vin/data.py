"""Grid-world demonstrations: generated in seed blocks, stored as shards, read into memory.

A dataset directory (written by ``python -m examples.vin.generate``) is the shared store of
:mod:`examples.common.shards`: ``manifest.json`` (kind ``"vin-gridworld"``, the
:class:`~examples.vin.gridworld.GridworldConfig`, split, seeds) and ``shards/shard-NNNNNN.npz``
with members

* per map: ``seeds (E,) int64``, ``grids (E, M, M) uint8`` (1 = obstacle), ``goals (E, 2) int64``;
* per trajectory: ``traj_env (T,)`` (index into the maps), ``starts (T, 2)``, ``costs (T,)``
  (optimal path length), ``steps (T,)`` (moves);
* per sample (every position of a path but the goal): ``sample_env (S,)``, ``positions (S, 2)
  int16``, ``actions (S,) uint8`` (the expert's move there).

Seeds of the splits are disjoint: training maps ``[0, 1e6)``, validation ``[1e6, 2e6)``, test
``[2e6, 3e6)``.

Example:
    >>> import tempfile
    >>> from examples.vin.gridworld import GridworldConfig
    >>> root = tempfile.mkdtemp()
    >>> config = GridworldConfig.paper(8)
    >>> _ = write_block(root, 0, range(3), config)
    >>> _ = write_dataset_manifest(root, config, split="train", maps=3, maps_per_shard=3)
    >>> ds = GridworldDataset(root)
    >>> len(ds), ds.grids.shape
    (3, (3, 8, 8))
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch

from examples.common.integrity import DataError
from examples.common.shards import (
    read_json_manifest,
    shard_path,
    write_arrays_shard,
    write_manifest,
)
from examples.common.splits import split_seeds
from examples.vin.gridworld import GridworldConfig, sample_environment

__all__ = [
    "GOAL_VALUE",
    "KIND",
    "GridworldDataset",
    "check_one_size",
    "dataset_settings",
    "environment_arrays",
    "held_out",
    "network_inputs",
    "write_block",
    "write_dataset_manifest",
]

KIND = "vin-gridworld"
#: The arrays a dataset holds (see the module docstring).
MEMBERS = ("seeds", "grids", "goals", "traj_env", "starts", "costs", "steps", "sample_env", "positions", "actions")
#: The goal image holds this value at the goal (the reference data's reward prior).
GOAL_VALUE = 10.0


def dataset_settings(config: GridworldConfig, *, split: str, maps: int, maps_per_shard: int, first: int = 0) -> dict:
    """The settings a dataset is made with: recorded in its manifest and every shard, checked on resume."""
    return {"kind": KIND, "gridworld": config.to_dict(), "split": split, "first": int(first), "maps": int(maps),
            "maps_per_shard": int(maps_per_shard)}


def environment_arrays(seeds: Sequence[int], config: GridworldConfig) -> dict:
    """The shard members (see the module docstring) of the maps of ``seeds``."""
    envs = [sample_environment(int(s), config) for s in seeds]
    traj_env, starts, costs, steps, sample_env, positions, actions = [], [], [], [], [], [], []
    for e, env in enumerate(envs):
        for (path, acts), cost in zip(env.paths, env.costs):
            traj_env.append(e)
            starts.append(path[0])
            costs.append(cost)
            steps.append(len(acts))
            sample_env.append(np.full(len(acts), e))
            positions.append(path[:-1])
            actions.append(acts)
    return {
        "seeds": np.array([env.seed for env in envs], dtype=np.int64),
        "grids": np.stack([env.grid for env in envs]).astype(np.uint8),
        "goals": np.stack([env.goal for env in envs]).astype(np.int64),
        "traj_env": np.array(traj_env, dtype=np.int64),
        "starts": np.stack(starts).astype(np.int64),
        "costs": np.array(costs, dtype=np.float64),
        "steps": np.array(steps, dtype=np.int64),
        "sample_env": np.concatenate(sample_env).astype(np.int64),
        "positions": np.concatenate(positions).astype(np.int16),
        "actions": np.concatenate(actions).astype(np.uint8),
    }


def write_block(root, index: int, seeds: Sequence[int], config: GridworldConfig, settings: dict | None = None) -> dict:
    """Draw the maps of ``seeds`` and their demonstrations; write shard ``index`` atomically."""
    seeds = [int(s) for s in seeds]
    arrays = environment_arrays(seeds, config)
    meta = {"block": [min(seeds), max(seeds) + 1], "envs": len(seeds), "attempted": len(arrays["steps"]),
            "kept": len(arrays["steps"]), "dropped": 0, "steps": int(arrays["steps"].sum())}
    return write_arrays_shard(root, index, arrays, meta, settings=settings)


def write_dataset_manifest(root, config: GridworldConfig, *, split: str, maps: int, maps_per_shard: int,
                           first: int = 0, complete: bool = True, **extra) -> dict:
    """Write ``manifest.json`` from the settings and the shards present (``complete``: all of them are)."""
    Path(root).mkdir(parents=True, exist_ok=True)
    settings = dataset_settings(config, split=split, maps=maps, maps_per_shard=maps_per_shard, first=first)
    return write_manifest(root, {**settings, "complete": bool(complete), "expert": "shortest path (scipy dijkstra)",
                                 **extra})


class GridworldDataset:
    """All maps and demonstrations of a dataset directory, in memory (5,000 28x28 maps are 4 MB).

    The dataset is verified first (complete, every shard's SHA-256 as its manifest records it).

    Args:
        root: directory with ``manifest.json``.
        limit: at most this many maps (the first by seed), e.g. a validation subset.

    Attributes:
        config: the :class:`~examples.vin.gridworld.GridworldConfig`.
        seeds, grids, goals: per map; ``traj_env``, ``starts``, ``costs``, ``steps``: per
        trajectory; ``sample_env``, ``positions``, ``actions``: per sample (numpy arrays).
    """

    def __init__(self, root, *, limit: int | None = None, allow_incomplete: bool = False) -> None:
        self.root = Path(root)
        self.manifest = read_json_manifest(self.root, KIND, allow_incomplete=allow_incomplete)
        self.config = GridworldConfig(**self.manifest["gridworld"])
        parts = []
        for k in sorted(s["index"] for s in self.manifest["shards"]):
            with np.load(shard_path(self.root, k)) as z:
                parts.append({name: z[name] for name in z.files if name != "meta"})
        if not parts:
            raise ValueError(f"{root} holds no shards")
        self._set(parts, limit)

    @classmethod
    def from_arrays(cls, arrays: dict, config: GridworldConfig) -> GridworldDataset:
        """A dataset of arrays made by :func:`environment_arrays` (no directory), e.g. test maps drawn from seeds."""
        obj = cls.__new__(cls)
        obj.root, obj.manifest, obj.config = None, None, config
        obj._set([arrays], None)
        return obj

    @classmethod
    def concatenate(cls, datasets: Sequence[GridworldDataset], *, what: str = "the datasets") -> GridworldDataset:
        """The maps of ``datasets`` one after another, e.g. two map distributions trained as one set.

        The maps must have one size (:func:`check_one_size`, naming ``what``); the others may be
        drawn otherwise, and ``config`` is the first one's. A single dataset is returned as it is.
        """
        check_one_size(datasets, what)
        if len(datasets) == 1:
            return datasets[0]
        obj = cls.__new__(cls)
        obj.root, obj.manifest, obj.config = None, None, datasets[0].config
        obj._set([{key: getattr(d, key) for key in MEMBERS} for d in datasets], None)
        return obj

    def _set(self, parts: list, limit: int | None) -> None:
        base = np.cumsum([0] + [len(p["seeds"]) for p in parts])[:-1]
        cat = lambda key: np.concatenate([p[key] for p in parts])  # noqa: E731
        for key in ("seeds", "grids", "goals", "starts", "costs", "steps", "positions", "actions"):
            setattr(self, key, cat(key))
        self.traj_env = np.concatenate([p["traj_env"] + b for p, b in zip(parts, base)])
        self.sample_env = np.concatenate([p["sample_env"] + b for p, b in zip(parts, base)])
        if limit is not None and limit < len(self.seeds):
            keep = np.sort(np.argsort(self.seeds, kind="stable")[:limit])
            self._restrict(keep)

    def _restrict(self, keep: np.ndarray) -> None:
        new_index = np.full(len(self.seeds), -1)
        new_index[keep] = np.arange(len(keep))
        for key in ("seeds", "grids", "goals"):
            setattr(self, key, getattr(self, key)[keep])
        t = new_index[self.traj_env] >= 0
        s = new_index[self.sample_env] >= 0
        for key in ("starts", "costs", "steps"):
            setattr(self, key, getattr(self, key)[t])
        for key in ("positions", "actions"):
            setattr(self, key, getattr(self, key)[s])
        self.traj_env = new_index[self.traj_env[t]]
        self.sample_env = new_index[self.sample_env[s]]

    def __len__(self) -> int:
        return len(self.seeds)

    @property
    def num_samples(self) -> int:
        return len(self.actions)

    def batches(self, maps_per_batch: int, *, rng: np.random.Generator | None = None) -> Iterator[dict]:
        """Batches of ``maps_per_batch`` maps with all their samples (shuffled by ``rng`` if given).

        Value iteration runs once per map, and every sample of the map reads its result: the
        same loss as one sample per map copy, at a fraction of the cost (the reference's
        "state batches").

        Yields:
            dict of tensors: "grids" float32 ``(E, M, M)``, "goals" ``(E, 2)``, "sample_env" ``(S,)``
            (index into the batch's maps), "positions" ``(S, 2)``, "actions" ``(S,)`` int64.
        """
        order = np.arange(len(self)) if rng is None else rng.permutation(len(self))
        by_env = np.argsort(self.sample_env, kind="stable")
        bounds = np.searchsorted(self.sample_env[by_env], np.arange(len(self) + 1))
        for lo in range(0, len(order), maps_per_batch):
            maps = order[lo:lo + maps_per_batch]
            rows = [by_env[bounds[e]:bounds[e + 1]] for e in maps]
            local = np.concatenate([np.full(len(r), i) for i, r in enumerate(rows)])
            rows = np.concatenate(rows)
            yield {
                "grids": torch.from_numpy(self.grids[maps].astype(np.float32)),
                "goals": torch.from_numpy(self.goals[maps]),
                "sample_env": torch.from_numpy(local),
                "positions": torch.from_numpy(self.positions[rows].astype(np.int64)),
                "actions": torch.from_numpy(self.actions[rows].astype(np.int64)),
            }


def check_one_size(datasets: Sequence[GridworldDataset], what: str) -> None:
    """DataError unless ``datasets`` (at least one) hold maps of one size; the message names ``what`` and each size."""
    if not datasets:
        raise ValueError(f"{what}: no dataset given")
    sizes = [d.config.size for d in datasets]
    if len(set(sizes)) > 1:
        found = ", ".join(f"{s}x{s} in {d.root or 'memory'}" for s, d in zip(sizes, datasets))
        raise DataError(f"{what} hold maps of different sizes ({found}): one network trains on one map size")


def network_inputs(grids: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """VIN's input image ``(E, 2, M, M)``: the obstacle map and the goal image (``GOAL_VALUE`` at the goal)."""
    goal_image = torch.zeros_like(grids)
    goal_image[torch.arange(len(goals)), goals[:, 0], goals[:, 1]] = GOAL_VALUE
    return torch.stack([grids, goal_image], 1)


def held_out(config: GridworldConfig, maps: int, *, split: str = "test", first: int = 0) -> GridworldDataset:
    """The first ``maps`` maps of ``split`` drawn from their seeds, in memory (what a generated dataset holds)."""
    if maps < 1:
        raise ValueError(f"maps must be >= 1, got {maps}")
    return GridworldDataset.from_arrays(environment_arrays(split_seeds(split, maps, first), config), config)
