"""Training CLI: outputs, exact resume, curriculum initialisation, argument validation, DDP."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from examples.common.runs import read_log
from examples.navnet import data, train
from examples.navnet.model import (
    CheckpointError,
    NavNet,
    config_for_task,
    load_checkpoint,
    load_model,
    save_checkpoint,
    train_config_of,
)
from examples.navnet.training import curriculum, datasets, epochs, loop
from examples.navnet.training.distributed import ProcessGroup

REPO = Path(__file__).resolve().parents[2]
#: The keys of every line of a run's log.jsonl, in order.
LOG_KEYS = ["epoch", "train_steps_per_second", "skipped_batches", "lr", "train_loss", "train_accuracy",
            "train_belief_nll", "train_cone_bce", "val_loss", "val_accuracy", "val_belief_nll", "val_cone_bce",
            "train_seconds", "val_seconds", "elapsed"]
#: What depends on the clock, not on the training.
TIMING = ("train_steps_per_second", "train_seconds", "val_seconds", "elapsed")
TINY = ["--planning-steps", "3", "--width", "0.25", "--batch-size", "3", "--threads", "1", "--no-progress",
        "--device", "cpu"]


def make_dataset(root: Path, task: str, envs: int = 4, trajs: int = 2, seed: int = 0, first_seed: int = 0) -> Path:
    """A small synthetic demonstration dataset in the on-disk format of examples.navnet.data."""
    rng = np.random.default_rng(seed)
    images = task != "grid"
    env_list = []
    for e in range(envs):
        floor = (rng.random((19, 19)) < 0.2).astype(np.float32)
        floor[0] = floor[-1] = floor[:, 0] = floor[:, -1] = 1
        floor[5, 5] = 0
        trajectories = []
        for k in range(trajs):
            t = int(rng.integers(3, 7))
            traj = {"observations": (rng.random((t, 9)) < 0.5).astype(np.float32),
                    "actions": rng.integers(0, 4, t), "poses": rng.integers(1, 18, (t, 3)) % [19, 19, 4],
                    "attempt": k}
            if images:
                traj["images"] = rng.integers(0, 256, (t, 60, 80, 3), dtype=np.uint8)
            trajectories.append(traj)
        env_list.append({"seed": first_seed + e, "floor_map": floor, "goal": (5, 5), "trajectories": trajectories,
                         "attempted": trajs})
    data.write_shard(root, 0, env_list, block=(first_seed, first_seed + envs), images=images)
    data.write_manifest(root, {"task": task, "images": images, "envs_per_shard": envs})
    return root


@pytest.fixture(scope="module")
def grid_data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("grid"), "grid", envs=5)


def test_help_runs():
    with pytest.raises(SystemExit) as info:
        train.main(["--help"])
    assert info.value.code == 0


def test_train_writes_outputs(grid_data, tmp_path):
    out = tmp_path / "run"
    summary = train.main(["--task", "grid", "--data", str(grid_data), "--out", str(out), "--epochs", "2", *TINY])
    for name in ("last.pt", "best.pt", "log.jsonl", "curve.png", "summary.json"):
        assert (out / name).is_file(), name
    assert not (out / "log.csv").exists()
    rows = read_log(out)
    assert [r["epoch"] for r in rows] == [1, 2] and all(list(r) == LOG_KEYS for r in rows)
    assert all(np.isfinite(r["train_loss"]) and np.isfinite(r["val_loss"]) for r in rows)
    assert all(np.isnan(r["train_cone_bce"]) for r in rows)  # no mapping: no detector
    assert 0 < rows[0]["elapsed"] <= rows[1]["elapsed"]
    history = load_checkpoint(out / "last.pt")["history"]
    assert _comparable(rows) == _comparable(history) == _comparable(summary["history"])
    assert summary["val_trajectories"] > 0 and summary["train_trajectories"] > 0
    ckpt = load_checkpoint(out / "last.pt")
    assert ckpt["epoch"] == 2 and ckpt["task"] == "grid"
    model, _ = load_model(out / "best.pt")
    assert isinstance(model, NavNet)


def test_validation_split_is_by_environment(grid_data):
    ds = data.TrajectoryDataset(grid_data)
    seeds = datasets.trajectory_seeds(ds)
    assert seeds.tolist() == [ds[i]["seed"] for i in range(len(ds))]
    tr, va = datasets.split_by_seed(seeds, 0.4, seed=3)
    assert len(va) > 0 and not set(seeds[tr]) & set(seeds[va])
    assert sorted(tr.tolist() + va.tolist()) == list(range(len(ds)))


@pytest.mark.parametrize("schedule", ["plateau", "cosine"])
def test_resume_is_exact(grid_data, tmp_path, monkeypatch, schedule):
    """2 epochs straight == killed after the 1st epoch's checkpoint, before its log, then the same
    command with --resume: weights, optimiser, learning rate, RNG, log."""
    common = ["--task", "grid", "--data", str(grid_data), *TINY, "--seed", "5", "--lr-schedule", schedule,
              "--epochs", "2"]
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    train.main([*common, "--out", str(straight)])
    write_log = loop.write_log

    def killed(out, history):
        raise KeyboardInterrupt

    monkeypatch.setattr(loop, "write_log", killed)
    with pytest.raises(KeyboardInterrupt):
        train.main([*common, "--out", str(resumed), "--resume"])
    assert load_checkpoint(resumed / "last.pt")["epoch"] == 1 and not (resumed / "log.jsonl").exists()
    monkeypatch.setattr(loop, "write_log", write_log)
    train.main([*common, "--out", str(resumed), "--resume"])
    a, b = load_checkpoint(straight / "last.pt"), load_checkpoint(resumed / "last.pt")
    assert a["epoch"] == b["epoch"] == 2
    for key in a["model"]:
        assert torch.equal(a["model"][key], b["model"][key]), key
    for sa, sb in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values()):
        for key in sa:
            assert torch.equal(torch.as_tensor(sa[key]), torch.as_tensor(sb[key])), key
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"])
    assert torch.equal(a["rng"]["numpy"]["keys"], b["rng"]["numpy"]["keys"])
    assert a["rng"]["python"] == b["rng"]["python"]
    assert [r["train_loss"] for r in a["history"]] == [r["train_loss"] for r in b["history"]]
    assert [r["lr"] for r in a["history"]] == [r["lr"] for r in b["history"]]
    # one line per epoch, none lost or repeated: the straight run's, but for the clock
    assert _comparable(read_log(straight), TIMING) == _comparable(read_log(resumed), TIMING)
    assert [r["epoch"] for r in read_log(resumed)] == [1, 2]
    assert _comparable(read_log(resumed)) == _comparable(b["history"])


def _comparable(rows: list[dict], without: tuple = ()) -> list[dict]:
    """Log rows without the keys ``without``, NaN as a string: equal rows compare equal (NaN != NaN)."""
    return [{k: "nan" if isinstance(v, float) and np.isnan(v) else v for k, v in r.items() if k not in without}
            for r in rows]


def test_a_resumed_run_logs_its_wall_clock_from_the_history(grid_data, tmp_path):
    """The run's ``elapsed`` goes on from the last logged epoch's: a resumed run counts the time before it."""
    common = ["--task", "grid", "--data", str(grid_data), *TINY, "--out", str(tmp_path / "r")]
    train.main([*common, "--epochs", "1"])
    (first,) = read_log(tmp_path / "r")
    train.main([*common, "--epochs", "2", "--resume"])
    rows = read_log(tmp_path / "r")
    assert rows[0] == first and rows[1]["elapsed"] > first["elapsed"]


def test_cosine_schedule_anneals_to_zero_and_resume_keeps_the_schedule(grid_data, tmp_path):
    common = ["--task", "grid", "--data", str(grid_data), *TINY, "--out", str(tmp_path / "r"), "--lr", "0.01"]
    summary = train.main([*common, "--epochs", "2", "--lr-schedule", "cosine"])
    lrs = [r["lr"] for r in load_checkpoint(tmp_path / "r" / "last.pt")["history"]]
    assert lrs == pytest.approx([0.005, 0.0], abs=1e-12)  # the rate the next epoch uses: lr (1 + cos(pi e / E)) / 2
    assert summary["final"]["lr"] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(CheckpointError, match="--lr-schedule cosine"):
        train.main([*common, "--epochs", "2", "--resume"])
    with pytest.raises(CheckpointError, match="anneals its learning rate over --epochs 2"):
        train.main([*common, "--epochs", "3", "--resume", "--lr-schedule", "cosine"])


def test_resume_refuses_another_network(grid_data, tmp_path):
    out = tmp_path / "run"
    train.main(["--task", "grid", "--data", str(grid_data), "--out", str(out), "--epochs", "1", *TINY])
    with pytest.raises(CheckpointError, match="another task or network"):
        train.main(["--task", "grid", "--data", str(grid_data), "--out", str(out), "--epochs", "2", "--resume",
                    *TINY, "--planning-steps", "5"])


def test_resume_reports_corrupted_checkpoint(grid_data, tmp_path):
    out = tmp_path / "run"
    train.main(["--task", "grid", "--data", str(grid_data), "--out", str(out), "--epochs", "1", *TINY])
    (out / "last.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        train.main(["--task", "grid", "--data", str(grid_data), "--out", str(out), "--epochs", "2", "--resume", *TINY])


def test_curriculum_initialisation(tmp_path):
    small = dict(planning_steps=3, match_channels=4, map_channels=4, image_channels=(4, 4, 4), image_features=4,
                 reward_channels=4, actor_hidden=4)
    nets = {t: NavNet(config_for_task(t, **small)) for t in ("grid", "A", "B", "C")}
    for task, net in nets.items():
        save_checkpoint(tmp_path / f"{task}.pt", {"task": task, "config": net.config.to_dict(), "model": net.state_dict()})
    # grid -> A: everything but the observation encoder/head (cone vs image).
    a = NavNet(config_for_task("A", **small))
    curriculum.initialise_from(a, tmp_path / "grid.pt")
    assert torch.equal(a.transition.logits, nets["grid"].transition.logits)
    assert torch.equal(a.map_encoder.net[0].weight, nets["grid"].map_encoder.net[0].weight)
    assert torch.equal(a.actor.fc.weight, nets["grid"].actor.fc.weight)
    assert not torch.equal(a.observation_head.weight, nets["grid"].observation_head.weight)
    # Task C (paper footnote): filter + planner from A, the actor's visual block from B.
    c = NavNet(config_for_task("C", **small))
    curriculum.initialise_from(c, tmp_path / "A.pt")
    curriculum.initialise_from(c, tmp_path / "B.pt", actor_visual=True)
    for name, value in nets["A"].state_dict().items():
        if not name.startswith("actor."):
            assert torch.equal(c.state_dict()[name], value), name
    for name, value in nets["B"].observation_encoder.state_dict().items():
        assert torch.equal(c.actor.image_encoder.state_dict()[name], value), name
    with pytest.raises(ValueError, match="history actor"):
        curriculum.initialise_from(NavNet(config_for_task("A", **small)), tmp_path / "B.pt", actor_visual=True)


def test_extended_actor_starts_as_the_paper_actor(tmp_path):
    """--init from a paper-actor C network into one with the plan section and past images: same logits."""
    small = dict(planning_steps=3, match_channels=4, map_channels=4, image_channels=(4, 4, 4), image_features=4,
                 reward_channels=4, actor_hidden=8)
    torch.manual_seed(0)
    paper = NavNet(config_for_task("C", **small))
    for param in paper.actor.parameters():  # non-trivial weights everywhere (the output layer starts near 0)
        torch.nn.init.normal_(param)
    save_checkpoint(tmp_path / "C.pt", {"task": "C", "config": paper.config.to_dict(), "model": paper.state_dict()})
    wide = NavNet(config_for_task("C", **small, plan_window=3, image_history=True))
    report = curriculum.initialise_from(wide, tmp_path / "C.pt")
    assert report == {"loaded": len(paper.state_dict()), "skipped": 0, "widened": 2}
    g = torch.Generator().manual_seed(3)
    floor = torch.ones(1, 19, 19)
    floor[0, 1:-1, 1:-1] = 0.0
    goal = torch.zeros(1, 19, 19)
    goal[0, 5, 5] = 1.0
    obs = torch.randint(0, 256, (1, 6, 60, 80, 3), generator=g, dtype=torch.uint8)
    actions = torch.randint(0, 4, (1, 6), generator=g)
    with torch.no_grad():
        torch.testing.assert_close(wide(floor, goal, obs, actions), paper(floor, goal, obs, actions))
    # Another history length moves pi_t's columns: plan_fc's first layer is left as built, not widened.
    longer = NavNet(config_for_task("C", **small, history=6, plan_window=3))
    before = longer.actor.plan_fc[0].weight.clone()
    assert curriculum.initialise_from(longer, tmp_path / "C.pt") == {"loaded": len(paper.state_dict()) - 1, "skipped": 1}
    assert torch.equal(longer.actor.plan_fc[0].weight, before)


@pytest.mark.parametrize("argv, message", [
    (["--epochs", "0"], "expected an integer in [1, 10000]"),
    (["--val-fraction", "1.5"], "[0, 1)"),
    (["--belief-loss", "-1"], "non-negative"),
    (["--init", "missing.pt"], "no such checkpoint"),
    (["--init-actor-visual", "x.pt"], ""),
    (["--history", "6"], "--history applies to --task C"),
    (["--plan-window", "3"], "--plan-window applies to --task C"),
    (["--image-history"], "--image-history applies to --task C"),
    (["--history", "0"], "expected an integer in [1, 100]"),
])
def test_bad_arguments_exit_with_message(grid_data, tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as info:
        train.main(["--task", "grid", "--data", str(grid_data), "--out", str(tmp_path / "r"), *argv])
    assert info.value.code == 2
    assert message in capsys.readouterr().err


def test_missing_dataset_and_task_mismatch(grid_data, tmp_path, capsys):
    with pytest.raises(SystemExit):
        train.main(["--task", "grid", "--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "r")])
    assert "manifest.json" in capsys.readouterr().err
    with pytest.raises(ValueError, match="holds task 'grid'"):
        train.main(["--task", "A", "--data", str(grid_data), "--out", str(tmp_path / "r"), *TINY])


def test_image_task_trains(tmp_path):
    root = make_dataset(tmp_path / "c", "C", envs=3, trajs=1)
    summary = train.main(["--task", "C", "--data", str(root), "--out", str(tmp_path / "run"), "--epochs", "1",
                          "--val-fraction", "0.3", "--tbptt", "2", "--cache", "--history", "6", *TINY])
    assert np.isfinite(summary["final"]["train_loss"])
    net, _ = load_model(tmp_path / "run" / "last.pt")
    assert net.actor.history == 6
    assert net.actor.plan_fc[0].in_features == (6 + 1) * 4 + 6 * 4  # q_t..q_{t-6}, u_{t-1}..u_{t-6}


def test_task_c_actor_extensions_train(tmp_path, capsys):
    root = make_dataset(tmp_path / "c", "C", envs=3, trajs=1)
    run = tmp_path / "run"
    train.main(["--task", "C", "--data", str(root), "--out", str(run), "--epochs", "1", "--val-fraction", "0.3",
                "--plan-window", "3", "--image-history", *TINY])
    net, _ = load_model(run / "last.pt")
    assert (net.config.plan_window, net.config.image_history) == (3, True)
    assert net.actor.plan_fc[0].in_features == 5 * 4 + 4 * 4 + 9
    with pytest.raises(SystemExit):
        train.main(["--task", "C", "--data", str(root), "--out", str(run), "--plan-window", "4", *TINY])
    assert "--plan-window must be odd" in capsys.readouterr().err


@pytest.mark.slow
def test_torchrun_two_gloo_processes(grid_data, tmp_path):
    out = tmp_path / "ddp"
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "examples.navnet.train", "--task", "grid", "--data", str(grid_data), "--out", str(out),
           "--epochs", "1", *TINY]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = (out / "summary.json").read_text()
    assert '"processes": 2' in summary
    assert load_checkpoint(out / "last.pt")["epoch"] == 1


def test_transition_learning_rate_group():
    model = NavNet(config_for_task("grid", planning_steps=2))
    groups = curriculum.param_groups(model, 1e-3, 10.0)
    assert [g["name"] for g in groups] == ["network", "transition"]
    assert groups[1]["lr"] == pytest.approx(1e-2)
    assert groups[1]["params"] == [model.transition.logits]
    ids = [id(p) for g in groups for p in g["params"]]
    assert len(ids) == len(set(ids)) == len(list(model.parameters()))


class _Blows(torch.nn.Module):
    """Logits that are finite on the first batch and NaN on the second (a diverging step)."""

    def __init__(self):
        super().__init__()
        self.weight = torch.nn.Parameter(torch.zeros(4))
        self.calls = 0

    def forward(self, floor, goal, obs, actions, mask, tbptt=None, return_beliefs=False):
        self.calls += 1
        scale = 1.0 if self.calls == 1 else float("nan")
        beliefs = torch.full((*actions.shape, 4, 19, 19), 1 / (4 * 19 * 19))
        return (self.weight * scale).expand(*actions.shape, 4), beliefs


def test_non_finite_gradient_skips_the_step(grid_data):
    model = _Blows()
    optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
    loader = torch.utils.data.DataLoader(data.TrajectoryDataset(grid_data), batch_size=3,
                                         collate_fn=data.collate_trajectories)
    batches = list(loader)[:2]
    result = epochs.run_epoch(model, batches, config_for_task("grid"), optimizer=optimizer, grad_clip=10.0,
                              device=torch.device("cpu"), progress=False, desc="t", dist_=ProcessGroup("cpu"))
    assert result["skipped"] == 1
    assert torch.isfinite(model.weight).all() and model.weight.abs().sum() > 0  # first step taken, second not


def test_mapping_detector_trains_alone_from_a_task_c_network(tmp_path):
    """--mapping --train-only obstacle_detector: the detector starts from the actor's image CNN, learns
    from the cone readings, and nothing else moves."""
    root = make_dataset(tmp_path / "c", "C", envs=3, trajs=2)
    train.main(["--task", "C", "--data", str(root), "--out", str(tmp_path / "C"), "--epochs", "1",
                "--val-fraction", "0.3", *TINY])
    run = tmp_path / "C-map"
    summary = train.main(["--task", "C", "--mapping", "--map-threshold", "2.5", "--data", str(root), "--out", str(run),
                          "--epochs", "2", "--val-fraction", "0.3", "--init", str(tmp_path / "C" / "last.pt"),
                          "--train-only", "obstacle_detector", "--lr", "0.01", *TINY])
    source, _ = load_model(tmp_path / "C" / "last.pt")
    mapped, _ = load_model(run / "last.pt")
    assert (mapped.config.mapping, mapped.config.map_threshold) == (True, 2.5)
    for name, value in source.state_dict().items():
        assert torch.equal(mapped.state_dict()[name], value), name
    moved = [not torch.equal(mapped.obstacle_detector.encoder.state_dict()[k], v)
             for k, v in source.actor.image_encoder.state_dict().items()]
    assert any(moved)
    history = summary["final"]
    assert np.isfinite(history["train_cone_bce"]) and np.isfinite(history["val_cone_bce"])
    assert np.isnan(history["train_loss"]) and np.isnan(history["val_loss"])  # only the detector ran
    assert summary["best_val_loss"] == pytest.approx(min(r["val_cone_bce"] for r in load_checkpoint(run / "last.pt")["history"]))
    rows = read_log(run)
    assert rows[1]["train_cone_bce"] < rows[0]["train_cone_bce"]
    assert all(np.isnan(r["train_loss"]) and np.isnan(r["val_accuracy"]) for r in rows)  # logged as NaN
    # Initialisation alone copies the actor's image CNN into the detector.
    fresh = NavNet(mapped.config)
    curriculum.initialise_from(fresh, tmp_path / "C" / "last.pt")
    for key, value in source.actor.image_encoder.state_dict().items():
        assert torch.equal(fresh.obstacle_detector.encoder.state_dict()[key], value), key


def test_detector_epoch_equals_the_whole_network_epoch(tmp_path):
    """With everything but the detector frozen, the detector-only epoch takes the steps the full
    forward pass takes (the action and belief losses do not reach the detector) and reports its BCE."""
    root = make_dataset(tmp_path / "c", "C", envs=3, trajs=2)
    config = config_for_task("C", planning_steps=3, match_channels=4, map_channels=4, image_channels=(4, 4, 4),
                             image_features=4, reward_channels=4, actor_hidden=8, mapping=True)
    torch.manual_seed(0)
    whole = NavNet(config)
    alone = NavNet(config)
    alone.load_state_dict(whole.state_dict())
    curriculum.freeze_except(whole, ["obstacle_detector"])
    loader = torch.utils.data.DataLoader(data.TrajectoryDataset(root), batch_size=2, collate_fn=data.collate_trajectories)
    batches = list(loader)
    common = dict(grad_clip=0.05, device=torch.device("cpu"), progress=False, desc="t", dist_=ProcessGroup("cpu"))
    full = epochs.run_epoch(whole, batches, config, optimizer=torch.optim.Adam(whole.obstacle_detector.parameters(), 0.01),
                            belief_loss=1.0, cone_loss=1.0, **common)
    fast = epochs.run_detector_epoch(alone.obstacle_detector, batches, config,
                                     optimizer=torch.optim.Adam(alone.obstacle_detector.parameters(), 0.01), **common)
    assert fast["cone_bce"] == pytest.approx(full["cone_bce"], rel=1e-6)
    assert fast["steps"] == full["steps"] and np.isnan(fast["loss"])
    for key, value in whole.obstacle_detector.state_dict().items():
        torch.testing.assert_close(alone.obstacle_detector.state_dict()[key], value, rtol=1e-5, atol=1e-6)
    assert not torch.equal(alone.obstacle_detector.head.weight, NavNet(config).obstacle_detector.head.weight)


def test_freeze_except_rejects_unknown_modules():
    net = NavNet(config_for_task("C", planning_steps=3, match_channels=4, map_channels=4, image_channels=(4, 4, 4),
                                 image_features=4, reward_channels=4, actor_hidden=8))
    with pytest.raises(ValueError, match="'obstacle_detector' is not a submodule"):
        curriculum.freeze_except(net, ["obstacle_detector"])
    with pytest.raises(ValueError, match="is not a submodule"):
        curriculum.freeze_except(net, [""])
    trainable = curriculum.freeze_except(net, ["actor"])
    assert trainable == sum(p.numel() for p in net.actor.parameters())
    assert all(not g["params"] or all(p.requires_grad for p in g["params"]) for g in curriculum.param_groups(net, 1e-3))


@pytest.mark.parametrize("argv, message", [
    (["--task", "grid", "--mapping"], "--mapping needs camera images"),
    (["--task", "grid", "--map-threshold", "2"], "--map-threshold applies with --mapping only"),
    (["--task", "C", "--mapping", "--train-only", "obstacle_detector", "--cone-loss", "0"],
     "the detector would have nothing to learn from"),
    (["--task", "C", "--plan-on-seen-map"], "--plan-on-seen-map applies with --mapping only"),
    (["--task", "C", "--mapping", "--plan-on-seen-map", "--train-only", "obstacle_detector"],
     "a detector-only run makes no plan"),
])
def test_mapping_arguments(grid_data, tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as info:
        train.main(["--data", str(grid_data), "--out", str(tmp_path / "r"), *argv])
    assert info.value.code == 2
    assert message in capsys.readouterr().err


def test_plan_on_seen_map_trains_the_actor_on_mapped_plans(tmp_path):
    """--plan-on-seen-map: the epoch's plans are made on the walls plus the furniture the demonstrations'
    cones saw (over the whole trajectory, or up to each step), so the actor's loss differs from the
    floor-map plan's and between the two; the whole run trains and records the choice."""
    root = make_dataset(tmp_path / "c", "C", envs=3, trajs=2)
    config = config_for_task("C", planning_steps=3, match_channels=4, map_channels=4, image_channels=(4, 4, 4),
                             image_features=4, reward_channels=4, actor_hidden=8, mapping=True)
    torch.manual_seed(0)
    net = NavNet(config)
    batches = list(torch.utils.data.DataLoader(data.TrajectoryDataset(root), batch_size=3,
                                               collate_fn=data.collate_trajectories))
    assert any(float(b["observations"].sum()) > 0 for b in batches)  # some cone saw something
    common = dict(device=torch.device("cpu"), progress=False, desc="t", dist_=ProcessGroup("cpu"))
    floor_plans = epochs.run_epoch(net, batches, config, **common)
    seen_plans = epochs.run_epoch(net, batches, config, plan_on_seen_map="final", **common)
    step_plans = epochs.run_epoch(net, batches, config, plan_on_seen_map="per-step", **common)
    assert seen_plans["loss"] != floor_plans["loss"]
    assert step_plans["loss"] not in (floor_plans["loss"], seen_plans["loss"])
    for run in (seen_plans, step_plans):  # f_Z reads the floor map either way
        assert run["belief_nll"] == pytest.approx(floor_plans["belief_nll"])
    run = tmp_path / "C-seen"
    summary = train.main(["--task", "C", "--mapping", "--plan-on-seen-map", "--data", str(root), "--out", str(run),
                          "--epochs", "1", "--val-fraction", "0.3", "--train-only", "actor", *TINY])
    assert np.isfinite(summary["final"]["train_loss"])
    assert train_config_of(load_checkpoint(run / "last.pt"))["plan_on_seen_map"] == "final"
    summary = train.main(["--task", "C", "--mapping", "--plan-on-seen-map", "per-step", "--data", str(root), "--out",
                          str(tmp_path / "C-step"), "--epochs", "1", "--val-fraction", "0.3", "--train-only", "actor",
                          *TINY])
    assert np.isfinite(summary["final"]["train_loss"])
    assert train_config_of(load_checkpoint(tmp_path / "C-step" / "last.pt"))["plan_on_seen_map"] == "per-step"


