"""VIN trained on several dataset directories of one map size, and started from a trained network's weights."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from examples.common.checkpoints import save_checkpoint
from examples.common.cli import EXIT_FAILURE, run_cli
from examples.common.config_cli import parse_config, write_config
from examples.common.integrity import CheckpointError
from examples.vin import generate, pretrained, release, train
from examples.vin.data import GridworldDataset
from examples.vin.metrics import measure
from examples.vin.model import VIN, VINConfig

SMALL = ["--k", "4", "--l-h", "8", "--l-q", "4", "--maps-per-batch", "6", "--quiet"]


@pytest.fixture(scope="module")
def other_data(tmp_path_factory):
    """8x8 maps of the reference generator's test.py distribution (train and val), and 16x16 validation maps."""
    d = tmp_path_factory.mktemp("vin-other")
    for split, maps in (("train", 8), ("val", 4)):
        assert generate.main([str(d / split), "--size", "8", "--split", split, "--maps", str(maps),
                              "--distribution", "reference-test", "--quiet"]) == 0
    assert generate.main([str(d / "val16"), "--size", "16", "--split", "val", "--maps", "1", "--quiet"]) == 0
    return d


@pytest.fixture(scope="module")
def source_run(tiny_data, tmp_path_factory):
    """A one-epoch run on the tiny data: its best.pt and last.pt are weights to start from."""
    out = tmp_path_factory.mktemp("vin-source")
    assert train.main([str(tiny_data / "train"), "--val", str(tiny_data / "val"), "--out", str(out), "--lrs", "0.01",
                       "--epochs-per-stage", "1", *SMALL]) == 0
    return out


def _one_line_failure(main, argv, capsys) -> str:
    assert run_cli(main, "tool", argv) == EXIT_FAILURE
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1 and err.startswith("tool: error: "), err
    return err


def _weights(path) -> dict:
    data = torch.load(path, weights_only=True)
    return data["model"] if "model" in data else data["state_dict"]


def test_concatenated_datasets_hold_every_map_and_sample_once(tiny_data, other_data):
    a, b = GridworldDataset(tiny_data / "train"), GridworldDataset(other_data / "train")
    both = GridworldDataset.concatenate([a, b])
    assert len(both) == len(a) + len(b) and both.num_samples == a.num_samples + b.num_samples
    assert both.config == a.config and GridworldDataset.concatenate([a]) is a
    np.testing.assert_array_equal(both.grids, np.concatenate([a.grids, b.grids]))
    np.testing.assert_array_equal(both.sample_env[a.num_samples:], b.sample_env + len(a))
    seen = sum(len(batch["actions"]) for batch in both.batches(5, rng=np.random.default_rng(0)))
    assert seen == both.num_samples


