"""Reading a demonstration dataset for training: one ``Dataset`` item per kept trajectory, and batching.

The files are those of :mod:`examples.navnet.data.shards` (``generate`` writes them).
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from examples.common.integrity import DataError
from examples.navnet.data.shards import read_manifest

__all__ = ["TrajectoryDataset", "collate_trajectories"]


class TrajectoryDataset(Dataset):
    """Kept expert trajectories of a dataset directory, one item per trajectory.

    Shards are opened lazily (per process, so ``DataLoader`` workers each open their own
    handles); a trajectory's step arrays come from a per-shard cache and its images member is
    inflated only when the item is read.

    Args:
        root: directory written by ``examples.navnet.generate`` (with ``manifest.json``).

    Items are dicts: "map" float32 ``(M, N)``; "goal" float32 ``(M, N)`` one-hot;
    "observations" float32 ``(T, 9)``; "actions" int64 ``(T,)`` (executed); "labels" int64
    ``(T,)`` (the training target: the expert's actions; equal to "actions" in expert
    demonstrations); "poses" int64 ``(T, 3)``;
    "images" uint8 ``(T, 60, 80, 3)`` (only when the dataset stores images); "seed" int;
    "attempt" int; "task" str.
    """

    def __init__(self, root) -> None:
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        self.task = self.manifest["task"]
        self.has_images = bool(self.manifest.get("images", False))
        self._files = [self.root / s["file"] for s in self.manifest["shards"]]
        counts = np.array([s["kept"] for s in self.manifest["shards"]], dtype=np.int64)
        self._starts = np.concatenate([[0], np.cumsum(counts)])
        self._handles: dict[int, object] = {}
        self._arrays: dict[int, dict] = {}
        self._pid = os.getpid()

    def __len__(self) -> int:
        return int(self._starts[-1])

    def _shard(self, s: int):
        if self._pid != os.getpid():  # forked into a DataLoader worker: do not share handles
            self._handles, self._arrays, self._pid = {}, {}, os.getpid()
        if s not in self._handles:
            try:
                z = np.load(self._files[s])
                arrays = {
                    k: z[k]
                    for k in ("env_seeds", "env_maps", "env_goals", "traj_env", "traj_attempt", "offsets", "observations", "actions", "poses")
                }
                arrays["labels"] = z["labels"] if "labels" in z.files else arrays["actions"]
            except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as err:
                raise DataError(f"{self._files[s]} is not a readable shard ({type(err).__name__}: {err})") from None
            self._handles[s], self._arrays[s] = z, arrays
            if len(self._arrays[s]["traj_env"]) != self.manifest["shards"][s]["kept"]:
                raise ValueError(f"{self._files[s]} does not match the manifest (rebuild it with generate --merge)")
        return self._handles[s], self._arrays[s]

    def __getitem__(self, index: int) -> dict:
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"index {index} out of range for a dataset of {n} trajectories")
        index = int(index) % n
        s = int(np.searchsorted(self._starts, index, side="right") - 1)
        k = index - int(self._starts[s])
        z, a = self._shard(s)
        e = int(a["traj_env"][k])
        lo, hi = int(a["offsets"][k]), int(a["offsets"][k + 1])
        floor = a["env_maps"][e].astype(np.float32)
        goal = np.zeros_like(floor)
        goal[tuple(a["env_goals"][e])] = 1.0
        item = {
            "map": floor,
            "goal": goal,
            "observations": a["observations"][lo:hi].astype(np.float32),
            "actions": a["actions"][lo:hi].astype(np.int64),
            "labels": a["labels"][lo:hi].astype(np.int64),
            "poses": a["poses"][lo:hi].astype(np.int64),
            "seed": int(a["env_seeds"][e]),
            "attempt": int(a["traj_attempt"][k]),
            "task": self.task,
        }
        if self.has_images:
            try:
                item["images"] = z[f"images_{k}"]
            except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as err:
                raise DataError(f"{self._files[s]}: images of trajectory {k} unreadable ({type(err).__name__}: {err})") from None
        return item

    def __getstate__(self):  # picklable for spawn-based DataLoader workers
        state = dict(self.__dict__)
        state["_handles"], state["_arrays"] = {}, {}
        return state


def collate_trajectories(items: Sequence[dict]) -> dict:
    """Pad trajectories to the longest one and stack them.

    Args:
        items: dataset items (see ``TrajectoryDataset``).

    Returns:
        dict of tensors: "map", "goal" ``(B, M, N)`` float32; "observations" ``(B, T, 9)``;
        "actions" ``(B, T)`` int64; "labels" ``(B, T)`` int64 (the items' "labels", else their
        actions); "poses" ``(B, T, 3)`` int64; "images" ``(B, T, 60, 80, 3)``
        uint8 (when the items have images); "mask" ``(B, T)`` bool (True on real steps);
        "lengths" ``(B,)`` int64; "seed" ``(B,)`` int64; "task": list of str. Padded steps are 0.

    Example:
        >>> a = {"map": np.zeros((2, 2), np.float32), "goal": np.zeros((2, 2), np.float32),
        ...      "observations": np.ones((2, 9), np.float32), "actions": np.array([1, 2]),
        ...      "poses": np.zeros((2, 3), np.int64), "seed": 0, "task": "grid"}
        >>> b = dict(a, actions=np.array([3]), observations=np.ones((1, 9), np.float32), poses=np.zeros((1, 3), np.int64), seed=1)
        >>> batch = collate_trajectories([a, b])
        >>> batch["actions"].tolist(), batch["mask"].tolist()
        ([[1, 2], [3, 0]], [[True, True], [True, False]])
    """
    items = list(items)
    if not items:
        raise ValueError("items must contain at least one trajectory")
    lengths = torch.tensor([len(it["actions"]) for it in items], dtype=torch.int64)
    t_max = int(lengths.max())

    def pad(key, dtype):
        first = np.asarray(items[0][key])
        out = torch.zeros((len(items), t_max, *first.shape[1:]), dtype=dtype)
        for b, it in enumerate(items):
            x = torch.as_tensor(np.asarray(it[key]))
            out[b, : len(x)] = x.to(dtype)
        return out

    batch = {
        "map": torch.stack([torch.as_tensor(it["map"], dtype=torch.float32) for it in items]),
        "goal": torch.stack([torch.as_tensor(it["goal"], dtype=torch.float32) for it in items]),
        "observations": pad("observations", torch.float32),
        "actions": pad("actions", torch.int64),
        "labels": pad("labels" if all("labels" in it for it in items) else "actions", torch.int64),
        "poses": pad("poses", torch.int64),
        "mask": torch.arange(t_max)[None, :] < lengths[:, None],
        "lengths": lengths,
        "seed": torch.tensor([int(it["seed"]) for it in items], dtype=torch.int64),
        "task": [it["task"] for it in items],
    }
    with_images = ["images" in it and len(it["images"]) > 0 for it in items]
    if any(with_images):
        if not all(with_images):
            raise ValueError("either all items or none must carry images")
        batch["images"] = pad("images", torch.uint8)
    return batch
