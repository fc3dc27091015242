"""Occupancy mapping: the cone scatter against a loop reference and the sensor, log-odds updates,
the planner's map, the detector inside NavNet, and re-planning in the closed-loop policy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from small_worlds import SMALL, open_room

from examples.navnet.evaluation.ablations import TrueCones, TruePose
from examples.navnet.model import NavNet, NavNetPolicy, config_for_task
from examples.navnet.model.mapping import (
    EVIDENCE_LIMIT,
    LOG_ODDS_LIMIT,
    ObstacleDetector,
    planning_map,
    scatter_cone,
    update_log_odds,
)
from examples.navnet.world import sensing


def reference_scatter(belief: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Straight from the definition: every state, every cone cell of the sensor (``sensing.cone_cells``)."""
    b, _, m, n = belief.shape
    out = np.zeros((b, m, n))
    for k in range(b):
        for l, i, j in np.ndindex(4, m, n):
            for e, (ci, cj) in enumerate(sensing.cone_cells((i, j, l))):
                if 0 <= ci < m and 0 <= cj < n:
                    out[k, ci, cj] += belief[k, l, i, j] * values[k, e]
    return out


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), m=st.integers(1, 7), n=st.integers(1, 7), batch=st.integers(1, 3))
def test_scatter_matches_the_sensor_reference(seed, m, n, batch):
    rng = np.random.default_rng(seed)
    belief = rng.random((batch, 4, m, n))
    belief /= belief.sum(axis=(1, 2, 3), keepdims=True)
    values = rng.normal(size=(batch, 9))
    got = scatter_cone(torch.from_numpy(belief), torch.from_numpy(values))
    np.testing.assert_allclose(got.numpy(), reference_scatter(belief, values), rtol=1e-10, atol=1e-10)


@settings(max_examples=25, deadline=None)
@given(i=st.integers(0, 8), j=st.integers(0, 8), l=st.integers(0, 3))
def test_a_sure_belief_writes_the_reading_where_the_sensor_looks(i, j, l):
    """With the robot's pose known, mapping the true cone reading marks exactly the occupied cone cells."""
    rng = np.random.default_rng(i * 100 + j * 10 + l)
    occupied = rng.random((9, 9)) < 0.4
    reading = sensing.cone_observation(occupied, (i, j, l))
    belief = torch.zeros(1, 4, 9, 9, dtype=torch.float64)
    belief[0, l, i, j] = 1.0
    logits = torch.from_numpy(np.where(reading > 0.5, 10.0, -10.0))[None]
    log_odds = torch.zeros(1, 9, 9, dtype=torch.float64)
    writable = torch.ones(1, 9, 9, dtype=torch.bool)
    for _ in range(2):  # two readings cross a threshold above one reading's evidence
        log_odds = update_log_odds(log_odds, belief, logits, writable)
    marked = planning_map(torch.zeros(1, 9, 9, dtype=torch.float64), log_odds, EVIDENCE_LIMIT + 0.1)[0].numpy() > 0
    cells = sensing.cone_cells((i, j, l))
    inside = (cells >= 0).all(1) & (cells < 9).all(1)
    want = np.zeros((9, 9), bool)
    want[cells[inside, 0], cells[inside, 1]] = reading[inside] > 0.5
    assert (marked == want).all()


def test_one_reading_stays_below_a_threshold_above_its_evidence():
    belief = torch.zeros(1, 4, 5, 5)
    belief[0, 0, 2, 1] = 1.0
    once = update_log_odds(torch.zeros(1, 5, 5), belief, torch.full((1, 9), 50.0), torch.ones(1, 5, 5, dtype=torch.bool))
    assert float(once.max()) == pytest.approx(EVIDENCE_LIMIT)
    assert not planning_map(torch.zeros(1, 5, 5), once, EVIDENCE_LIMIT + 0.01).any()


def test_log_odds_saturate_and_respect_writable():
    belief = torch.zeros(1, 4, 5, 5)
    belief[0, 0, 2, 1] = 1.0  # facing east: (2, 2) lies ahead
    writable = torch.ones(1, 5, 5, dtype=torch.bool)
    writable[0, 2, 2] = False
    log_odds = torch.zeros(1, 5, 5)
    for _ in range(200):
        log_odds = update_log_odds(log_odds, belief, torch.full((1, 9), 50.0), writable)
    assert float(log_odds.max()) == LOG_ODDS_LIMIT
    assert float(log_odds[0, 2, 2]) == 0.0 and float(log_odds[0, 2, 3]) == LOG_ODDS_LIMIT


