"""DAgger: the expert labels the learner's states; rollout datasets; training on their labels."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from test_data import assert_same_contents, shard_contents
from test_train import TINY, make_dataset

from examples.common.splits import SPLIT_OFFSETS
from examples.navnet import data, generate, train
from examples.navnet.data.dagger import LEARNER_STREAM, ExpertLabelledPolicy
from examples.navnet.data.provenance import checkpoint_digest
from examples.navnet.expert import ClairvoyantExpert
from examples.navnet.model import NavNet, config_for_task, save_checkpoint
from examples.navnet.training import epochs
from examples.navnet.world import sensing
from examples.navnet.world.episodes import make_layout, sample_start, task_maps
from examples.navnet.world.grid import NUM_ACTIONS, NUM_ORIENTATIONS, step_pose
from examples.navnet.world.rollout import run_episode

torch.set_num_threads(1)


class RandomLearner:
    """Uniformly random actions: drives the robot far from the expert's states."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self.executed_actions: list[int] = []

    def reset(self, *args) -> None:
        self.executed_actions = []

    def act(self, observation, info) -> int:
        return int(self.rng.integers(0, NUM_ACTIONS))

    def executed(self, action: int) -> None:
        self.executed_actions.append(action)


class RecordingExpert(ClairvoyantExpert):
    """The expert, keeping a copy of its belief after every observation."""

    def reset(self, *args, **kwargs) -> None:
        super().reset(*args, **kwargs)
        self.history = []

    def act(self, observation, info=None) -> int:
        action = super().act(observation, info)
        self.history.append(self.belief[0].numpy().copy())
        return action


def dense_filter_beliefs(collide: np.ndarray, goal, observations, actions, noise: float) -> list[np.ndarray]:
    """Reference Bayes filter over every (l, i, j) by enumeration (numpy, independent of algoprior)."""
    m, n = collide.shape
    belief = np.broadcast_to(~collide, (NUM_ORIENTATIONS, m, n)).astype(np.float64)
    belief[:, goal[0], goal[1]] = 0.0
    out = []
    for t, cone in enumerate(observations):
        if t > 0:
            moved = np.zeros_like(belief)
            for l, i, j in zip(*np.nonzero(belief)):
                if (i, j) == tuple(goal):
                    nxt = (i, j, l)  # the goal is absorbing
                else:
                    nxt, _ = step_pose((i, j, l), actions[t - 1], collide)
                moved[nxt[2], nxt[0], nxt[1]] += belief[l, i, j]
            belief = moved
        belief = belief * sensing.cone_likelihood(cone, collide, noise=noise)
        belief = belief / belief.sum()
        out.append(belief)
    return out


@pytest.mark.parametrize("seed", [3, 11])
def test_expert_belief_follows_the_executed_actions(seed):
    layout = make_layout("grid", seed)
    _, collide = task_maps(layout, "grid")
    expert = RecordingExpert()
    driver = ExpertLabelledPolicy(RandomLearner(seed), expert)
    start = sample_start(layout, "grid", np.random.default_rng(seed))
    result = run_episode(layout, "grid", driver, start, max_steps=25)
    assert len(driver.labels) == result.steps
    assert (np.asarray(driver.labels) != result.actions).any(), "the learner should disagree with the expert"
    reference = dense_filter_beliefs(collide, layout.goal, result.observations, result.actions, expert.config.noise)
    for t, (got, want) in enumerate(zip(expert.history, reference)):
        np.testing.assert_allclose(got, want, atol=1e-9, err_msg=f"step {t}")


def test_expert_probability_one_is_the_expert():
    layout = make_layout("grid", 5)
    for k in range(3):
        start = sample_start(layout, "grid", np.random.default_rng([5, k]))
        alone = run_episode(layout, "grid", ClairvoyantExpert(), start)
        driver = ExpertLabelledPolicy(RandomLearner(k), ClairvoyantExpert(), expert_probability=1.0)
        mixed = run_episode(layout, "grid", driver, start)
        np.testing.assert_array_equal(mixed.actions, alone.actions)
        assert driver.labels == alone.actions.tolist()


def test_mixing_probability_is_respected():
    layout = make_layout("grid", 8)
    learner = RandomLearner(1)
    driver = ExpertLabelledPolicy(learner, ClairvoyantExpert(), expert_probability=0.5, seed=4)
    taken = learned = 0
    for k in range(6):
        start = sample_start(layout, "grid", np.random.default_rng([8, k]))
        res = run_episode(layout, "grid", driver, start, max_steps=40)
        taken += res.steps
        learned += int(sum(a != lab for a, lab in zip(res.actions, driver.labels)))
    # Roughly half of the steps are the learner's, and a random learner disagrees 3/4 of the time.
    assert 0.2 < learned / taken < 0.6


