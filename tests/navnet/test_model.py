"""NavNet network: shapes, gradients into every component, closed loop == teacher forcing, checkpoints."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from examples.navnet.evaluation.ablations import SensorLikelihood, TruePose
from examples.navnet.model import (
    CheckpointError,
    NavNet,
    NavNetConfig,
    NavNetPolicy,
    config_for_task,
    load_checkpoint,
    load_model,
    save_checkpoint,
)

SMALL = dict(planning_steps=4, match_channels=8, map_channels=8, image_channels=(4, 4, 4), image_features=8,
             reward_channels=8, actor_hidden=16)


def _net(task: str, **kw) -> NavNet:
    torch.manual_seed(0)
    return NavNet(config_for_task(task, **{**SMALL, **kw}))


def _maps(b: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    floor = (torch.rand(b, 19, 19, generator=g) < 0.2).float()
    floor[:, 0] = floor[:, -1] = floor[:, :, 0] = floor[:, :, -1] = 1.0
    goal = torch.zeros(b, 19, 19)
    goal[:, 9, 9] = 1.0
    floor[:, 9, 9] = 0.0
    return floor, goal


def _obs(task: str, b: int, t: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    if task == "grid":
        return (torch.rand(b, t, 9, generator=g) < 0.5).float()
    return torch.randint(0, 256, (b, t, 60, 80, 3), generator=g, dtype=torch.uint8)


@pytest.mark.parametrize("task", ["grid", "A", "C"])
def test_forward_shapes_and_beliefs(task):
    net = _net(task)
    floor, goal = _maps(2)
    actions = torch.randint(0, 4, (2, 5))
    logits, beliefs = net(floor, goal, _obs(task, 2, 5), actions, return_beliefs=True)
    assert logits.shape == (2, 5, 4)
    assert beliefs.shape == (2, 5, 4, 19, 19)
    assert torch.isfinite(logits).all()
    torch.testing.assert_close(beliefs.flatten(2).sum(-1), torch.ones(2, 5))


def test_initial_belief_uniform_over_free_cells():
    net = _net("grid")
    floor, _ = _maps(3)
    belief = net.initial_belief(floor)
    free = (floor < 0.5).unsqueeze(1).expand(-1, 4, -1, -1)
    assert torch.all(belief[~free] == 0)
    for b in range(3):
        values = belief[b][free[b]]
        torch.testing.assert_close(values, torch.full_like(values, 1.0 / free[b].sum().item()))


#: The paper's proposed Task C extensions (Sec. V): past image features and a local plan section.
EXTENDED = dict(plan_window=5, image_history=True)

COMPONENTS = {
    "grid": ("map_encoder", "observation_encoder", "observation_head", "transition", "reward_model", "actor"),
    "A": ("map_encoder", "observation_encoder", "observation_head", "transition", "reward_model", "actor"),
    "C": ("map_encoder", "observation_encoder", "observation_head", "transition", "reward_model",
          "actor.image_encoder", "actor.plan_fc", "actor.head"),
}


@pytest.mark.parametrize("task, extra", [("grid", {}), ("A", {}), ("C", {}), ("C", EXTENDED)])
def test_gradients_reach_every_component(task, extra):
    net = _net(task, **extra)
    floor, goal = _maps(2)
    actions = torch.randint(0, 4, (2, 6), generator=torch.Generator().manual_seed(1))
    logits = net(floor, goal, _obs(task, 2, 6), actions)
    torch.nn.functional.cross_entropy(logits.reshape(-1, 4), actions.reshape(-1)).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None, f"no gradient reaches {name}"
    for component in COMPONENTS[task]:
        grads = [p.grad.abs().sum() for n, p in net.named_parameters() if n.startswith(component + ".")]
        assert grads, f"component {component} has no parameters"
        assert sum(grads) > 0, f"zero gradient for {component}"


def test_transition_gradient_through_filter_alone():
    # The filter path alone (a single step plans nothing new) must also train f_T.
    net = _net("grid")
    floor, goal = _maps(1)
    q_values = net.plan(floor, goal).detach()
    z = net.likelihood_input(net.log_likelihood(net.map_encoder(floor), net.encode_observations(_obs("grid", 1, 1)[:, 0])[:, None]))
    b0 = net.first_update(net.initial_belief(floor), z[:, 0])
    b1 = net.filter(b0, torch.tensor([0]), z[:, 0])
    net.planner.readout(net.belief_probabilities(b1), q_values).sum().backward()
    assert net.transition.logits.grad.abs().sum() > 0


def test_padding_does_not_change_real_steps():
    net = _net("A")
    floor, goal = _maps(2)
    obs = _obs("A", 2, 6)
    actions = torch.randint(0, 4, (2, 6), generator=torch.Generator().manual_seed(2))
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[1, 4:] = False
    ref = net(floor, goal, obs, actions, mask)
    obs2 = obs.clone()
    obs2[1, 4:] = 0
    actions2 = actions.clone()
    actions2[1, 4:] = -1
    out = net(floor, goal, obs2, actions2, mask)
    torch.testing.assert_close(out[mask], ref[mask])


def test_tbptt_same_forward_as_full_bptt():
    net = _net("grid")
    floor, goal = _maps(2)
    obs, actions = _obs("grid", 2, 9), torch.randint(0, 4, (2, 9))
    torch.testing.assert_close(net(floor, goal, obs, actions, tbptt=3), net(floor, goal, obs, actions))


@pytest.mark.parametrize("task, extra", [("grid", {}), ("C", {}), ("C", EXTENDED)])
def test_closed_loop_policy_matches_teacher_forcing(task, extra):
    """The policy's step-by-step logits equal forward() on the trajectory it produced."""
    net = _net(task, **extra)
    floor, goal = _maps(1)
    obs = _obs(task, 1, 7)
    policy = NavNetPolicy(net, record=True)
    policy.reset(None, task, floor[0].numpy(), goal[0].numpy())
    key = "cone" if task == "grid" else "image"
    actions, logits = [], []
    for t in range(7):
        actions.append(policy.act({key: obs[0, t].numpy()}, {}))
        logits.append(policy.last_logits)
    expected = net(floor, goal, obs, torch.tensor([actions]))
    torch.testing.assert_close(torch.stack(logits), expected[0], rtol=1e-4, atol=1e-5)
    assert len(policy.beliefs) == 7 and policy.beliefs[0].shape == (4, 19, 19)