def test_two_directories_train_as_one_set_with_exact_resume_and_pooled_validation(tiny_data, other_data, tmp_path,
                                                                                  capsys):
    vals = [str(tiny_data / "val"), str(other_data / "val")]
    common = [str(tiny_data / "train"), str(other_data / "train"), "--val", *vals, "--lrs", "0.01,0.005",
              "--epochs-per-stage", "1", *SMALL]
    assert train.main(common + ["--out", str(tmp_path / "straight")]) == 0
    assert train.main(common + ["--out", str(tmp_path / "resumed"), "--max-minutes", "1e-9"]) == 0
    assert train.main(common + ["--out", str(tmp_path / "resumed")]) == 0
    a, b = _weights(tmp_path / "straight" / "last.pt"), _weights(tmp_path / "resumed" / "last.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)  # the resumed run ends where the straight one does
    capsys.readouterr()

    log = [json.loads(line) for line in (tmp_path / "straight" / "log.jsonl").read_text().splitlines()]
    last = log[-1]
    assert list(last["val_success_by_data"]) == vals
    net = VIN(VINConfig(k=4, l_h=8, l_q=4))
    net.load_state_dict(a)
    each = [measure(net, GridworldDataset(v)) for v in vals]
    assert [last["val_success_by_data"][v] for v in vals] == [m["success"] for m in each]
    assert last["val_episodes"] == sum(m["episodes"] for m in each)  # pooled over every episode
    pooled = sum(m["success"] * m["episodes"] for m in each) / last["val_episodes"]
    assert last["val_success"] == pytest.approx(pooled)
    settings = torch.load(tmp_path / "straight" / "last.pt", weights_only=True)["settings"]
    assert settings["train"] == [str(tiny_data / "train"), str(other_data / "train")] and settings["val"] == vals

    folder = tmp_path / "shipped"
    assert release.main([str(tmp_path / "straight" / "best.pt"), "--name", "8", "--train", str(tiny_data / "train"),
                         str(other_data / "train"), "--val", *vals, "--run", str(tmp_path / "straight"),
                         "--test-maps", "2", "--regression-maps", "1", "--folder", str(folder)]) == 0
    card = pretrained.card("8", folder)
    assert [d["directory"] for d in card.training["data"]["val"]] == vals
    assert card.training["data"]["train"][1]["gridworld"]["generator"] == "reference"
    assert list(card.results["val_by_data"]) == vals
    assert card.results["val"]["episodes"] == last["val_episodes"]
    assert card.training["epochs"][-1]["val_success_by_data"] == last["val_success_by_data"]


def test_one_directory_records_its_settings_as_before(tiny_data, tmp_path):
    config = train.TrainConfig([tiny_data / "train"], val=(str(tiny_data / "val"),), out=tmp_path / "run")
    assert config.train == tiny_data / "train" and config.val == tiny_data / "val"
    settings = train._settings(config, VINConfig())
    assert settings["train"] == str(tiny_data / "train") and settings["init_weights"] is None


def test_directories_of_different_map_sizes_are_refused_in_one_line(tiny_data, other_data, tmp_path, capsys):
    out = tmp_path / "run"
    err = _one_line_failure(train.main, [str(tiny_data / "train"), str(other_data / "val16"), "--val",
                                         str(tiny_data / "val"), "--out", str(out), "--quiet"], capsys)
    assert "the train directories hold maps of different sizes" in err
    assert f"8x8 in {tiny_data / 'train'}, 16x16 in {other_data / 'val16'}" in err
    err = _one_line_failure(train.main, [str(tiny_data / "train"), "--val", str(tiny_data / "val"),
                                         str(other_data / "val16"), "--out", str(out), "--quiet"], capsys)
    assert "the --val directories hold maps of different sizes" in err and "16x16" in err
    err = _one_line_failure(train.main, [str(tiny_data / "train"), "--val", str(tiny_data / "val"),
                                         str(other_data / "train"), "--out", str(out), "--quiet"], capsys)
    assert f"--val {other_data / 'train'} holds 'train' maps" in err
    assert not out.exists(), "nothing is written before the data are checked"


@pytest.mark.parametrize("argv, message", [
    (["T", "T", "--val", "V", "--out", "O"], "train: each directory once, got T more than once"),
    (["T", "--val", "V", "W", "V", "--out", "O"], "--val: each directory once, got V more than once"),
])
def test_a_directory_given_twice_is_a_usage_error(argv, message, capsys):
    with pytest.raises(SystemExit) as info:
        train.main(argv)
    assert info.value.code == 2 and message in capsys.readouterr().err


def test_a_config_file_gives_several_directories(tmp_path):
    made = train.TrainConfig(train=["d/a", "d/b"], val=["v/a", "v/b"], out="runs/x", init_weights="w.pt", k=6)
    path = write_config(tmp_path / "run.json", made)
    assert json.loads(path.read_text())["train"] == ["d/a", "d/b"]
    parser = train.build_parser()
    assert parse_config(parser, train.TrainConfig, ["--config", str(path)]) == made
    config = parse_config(parser, train.TrainConfig, ["d/c", "--config", str(path)])
    assert str(config.train) == "d/c" and config.val_dirs == made.val_dirs


def test_the_first_forward_is_the_source_networks_at_the_same_k(tiny_data):
    source = pretrained.load("8")  # K = 10
    maps = GridworldDataset(tiny_data / "val")
    grids, goals = torch.from_numpy(maps.grids.astype(np.float32)), torch.from_numpy(maps.goals)
    for k in (10, 3):
        network = VINConfig(k=k, l_h=150, l_q=10)
        config = train.TrainConfig("t", val="v", out="o", k=k, init_weights=pretrained.FOLDER / "8.pt")
        net = train.build_network(config, network, train.initial_weights(config.init_weights, network)).eval()
        expected = VIN(network).eval()
        expected.load_state_dict(source.state_dict())
        with torch.no_grad():
            assert torch.equal(net.action_logits(grids, goals), expected.action_logits(grids, goals))
            if k == 10:
                assert torch.equal(net.action_logits(grids, goals), source.action_logits(grids, goals))


def test_training_starts_from_the_weights_of_best_or_last(tiny_data, source_run, tmp_path):
    for name in ("best.pt", "last.pt"):
        out = tmp_path / name
        # a learning rate too small to move a weight: the run ends with the weights it started from
        assert train.main([str(tiny_data / "train"), "--val", str(tiny_data / "val"), "--out", str(out),
                           "--init-weights", str(source_run / name), "--lrs", "1e-30", "--epochs-per-stage", "1",
                           *SMALL[:-1], "--k", "6", "--quiet"]) == 0
        start, end = _weights(source_run / name), _weights(out / "last.pt")
        assert all(torch.equal(start[k], end[k]) for k in start)
        settings = torch.load(out / "last.pt", weights_only=True)["settings"]
        assert settings["k"] == 6 and settings["init_weights"]["file"] == str(source_run / name)
        assert len(settings["init_weights"]["sha256"]) == 64


def test_weights_of_other_channels_or_no_weights_are_refused_in_one_line(tiny_data, source_run, tmp_path, capsys):
    out = tmp_path / "run"
    argv = [str(tiny_data / "train"), "--val", str(tiny_data / "val"), "--out", str(out), "--quiet"]
    err = _one_line_failure(train.main, argv + ["--init-weights", str(source_run / "best.pt"), "--l-h", "8"], capsys)
    assert "holds a VIN of --l-h 8 --l-q 4; this run has --l-h 8 --l-q 10" in err
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    err = _one_line_failure(train.main, argv + ["--init-weights", str(tmp_path / "junk.pt")], capsys)
    assert "not a readable checkpoint" in err
    for other in ({"weights": [1]}, {"config": {"K": 30}, "state_dict": {}}):  # no VIN's, e.g. a QMDP-net's
        torch.save(other, tmp_path / "other.pt")
        err = _one_line_failure(train.main, argv + ["--init-weights", str(tmp_path / "other.pt")], capsys)
        assert "is not a VIN's weights" in err
    err = _one_line_failure(train.main, argv + ["--init-weights", str(tmp_path / "missing.pt")], capsys)
    assert "missing.pt" in err
    assert not out.exists(), "nothing is written before the weights are checked"


def test_resume_refuses_another_init_file_and_resumes_a_run_from_before_the_option(tiny_data, source_run, tmp_path):
    init = tmp_path / "init.pt"
    shutil.copy(source_run / "best.pt", init)
    out = tmp_path / "run"
    argv = [str(tiny_data / "train"), "--val", str(tiny_data / "val"), "--out", str(out), "--lrs", "0.01,0.005",
            "--epochs-per-stage", "1", *SMALL]
    assert train.main(argv + ["--init-weights", str(init), "--max-minutes", "1e-9"]) == 0
    shutil.copy(source_run / "last.pt", init)  # the same path, other contents
    with pytest.raises(CheckpointError, match=r"other settings: --init-weights \{'file'.*'sha256'.*\(now \{"):
        train.main(argv + ["--init-weights", str(init)])
    with pytest.raises(CheckpointError, match=r"--init-weights .* \(now None\)"):
        train.main(argv)

    # a checkpoint written before --init-weights existed records no such setting, and resumes
    plain_run = tmp_path / "plain"
    assert train.main(argv + ["--out", str(plain_run), "--max-minutes", "1e-9"]) == 0
    ckpt = torch.load(plain_run / "last.pt", weights_only=True)
    del ckpt["settings"]["init_weights"]
    save_checkpoint(plain_run / "last.pt", ckpt, format=ckpt.pop("format"), version=ckpt.pop("version"))
    assert train.main(argv + ["--out", str(plain_run)]) == 0
    assert torch.load(plain_run / "last.pt", weights_only=True)["state"]["epoch"] == 2