def test_bad_arguments():
    with pytest.raises(ValueError, match="expert_probability"):
        ExpertLabelledPolicy(RandomLearner(), ClairvoyantExpert(), expert_probability=1.5)

    class NoExecuted:
        def reset(self, *args): ...
        def act(self, observation, info): return 0

    with pytest.raises(TypeError, match="learner must have an executed"):
        ExpertLabelledPolicy(NoExecuted(), ClairvoyantExpert())
    with pytest.raises(RuntimeError, match="follows an act"):
        ClairvoyantExpert().executed(0)
    expert = ClairvoyantExpert()
    expert.reset(make_layout("grid", 0), "grid")
    expert.act({}, {"pose": sample_start(make_layout("grid", 0), "grid", np.random.default_rng(0))})
    with pytest.raises(ValueError, match="action must be an int"):
        expert.executed(7)


# ------------------------------------------------------------------ generate --learner
@pytest.fixture(scope="module")
def grid_learner(tmp_path_factory):
    torch.manual_seed(0)
    config = config_for_task("grid", planning_steps=3)
    path = tmp_path_factory.mktemp("learner") / "grid.pt"
    save_checkpoint(path, {"task": "grid", "config": config.to_dict(), "model": NavNet(config).state_dict()})
    return path


LEARNER_ARGS = ["--task", "grid", "--envs", "3", "--trajectories", "2", "--envs-per-shard", "2", "--no-progress"]