def test_policy_rejects_missing_observation():
    policy = NavNetPolicy(_net("A"))
    floor, goal = _maps(1)
    policy.reset(None, "A", floor[0].numpy(), goal[0].numpy())
    with pytest.raises(ValueError, match="image"):
        policy.act({"cone": np.zeros(9, np.float32)}, {})


@pytest.mark.parametrize("log_space", [True, False])
def test_sensor_likelihood_replaces_the_observation_model(log_space):
    """The ablation's first belief is Bayes' rule with the cone sensor's likelihood (a numpy reference),
    whatever the image; the next steps predict with f_T as usual."""
    from examples.navnet.world import sensing

    net = _net("A", log_space=log_space)
    floor, goal = _maps(1)
    floor_np = floor[0].numpy()
    occupied = floor_np > 0.5
    pose = tuple(int(v) for v in np.argwhere(~occupied)[7]) + (1,)
    cone = sensing.cone_observation(occupied, (pose[0], pose[1], pose[2]))
    beliefs = []
    for seed in (0, 1):  # two unrelated images
        image = np.random.default_rng(seed).integers(0, 256, (60, 80, 3), dtype=np.uint8)
        policy = SensorLikelihood(NavNetPolicy(net, record=True))
        policy.reset(None, "A", floor_np, goal[0].numpy())
        policy.act({"image": image, "cone": cone}, {})
        beliefs.append(policy.beliefs[0])
    z = sensing.cone_likelihood(cone, occupied, noise=sensing.CONE_NOISE)
    prior = np.broadcast_to(~occupied, z.shape).astype(np.float64)
    expected = z * prior / (z * prior).sum()
    np.testing.assert_allclose(beliefs[0], expected, rtol=1e-4, atol=1e-7)
    np.testing.assert_array_equal(beliefs[0], beliefs[1])
    plain = NavNetPolicy(net, record=True)
    plain.reset(None, "A", floor_np, goal[0].numpy())
    plain.act({"image": image}, {})
    assert not np.allclose(plain.beliefs[0], expected, atol=1e-3)  # f_Z's belief is another one
    with pytest.raises(ValueError, match=r"\['cone', 'image'\].*sensor_likelihood"):
        policy.act({"image": image}, {})


