"""The grid POMDP and its QMDP expert against the dense numpy reference (``_reference.py``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from examples.qmdpnet.expert import QMDPExpert, expert_q_values
from examples.qmdpnet.pomdp import (
    MOVES,
    STAY,
    GridConfig,
    neighbour_bits,
    observation_index,
    observation_likelihood,
    sample_environment,
    simulate_step,
    true_kernel,
    true_reward,
)
from examples.qmdpnet.rollout import rollout, stack_episodes, summarise

from . import _reference as ref


def _env(seed: int, size: int = 7, **kw):
    config = GridConfig(size=size, **kw)
    return config, sample_environment(seed, config, trajectories=3)


@pytest.mark.parametrize("seed,p_move", [(0, 0.8), (1, 1.0), (5, 0.5)])
def test_q_values_match_dense_value_iteration(seed, p_move):
    config, env = _env(seed, p_move=p_move)
    grid = torch.from_numpy(env.grid)[None]
    goal = torch.tensor([env.goal])
    q = expert_q_values(grid, goal, config, num_iterations=30)[0, :, 0].reshape(5, -1).numpy()
    T, R = ref.build_tr(env.grid, env.goal, p_move, config.r_step, config.r_obstacle, config.r_goal)
    q_ref = ref.value_iteration(T, R, config.gamma, 30)
    free = ~env.grid.ravel()
    np.testing.assert_allclose(q[:, free], q_ref[:, free], rtol=1e-10, atol=1e-10)


def test_kernel_is_the_dense_transition():
    config, env = _env(2)
    grid = torch.from_numpy(env.grid)[None]
    kernel = true_kernel(grid, torch.tensor([env.goal]), config.p_move)[0, :, 0, :, :, 0]  # (A, N, N, 3, 3)
    T, _ = ref.build_tr(env.grid, env.goal, config.p_move, config.r_step, config.r_obstacle, config.r_goal)
    n = config.size
    dense = np.zeros_like(T)
    for a in range(5):
        for i in range(1, n - 1):
            for j in range(1, n - 1):
                for di in (-1, 0, 1):
                    for dj in (-1, 0, 1):
                        dense[a, i * n + j, (i + di) * n + j + dj] += float(kernel[a, i, j, 1 + di, 1 + dj])
    inner = np.zeros((n, n), bool)
    inner[1:-1, 1:-1] = True
    rows = inner.ravel()
    np.testing.assert_allclose(dense[:, rows], T[:, rows], atol=1e-12)


def test_reward_is_the_dense_expected_reward():
    config, env = _env(3)
    r = true_reward(torch.from_numpy(env.grid)[None], torch.tensor([env.goal]), config)[0, :, 0].reshape(5, -1).numpy()
    T, R = ref.build_tr(env.grid, env.goal, config.p_move, config.r_step, config.r_obstacle, config.r_goal)
    free = ~env.grid.ravel()
    np.testing.assert_allclose(r[:, free], (T * R).sum(-1)[:, free], atol=1e-12)


@pytest.mark.parametrize("p_obs", [0.9, 1.0])
def test_likelihood_matches_dense_observation_model(p_obs):
    config, env = _env(4, p_obs=p_obs)
    grid = torch.from_numpy(env.grid)[None]
    bits = neighbour_bits(grid)
    Z = ref.build_z(env.grid, p_obs)
    for o in range(16):
        obs = torch.tensor([[(o >> (3 - k)) & 1 for k in range(4)]], dtype=torch.bool)
        assert int(observation_index(obs)) == o
        z = observation_likelihood(bits, obs, p_obs)[0, 0].reshape(-1).numpy()
        np.testing.assert_allclose(z, Z[:, o], atol=1e-12)
    np.testing.assert_allclose(Z.sum(1), 1.0)


def test_expert_belief_is_the_dense_bayes_filter():
    config, env = _env(6)
    episodes = stack_episodes([env])
    expert = QMDPExpert(config, num_iterations=20)
    out = rollout(expert, episodes, config, step_limit=5)
    T, _ = ref.build_tr(env.grid, env.goal, config.p_move, config.r_step, config.r_obstacle, config.r_goal)
    Z = ref.build_z(env.grid, config.p_obs)
    # replay the first episode's actions and observations through the dense filter
    expert2 = QMDPExpert(config, num_iterations=20)
    expert2.reset(episodes["grid"][:1], episodes["goal"][:1], episodes["b0"][:1])
    b = episodes["b0"][0].double().reshape(-1).numpy()
    steps = int(out["steps"][0])
    for t in range(steps + 1):
        a, o = int(out["actions"][0, t]), out["observations"][0, t]
        chosen = expert2.act(torch.tensor([a]), o[None])
        b = ref.belief_update(b, T, Z, a, int(observation_index(o)))
        np.testing.assert_allclose(expert2.belief[0, 0].reshape(-1).numpy(), b, atol=1e-12)
        q_ref = b @ ref.value_iteration(T, ref.build_tr(env.grid, env.goal, config.p_move, config.r_step,
                                                        config.r_obstacle, config.r_goal)[1], config.gamma, 20).T
        assert int(chosen) == int(np.argmax(q_ref))
        if t < steps:
            assert int(out["actions"][0, t + 1]) == int(chosen)


@given(st.integers(0, 10**6), st.sampled_from([5, 8, 10]))
def test_environments_are_valid(seed, size):
    config = GridConfig(size=size)
    env = sample_environment(seed, config, trajectories=2)
    g = env.grid
    assert g[0].all() and g[-1].all() and g[:, 0].all() and g[:, -1].all()
    assert not g[env.goal]
    free = int((~g).sum())
    sizes = {free // 2**j for j in range(20)} - {0}
    for e in range(2):
        start = tuple(env.start[e])
        assert env.b0[e][start] and not (env.b0[e] & g).any()
        assert start != env.goal
        assert int(env.b0[e].sum()) in sizes
    assert env.noise.shape == (2, config.step_limit + 1, 5)
    again = sample_environment(seed, config, trajectories=2)
    assert np.array_equal(again.grid, g) and np.array_equal(again.noise, env.noise)


def test_a_goal_in_a_small_component_still_gets_starts_that_reach_it():
    # Seed 6235 at 18 x 18 puts the goal in a 2-cell component: 1,000 draws of a start among all
    # free cells miss it, so the start is drawn inside the component instead of raising.
    from scipy import ndimage

    config = GridConfig(size=18)
    env = sample_environment(6235, config, trajectories=5)
    labels, _ = ndimage.label(~env.grid)
    goal_label = labels[env.goal]
    free = int((~env.grid).sum())
    sizes = {free // 2**j for j in range(20)} - {0}
    for e in range(5):
        start = tuple(env.start[e])
        assert labels[start] == goal_label and start != env.goal
        assert env.b0[e][start] and not (env.b0[e] & env.grid).any()
        assert int(env.b0[e].sum()) in sizes
    assert int((labels == goal_label).sum()) <= 3  # the case the fallback exists for


def test_simulate_step_moves_blocks_and_observes():
    grid = torch.ones(1, 5, 5, dtype=torch.bool)
    grid[0, 1:4, 1:4] = False
    grid[0, 2, 3] = True
    bits = neighbour_bits(grid)
    config = GridConfig(size=5, p_move=0.8, p_obs=0.9)
    pos = torch.tensor([[2, 2]])
    quiet = torch.tensor([[0.0, 0.5, 0.5, 0.5, 0.5]])
    p, o, hit = simulate_step(grid, bits, pos, torch.tensor([0]), quiet, config)  # right: obstacle
    assert p.tolist() == [[2, 2]] and bool(hit) and o.tolist() == [[True, False, False, False]]
    p, o, hit = simulate_step(grid, bits, pos, torch.tensor([3]), quiet, config)  # up: free
    assert p.tolist() == [[1, 2]] and not bool(hit) and o.tolist() == [[False, False, False, True]]
    failed = torch.tensor([[0.85, 0.95, 0.5, 0.5, 0.5]])  # the move fails, bit 0 flips
    p, o, hit = simulate_step(grid, bits, pos, torch.tensor([3]), failed, config)
    assert p.tolist() == [[2, 2]] and o.tolist() == [[False, False, False, False]]
    assert MOVES[STAY] == (0, 0)


def test_expert_reaches_the_goal_and_deterministic_worlds_are_easier():
    config = GridConfig(size=7)
    episodes = stack_episodes([sample_environment(s, config, 2) for s in range(20)])
    summary = summarise(rollout(QMDPExpert(config), episodes, config))
    assert summary["success_rate"] >= 0.9
    det = GridConfig(size=7, p_move=1.0, p_obs=1.0)
    episodes = stack_episodes([sample_environment(s, det, 2) for s in range(20)])
    out = rollout(QMDPExpert(det), episodes, det)
    assert summarise(out)["success_rate"] >= 0.95
    # a success ends at the goal
    last = out["positions"][torch.arange(40), out["steps"]]
    assert torch.equal(last[out["success"]], episodes["goal"][out["success"]])


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="size"):
        GridConfig(size=2)
    with pytest.raises(ValueError, match="p_obs"):
        GridConfig(p_obs=0.3)
    with pytest.raises(ValueError, match="trajectories"):
        sample_environment(0, GridConfig(), trajectories=0)
    with pytest.raises(ValueError, match="goal"):
        true_kernel(torch.zeros(2, 5, 5, dtype=torch.bool), torch.zeros(1, 2, dtype=torch.long), 0.8)
    with pytest.raises(ValueError, match="grid"):
        neighbour_bits(torch.zeros(2, 5, 5))
    with pytest.raises(ValueError, match="observed"):
        observation_likelihood(torch.zeros(1, 4, 5, 5, dtype=torch.bool), torch.zeros(1, 3, dtype=torch.bool), 0.9)
