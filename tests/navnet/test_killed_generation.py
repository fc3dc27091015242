"""A NavNet generation killed without warning (``kill -9``) leaves a manifest that lists the shards it wrote."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from examples.navnet.data import verify_dataset

ROOT = Path(__file__).resolve().parents[2]

# Generates 3 one-environment shards of the grid task and is killed by SIGKILL as the
# second begins: no except or finally clause runs, as with kill -9 from outside.
_KILLED_RUN = """
import os, signal, sys
from examples.navnet.data import generate_dataset, generation
written = []
real = generation.generate_block
def block_then_die(job):
    if written:
        os.kill(os.getpid(), signal.SIGKILL)
    written.append(job["index"])
    return real(job)
generate_dataset.generate_block = block_then_die
generate_dataset.run(generate_dataset.GenerateConfig(task="grid", envs=3, trajectories=1, envs_per_shard=1,
                                                  split="val", out=sys.argv[1], no_progress=True))
"""


def test_a_killed_generation_lists_the_shards_it_wrote(tmp_path):
    out = tmp_path / "grid"
    done = subprocess.run([sys.executable, "-c", _KILLED_RUN, str(out)], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == -9, done.stderr
    shards = sorted(p.name for p in (out / "shards").glob("shard-*.npz"))
    manifest = json.loads((out / "manifest.json").read_text())
    assert shards == ["shard-000000.npz"]
    assert [Path(s["file"]).name for s in manifest["shards"]] == shards and manifest["complete"] is False
    # what train's advice (--allow-incomplete) then reads: the trajectories of that shard
    checked, _ = verify_dataset(out, allow_incomplete=True)
    assert checked["counts"]["kept"] == 1
