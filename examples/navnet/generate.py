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
SHA-256 and records the config of the command. A rerun first checks what the directory holds:
a shard that is corrupted or truncated (its checksum, or its zip CRC-32s where no manifest
lists it) is regenerated; a shard or manifest made with other settings is refused, however the
directory got into that state; temporary files of interrupted runs are removed.

With ``--learner`` the episodes are driven by a trained network instead (``data/dagger.py``): every
episode is kept, and the shards store the expert's action at each visited state as the label.

The options are the fields of :class:`~examples.navnet.data.generate_dataset.GenerateConfig`, and the work
is :func:`~examples.navnet.data.generate_dataset.run` (the workers in ``data/generation.py``, the resume
checks and ``--merge`` in ``data/manifests.py``); this file is the command line around them.
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

from examples.common.cli import run_cli
from examples.common.config_cli import ConfigError, build_parser as parser_of, parse_config
from examples.navnet.data.generate_dataset import GenerateConfig, run

__all__ = ["main", "build_parser"]

PROG = "python -m examples.navnet.generate"


def build_parser():
    """The command-line interface: one option per field of :class:`GenerateConfig`."""
    parser = parser_of(GenerateConfig, prog=PROG, description=GenerateConfig.__doc__)
    parser.epilog = ("Rerun the same command to resume an interrupted generation. "
                     "Merge --shard parts with: --merge OUT PART_DIR [PART_DIR ...].")
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the CLI (returns the exit status)."""
    parser = build_parser()
    config = parse_config(parser, GenerateConfig, argv)
    try:
        run(config)
    except ConfigError as err:
        parser.error(str(err))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG))