def test_true_pose_replaces_the_filters_belief():
    """The ablation reads out q at the true pose: the belief it records is one-hot there, and an A network's
    action (a function of q alone) no longer depends on the image, while the filter's own belief does."""
    net = _net("A")
    floor, goal = _maps(1)
    floor_np = floor[0].numpy()
    pose = tuple(int(v) for v in np.argwhere(floor_np < 0.5)[11]) + (2,)
    logits, filtered = [], []
    for seed in (0, 1):  # two unrelated images
        image = np.random.default_rng(seed).integers(0, 256, (60, 80, 3), dtype=np.uint8)
        policy = TruePose(NavNetPolicy(net, record=True))
        policy.reset(None, "A", floor_np, goal[0].numpy())
        policy.act({"image": image}, {"pose": pose})
        expected = np.zeros_like(policy.beliefs[0])
        expected[pose[2], pose[0], pose[1]] = 1.0
        np.testing.assert_array_equal(policy.beliefs[0], expected)
        logits.append(policy.last_logits)
        filtered.append(net.belief_probabilities(policy.state.belief))
    torch.testing.assert_close(logits[0], logits[1])
    assert not torch.allclose(filtered[0], filtered[1])
    q = policy.state.q_values[0, :, pose[2], pose[0], pose[1]]
    torch.testing.assert_close(logits[0], net.act_logits(q[None, None], None, torch.zeros(1, 1, dtype=torch.long))[0, -1])
    with pytest.raises(ValueError, match=r"true_pose .*info\['pose'\]"):
        policy.act({"image": image}, {})
    with pytest.raises(ValueError, match=r"info\['pose'\] must be .* inside the \(19, 19\) grid"):
        policy.act({"image": image}, {"pose": (19, 3, 0)})
    assert len(policy.beliefs) == 1 and len(policy.state.values) == 1  # rejected before any change


def test_plan_map_changes_the_plan_not_the_belief():
    """``plan_map`` replaces the map the planner reads; f_Z and the initial belief keep the floor map."""
    net = _net("C", mapping=True)
    floor, goal = _maps(2)
    obs, actions = _obs("C", 2, 4), torch.randint(0, 4, (2, 4))
    logits, beliefs = net(floor, goal, obs, actions, return_beliefs=True)
    same, same_b = net(floor, goal, obs, actions, return_beliefs=True, plan_map=floor.clone())
    torch.testing.assert_close(same, logits)
    other = floor.clone()
    other[:, 8, 8] = other[:, 10, 10] = 1.0  # two obstacles next to the goal
    moved, moved_b = net(floor, goal, obs, actions, return_beliefs=True, plan_map=other)
    torch.testing.assert_close(moved_b, beliefs)
    assert not torch.allclose(moved, logits)
    with pytest.raises(ValueError, match="plan_map must have floor_map's shape"):
        net(floor, goal, obs, actions, plan_map=floor[:1])


def test_plan_each_step_plans_every_step_like_plan():
    """The distinct maps are planned once; every step gets the plan of its own map and goal."""
    net = _net("C", mapping=True)
    floor, goal = _maps(2)
    goal[1] = 0.0
    goal[1, 4, 4] = 1.0  # two trajectories, two goals
    maps = floor[:, None].repeat(1, 5, 1, 1)
    maps[0, 2:, 6, 6] = 1.0  # trajectory 0 sees one obstacle at step 2, another at step 4
    maps[0, 4:, 12, 3] = 1.0
    maps[1, 1:, 8, 8] = 1.0
    got = net.plan_each_step(maps, goal)
    want = torch.stack([torch.stack([net.plan(maps[k, t][None], goal[k][None])[0] for t in range(5)])
                        for k in range(2)])
    torch.testing.assert_close(got, want)


