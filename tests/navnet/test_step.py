"""NavNet.step: forward is the loop over it, the closed-loop policy runs it, truncated BPTT cuts only the belief."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from examples.navnet.world.episodes import make_layout
from examples.navnet.evaluation.closed_loop import start_pose
from examples.navnet.model import NavNet, NavNetPolicy, NavNetState, config_for_task
from examples.navnet.world.rollout import run_episode

from small_worlds import SMALL

CASES = [("grid", {}), ("A", {"log_space": False}), ("C", {}), ("C", {"plan_window": 3, "image_history": True})]


def _inputs(task: str, b: int, t: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    floor = (torch.rand(b, 19, 19, generator=g) < 0.2).float()
    floor[:, 0] = floor[:, -1] = floor[:, :, 0] = floor[:, :, -1] = 1.0
    goal = torch.zeros(b, 19, 19)
    goal[:, 9, 9], floor[:, 9, 9] = 1.0, 0.0
    if task == "grid":
        obs = (torch.rand(b, t, 9, generator=g) < 0.5).float()
    else:
        obs = torch.randint(0, 256, (b, t, 60, 80, 3), generator=g, dtype=torch.uint8)
    return floor, goal, obs, torch.randint(0, 4, (b, t), generator=g)


def _net(task: str, **changes) -> NavNet:
    torch.manual_seed(0)
    return NavNet(config_for_task(task, **{**SMALL, **changes}))


@pytest.mark.parametrize("task, changes", CASES)
def test_forward_is_the_loop_over_step(task, changes):
    """Stepping by hand on raw observations gives forward's logits and beliefs (up to the encoders'
    batch rounding: forward encodes all steps in one batch)."""
    net = _net(task, **changes)
    floor, goal, obs, actions = _inputs(task, 2, 6)
    logits, beliefs = net(floor, goal, obs, actions, return_beliefs=True)
    state = net.initial_state(floor, goal)
    for t in range(6):
        state, step_logits = net.step(state, obs[:, t], None if t == 0 else actions[:, t - 1])
        torch.testing.assert_close(step_logits, logits[:, t], rtol=0, atol=1e-6)
        torch.testing.assert_close(net.belief_probabilities(state.belief), beliefs[:, t], rtol=0, atol=1e-6)
    assert isinstance(state, NavNetState) and len(state.values) == min(6, net.config.history + 1)
    assert len(state.previous_actions) == min(5, net.config.history)


@pytest.mark.parametrize("task, changes", [("grid", {}), ("C", {"plan_window": 3})])
def test_closed_loop_episode_equals_teacher_forcing(task, changes):
    """A real episode in closed loop, then forward on the trajectory it produced: the same logits."""
    net = _net(task, **changes)
    layout = make_layout("grid", 3)
    images = np.random.default_rng(0).integers(0, 256, (30, 60, 80, 3), dtype=np.uint8)

    class Recording(NavNetPolicy):  # feeds a network that reads images the fixed images above
        def act(self, observation, info=None, **privileged):
            if self.observation_key == "image":
                observation = dict(observation, image=images[info["step"]])
            action = super().act(observation, info, **privileged)
            self.logits.append(self.last_logits)
            return action

    policy = Recording(net)
    policy.logits = []
    result = run_episode(layout, "grid", policy, start_pose(layout, "grid", 3, 0), max_steps=30)
    assert result.steps >= 5
    obs = (torch.from_numpy(result.observations) if task == "grid" else torch.from_numpy(images[: result.steps]))[None]
    floor = torch.from_numpy(policy.state.initial_belief[0, 0].numpy() == 0).float()[None]  # the floor map
    goal = torch.zeros_like(floor)
    goal[0, layout.goal[0], layout.goal[1]] = 1.0
    expected = net(floor, goal, obs, torch.from_numpy(result.actions)[None])
    torch.testing.assert_close(torch.stack(policy.logits), expected[0], rtol=0, atol=1e-6)


def test_step_checks_the_previous_action():
    net = _net("grid")
    floor, goal, obs, actions = _inputs("grid", 1, 2)
    state = net.initial_state(floor, goal)
    with pytest.raises(ValueError, match="previous_action must be None exactly at the first step"):
        net.step(state, obs[:, 0], actions[:, 0])
    state, _ = net.step(state, obs[:, 0])
    with pytest.raises(ValueError, match="previous_action must be None exactly at the first step"):
        net.step(state, obs[:, 1])


def test_step_returns_a_new_state():
    """States are frozen: a step leaves the state it was given as it was."""
    net = _net("C")
    floor, goal, obs, _ = _inputs("C", 1, 1)
    state = net.initial_state(floor, goal)
    after, _ = net.step(state, obs[:, 0])
    assert state.belief is None and state.values == () and after.belief is not None
    with pytest.raises(dataclasses.FrozenInstanceError):
        after.belief = None


def test_before_readout_replaces_the_plan_and_the_belief():
    """The hook between filter and readout sees the filter's belief and may change what the readout uses."""
    net = _net("grid")
    floor, goal, obs, _ = _inputs("grid", 1, 1)
    state = net.initial_state(floor, goal)
    pose = torch.zeros_like(state.initial_belief)
    pose[0, 2, 4, 5] = 1.0
    seen = []

    def hook(s, probabilities):
        seen.append(probabilities)
        return dataclasses.replace(s, q_values=2 * s.q_values), pose

    after, logits = net.step(state, obs[:, 0], before_readout=hook)
    torch.testing.assert_close(seen[0], net.belief_probabilities(after.belief))
    q = net.planner.readout(pose, 2 * state.q_values)
    torch.testing.assert_close(after.values[-1], q)
    torch.testing.assert_close(logits, net.act_logits(q[:, None], None, torch.zeros(1, 1, dtype=torch.long))[:, -1])


@pytest.mark.parametrize("tbptt", [1, 2, 3])
def test_tbptt_cuts_the_gradient_through_the_belief_only(tbptt):
    """With ``tbptt = k`` the last step's logits depend on the first observation only through the
    belief, so their gradient there vanishes once the window has passed; without truncation it does not."""
    net = _net("grid")
    floor, goal, obs, actions = _inputs("grid", 1, 2 + tbptt)
    obs.requires_grad_(True)
    (grad_cut,) = torch.autograd.grad(net(floor, goal, obs, actions, tbptt=tbptt)[0, -1].sum(), obs)
    (grad_full,) = torch.autograd.grad(net(floor, goal, obs, actions)[0, -1].sum(), obs)
    assert grad_cut[0, 0].abs().max() == 0 and grad_full[0, 0].abs().max() > 0
    torch.testing.assert_close(grad_cut[0, -1], grad_full[0, -1])
