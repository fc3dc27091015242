"""NavNet's demonstration data: the shard store, the training dataset, DAgger labels.

The seed ranges of train, val and test are :mod:`examples.common.splits`'.

- :mod:`~examples.navnet.data.shards`: the files (shards of trajectories, on :mod:`examples.common.shards`' store).
- :mod:`~examples.navnet.data.generate_dataset`: the generation stage, ``GenerateConfig``, ``run(config)`` and
  ``dataset_complete(config)`` (``python -m examples.navnet.generate`` is its command line).
- :mod:`~examples.navnet.data.generation`: the workers, one seed block of expert demonstrations each.
- :mod:`~examples.navnet.data.manifests`: what a rerun may keep, the parts' manifests and their merge.
- :mod:`~examples.navnet.data.dataset`: ``TrajectoryDataset`` and batching for training.
- :mod:`~examples.navnet.data.dagger`: a learner drives, the expert labels (``generate --learner``): the rollout shards.
- :mod:`~examples.navnet.data.provenance`: what a dataset records about the code and checkpoint that made it.
"""

from examples.common.integrity import DataError
from examples.common.shards import (
    FORMAT_VERSION,
    MANIFEST,
    SHARD_DIR,
    complete_shards,
    read_shard_meta,
    shard_files,
    shard_path,
    shard_settings_mismatch,
    write_manifest,
)

from .dataset import TrajectoryDataset, collate_trajectories
from .shards import read_manifest, verify_dataset, write_shard

__all__ = [
    "FORMAT_VERSION",
    "MANIFEST",
    "SHARD_DIR",
    "DataError",
    "TrajectoryDataset",
    "collate_trajectories",
    "complete_shards",
    "read_manifest",
    "read_shard_meta",
    "shard_files",
    "shard_path",
    "shard_settings_mismatch",
    "verify_dataset",
    "write_manifest",
    "write_shard",
]
