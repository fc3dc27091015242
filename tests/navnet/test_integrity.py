"""Bad data is never trained on: checksums, corrupt and truncated shards, incomplete datasets,
mixed settings, full disks, and one-line errors from the command-line tools."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from examples.navnet import data, generate, train
from examples.navnet.data import generation, provenance
from examples.navnet.data import generate_dataset
from examples.common import cli
from examples.common import integrity
from examples.common.integrity import DataError
from examples.navnet.training import checked_run

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[2]
ARGS = ["--task", "grid", "--envs", "4", "--trajectories", "2", "--envs-per-shard", "1", "--no-progress"]


@pytest.fixture(scope="module", autouse=True)
def fixed_code_version():
    """One source hash for the whole module (the sources may change while the tests run)."""
    version = provenance.code_version()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(generate_dataset, "code_version", lambda: version)
        yield


def counts(manifest):
    return manifest["counts"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory, fixed_code_version):
    root = tmp_path_factory.mktemp("ref")
    assert generate.main([*ARGS, "--out", str(root)]) == 0
    return root


@pytest.fixture
def dataset(reference, tmp_path):
    """A fresh copy of the reference dataset."""
    root = tmp_path / "D"
    shutil.copytree(reference, root)
    return root


def contents(root):
    out = {}
    for index, path in data.shard_files(root).items():
        with np.load(path) as z:
            out[index] = {k: z[k].copy() for k in z.files}
    return out


def flip_bytes(path: Path, count: int = 200) -> None:
    raw = bytearray(path.read_bytes())
    middle = len(raw) // 2
    for k in range(middle - count // 2, middle + count // 2):
        raw[k] ^= 0xFF
    path.write_bytes(bytes(raw))


def train_args(root, out, *extra):
    return ["--task", "grid", "--data", str(root), "--out", str(out), "--epochs", "1", "--planning-steps", "3",
            "--width", "0.25", "--batch-size", "3", "--threads", "1", "--no-progress", "--device", "cpu", *extra]


def python_m(module: str, *argv: str):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [os.environ.get("PYTHONPATH"), str(REPO)])),
           "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", module, *argv], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=300)


# ------------------------------------------------------------------ the manifest


def test_manifest_lists_every_shards_checksum_and_settings(reference):
    manifest = data.read_manifest(reference)
    for entry in manifest["shards"]:
        path = reference / entry["file"]
        assert entry["sha256"] == integrity.sha256_file(path) and entry["bytes"] == path.stat().st_size
        assert entry["settings"]["trajectories"] == 2 and entry["settings"]["task"] == "grid"
        assert entry["settings"]["code_version"] == manifest["code_version"]["source_sha256"]
        assert data.read_shard_meta(path)["settings"] == entry["settings"]  # the shard records them too
    assert data.verify_dataset(reference) == (manifest, [])


def test_sha256_is_streamed_and_equals_hashlib(tmp_path):
    import hashlib

    path = tmp_path / "x"
    path.write_bytes(os.urandom(3 * 1024 + 5))
    assert integrity.sha256_file(path, chunk_size=1024) == hashlib.sha256(path.read_bytes()).hexdigest()


# ------------------------------------------------------------------ 1. corrupt and truncated shards


def test_corrupt_shard_is_named_before_training(dataset, tmp_path):
    flip_bytes(data.shard_path(dataset, 2))
    with pytest.raises(DataError, match=r"shard-000002\.npz is corrupted: its SHA-256"):
        data.verify_dataset(dataset)
    out = tmp_path / "run"
    with pytest.raises(DataError, match=r"shard-000002\.npz is corrupted"):
        train.main(train_args(dataset, out))
    assert not out.exists()  # refused before any work


def test_truncated_shard_is_named_before_training(dataset, tmp_path):
    path = data.shard_path(dataset, 1)
    path.write_bytes(path.read_bytes()[:300])
    with pytest.raises(DataError, match=r"shard-000001\.npz is truncated or was replaced: 300 bytes"):
        train.main(train_args(dataset, tmp_path / "run"))
    path.unlink()
    with pytest.raises(DataError, match=r"shard-000001\.npz is missing"):
        data.verify_dataset(dataset)


@pytest.mark.parametrize("damage", ["flip", "truncate"])
@pytest.mark.parametrize("manifest", ["kept", "deleted"])
def test_generate_regenerates_a_corrupt_or_truncated_shard(dataset, reference, capsys, damage, manifest):
    path = data.shard_path(dataset, 1)
    if damage == "flip":
        flip_bytes(path)
    else:
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    if manifest == "deleted":  # no checksum to compare with: the zip CRC-32s catch it
        (dataset / data.MANIFEST).unlink()
    intact = data.shard_path(dataset, 0).stat().st_mtime_ns
    assert generate.main([*ARGS, "--out", str(dataset)]) == 0
    err = capsys.readouterr().err
    assert "shard-000001.npz" in err and "regenerating it" in err
    assert data.shard_path(dataset, 0).stat().st_mtime_ns == intact  # intact shards are kept
    ref = contents(reference)
    got = contents(dataset)
    assert sorted(got) == sorted(ref)
    for index in ref:
        for key in ref[index]:
            np.testing.assert_array_equal(got[index][key], ref[index][key])
    manifest_now, _ = data.verify_dataset(dataset)
    assert manifest_now["complete"] and counts(manifest_now) == counts(data.read_manifest(reference))


def test_merge_refuses_a_corrupt_part(tmp_path):
    part = tmp_path / "p0"
    assert generate.main([*ARGS, "--shard", "0/2", "--out", str(part)]) == 0
    flip_bytes(data.shard_path(part, 2))
    with pytest.raises(SystemExit):
        generate.main(["--merge", str(tmp_path / "merged"), str(part)])


def test_dataset_names_an_unreadable_shard_while_reading(dataset):
    ds = data.TrajectoryDataset(dataset)  # no verification: the reader still names the file
    data.shard_path(dataset, 0).write_bytes(b"not a zip")
    with pytest.raises(DataError, match=r"shard-000000\.npz is not a readable shard"):
        ds[0]


# ------------------------------------------------------------------ 2. incomplete datasets


def incomplete(root: Path, keep: int) -> None:
    """Make ``root`` look like a generation killed after ``keep`` shards."""
    manifest = json.loads((root / data.MANIFEST).read_text())
    for entry in manifest["shards"][keep:]:
        (root / entry["file"]).unlink()
    manifest["shards"] = manifest["shards"][:keep]
    manifest["counts"]["kept"] = sum(e["kept"] for e in manifest["shards"])
    manifest["complete"] = False
    (root / data.MANIFEST).write_text(json.dumps(manifest))


def test_incomplete_dataset_is_refused_unless_allowed(dataset, tmp_path, monkeypatch):
    incomplete(dataset, 2)
    with pytest.raises(DataError, match=r"incomplete dataset \(2 shards listed.*--allow-incomplete"):
        train.main(train_args(dataset, tmp_path / "run"))
    calls = []
    monkeypatch.setattr(checked_run, "train", lambda config: calls.append(config) or {})
    train.main(train_args(dataset, tmp_path / "run", "--allow-incomplete"))
    assert len(calls) == 1


def test_incomplete_dataset_warns_when_allowed(dataset, tmp_path, monkeypatch, capsys):
    incomplete(dataset, 2)
    monkeypatch.setattr(checked_run, "train", lambda config: {})
    train.main(train_args(dataset, tmp_path / "run", "--allow-incomplete"))
    err = capsys.readouterr().err
    assert "[train] warning:" in err and "is an incomplete dataset (2 shards listed); using it as it is" in err


def test_empty_incomplete_dataset_says_so(dataset, tmp_path):
    incomplete(dataset, 0)
    with pytest.raises(DataError, match="incomplete dataset"):
        train.main(train_args(dataset, tmp_path / "run"))
    with pytest.raises(DataError, match="its manifests list no shards or no kept trajectories"):
        train.main(train_args(dataset, tmp_path / "run", "--allow-incomplete"))


# ------------------------------------------------------------------ 3. mixed settings


def test_other_settings_in_a_part_run_are_refused(tmp_path, capsys):
    one = [*ARGS[:5], "1", *ARGS[6:]]  # --trajectories 1
    assert generate.main([*one, "--out", str(tmp_path)]) == 0
    with pytest.raises(SystemExit):
        generate.main([*ARGS, "--shard", "0/2", "--out", str(tmp_path)])
    assert "manifest.json differs in ['trajectories']" in capsys.readouterr().err


def test_other_settings_without_a_manifest_are_refused(tmp_path, capsys):
    one = [*ARGS[:5], "1", *ARGS[6:]]
    assert generate.main([*one, "--out", str(tmp_path)]) == 0
    (tmp_path / data.MANIFEST).unlink()
    with pytest.raises(SystemExit):
        generate.main([*ARGS[:5], "3", *ARGS[6:], "--out", str(tmp_path)])
    assert "shard-000000.npz was generated with other settings (differ in ['trajectories'])" in capsys.readouterr().err


def test_shards_without_settings_are_not_reused(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(generation, "write_shard", lambda *a, settings=None, **k: DATA_WRITE_SHARD(*a, **k))
    assert generate.main([*ARGS, "--out", str(tmp_path)]) == 0
    monkeypatch.undo()
    (tmp_path / data.MANIFEST).unlink()
    with pytest.raises(SystemExit):
        generate.main([*ARGS, "--out", str(tmp_path)])
    assert "records no generation settings" in capsys.readouterr().err


DATA_WRITE_SHARD = data.write_shard


def test_a_manifest_that_misdescribes_its_shards_is_refused(dataset, tmp_path):
    manifest = json.loads((dataset / data.MANIFEST).read_text())
    manifest["trajectories"] = 3  # claims another setting than its shards were made with
    (dataset / data.MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(DataError, match=r"shard-000000\.npz was generated with other settings .* \['trajectories'\]"):
        train.main(train_args(dataset, tmp_path / "run"))


def test_manifest_without_checksums_is_verified_by_zip_crc(dataset):
    manifest = json.loads((dataset / data.MANIFEST).read_text())
    for entry in manifest["shards"]:
        del entry["sha256"], entry["settings"]
    (dataset / data.MANIFEST).write_text(json.dumps(manifest))
    _, warnings = data.verify_dataset(dataset)
    assert any("records no shard checksums" in w and "CRC-32" in w for w in warnings)
    flip_bytes(data.shard_path(dataset, 3))
    with pytest.raises(DataError, match=r"shard-000003\.npz is (corrupted|truncated or corrupted)"):
        data.verify_dataset(dataset)


# ------------------------------------------------------------------ 4. full disk, temporary files


def test_full_disk_leaves_no_temporary_file(tmp_path, reference, monkeypatch, capsys):
    out = tmp_path / "D"
    savez = data.shards._savez
    writes = []

    def disk_full(fh, arrays):
        writes.append(1)
        if len(writes) == 3:
            fh.write(b"x" * 1000)
            raise OSError(errno.ENOSPC, "No space left on device")
        savez(fh, arrays)

    monkeypatch.setattr(data.shards, "_savez", disk_full)
    assert cli.run_cli(generate.main, "generate", [*ARGS, "--out", str(out)]) == cli.EXIT_FAILURE
    err = capsys.readouterr().err
    assert err.strip().splitlines() == ["generate: error: [Errno 28] No space left on device"]
    assert not list((out / data.SHARD_DIR).glob(".*tmp*"))
    assert data.read_manifest(out)["complete"] is False and len(data.read_manifest(out)["shards"]) == 2
    monkeypatch.setattr(data.shards, "_savez", savez)
    stale = data.shard_path(out, 3).with_name(".shard-000003.npz.tmp-99999")  # left by a killed run
    stale.write_bytes(b"partial")
    assert generate.main([*ARGS, "--out", str(out)]) == 0
    assert not stale.exists()
    assert counts(data.verify_dataset(out)[0]) == counts(data.read_manifest(reference))


# ------------------------------------------------------------------ one-line errors from the tools


def test_train_cli_reports_bad_data_in_one_line(dataset, tmp_path):
    flip_bytes(data.shard_path(dataset, 1))
    result = python_m("examples.navnet.train", *train_args(dataset, tmp_path / "run"))
    assert result.returncode == cli.EXIT_FAILURE
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m examples.navnet.train: error: ")
    assert "shard-000001.npz is corrupted" in lines[0]


def test_run_cli_turns_expected_failures_into_exit_statuses(capsys):
    def interrupted(argv):
        raise KeyboardInterrupt

    def bad_data(argv):
        raise DataError("D/shards/shard-000001.npz is corrupted")

    def bug(argv):
        raise ZeroDivisionError("a bug keeps its traceback")

    assert cli.run_cli(interrupted, "tool") == cli.EXIT_INTERRUPTED
    assert capsys.readouterr().err == "tool: interrupted\n"
    assert cli.run_cli(bad_data, "tool") == cli.EXIT_FAILURE
    assert capsys.readouterr().err == "tool: error: D/shards/shard-000001.npz is corrupted\n"
    with pytest.raises(ZeroDivisionError):
        cli.run_cli(bug, "tool")
    assert cli.run_cli(lambda argv: {"summary": 1}, "tool") == 0


def test_pipeline_generates_again_over_a_corrupt_shard(dataset, capsys):
    from examples.common.config_cli import build_parser, parse_config
    from examples.navnet.data.generate_dataset import GenerateConfig, dataset_complete

    args = [*ARGS, "--split", "train", "--max-steps", "100", "--out", str(dataset)]
    config = parse_config(build_parser(GenerateConfig, prog="generate"), GenerateConfig, args)
    assert dataset_complete(config)
    flip_bytes(data.shard_path(dataset, 0))
    assert not dataset_complete(config)
    assert "shard-000000.npz is corrupted" in capsys.readouterr().err
    assert generate.main(args) == 0 and dataset_complete(config)


def test_a_shard_of_another_block_is_refused(dataset, capsys):
    shutil.copyfile(data.shard_path(dataset, 0), data.shard_path(dataset, 1))  # same settings, other seeds
    (dataset / data.MANIFEST).unlink()
    with pytest.raises(SystemExit):
        generate.main([*ARGS, "--out", str(dataset)])
    assert "shard-000001.npz holds the seeds [0, 1], not its block [1, 2]" in capsys.readouterr().err


@pytest.mark.slow
def test_ctrl_c_in_generate_is_one_line_and_leaves_a_consistent_directory(tmp_path):
    import signal
    import time

    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [os.environ.get("PYTHONPATH"), str(REPO)])),
           "OMP_NUM_THREADS": "1"}
    out = tmp_path / "D"
    cmd = [sys.executable, "-m", "examples.navnet.generate", "--task", "grid", "--envs", "2000", "--trajectories", "1",
           "--envs-per-shard", "1", "--no-progress", "--out", str(out)]
    # A job started in the background of a non-interactive shell inherits SIGINT ignored, and Python then
    # installs no KeyboardInterrupt handler: restore the default so the test sees what a terminal's Ctrl-C does.
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.time() + 120
        while not data.shard_path(out, 1).exists() and proc.poll() is None and time.time() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == cli.EXIT_INTERRUPTED
    assert err.strip() == "python -m examples.navnet.generate: interrupted"
    assert not list((out / data.SHARD_DIR).glob(".*tmp*"))
    manifest = data.read_manifest(out)
    assert manifest["complete"] is False and len(manifest["shards"]) == len(data.shard_files(out)) >= 2
    with pytest.raises(DataError, match=r"is an incomplete dataset \(\d+ shards listed; its manifest says "
                                         r"\"complete\": false\)"):
        data.verify_dataset(out)
