"""NavNetPolicy(detect_blocked=True): failed forward moves noticed from the camera alone."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from small_worlds import SMALL, open_room

from examples.navnet.model import NavNet, NavNetPolicy, config_for_task
from examples.navnet.model.mapping import CELL_AHEAD, CONE_OFFSETS, LOG_ODDS_LIMIT, scatter_cone
from examples.navnet.world.grid import FORWARD, HEADINGS, TURN_LEFT


def _forward_loving(task: str, **changes) -> NavNet:
    """A network whose actor always prefers FORWARD (then TURN_LEFT)."""
    torch.manual_seed(0)
    net = NavNet(config_for_task(task, **SMALL, **changes))
    with torch.no_grad():
        fc = net.actor.fc if task != "C" else net.actor.head[-1]
        fc.weight.zero_()
        fc.bias.copy_(torch.tensor([10.0, 5.0, 0.0, -5.0]))
    return net


def _image(value: int) -> dict:
    return {"image": np.full((60, 80, 3), value, np.uint8)}


def test_cell_ahead_is_the_heading():
    for heading, (di, dj) in enumerate(HEADINGS):
        assert CONE_OFFSETS[heading, CELL_AHEAD].tolist() == [di, dj]


def test_a_forward_move_that_changes_nothing_is_not_repeated():
    policy = NavNetPolicy(_forward_loving("B"), detect_blocked=True)
    policy.reset(None, "B", *open_room())
    assert policy.act(_image(10)) == FORWARD
    assert policy.act(_image(10)) == TURN_LEFT  # the same image: the move failed
    assert policy.act(_image(10)) == FORWARD  # a turn that changes nothing is no failed move
    assert policy.act(_image(11)) == FORWARD  # the image changed: the move happened
    assert policy.blocked_moves == 1
    plain = NavNetPolicy(_forward_loving("B"))
    plain.reset(None, "B", *open_room())
    assert [plain.act(_image(10)) for _ in range(3)] == [FORWARD] * 3 and plain.blocked_moves == 0
    policy.reset(None, "B", *open_room())  # a new episode has no previous image
    assert policy.act(_image(10)) == FORWARD and policy.blocked_moves == 0


def test_any_change_of_the_image_means_the_move_happened():
    policy = NavNetPolicy(_forward_loving("A"), detect_blocked=True)
    policy.reset(None, "A", *open_room())
    moved = np.full((60, 80, 3), 10, np.uint8)
    moved[0, 0, 0] = 11  # one pixel: a move can change a far, plain view that little
    policy.act(_image(10))
    assert policy.act({"image": moved}) == FORWARD and policy.blocked_moves == 0


def test_a_mapping_network_marks_the_cell_it_ran_into():
    net = _forward_loving("C", mapping=True, map_confidence=0.0)
    with torch.no_grad():  # a detector that sees nothing anywhere
        net.obstacle_detector.head.weight.zero_()
        net.obstacle_detector.head.bias.fill_(0.0)
    floor, goal = open_room()
    logs = []
    for detect in (False, True):
        policy = NavNetPolicy(net, detect_blocked=detect, record=True)
        policy.reset(None, "C", floor, goal)
        policy.act(_image(10))
        policy.act(_image(10))
        logs.append((policy.occupancy.log_odds.clone(), torch.from_numpy(policy.beliefs[-1])[None]))
    (plain, _), (bumped, belief) = logs
    assert float(plain.abs().max()) == 0.0  # logit 0: the detector wrote nothing
    ahead = torch.zeros(1, 9)
    ahead[0, CELL_AHEAD] = LOG_ODDS_LIMIT
    writable = torch.from_numpy((floor < 0.5) & (goal < 0.5))
    want = torch.where(writable, scatter_cone(belief, ahead).clamp(-LOG_ODDS_LIMIT, LOG_ODDS_LIMIT), torch.zeros(()))
    torch.testing.assert_close(bumped, want)
    assert float(bumped.max()) > 0


def test_detect_blocked_needs_images():
    with pytest.raises(ValueError, match="detect_blocked compares camera images"):
        NavNetPolicy(NavNet(config_for_task("grid", planning_steps=2)), detect_blocked=True)


def test_block_obstacles_plans_with_the_map_cells_blocked():
    torch.manual_seed(2)
    net = NavNet(config_for_task("B", **SMALL))
    blocking = NavNet(net.config.replace(block_obstacles=True))
    blocking.load_state_dict(net.state_dict())
    floor, goal = (torch.from_numpy(a)[None] for a in open_room())
    floor[0, 5:12, 9] = 1.0  # a wall between the robot's side and the goal
    reward = net.reward_model(floor, goal)
    blocked = (floor > 0.5)[:, None].expand(-1, 4, -1, -1)
    torch.testing.assert_close(blocking.plan(floor, goal), net.planner.plan(reward, blocked=blocked))
    assert not torch.allclose(blocking.plan(floor, goal), net.plan(floor, goal))
    blocking.plan(floor, goal).square().mean().backward()  # trainable: gradients reach f_R and f_T
    assert all(p.grad is not None and p.grad.abs().sum() > 0
               for p in (*blocking.reward_model.parameters(), *blocking.transition.parameters()))


def test_block_obstacles_is_a_bool():
    with pytest.raises(ValueError, match="block_obstacles must be a bool"):
        config_for_task("B", block_obstacles=1)