def test_a_run_killed_between_best_and_last_resumes_to_the_same_files(grid_data, tmp_path, monkeypatch):
    """``best.pt`` is written before ``last.pt``: a run killed between the two runs the epoch again on resume, so
    its best checkpoint is the straight run's (written after, a kill would leave the old best.pt behind)."""
    common = ["--task", "grid", "--data", str(grid_data), *TINY, "--seed", "1", "--epochs", "3"]
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    train.main([*common, "--out", str(straight)])
    losses = [row["val_loss"] for row in load_checkpoint(straight / "last.pt")["history"]]  # no mapping: monitored
    best = load_checkpoint(straight / "best.pt")
    assert best["epoch"] == 1 + losses.index(min(losses)) and best["best_val_loss"] == min(losses)
    save = loop.save_checkpoint

    def killed_writing_last(path, payload):
        if path.name == "last.pt" and payload["epoch"] == best["epoch"]:
            raise KeyboardInterrupt
        save(path, payload)

    monkeypatch.setattr(loop, "save_checkpoint", killed_writing_last)
    with pytest.raises(KeyboardInterrupt):
        train.main([*common, "--out", str(killed)])
    assert load_checkpoint(killed / "best.pt")["epoch"] == best["epoch"]
    monkeypatch.setattr(loop, "save_checkpoint", save)
    train.main([*common, "--out", str(killed), "--resume"])
    for name in ("best.pt", "last.pt"):
        a, b = load_checkpoint(straight / name), load_checkpoint(killed / name)
        assert (a["epoch"], a["best_val_loss"]) == (b["epoch"], b["best_val_loss"]), name
        for key in a["model"]:
            assert torch.equal(a["model"][key], b["model"][key]), (name, key)
    assert _comparable(read_log(straight), TIMING) == _comparable(read_log(killed), TIMING)
    assert [r["epoch"] for r in read_log(killed)] == [1, 2, 3]
