"""Cone sensing, the clairvoyant QMDP expert and closed-loop rollouts on hand-made maps."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from examples.navnet.expert import ClairvoyantExpert, ExpertConfig, true_kernel, true_reward
from examples.navnet.world import sensing
from examples.navnet.world.episodes import make_layout, sample_start, task_maps
from examples.navnet.world.grid import FORWARD, STAY, TURN_LEFT, step_pose
from examples.navnet.world.layout import Layout, PlacedObject
from examples.navnet.world.rollout import EpisodeResult, Policy, run_episode, summarize

torch.set_num_threads(1)


def room(shape, inner_walls=()):
    walls = np.ones(shape, dtype=bool)
    walls[1:-1, 1:-1] = False
    for cell in inner_walls:
        walls[cell] = True
    return walls


# ---------------------------------------------------------------- sensing


def test_cone_cells_each_orientation():
    # Facing east from (5, 5): rows d = 1..3 ahead, left (north, smaller i) first.
    assert sensing.cone_cells((5, 5, 0)).tolist() == [
        [4, 6], [5, 6], [6, 6], [4, 7], [5, 7], [6, 7], [4, 8], [5, 8], [6, 8]
    ]
    # Facing north: left is west.
    assert sensing.cone_cells((5, 5, 1))[[0, 1, 2, 7]].tolist() == [[4, 4], [4, 5], [4, 6], [2, 5]]
    # Facing west: left is south.
    assert sensing.cone_cells((5, 5, 2))[[0, 1, 2]].tolist() == [[6, 4], [5, 4], [4, 4]]
    # Facing south: left is east.
    assert sensing.cone_cells((5, 5, 3))[[0, 1, 2, 8]].tolist() == [[6, 6], [6, 5], [6, 4], [8, 4]]


def test_cone_observation_hand_made():
    occ = np.zeros((6, 6), dtype=bool)
    occ[2, 3] = True  # straight ahead, second row, of a robot at (2, 1) facing east
    occ[1, 2] = True  # front-left, first row
    obs = sensing.cone_observation(occ, (2, 1, 0))
    assert obs.dtype == np.float32 and obs.shape == (9,)
    assert obs.tolist() == [1, 0, 0, 0, 1, 0, 0, 0, 0]
    # Off-grid cells read as occupied: at the right edge facing east everything beyond is off-grid.
    assert sensing.cone_observation(occ, (3, 4, 0)).tolist() == [0, 0, 0, 1, 1, 1, 1, 1, 1]
    # Facing north from the top row: every cone cell is off-grid.
    assert sensing.cone_observation(np.zeros((4, 4)), (0, 2, 1)).tolist() == [1] * 9


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_expected_observations_match_pointwise(seed):
    rng = np.random.default_rng(seed)
    occ = rng.random((6, 7)) < 0.3
    expected = sensing.expected_cone_observations(occ)
    for _ in range(20):
        pose = (int(rng.integers(6)), int(rng.integers(7)), int(rng.integers(4)))
        np.testing.assert_array_equal(expected[pose[2], pose[0], pose[1]], sensing.cone_observation(occ, pose))


def test_cone_likelihood_counts_mismatches():
    occ = room((6, 7), inner_walls=[(2, 4)])
    pose = (2, 2, 0)
    obs = sensing.cone_observation(occ, pose)
    z = sensing.cone_likelihood(obs, occ, noise=0.1)
    assert z.shape == (4, 6, 7) and z.dtype == np.float32
    expected = sensing.expected_cone_observations(occ)
    mismatches = np.abs(expected - obs).sum(-1)
    np.testing.assert_allclose(z, 0.1**mismatches * 0.9 ** (9 - mismatches), rtol=1e-5)
    assert z[0, 2, 2] == pytest.approx(0.9**9)
    assert (z > 0).all()  # never zero: a wrong map cannot collapse the belief


def test_sensing_bad_inputs():
    with pytest.raises(ValueError, match="noise"):
        sensing.cone_likelihood(np.zeros(9), np.zeros((4, 4)), noise=0.0)
    with pytest.raises(ValueError, match=r"observation must have shape \(9,\)"):
        sensing.cone_likelihood(np.zeros(8), np.zeros((4, 4)), noise=0.1)
    with pytest.raises(ValueError, match="occupied must be a 2-D"):
        sensing.cone_observation(np.zeros(4), (0, 0, 0))
    with pytest.raises(ValueError, match="orientation"):
        sensing.cone_cells((1, 1, 4))


# ---------------------------------------------------------------- model


def test_true_kernel_matches_step_pose():
    occ = room((5, 6), inner_walls=[(2, 3)])
    goal = (1, 4)
    kernel = true_kernel(occ, goal)
    assert kernel.shape == (1, 4, 4, 5, 6, 4, 3, 3)
    torch.testing.assert_close(kernel.sum((-3, -2, -1)), torch.ones(1, 4, 4, 5, 6, dtype=torch.float64))
    for i, j in np.argwhere(~occ):
        if (i, j) == goal:
            continue
        for l in range(4):
            for a in range(4):
                (ni, nj, nl), _ = step_pose((int(i), int(j), l), a, occ)
                assert kernel[0, a, l, i, j, nl, 1 + ni - i, 1 + nj - j] == 1.0
    # The goal is absorbing.
    assert kernel[0, FORWARD, 0, 1, 4, 0, 1, 1] == 1.0


def test_true_reward():
    occ = room((5, 6))
    cfg = ExpertConfig()
    r = true_reward(occ, (2, 3), cfg)
    assert r.shape == (1, 4, 4, 5, 6)
    assert r[0, FORWARD, 0, 2, 2] == pytest.approx(cfg.goal_reward - cfg.step_cost)  # east into the goal
    assert r[0, FORWARD, 1, 1, 2] == pytest.approx(-cfg.step_cost - cfg.collision_penalty)  # north into the wall
    assert r[0, TURN_LEFT, 0, 2, 2] == pytest.approx(-cfg.step_cost)
    assert (r[0, :, :, 2, 3] == 0).all()


def test_expert_config_validation():
    with pytest.raises(ValueError, match="gamma"):
        ExpertConfig(gamma=1.0)
    with pytest.raises(ValueError, match="num_iterations"):
        ExpertConfig(num_iterations=0)
    with pytest.raises(ValueError, match="sensing_map"):
        ExpertConfig(sensing_map="camera")


# ---------------------------------------------------------------- closed loop

HAND_MADE = {
    # An L-shaped flat: a wall stub and a pillar break the symmetry.
    "l_room": (room((7, 9), inner_walls=[(3, 2), (3, 3), (3, 4), (3, 5), (1, 7)]), (5, 7)),
    # Two rooms joined by a doorway.
    "two_rooms": (room((7, 11), inner_walls=[(1, 5), (2, 5), (4, 5), (5, 5), (2, 2)]), (1, 9)),
    # A corridor with a dead end.
    "corridor": (room((5, 12), inner_walls=[(2, j) for j in range(2, 9)] + [(1, 10)]), (3, 10)),
}


def free_starts(walls, goal):
    return [(int(i), int(j), l) for i, j in np.argwhere(~walls) for l in range(4) if (i, j) != goal]


def shortest_steps(walls, goal, start):
    """Fewest actions from ``start`` to the goal cell (breadth-first over poses)."""
    frontier, seen, steps = [tuple(start)], {tuple(start)}, 0
    while frontier:
        if any(p[:2] == goal for p in frontier):
            return steps
        nxt = []
        for p in frontier:
            for a in range(4):
                q, _ = step_pose(p, a, walls)
                if q not in seen:
                    seen.add(q)
                    nxt.append(q)
        frontier, steps = nxt, steps + 1
    return None


@pytest.mark.parametrize("name", sorted(HAND_MADE))
def test_expert_reaches_goal_on_hand_made_maps(name):
    # Unknown start: QMDP does not gather information on purpose, so it can stall in
    # ambiguous spots; on these maps it still reaches the goal from most starts.
    walls, goal = HAND_MADE[name]
    layout = Layout(seed=0, walls=walls, goal=goal)
    expert = ClairvoyantExpert()
    stats = summarize([run_episode(layout, "grid", expert, s) for s in free_starts(walls, goal)[::2]])
    assert stats["collision_rate"] == 0.0
    assert stats["success_rate"] >= 0.75, stats


@pytest.mark.parametrize("name", sorted(HAND_MADE))
def test_localized_expert_takes_a_shortest_path(name):
    # With the belief a point mass at the true pose, QMDP is the optimal MDP policy.
    walls, goal = HAND_MADE[name]
    layout = Layout(seed=0, walls=walls, goal=goal)

    class Localized(ClairvoyantExpert):
        def act(self, observation, info):
            if self._last_action is None:
                self.belief = torch.zeros_like(self.belief)
                self.belief[(0, info["pose"][2], *info["pose"][:2])] = 1.0
            return super().act(observation, info)

    for start in free_starts(walls, goal)[::5]:
        res = run_episode(layout, "grid", Localized(), start)
        assert res.success and not res.collided
        assert res.steps == shortest_steps(walls, goal, start), start


def test_expert_ignores_pose_given_a_cone_reading():
    walls, goal = HAND_MADE["two_rooms"]
    layout = Layout(seed=0, walls=walls, goal=goal)

    class Misled(ClairvoyantExpert):
        def act(self, observation, info):
            return super().act(observation, {**info, "pose": (1, 1, 0)})  # a wrong pose changes nothing

    a = run_episode(layout, "grid", ClairvoyantExpert(), (5, 1, 1))
    b = run_episode(layout, "grid", Misled(), (5, 1, 1))
    assert a.success and a.actions.tolist() == b.actions.tolist()


def test_expert_without_cone_reads_its_own_sensor():
    walls, goal = HAND_MADE["l_room"]
    e1, e2 = ClairvoyantExpert(), ClairvoyantExpert()
    e1.reset_grid(walls, goal)
    e2.reset_grid(walls, goal)
    pose = (5, 1, 0)
    assert e1.act({"cone": sensing.cone_observation(walls, pose)}, {}) == e2.act({}, {"pose": pose})
    torch.testing.assert_close(e1.belief, e2.belief)
    with pytest.raises(ValueError, match="pose"):
        e2.act({}, {})


def test_expert_knows_objects_in_task_b():
    # A chair blocks the short way; the clairvoyant expert walks around it without colliding.
    walls = room((5, 9), inner_walls=[(1, 2), (3, 6)])
    layout = Layout(seed=0, walls=walls, objects=(PlacedObject("chair", (2, 4)),), goal=(2, 7))
    expert = ClairvoyantExpert()
    res = run_episode(layout, "B", expert, (2, 1, 0))
    assert res.success and not res.collided
    assert all(tuple(p[:2]) != (2, 4) for p in res.poses)


def test_run_episode_counts_collisions_and_truncates():
    walls = room((4, 4))
    layout = Layout(seed=0, walls=walls, goal=(2, 2))

    class Bump:
        def reset(self, layout, task, floor_map, goal):
            assert floor_map.shape == goal.shape == (4, 4) and goal[2, 2] == 1

        def act(self, observation, info):
            return FORWARD if info["step"] < 3 else STAY

    assert isinstance(Bump(), Policy)
    res = run_episode(layout, "grid", Bump(), (1, 1, 1), max_steps=5)  # facing north into the wall
    assert (res.success, res.collided, res.collisions, res.steps) == (False, True, 3, 5)
    assert res.poses.shape == (5, 3) and res.observations.shape == (5, 9)
    s = summarize([res])
    assert s["success_rate"] == 0.0 and s["collision_rate"] == 1.0 and np.isnan(s["mean_steps"])
    with pytest.raises(ValueError, match="max_steps"):
        run_episode(layout, "grid", Bump(), (1, 1, 1), max_steps=0)
    with pytest.raises(ValueError, match="goal"):
        run_episode(layout, "grid", Bump(), (2, 2, 0))


def test_summarize_metrics():
    def ep(success, collisions, steps):
        return EpisodeResult(success, collisions > 0, collisions, steps, np.zeros((steps, 3)), np.zeros(steps), np.zeros((steps, 9)), (0, 0, 0))

    s = summarize([ep(True, 0, 10), ep(True, 1, 20), ep(False, 0, 100), ep(False, 2, 100)])
    assert s["success_rate"] == 0.5
    assert s["success_rate_no_collision"] == 0.25
    assert s["collision_rate"] == 0.5
    assert s["mean_steps"] == 15.0
    with pytest.raises(ValueError):
        summarize([])


def test_grid_task_layouts_are_reproducible_and_connected():
    a, b = make_layout("grid", 11), make_layout("grid", 11)
    assert a == b and a != make_layout("grid", 12)
    floor, collide = task_maps(a, "grid")
    assert collide[0].all() and collide[:, -1].all()
    start = sample_start(a, "grid", np.random.default_rng(0))
    assert not collide[start[:2]] and start[:2] != a.goal
    with pytest.raises(ValueError, match="task"):
        make_layout("D", 0)