@pytest.mark.parametrize("plan_window", [0, 5])
def test_a_plan_map_per_step_reaches_that_step_and_later_only(plan_window):
    """Step t's readout, plan section and actor use step t's plan: a map that changes at step 2
    leaves the logits of steps 0-1 as they were and changes the rest; the beliefs never change.
    A map that stays the same at every step gives the one-map result."""
    net = _net("C", mapping=True, plan_window=plan_window)
    floor, goal = _maps(2)
    obs, actions = _obs("C", 2, 4), torch.randint(0, 4, (2, 4))
    logits, beliefs = net(floor, goal, obs, actions, return_beliefs=True)
    steady = net(floor, goal, obs, actions, plan_map=floor[:, None].repeat(1, 4, 1, 1))
    torch.testing.assert_close(steady, logits)
    maps = floor[:, None].repeat(1, 4, 1, 1)
    maps[:, 2:, 8, 8] = maps[:, 2:, 10, 10] = 1.0  # two obstacles next to the goal, seen at step 2
    moved, moved_b = net(floor, goal, obs, actions, return_beliefs=True, plan_map=maps)
    torch.testing.assert_close(moved_b, beliefs)
    torch.testing.assert_close(moved[:, :2], logits[:, :2])
    assert not torch.allclose(moved[:, 2], logits[:, 2])
    with pytest.raises(ValueError, match=r"or \(B, T, M, N\) = \(2, 4, 19, 19\)"):
        net(floor, goal, obs, actions, plan_map=maps[:, :3])


def _sampled_actions(policy, seed, steps=12):
    floor, goal = _maps(1)
    policy.reset(None, "grid", floor[0].numpy(), goal[0].numpy())
    policy.reseed(seed)
    return [policy.act({"cone": np.zeros(9, np.float32)}, {}) for _ in range(steps)]


def test_sampled_actions_follow_the_seed_and_the_temperature():
    net = _net("grid")
    with torch.no_grad():  # a strong, state-independent preference for action 2
        net.actor.fc.bias.copy_(torch.tensor([0.0, 0.0, 3.0, 0.0]))
    policy = NavNetPolicy(net, sample=True)
    first = _sampled_actions(policy, 7)
    assert _sampled_actions(policy, 7) == first  # reseeding replays the episode
    assert any(_sampled_actions(policy, s) != first for s in range(8, 12))
    # Temperature: near 0 is the argmax, large is near uniform.
    assert set(_sampled_actions(NavNetPolicy(net, sample=True, temperature=1e-3), 0, 40)) == {2}
    assert len(set(_sampled_actions(NavNetPolicy(net, sample=True, temperature=100.0), 0, 40))) == 4
    for bad in (0, -1.0, float("nan"), "1"):
        with pytest.raises(ValueError, match="temperature"):
            NavNetPolicy(net, sample=True, temperature=bad)


def test_config_validation_names_the_argument():
    with pytest.raises(ValueError, match="observation"):
        NavNetConfig(observation="lidar")
    with pytest.raises(ValueError, match="gamma"):
        NavNetConfig(gamma=1.0)
    with pytest.raises(ValueError, match="planning_steps"):
        NavNetConfig(planning_steps=0)
    with pytest.raises(ValueError, match="history"):
        NavNetConfig(observation="cone", actor="history")
    for bad, message in ((dict(plan_window=4), "plan_window must be 0"), (dict(plan_window=True), "plan_window"),
                         (dict(image_history=1), "image_history must be a bool"),
                         (dict(plan_window=3, num_orientations=8), "num_orientations=4")):
        with pytest.raises(ValueError, match=message):
            config_for_task("C", **bad)
    with pytest.raises(ValueError, match="extend the history actor"):
        config_for_task("A", plan_window=3)
    config = config_for_task("C", planning_steps=7, **EXTENDED)
    assert NavNetConfig.from_dict(config.to_dict()) == config
    # A checkpoint's config from before these fields existed still loads (both off).
    old = {k: v for k, v in config_for_task("C").to_dict().items() if k not in ("plan_window", "image_history")}
    assert NavNetConfig.from_dict(old) == config_for_task("C")


def test_history_actor_checks_the_plan_section():
    net = _net("C", **EXTENDED)
    with pytest.raises(ValueError, match=r"plan_section must have shape \(1, 3, 25\)"):
        net.actor(torch.zeros(1, 3, 4), image_features=torch.zeros(1, 3, 8), actions=torch.zeros(1, 3, dtype=torch.long))