def test_an_unsure_robot_writes_nothing():
    """Below MIN_CONFIDENCE on its best pose the map stays; above it, the reading lands (batched)."""
    unsure = torch.full((1, 4, 9, 9), 1 / (4 * 81))
    sure = torch.zeros(1, 4, 9, 9)
    sure[0, 0, 4, 4] = 0.6
    sure[0, 0, 4, 3] = 0.4
    belief = torch.cat([unsure, sure])
    log_odds = update_log_odds(torch.zeros(2, 9, 9), belief, torch.full((2, 9), 50.0), torch.ones(2, 9, 9, dtype=torch.bool))
    assert float(log_odds[0].abs().max()) == 0.0
    torch.testing.assert_close(log_odds[1], scatter_cone(sure, torch.full((1, 9), EVIDENCE_LIMIT))[0])
    assert float(log_odds[1].max()) == pytest.approx(EVIDENCE_LIMIT)  # (4, 5): ahead of both poses


def test_scatter_gradcheck():
    g = torch.Generator().manual_seed(0)
    belief = torch.rand(2, 4, 4, 5, generator=g, dtype=torch.float64, requires_grad=True)
    values = torch.randn(2, 9, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(scatter_cone, (belief, values))


@pytest.mark.parametrize("belief, values, match", [
    (torch.zeros(1, 3, 5, 5), torch.zeros(1, 9), "belief must have shape"),
    (torch.zeros(1, 4, 5, 5), torch.zeros(1, 8), "values must have shape"),
    (torch.zeros(2, 4, 5, 5), torch.zeros(1, 9), "values must have shape"),
])
def test_scatter_rejects_bad_shapes(belief, values, match):
    with pytest.raises(ValueError, match=match):
        scatter_cone(belief, values)


def test_update_rejects_mismatched_maps():
    with pytest.raises(ValueError, match="log_odds must have shape"):
        update_log_odds(torch.zeros(1, 5, 4), torch.zeros(1, 4, 5, 5), torch.zeros(1, 9),
                        torch.ones(1, 5, 5, dtype=torch.bool))


def test_planning_map_keeps_every_free_region_in_one_piece():
    floor = torch.zeros(1, 5, 7)
    floor[0, :, 3] = 1.0  # a wall splits the grid into two rooms (a disconnected floor map)
    floor[0, 2, 3] = 0.0  # ... with one doorway at (2, 3)
    floor[0, :, 5] = 1.0  # and a second wall closes off column 6 entirely
    log_odds = torch.zeros(1, 5, 7)
    log_odds[0, 2, 3] = 5.0  # the doorway: marking it splits a region
    log_odds[0, 0, 0] = 4.5  # a corner: harmless
    log_odds[0, 0, 6] = 4.0  # the end of the closed-off column: harmless (it stays one region)
    log_odds[0, 2, 6] = 3.5  # its middle: that would cut it in two
    kept = planning_map(floor, log_odds, 3.0, keep_connected=True)[0]
    assert kept[2, 3] == 0 and kept[0, 0] == 1 and kept[0, 6] == 1 and kept[2, 6] == 0
    assert planning_map(floor, log_odds, 3.0)[0, 2, 3] == 1  # without the rule the doorway closes


@pytest.mark.parametrize("changes, match", [
    (dict(mapping="yes"), "mapping must be a bool"),
    (dict(mapping=True, map_threshold=6.0), "map_threshold"),
    (dict(mapping=True, map_threshold=-1), "map_threshold"),
    (dict(mapping=True, map_threshold=True), "map_threshold"),
    (dict(mapping=True, map_confidence=1.5), "map_confidence"),
])
def test_config_validation(changes, match):
    with pytest.raises(ValueError, match=match):
        config_for_task("C", **changes)
    with pytest.raises(ValueError, match="needs observation='image'"):
        config_for_task("grid", mapping=True)


def test_detector_in_the_network_gets_gradients():
    torch.manual_seed(0)
    net = NavNet(config_for_task("C", **SMALL, mapping=True))
    floor = torch.ones(2, 19, 19)
    floor[:, 1:-1, 1:-1] = 0
    goal = torch.zeros(2, 19, 19)
    goal[:, 5, 5] = 1
    obs = torch.randint(0, 256, (2, 4, 60, 80, 3), dtype=torch.uint8)
    mask = torch.tensor([[True] * 4, [True, True, False, False]])
    logits, cones = net(floor, goal, obs, torch.zeros(2, 4, dtype=torch.long), mask, return_cone_logits=True)
    assert logits.shape == (2, 4, 4) and cones.shape == (2, 4, 9)
    assert torch.equal(cones[1, 2:], torch.zeros(2, 9))  # padding skips the detector
    torch.testing.assert_close(cones[0], net.obstacle_detector(obs[0]))
    cones.sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in net.obstacle_detector.parameters())
    with pytest.raises(ValueError, match="return_cone_logits needs"):
        NavNet(config_for_task("C", **SMALL))(floor, goal, obs, torch.zeros(2, 4, dtype=torch.long),
                                              return_cone_logits=True)


