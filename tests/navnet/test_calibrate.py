"""Detector calibration: per-cell evidence limits (against a counting reference), their use in
the map and the policy, the config field, and the calibrate CLI."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from small_worlds import SMALL, open_room
from test_train import make_dataset

from examples.navnet import calibrate, data
from examples.navnet.model import NavNet, NavNetPolicy, config_for_task, load_checkpoint, save_checkpoint
from examples.navnet.model.config import NavNetConfig
from examples.navnet.model.mapping import (
    EVIDENCE_LIMIT,
    LOG_ODDS_LIMIT,
    cone_cell_writable,
    detector_evidence_limits,
    scatter_cone,
    update_log_odds,
)
from examples.navnet.world import sensing


def reference_limits(logits, truth, counted):
    """Log-likelihood ratios of hard readings from explicit counts (add-one), one cell at a time."""
    free, occupied = [], []
    for e in range(logits.shape[1]):
        tp = fp = tn = fn = 0
        for s in range(logits.shape[0]):
            if not counted[s, e]:
                continue
            said, is_occupied = logits[s, e] > 0, bool(truth[s, e])
            tp += said and is_occupied
            fp += said and not is_occupied
            tn += (not said) and not is_occupied
            fn += (not said) and is_occupied
        tpr, fpr = (tp + 1) / (tp + fn + 2), (fp + 1) / (fp + tn + 2)
        tnr, fnr = (tn + 1) / (fp + tn + 2), (fn + 1) / (tp + fn + 2)
        occupied.append(min(max(np.log(tpr / fpr), 0.01), LOG_ODDS_LIMIT))
        free.append(min(max(np.log(tnr / fnr), 0.01), LOG_ODDS_LIMIT))
    return free, occupied


@settings(deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 40), st.floats(0.0, 1.0))
def test_limits_match_the_counting_reference(seed, samples, skill):
    rng = np.random.default_rng(seed)
    truth = rng.random((samples, 9)) < 0.3
    # A detector right with probability ~ (1 + skill) / 2 on each reading.
    right = rng.random((samples, 9)) < (1 + skill) / 2
    logits = np.where(truth == right, 1.0, -1.0) * rng.uniform(0.1, 5.0, (samples, 9))
    counted = rng.random((samples, 9)) < 0.8
    free, occupied = detector_evidence_limits(logits, truth, counted)
    want_free, want_occupied = reference_limits(logits, truth, counted)
    np.testing.assert_allclose(free, want_free, rtol=1e-12)
    np.testing.assert_allclose(occupied, want_occupied, rtol=1e-12)
    # Negating the logits and the truth swaps what "free" and "occupied" readings say.
    swapped_free, swapped_occupied = detector_evidence_limits(-logits, ~truth, counted)
    np.testing.assert_allclose(swapped_free, occupied, rtol=1e-12)
    np.testing.assert_allclose(swapped_occupied, free, rtol=1e-12)


def test_a_reliable_cell_says_more_than_an_unreliable_one():
    rng = np.random.default_rng(0)
    truth = rng.random((4000, 9)) < 0.1
    logits = np.where(truth, 3.0, -3.0)
    logits[:, 8] *= np.where(rng.random(4000) < 0.2, -1.0, 1.0)  # cell 8 is wrong one time in five
    free, occupied = detector_evidence_limits(logits, truth, np.ones_like(truth))
    assert occupied[0] > 5.0 and free[0] > 5.0  # (near-)perfect: close to the map's saturation
    assert 0.5 < occupied[8] < 2.0 and 0.5 < free[8] < 2.0  # log(0.8 / 0.2) = 1.39
    chance = detector_evidence_limits(rng.normal(size=(4000, 9)), truth, np.ones_like(truth))
    assert max(chance[0] + chance[1]) < 0.2  # a detector at chance says almost nothing


def test_limits_reject_mismatched_shapes():
    with pytest.raises(ValueError, match=r"share the shape \(S, 9\)"):
        detector_evidence_limits(np.zeros((3, 9)), np.zeros((3, 8), bool), np.ones((3, 9), bool))
    with pytest.raises(ValueError, match=r"share the shape \(S, 9\)"):
        detector_evidence_limits(np.zeros(9), np.zeros(9, bool), np.ones(9, bool))


@settings(deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_writable_cone_cells_match_the_sensor_geometry(seed):
    rng = np.random.default_rng(seed)
    floor = (rng.random((7, 6)) < 0.3).astype(np.float32)
    poses = np.stack([rng.integers(0, 7, 12), rng.integers(0, 6, 12), rng.integers(0, 4, 12)], 1)
    got = cone_cell_writable(floor, poses)
    for pose, row in zip(poses, got):
        cells = sensing.cone_cells(tuple(int(v) for v in pose))
        for cell, flag in zip(cells, row):
            inside = 0 <= cell[0] < 7 and 0 <= cell[1] < 6
            assert flag == (inside and floor[cell[0], cell[1]] < 0.5)


def test_per_cell_limits_clip_each_reading_on_its_own_side():
    g = torch.Generator().manual_seed(1)
    belief = torch.rand(2, 4, 6, 6, generator=g, dtype=torch.float64)
    belief[0, 0, 2, 2] += 500.0  # map 0 is sure of its pose; map 1 is not (and stays as it is)
    belief = belief / belief.flatten(1).sum(1).view(2, 1, 1, 1)
    logits = torch.randn(2, 9, generator=g, dtype=torch.float64) * 6
    free = torch.rand(9, generator=g, dtype=torch.float64) * 3 + 0.1
    occupied = torch.rand(9, generator=g, dtype=torch.float64) * 3 + 0.1
    writable = torch.rand(2, 6, 6, generator=g) < 0.8
    start = torch.randn(2, 6, 6, generator=g, dtype=torch.float64)
    got = update_log_odds(start, belief, logits, writable, 0.5, (free.tolist(), occupied.tolist()))
    evidence = np.minimum(np.maximum(logits.numpy(), -free.numpy()), occupied.numpy())
    want = (start + scatter_cone(belief, torch.from_numpy(evidence))).clamp(-LOG_ODDS_LIMIT, LOG_ODDS_LIMIT)
    want[1] = start[1]
    want = torch.where(writable, want, start)
    torch.testing.assert_close(got, want)
    assert not torch.equal(got[0], start[0])
    # Limits of EVIDENCE_LIMIT on both sides are the default.
    same = ([EVIDENCE_LIMIT] * 9, [EVIDENCE_LIMIT] * 9)
    torch.testing.assert_close(update_log_odds(start, belief, logits, writable, 0.5, same),
                               update_log_odds(start, belief, logits, writable, 0.5))


@pytest.mark.parametrize("evidence, match", [
    (([1.0] * 9,), "two sequences"),
    (([1.0] * 8, [1.0] * 9), "free limits must be 9 numbers"),
    (([1.0] * 9, [0.0] * 9), "occupied limits must be 9 numbers"),
    (([1.0] * 9, [LOG_ODDS_LIMIT + 1] * 9), "occupied limits"),
    (("abc", [1.0] * 9), "two sequences"),
])
def test_config_rejects_bad_evidence(evidence, match):
    with pytest.raises(ValueError, match=match):
        config_for_task("C", mapping=True, map_evidence=evidence)


def test_config_evidence_round_trips_through_a_checkpoint(tmp_path):
    config = config_for_task("C", **SMALL, mapping=True, map_evidence=([1, 2, 3] * 3, [4.5] * 9))
    assert config.map_evidence == ((1.0, 2.0, 3.0) * 3, (4.5,) * 9)
    save_checkpoint(tmp_path / "c.pt", {"task": "C", "config": config.to_dict(), "model": {}})
    assert NavNetConfig.from_dict(dict(load_checkpoint(tmp_path / "c.pt")["config"])) == config


def test_policy_writes_the_detector_within_its_limits():
    torch.manual_seed(0)
    base = config_for_task("C", **SMALL, mapping=True, map_confidence=0.0)
    net = NavNet(base)
    with torch.no_grad():  # a detector that reports every cone cell occupied, sure of it
        net.obstacle_detector.head.weight.zero_()
        net.obstacle_detector.head.bias.fill_(20.0)
    limited = NavNet(base.replace(map_evidence=([1.0] * 9, [0.25] * 9)))
    limited.load_state_dict(net.state_dict())
    floor, goal = open_room()
    maps = []
    for model in (net, limited):
        policy = NavNetPolicy(model)
        policy.reset(None, "C", floor, goal)
        policy.act({"image": np.zeros((60, 80, 3), np.uint8)})
        maps.append(policy.occupancy.log_odds)
    assert float(maps[0].max()) > 0
    # Same belief, same weights: the first step's map scales with the clipped reading.
    torch.testing.assert_close(maps[1], maps[0] * (0.25 / EVIDENCE_LIMIT))


def _mapping_checkpoint(path, **changes):
    net = NavNet(config_for_task("C", **SMALL, **changes))
    save_checkpoint(path, {"task": "C", "epoch": 1, "config": net.config.to_dict(), "model": net.state_dict()})
    return net


def test_cli_writes_a_calibrated_checkpoint(tmp_path, capsys):
    torch.manual_seed(0)
    net = _mapping_checkpoint(tmp_path / "C.pt", mapping=True)
    demos = make_dataset(tmp_path / "C-val", "C", envs=3, trajs=2)
    result = calibrate.main(["--checkpoint", str(tmp_path / "C.pt"), "--data", str(demos), "--no-progress"])
    out = tmp_path / "calibrated.pt"
    calibrated = load_checkpoint(out)
    free, occupied = calibrated["config"]["map_evidence"]
    # The same numbers as the limits of the detector's readings on every stored step.
    dataset = data.TrajectoryDataset(demos)
    steps = [dataset[k] for k in range(len(dataset))]
    with torch.no_grad():
        logits = np.concatenate([net.obstacle_detector(torch.as_tensor(s["images"])).numpy() for s in steps])
    truth = np.concatenate([s["observations"] > 0.5 for s in steps])
    counted = np.concatenate([cone_cell_writable(s["map"], s["poses"]) for s in steps])
    want_free, want_occupied = detector_evidence_limits(logits, truth, counted)
    np.testing.assert_allclose(free, want_free, rtol=1e-5)
    np.testing.assert_allclose(occupied, want_occupied, rtol=1e-5)
    assert sum(c["readings"] for c in result["cells"]) == int(counted.sum())
    assert calibrated["calibration"]["data"] == str(demos)
    for key, value in net.state_dict().items():  # the weights are the original's
        torch.testing.assert_close(calibrated["model"][key], value)
    assert '"map_evidence"' in capsys.readouterr().out


def test_cli_errors(tmp_path, capsys):
    _mapping_checkpoint(tmp_path / "plain.pt")
    _mapping_checkpoint(tmp_path / "C.pt", mapping=True)
    demos = make_dataset(tmp_path / "C-val", "C", envs=1, trajs=1)
    grid = make_dataset(tmp_path / "grid", "grid", envs=1, trajs=1)
    (tmp_path / "broken.pt").write_bytes(b"not a checkpoint")
    held_out = make_dataset(tmp_path / "C-test", "C", envs=1, trajs=1)
    data.write_manifest(held_out, {"task": "C", "images": True, "envs_per_shard": 1, "split": "test"})
    cases = [
        (["--checkpoint", str(tmp_path / "C.pt"), "--data", str(held_out)], "a test-split dataset"),
        (["--checkpoint", str(tmp_path / "C.pt"), "--data", str(demos), "--out", str(tmp_path / "C.pt")],
         "the same file as --checkpoint"),
        (["--checkpoint", str(tmp_path / "plain.pt"), "--data", str(demos)], "not a mapping network"),
        (["--checkpoint", str(tmp_path / "broken.pt"), "--data", str(demos)], "--checkpoint"),
        (["--checkpoint", str(tmp_path / "C.pt"), "--data", str(grid)], "stores no camera images"),
        (["--checkpoint", str(tmp_path / "C.pt"), "--data", str(tmp_path / "missing")], "--data"),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit):
            calibrate.main(argv + ["--no-progress"])
        assert message in capsys.readouterr().err
    assert not (tmp_path / "calibrated.pt").exists()