def test_forward_rejects_bad_shapes():
    net = _net("grid")
    floor, goal = _maps(2)
    with pytest.raises(ValueError, match="observations"):
        net(floor, goal, torch.zeros(2, 5, 8), torch.zeros(2, 5, dtype=torch.long))
    with pytest.raises(ValueError, match="floor_map"):
        net(floor[:, :5], goal, torch.zeros(2, 5, 9), torch.zeros(2, 5, dtype=torch.long))


# ------------------------------------------------------------------ checkpoints
def _payload(net: NavNet) -> dict:
    return {"task": "A", "epoch": 1, "config": net.config.to_dict(), "model": net.state_dict()}


def test_checkpoint_round_trip(tmp_path):
    net = _net("A")
    path = save_checkpoint(tmp_path / "ck.pt", _payload(net))
    model, data = load_model(path)
    assert data["task"] == "A" and model.config == net.config
    for (k, v), (k2, v2) in zip(net.state_dict().items(), model.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file was moved, not left behind


def test_config_changes_at_load(tmp_path):
    net = _net("A")
    path = save_checkpoint(tmp_path / "ck.pt", _payload(net))
    model, data = load_model(path, config_changes={"planning_steps": net.config.planning_steps + 5})
    assert model.config == net.config.replace(planning_steps=net.config.planning_steps + 5)
    assert data["config"] == net.config.to_dict()
    with pytest.raises(CheckpointError, match="weights do not fit"):
        load_model(path, config_changes={"reward_channels": net.config.reward_channels + 1})
    with pytest.raises(ValueError, match="planning_steps"):
        load_model(path, config_changes={"planning_steps": 0})


def test_corrupted_checkpoint_gives_clear_error(tmp_path):
    path = save_checkpoint(tmp_path / "ck.pt", _payload(_net("grid")))
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])  # truncated
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(path)
    path.write_bytes(b"\x00garbage" * 100)
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(path)


def test_foreign_checkpoint_gives_clear_error(tmp_path):
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, foreign)
    with pytest.raises(CheckpointError, match="not a NavNet checkpoint"):
        load_checkpoint(foreign)
    torch.save(torch.zeros(3), foreign)
    with pytest.raises(CheckpointError, match="not a NavNet checkpoint"):
        load_checkpoint(foreign)
    # Pickled code is refused (weights_only=True), not executed.
    torch.save({"format": "navnet-checkpoint", "obj": NavNetConfig()}, foreign)
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(foreign)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_checkpoint_version_and_weight_mismatch(tmp_path):
    net = _net("grid")
    path = tmp_path / "ck.pt"
    save_checkpoint(path, _payload(net))
    data = torch.load(path, weights_only=True)
    data["version"] = 99
    torch.save(data, path)
    with pytest.raises(CheckpointError, match="version 99"):
        load_checkpoint(path)
    bad = _payload(net)
    bad["config"] = _net("A").config.to_dict()  # weights of the grid network, config of the image one
    save_checkpoint(path, bad)
    with pytest.raises(CheckpointError, match="do not fit"):
        load_model(path)


def test_belief_loss_trains_the_filter_blocks_only():
    """The localisation loss reaches f_Z and f_T and nothing the belief does not depend on."""
    from examples.navnet.training.losses import belief_nll

    net = _net("grid")
    floor, goal = _maps(2)
    actions = torch.randint(0, 4, (2, 6), generator=torch.Generator().manual_seed(2))
    poses = torch.stack([torch.full((2, 6), 5), torch.full((2, 6), 5), actions % 4], dim=-1)
    _, beliefs = net(floor, goal, _obs("grid", 2, 6), actions, return_beliefs=True)
    belief_nll(beliefs, poses, torch.ones(2, 6, dtype=torch.bool)).backward()
    for component in ("map_encoder", "observation_encoder", "observation_head", "transition"):
        assert sum(p.grad.abs().sum() for n, p in net.named_parameters() if n.startswith(component + ".")) > 0, component
    for component in ("reward_model", "actor"):
        assert all(p.grad is None for n, p in net.named_parameters() if n.startswith(component + ".")), component