def test_policy_replans_when_the_detector_sees_obstacles():
    torch.manual_seed(0)
    # An untrained network is never sure where it is: write the map whatever the belief.
    net = NavNet(config_for_task("C", **SMALL, mapping=True, map_threshold=0.25, map_confidence=0.0))
    with torch.no_grad():  # a detector that reports every cone cell occupied
        net.obstacle_detector.head.weight.zero_()
        net.obstacle_detector.head.bias.fill_(20.0)
    policy = NavNetPolicy(net, record=True)
    floor, goal = open_room()
    policy.reset(None, "C", floor, goal)
    first_plan = policy.state.q_values.clone()
    image = np.zeros((60, 80, 3), np.uint8)
    for _ in range(4):  # spread over ~1,150 free states, a reading adds ~0.09 to a cell
        policy.act({"image": image})
    assert policy.replans >= 1
    assert not torch.equal(policy.state.q_values, first_plan)
    marked = policy.planning_maps[-1]
    assert marked.shape == (19, 19) and (marked >= floor).all() and (marked > floor).any()
    assert marked[9, 9] == 0  # the goal is never marked
    torch.testing.assert_close(policy.state.q_values,
                               net.plan(torch.from_numpy(marked)[None], torch.from_numpy(goal)[None]))
    policy.reset(None, "C", floor, goal)  # a new episode starts from the floor map again
    assert policy.replans == 0 and torch.equal(policy.state.q_values, first_plan)


def test_policy_without_evidence_keeps_the_floor_plan():
    """A detector that sees only free cells never changes the plan: mapping on = mapping off."""
    torch.manual_seed(1)
    net = NavNet(config_for_task("C", **SMALL, mapping=True, map_confidence=0.0))
    with torch.no_grad():
        net.obstacle_detector.head.weight.zero_()
        net.obstacle_detector.head.bias.fill_(-20.0)
    plain = NavNet(config_for_task("C", **SMALL))
    plain.load_state_dict({k: v for k, v in net.state_dict().items() if not k.startswith("obstacle_detector.")})
    floor, goal = open_room()
    images = torch.randint(0, 256, (5, 60, 80, 3), dtype=torch.uint8, generator=torch.Generator().manual_seed(2))
    actions = []
    for model in (net, plain):
        policy = NavNetPolicy(model)
        policy.reset(None, "C", floor, goal)
        actions.append([policy.act({"image": im.numpy()}) for im in images])
        if model is net:
            assert policy.replans == 0
    assert actions[0] == actions[1]


def test_detector_shapes():
    det = ObstacleDetector((60, 80, 3), (4, 4, 4), 8)
    assert det(torch.zeros(3, 60, 80, 3, dtype=torch.uint8)).shape == (3, 9)


def test_true_cones_replace_the_detector():
    """The ablation writes the sensor's readings, whatever the detector says."""
    torch.manual_seed(3)
    net = NavNet(config_for_task("C", **SMALL, mapping=True, map_threshold=0.25, map_confidence=0.0))
    with torch.no_grad():  # a detector that reports every cone cell occupied: ignored below
        net.obstacle_detector.head.weight.zero_()
        net.obstacle_detector.head.bias.fill_(20.0)
    floor, goal = open_room()
    image = np.zeros((60, 80, 3), np.uint8)
    for reading, replans in ((0.0, False), (1.0, True)):
        policy = TrueCones(NavNetPolicy(net))
        policy.reset(None, "C", floor, goal)
        for _ in range(4):
            policy.act({"image": image, "cone": np.full(9, reading, np.float32)})
        assert (policy.replans > 0) == replans
        # Every cell of the map moved towards the reading, never against it.
        log_odds = policy.occupancy.log_odds
        assert bool((log_odds <= 0).all() if reading == 0 else (log_odds >= 0).all())
        assert bool((log_odds != 0).any())


def test_true_cones_need_a_mapping_network_and_the_reading():
    with pytest.raises(ValueError, match="true_cones .* config.mapping = False"):
        TrueCones(NavNetPolicy(NavNet(config_for_task("C", **SMALL))))
    policy = TrueCones(NavNetPolicy(NavNet(config_for_task("C", **SMALL, mapping=True))))
    policy.reset(None, "C", *open_room())
    with pytest.raises(ValueError, match=r"must contain \['cone', 'image'\].*with true_cones"):
        policy.act({"image": np.zeros((60, 80, 3), np.uint8)})