def test_learner_rollouts_are_labelled_and_resume_exactly(grid_learner, tmp_path):
    out = tmp_path / "dagger"
    assert generate.main([*LEARNER_ARGS, "--learner", str(grid_learner), "--out", str(out)]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["learner"]["sha256"] == checkpoint_digest(grid_learner)
    assert manifest["counts"]["kept"] == manifest["counts"]["attempted"] == 6  # failures are kept too
    ds = data.TrajectoryDataset(out)
    for i in range(len(ds)):
        item = ds[i]
        assert item["labels"].shape == item["actions"].shape
        assert item["labels"].min() >= 0 and item["labels"].max() < NUM_ACTIONS
    assert any((ds[i]["labels"] != ds[i]["actions"]).any() for i in range(len(ds))), "an untrained learner disagrees"
    # Interrupted after the first shard: rerunning regenerates the rest bit for bit.
    before = shard_contents(out)
    data.shard_path(out, 1).unlink()
    assert generate.main([*LEARNER_ARGS, "--learner", str(grid_learner), "--out", str(out)]) == 0
    assert_same_contents(before, shard_contents(out))
    # Expert demonstrations carry no labels; their items label with the executed actions.
    demo = tmp_path / "demo"
    assert generate.main([*LEARNER_ARGS, "--out", str(demo)]) == 0
    item = data.TrajectoryDataset(demo)[0]
    np.testing.assert_array_equal(item["labels"], item["actions"])


def test_each_dagger_round_draws_its_own_starts(grid_learner, tmp_path):
    def starts(round_):
        out = tmp_path / f"round{round_}"
        argv = [*LEARNER_ARGS, "--learner", str(grid_learner), "--dagger-round", str(round_), "--out", str(out)]
        assert generate.main(argv) == 0
        assert json.loads((out / "manifest.json").read_text())["learner"]["round"] == round_
        ds = data.TrajectoryDataset(out)
        return [tuple(ds[i]["poses"][0]) for i in range(len(ds))]

    first, second = starts(1), starts(2)
    layouts = [make_layout("grid", SPLIT_OFFSETS["train"] + i) for i in range(3)]
    expected = [tuple(sample_start(lay, "grid", np.random.default_rng([SPLIT_OFFSETS["train"] + i, a, LEARNER_STREAM])))
                for i, lay in enumerate(layouts) for a in range(2)]
    assert first == expected  # round 1 keeps the stream of earlier rollout datasets
    assert first != second


def test_sampling_learner_rollouts_are_reproducible(grid_learner, tmp_path):
    def actions(name, *extra):
        out = tmp_path / name
        assert generate.main([*LEARNER_ARGS, "--learner", str(grid_learner), *extra, "--out", str(out)]) == 0
        ds = data.TrajectoryDataset(out)
        return out, [ds[i]["actions"].tolist() for i in range(len(ds))]

    greedy_out, greedy = actions("greedy")
    assert "temperature" not in json.loads((greedy_out / "manifest.json").read_text())["learner"]
    out, sampled = actions("sampled", "--learner-temperature", "2")
    assert json.loads((out / "manifest.json").read_text())["learner"]["temperature"] == 2.0
    assert sampled != greedy
    before = shard_contents(out)
    data.shard_path(out, 0).unlink()  # a resumed shard samples the same actions
    assert actions("sampled", "--learner-temperature", "2")[1] == sampled
    assert_same_contents(before, shard_contents(out))


def test_learner_arguments_are_checked(grid_learner, tmp_path, capsys):
    cases = [
        ([*LEARNER_ARGS, "--learner", str(tmp_path / "missing.pt")], "no such checkpoint"),
        ([*LEARNER_ARGS, "--expert-probability", "0.5"], "applies to --learner"),
        ([*LEARNER_ARGS, "--dagger-round", "2"], "applies to --learner"),
        ([*LEARNER_ARGS, "--learner-temperature", "0.5"], "applies to --learner"),
        ([*LEARNER_ARGS, "--learner", str(grid_learner), "--learner-temperature", "0"], "--learner-temperature"),
        ([*LEARNER_ARGS, "--learner", str(grid_learner), "--dagger-round", "0"], "--dagger-round"),
        ([*LEARNER_ARGS, "--learner", str(grid_learner), "--expert-probability", "2"], "probability in [0, 1]"),
        ([*LEARNER_ARGS[:1], "A", *LEARNER_ARGS[2:], "--learner", str(grid_learner)], "trained for task 'grid'"),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit):
            generate.main([*argv, "--out", str(tmp_path / "o")])
        assert message in capsys.readouterr().err
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(SystemExit):
        generate.main([*LEARNER_ARGS, "--learner", str(tmp_path / "junk.pt"), "--out", str(tmp_path / "o")])
    assert "not a readable checkpoint" in capsys.readouterr().err


def test_mixed_label_presence_is_refused(tmp_path):
    traj = dict(observations=np.zeros((2, 9)), actions=np.array([0, 1]), poses=np.ones((2, 3), int), attempt=0)
    env = dict(seed=0, floor_map=np.zeros((19, 19)), goal=(1, 3), attempted=2,
               trajectories=[traj, dict(traj, labels=np.array([2, 2]))])
    with pytest.raises(ValueError, match="all trajectories or none"):
        data.write_shard(tmp_path, 0, [env], block=(0, 1))


# ------------------------------------------------------------------ training on rollouts
def labelled_dataset(root, label: int):
    """A synthetic rollout dataset whose labels are all ``label`` (actions stay random)."""
    make_dataset(root, "grid", envs=3, seed=9, first_seed=100)
    with np.load(data.shard_path(root, 0)) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["labels"] = np.full_like(arrays["actions"], label)
    with open(data.shard_path(root, 0), "wb") as fh:
        data.shards._savez(fh, arrays)
    data.write_manifest(root, {"task": "grid", "images": False, "envs_per_shard": 3})  # the new shard's checksum
    return root


def test_training_targets_the_labels(tmp_path, monkeypatch):
    grid = make_dataset(tmp_path / "demo", "grid", envs=4)
    rollouts = labelled_dataset(tmp_path / "dagger", label=3)
    targets = []
    original = epochs.masked_loss

    def spy(logits, actions, mask):
        targets.append(actions[mask].clone())
        return original(logits, actions, mask)

    monkeypatch.setattr(epochs, "masked_loss", spy)
    summary = train.main(["--task", "grid", "--data", str(grid), str(rollouts), "--val-data", str(rollouts),
                          "--out", str(tmp_path / "run"), "--epochs", "1", *TINY])
    assert summary["train_trajectories"] == len(data.TrajectoryDataset(grid)) + len(data.TrajectoryDataset(rollouts))
    # Validation batches come from the rollouts only: their targets are the labels, not the actions.
    n_val = int(sum(len(data.TrajectoryDataset(rollouts)[i]["actions"]) for i in range(len(data.TrajectoryDataset(rollouts)))))
    val_targets = torch.cat(targets)[-n_val:]
    assert (val_targets == 3).all()


def test_training_refuses_mixed_tasks(tmp_path):
    grid = make_dataset(tmp_path / "g", "grid", envs=2)
    other = make_dataset(tmp_path / "a", "A", envs=1, trajs=1)
    with pytest.raises(ValueError, match="holds task 'A'"):
        train.main(["--task", "grid", "--data", str(grid), str(other), "--out", str(tmp_path / "r"), *TINY])
