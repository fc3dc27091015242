"""The VIN example end to end at tiny scale (generate, train with exact resume, evaluate, release, load), and the shipped weights."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from examples.common.config_cli import parse_config
from examples.common.integrity import CheckpointError, DataError
from examples.vin import evaluate, generate, pretrained, release, train
from examples.vin.data import GridworldDataset, held_out
from examples.vin.gridworld import GridworldConfig
from examples.vin.metrics import measure, success_by_length


def test_generation_resumes_byte_identically_and_refuses_other_settings(tiny_data, tmp_path):
    shards = sorted((tiny_data / "train" / "shards").glob("*.npz"))
    assert len(shards) == 3
    copy = tmp_path / "train"
    args = [str(copy), "--size", "8", "--split", "train", "--maps", "24", "--maps-per-shard", "8", "--quiet"]
    assert generate.main(args) == 0
    (copy / "shards" / shards[1].name).unlink()
    (copy / "shards" / shards[2].name).write_bytes(b"truncated")
    assert generate.main(args) == 0
    for s in shards:
        assert (copy / "shards" / s.name).read_bytes() == s.read_bytes()
    with pytest.raises(DataError, match=r"other settings \(trajectories\)"):  # the field, not the config holding it
        generate.generate(copy, GridworldConfig.paper(8, trajectories=3), split="train", maps=24, maps_per_shard=8)


def test_generate_writes_a_named_distribution(tmp_path):
    assert generate.main([str(tmp_path / "ref"), "--size", "8", "--split", "test", "--maps", "4",
                          "--distribution", "reference-test", "--quiet"]) == 0
    data = GridworldDataset(tmp_path / "ref")
    assert data.config == GridworldConfig.named("reference-test", 8)
    np.testing.assert_array_equal(data.grids, held_out(data.config, 4, split="test").grids)
    with pytest.raises(DataError, match="other settings"):  # another distribution into the same directory
        generate.main([str(tmp_path / "ref"), "--size", "8", "--split", "test", "--maps", "4", "--quiet"])


def test_dataset_batches_cover_every_sample_once(tiny_data):
    data = GridworldDataset(tiny_data / "train")
    seen = 0
    for batch in data.batches(5, rng=np.random.default_rng(0)):
        assert batch["grids"].shape[1:] == (8, 8) and int(batch["sample_env"].max()) < len(batch["grids"])
        free = batch["grids"][batch["sample_env"], batch["positions"][:, 0], batch["positions"][:, 1]]
        assert (free == 0).all()
        seen += len(batch["actions"])
    assert seen == data.num_samples == int(data.steps.sum())
    assert len(GridworldDataset(tiny_data / "train", limit=10)) == 10
    # a generated dataset holds what held_out draws from the same seeds
    again = held_out(data.config, 24, split="train")
    np.testing.assert_array_equal(again.grids, data.grids)
    np.testing.assert_array_equal(again.actions, data.actions)


def test_tiny_pipeline_with_exact_resume(tiny_data, tmp_path, capsys):
    common = [str(tiny_data / "train"), "--val", str(tiny_data / "val"), "--k", "4", "--l-h", "8", "--l-q", "4",
              "--lrs", "0.01,0.005", "--epochs-per-stage", "1", "--maps-per-batch", "6", "--quiet"]
    assert train.main(common + ["--out", str(tmp_path / "straight")]) == 0
    assert train.main(common + ["--out", str(tmp_path / "resumed"), "--max-minutes", "1e-9"]) == 0
    assert "stopping after epoch 1" in capsys.readouterr().out
    assert train.main(common + ["--out", str(tmp_path / "resumed")]) == 0
    assert "resuming" in capsys.readouterr().out
    a = torch.load(tmp_path / "straight" / "last.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "resumed" / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)  # the resumed run ends where the straight one does
    log = [json.loads(line) for line in (tmp_path / "resumed" / "log.jsonl").read_text().splitlines()]
    assert [row["epoch"] for row in log] == [1, 2] and [row["lr"] for row in log] == [0.01, 0.005]
    with pytest.raises(CheckpointError, match=r"other settings: --k 4 \(now 5\)"):
        train.train(parse_config(train.build_parser(), train.TrainConfig,
                                 common[:-1] + ["--out", str(tmp_path / "straight"), "--k", "5"]))

    out = tmp_path / "eval"
    assert evaluate.main(["--weights", str(tmp_path / "straight" / "best.pt"), "--data", str(tiny_data / "val"),
                          "--out", str(out)]) == 0
    rows = json.loads((out / "results.json").read_text())
    assert rows[0]["size"] == 8 and rows[0]["episodes"] > 0 and (out / "rollouts-8.png").stat().st_size > 1000

    folder = tmp_path / "shipped"
    assert release.main([str(tmp_path / "straight" / "best.pt"), "--name", "8", "--train", str(tiny_data / "train"),
                         "--val", str(tiny_data / "val"), "--run", str(tmp_path / "straight"), "--test-maps", "3",
                         "--regression-maps", "2", "--folder", str(folder)]) == 0
    card = pretrained.card("8", folder)
    assert card.results["test"]["maps"] == 3 and card.training["selected_epoch"] in (1, 2)
    net = pretrained.load("8", folder)
    assert torch.load(folder / "8.pt", weights_only=True).keys() == {"config", "state_dict"}
    regression = held_out(card.gridworld_config, 2, split="val")
    assert measure(net, regression)["episode_success"] == card.regression["episode_success"]
    weights = folder / card.file
    data = bytearray(weights.read_bytes())
    data[-1] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(pretrained.PretrainedError, match="corrupted"):
        pretrained.load("8", folder)
    with pytest.raises(pretrained.PretrainedError, match="no shipped policy"):
        pretrained.card("99", folder)


def test_training_refuses_test_data_for_selection(tiny_data, tmp_path):
    generate.main([str(tmp_path / "test"), "--size", "8", "--split", "test", "--maps", "2", "--quiet"])
    with pytest.raises(DataError, match="validation data only"):
        train.main([str(tiny_data / "train"), "--val", str(tmp_path / "test"), "--out", str(tmp_path / "r"), "--quiet"])


@pytest.mark.parametrize("argv, match", [
    (["--maps", "0"], "--maps"), (["--size", "10"], "--size"), (["--split", "dev"], "--split"),
    (["--distribution", "uniform"], "--distribution"),
])
def test_generate_refuses_bad_arguments(argv, match, tmp_path, capsys):
    with pytest.raises(SystemExit):
        generate.main([str(tmp_path / "x")] + argv)
    assert match in capsys.readouterr().err


def test_evaluate_needs_one_source(capsys):
    with pytest.raises(SystemExit):
        evaluate.main([])
    assert "either --pretrained" in capsys.readouterr().err


@pytest.mark.parametrize("name", pretrained.list())
def test_shipped_weights_reproduce_their_cards(name):
    card = pretrained.verify(name)
    data = torch.load(pretrained.FOLDER / card.file, map_location="cpu", weights_only=True)
    assert data["config"] == card.config
    net = pretrained.load(name)
    assert sum(p.numel() for p in net.parameters()) == card.parameters
    regression = held_out(card.gridworld_config, len(card.regression["seeds"]), split="val")
    assert regression.seeds.tolist() == card.regression["seeds"]
    result = measure(net, regression, keep_paths=True)
    assert result["episode_success"] == card.regression["episode_success"]
    assert [p.tolist() for p in result["paths"]] == card.regression["paths"]


def test_the_paper_sizes_ship():
    assert pretrained.list() == ["8", "16", "28"], "VIN weights for 8x8, 16x16 and 28x28 ship with the project"


def test_evaluate_by_distribution_path_length_and_planner(tmp_path, capsys):
    out = tmp_path / "lengths"
    assert evaluate.main(["--pretrained", "8", "--maps", "3", "--distribution", "project", "reference-paper",
                          "--tolerance", "1e-3", "--iterations", "50", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "0-9 moves" in printed and "fixed point (tol 0.001, at most 50)" in printed
    rows = json.loads((out / "results.json").read_text())
    assert [(r["distribution"], r["planner"]) for r in rows] == [
        ("project", "K = 10 (trained)"), ("project", "fixed point (tol 0.001, at most 50)"),
        ("reference-paper", "K = 10 (trained)"), ("reference-paper", "fixed point (tol 0.001, at most 50)")]
    net = pretrained.load("8")
    trained = measure(net, held_out(GridworldConfig.paper(8), 3))
    assert rows[0]["success"] == trained["success"] and rows[0]["episodes"] == trained["episodes"]
    for r in rows:
        assert sum(b["episodes"] for b in r["by_length"].values()) == r["episodes"]
    assert 1 <= rows[1]["planning"]["updates_max"] <= 50
    assert (out / "long-paths-8-reference-paper.png").stat().st_size > 1000
    # planner settings are chosen on the validation seeds' maps
    assert evaluate.main(["--pretrained", "8", "--maps", "2", "--split", "val", "--bins", "0,5",
                          "--out", str(out)]) == 0
    rows = json.loads((out / "results.json").read_text())
    val = measure(net, held_out(GridworldConfig.paper(8), 2, split="val"))
    assert rows[0]["success"] == val["success"] and list(rows[0]["by_length"]) == ["0-4", "5+"]


@pytest.mark.parametrize("argv, match", [
    (["--gamma", "0"], "--gamma"), (["--gamma", "1.5"], "--gamma"), (["--gamma", "soft"], "--gamma"),
    (["--bins", "5,10"], "--bins"), (["--bins", "0,10,5"], "--bins"), (["--tolerance", "0"], "--tolerance"),
    (["--iterations", "0"], "--iterations"), (["--distribution", "uniform"], "--distribution"),
    (["--split", "train"], "--split"),
])
def test_evaluate_refuses_bad_planning_flags(argv, match, capsys):
    with pytest.raises(SystemExit):
        evaluate.main(["--pretrained", "8"] + argv)
    assert match in capsys.readouterr().err


def test_evaluate_distribution_needs_shipped_networks(capsys, tmp_path):
    with pytest.raises(SystemExit):
        evaluate.main(["--weights", "w.pt", "--data", str(tmp_path), "--distribution", "project"])
    assert "--distribution applies to --pretrained" in capsys.readouterr().err


@given(st.lists(st.tuples(st.booleans(), st.integers(1, 80)), min_size=1, max_size=40))
def test_success_by_length_counts_every_episode_in_its_bin(episodes):
    success, steps = zip(*episodes)
    bins = success_by_length(success, steps, (0, 10, 20, 30, 40))
    assert list(bins) == ["0-9", "10-19", "20-29", "30-39", "40+"]
    for (label, b), lo, hi in zip(bins.items(), (0, 10, 20, 30, 40), (10, 20, 30, 40, 10**9)):
        inside = [s for s, n in episodes if lo <= n < hi]
        assert b["episodes"] == len(inside)
        assert b["success"] == (np.mean(inside) if inside else None)