def test_true_pose_maps_the_cone_of_that_pose():
    """With a perfect localiser and a perfect detector the map gains exactly the cone cells of the true pose."""
    torch.manual_seed(3)
    net = NavNet(config_for_task("C", **SMALL, mapping=True, map_threshold=0.25, map_confidence=0.0))
    floor, goal = open_room()
    pose = (5, 4, 0)
    policy = TruePose(TrueCones(NavNetPolicy(net)))
    policy.reset(None, "C", floor, goal)
    policy.act({"image": np.zeros((60, 80, 3), np.uint8), "cone": np.ones(9, np.float32)}, {"pose": pose})
    written = policy.occupancy.log_odds[0].numpy() > 0
    expected = np.zeros_like(written)
    for i, j in sensing.cone_cells(pose):
        expected[i, j] = floor[i, j] < 0.5 and goal[i, j] < 0.5
    assert expected.sum() >= 3
    np.testing.assert_array_equal(written, expected)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), batch=st.integers(1, 3), steps=st.integers(1, 6), m=st.integers(1, 7),
       n=st.integers(1, 7))
def test_seen_obstacles_match_the_sensor_reference(seed, batch, steps, m, n):
    """Every cone cell read occupied at a real step, from the sensor's own cell list; never the goal."""
    from examples.navnet.model.mapping import seen_obstacles

    rng = np.random.default_rng(seed)
    floor = (rng.random((batch, m, n)) < 0.2).astype(np.float32)
    goal = np.zeros((batch, m, n), np.float32)
    goal[np.arange(batch), rng.integers(m, size=batch), rng.integers(n, size=batch)] = 1.0
    poses = np.stack([rng.integers(m, size=(batch, steps)), rng.integers(n, size=(batch, steps)),
                      rng.integers(4, size=(batch, steps))], -1)
    cones = (rng.random((batch, steps, 9)) < 0.4).astype(np.float32)
    mask = rng.random((batch, steps)) < 0.7
    expected = floor.copy()
    for k, t in np.ndindex(batch, steps):
        if mask[k, t]:
            for e, (i, j) in enumerate(sensing.cone_cells(tuple(poses[k, t]))):
                if 0 <= i < m and 0 <= j < n and cones[k, t, e] and not goal[k, i, j]:
                    expected[k, i, j] = 1.0
    got = seen_obstacles(torch.from_numpy(floor), torch.from_numpy(goal), torch.from_numpy(poses),
                         torch.from_numpy(cones), torch.from_numpy(mask))
    np.testing.assert_array_equal(got.numpy(), expected)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), batch=st.integers(1, 3), steps=st.integers(1, 6), m=st.integers(1, 7),
       n=st.integers(1, 7))
def test_seen_obstacles_per_step_are_the_maps_of_each_prefix(seed, batch, steps, m, n):
    """``per_step``: the map after step t is the whole-trajectory map of steps 0..t; the last is the final map."""
    from examples.navnet.model.mapping import seen_obstacles

    g = torch.Generator().manual_seed(seed)
    floor = (torch.rand(batch, m, n, generator=g) < 0.2).float()
    goal = torch.zeros(batch, m, n)
    goal.view(batch, -1)[torch.arange(batch), torch.randint(m * n, (batch,), generator=g)] = 1.0
    poses = torch.stack([torch.randint(m, (batch, steps), generator=g), torch.randint(n, (batch, steps), generator=g),
                         torch.randint(4, (batch, steps), generator=g)], -1)
    cones = (torch.rand(batch, steps, 9, generator=g) < 0.4).float()
    mask = torch.rand(batch, steps, generator=g) < 0.7
    per_step = seen_obstacles(floor, goal, poses, cones, mask, per_step=True)
    assert per_step.shape == (batch, steps, m, n)
    for t in range(steps):
        prefix = mask & (torch.arange(steps) <= t)
        torch.testing.assert_close(per_step[:, t], seen_obstacles(floor, goal, poses, cones, prefix))
    torch.testing.assert_close(per_step[:, -1], seen_obstacles(floor, goal, poses, cones, mask))


def test_seen_obstacles_reject_mismatched_shapes():
    from examples.navnet.model.mapping import seen_obstacles

    floor = torch.zeros(2, 5, 5)
    with pytest.raises(ValueError, match=r"poses \(B, T, 3\)"):
        seen_obstacles(floor, floor, torch.zeros(2, 3, 2, dtype=torch.long), torch.zeros(2, 3, 9),
                       torch.ones(2, 3, dtype=torch.bool))
