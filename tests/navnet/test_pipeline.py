"""End-to-end pipeline at tiny scale (generate -> curriculum training -> evaluation), presets, evaluation CLI."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from examples.common.splits import SPLIT_OFFSETS
from examples.navnet import evaluate, pipeline
from examples.navnet.evaluation.closed_loop import held_out_seeds
from examples.navnet.evaluation.table import format_table
from examples.navnet.model import load_checkpoint, train_config_of
from examples.navnet.presets import PRESETS, STAGES, get_preset


def test_presets_are_consistent():
    for name, preset in PRESETS.items():
        assert set(preset.epochs) == set(STAGES), name
        assert preset.envs >= 1 and preset.test_envs >= 1
    paper = get_preset("paper")
    assert (paper.envs, paper.trajectories, paper.test_envs) == (10000, 5, 200)
    with pytest.raises(ValueError, match="preset must be one of"):
        get_preset("huge")


def test_curriculum_configs_follow_the_paper(tmp_path):
    configs = pipeline.stage_configs(get_preset("small"), tmp_path)
    train = {config.task: config for config in configs["train"]}
    assert train["grid"].init is None
    assert str(train["A"].init).endswith("grid/best.pt")
    assert str(train["B"].init).endswith("A-dagger/best.pt")  # each image stage ends with a DAgger round
    assert str(train["C"].init).endswith("A-dagger/best.pt")  # planner and filter from A
    assert str(train["C"].init_actor_visual).endswith("B-dagger/best.pt")  # actor visual block from B
    assert {(c.task, c.split) for c in configs["generate"]} == {(t, s) for t in STAGES for s in ("train", "val")}
    assert sorted(configs["dagger"]) == ["A", "B", "C"]
    for task, rounds in configs["dagger"].items():
        assert len(rounds) == 1
        gen, fine = rounds[0]["generate"], rounds[0]["train"]
        assert gen.learner == tmp_path / "train" / task / "best.pt"
        assert fine.init == gen.learner and fine.init_actor_visual is None
        assert fine.data == (train[task].data[0], gen.out)
    for off in (pipeline.stage_configs(get_preset("small").replace(dagger_rollouts=0), tmp_path),
                pipeline.stage_configs(get_preset("small").replace(dagger_rounds={}), tmp_path)):
        assert off["dagger"] == {}
        b = {c.task: c for c in off["train"]}["B"]
        assert str(b.init).endswith("train/A/best.pt")


def test_stage_configs_are_what_the_stage_commands_parse_to(tmp_path):
    """The pipeline's configs are the ones each stage's command line makes of the same options."""
    from examples.common.config_cli import build_parser, config_to_dict, parse_config

    preset = get_preset("small").replace(mapping_epochs=2, seen_map_epochs=1, tbptt=7)
    configs = pipeline.stage_configs(preset, tmp_path, threads=2, seed=3, progress=False)
    everything = [*configs["generate"], *configs["train"], *configs["mapping"], *configs["seen_map"],
                  *configs["calibrate"], *(c for rounds in configs["dagger"].values() for r in rounds for c in r.values())]
    assert len(everything) == 8 + 4 + 1 + 1 + 1 + 6
    for config in everything:
        cls, argv = type(config), []
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        for name, value in config_to_dict(config).items():
            if getattr(config, name) == defaults[name]:
                continue  # a command line leaves out what it does not change
            flag = "--" + name.replace("_", "-")
            argv += [flag] if value is True else [flag, *map(str, value if isinstance(value, list) else [value])]
        assert parse_config(build_parser(cls, prog="stage"), cls, argv) == config


def test_test_seeds_are_held_out():
    seeds = held_out_seeds(200)
    assert len(seeds) == 200 and seeds[0] == SPLIT_OFFSETS["test"]
    assert min(seeds) >= SPLIT_OFFSETS["test"] > SPLIT_OFFSETS["val"]
    with pytest.raises(ValueError, match="envs"):
        held_out_seeds(0)
    val = held_out_seeds(50, split="val")
    assert val[0] == SPLIT_OFFSETS["val"] and max(val) < SPLIT_OFFSETS["test"]
    with pytest.raises(ValueError, match="split must be"):
        held_out_seeds(5, split="train")


def test_format_table_layout():
    s = {"success_rate": 0.975, "success_rate_no_collision": 0.97, "collision_rate": 0.015, "mean_steps": 37.7}
    table = format_table({"A": {"navnet": s, "expert": dict(s, mean_steps=float("nan"))}}, paper=True)
    lines = table.splitlines()
    assert lines[0] == "| | Task A |"
    assert "| NavNet success rate | 97.5% (paper 97.5%) |" in lines
    assert "| QMDP steps to goal | - (paper 32.8) |" in lines


def test_cli_help():
    for module in (pipeline, evaluate):
        with pytest.raises(SystemExit) as info:
            module.main(["--help"])
        assert info.value.code == 0


def test_dagger_rounds_chain_and_aggregate(tmp_path):
    configs = pipeline.stage_configs(get_preset("small").replace(dagger_rounds={"A": 3, "B": 0}), tmp_path,
                                     stages=("A", "B"))
    assert "B" not in configs["dagger"]
    rounds = configs["dagger"]["A"]
    assert [r["generate"].dagger_round for r in rounds] == [1, 2, 3]
    assert [r["generate"].learner for r in rounds] == [tmp_path / "train" / run / "best.pt"
                                                       for run in ("A", "A-dagger", "A-dagger2")]
    for r in rounds:
        assert r["train"].init == r["generate"].learner
    fine = rounds[-1]["train"]
    assert fine.data == (configs["train"][0].data[0], *(r["generate"].out for r in rounds))  # all rounds
    assert fine.out == tmp_path / "train" / "A-dagger3"
    assert configs["train"][1].init == tmp_path / "train" / "A-dagger3" / "best.pt"


def test_task_envs_override_one_stage(tmp_path, monkeypatch):
    preset = get_preset("small").replace(envs=12, task_envs={"C": 30})
    configs = pipeline.stage_configs(preset, tmp_path)
    train_envs = {c.task: c.envs for c in configs["generate"] if c.split == "train"}
    assert train_envs == {"grid": 12, "A": 12, "B": 12, "C": 30}
    assert {t: r[0]["generate"].envs for t, r in configs["dagger"].items()} == {"A": 12, "B": 12, "C": 30}
    val_envs = {c.envs for c in configs["generate"] if c.split == "val"}
    assert val_envs == {preset.val_envs}
    monkeypatch.setitem(PRESETS, "small", preset)
    parser = pipeline.build_parser()
    assert pipeline.preset_of(parser, parser.parse_args([])).envs_for("C") == 30
    every = pipeline.preset_of(parser, parser.parse_args(["--envs", "5"]))
    assert all(every.envs_for(t) == 5 for t in STAGES)  # --envs sets every stage


def test_temperature_reaches_the_evaluation(tmp_path, capsys):
    parser = pipeline.build_parser()
    greedy = pipeline.stage_configs(pipeline.preset_of(parser, parser.parse_args([])), tmp_path)["evaluate"][0]
    assert isinstance(greedy, evaluate.EvaluateConfig) and not greedy.sample
    preset = pipeline.preset_of(parser, parser.parse_args(["--temperature", "0.5"]))
    sampled = pipeline.stage_configs(preset, tmp_path)["evaluate"][0]
    assert sampled.sample and sampled.temperature == 0.5
    with pytest.raises(SystemExit):
        parser.parse_args(["--temperature", "0"])
    assert "--temperature" in capsys.readouterr().err


def test_eval_planning_steps_reach_the_evaluation(tmp_path, capsys):
    parser = pipeline.build_parser()
    plain = pipeline.stage_configs(pipeline.preset_of(parser, parser.parse_args([])), tmp_path)["evaluate"][0]
    assert plain.planning_steps is None
    preset = pipeline.preset_of(parser, parser.parse_args(["--eval-planning-steps", "90"]))
    assert preset.test_time.planning_steps == 90 and preset.planning_steps == PRESETS["small"].planning_steps
    longer = pipeline.stage_configs(preset, tmp_path)["evaluate"][0]
    assert longer.planning_steps == 90
    trains = pipeline.stage_configs(preset, tmp_path)["train"]
    assert trains and all(c.planning_steps == preset.planning_steps for c in trains)  # training keeps its K
    with pytest.raises(SystemExit):
        parser.parse_args(["--eval-planning-steps", "0"])
    assert "--eval-planning-steps" in capsys.readouterr().err


@pytest.mark.parametrize("flag, field", [("--detect-blocked", "detect_blocked"),
                                         ("--block-obstacles", "block_obstacles")])
def test_evaluation_options_reach_the_evaluation_only(tmp_path, flag, field):
    parser = pipeline.build_parser()
    for argv, flagged in (([], False), ([flag], True)):
        preset = pipeline.preset_of(parser, parser.parse_args(argv))
        assert getattr(preset.test_time, field) is flagged
        configs = pipeline.stage_configs(preset, tmp_path)
        assert getattr(configs["evaluate"][0], flag[2:].replace("-", "_")) is flagged
        assert not any(hasattr(c, flag[2:].replace("-", "_")) for c in configs["train"])  # not a training option


def test_mapping_stage_trains_the_detector_of_task_c(tmp_path, capsys):
    preset = get_preset("small").replace(dagger_rounds={"A": 1, "B": 1, "C": 2}, mapping_epochs=3)
    configs = pipeline.stage_configs(preset, tmp_path)
    (mapping,) = configs["mapping"]
    assert mapping.task == "C" and mapping.mapping and mapping.epochs == 3
    assert mapping.init == tmp_path / "train" / "C-dagger2" / "best.pt"  # C's result
    assert mapping.train_only == ("obstacle_detector",)
    assert mapping.data == tuple(tmp_path / "data" / n for n in ("C-train", "C-dagger", "C-dagger2"))
    (seen,) = configs["seen_map"]  # then the actor, on plans made on what the demonstrations saw
    assert seen.init == tmp_path / "train" / "C-map" / "best.pt"
    assert seen.train_only == ("actor",) and seen.epochs == preset.seen_map_epochs
    assert seen.lr == preset.lr * preset.seen_map_lr_scale and seen.data == mapping.data
    assert seen.mapping and seen.plan_on_seen_map == "final" and seen.lr_schedule == "cosine"
    for stage, p in ((preset, "C-seen"), (preset.replace(seen_map_epochs=0), "C-map")):
        configs = pipeline.stage_configs(stage, tmp_path)
        assert len(configs["seen_map"]) == (0 if p == "C-map" else 1)
        evaluated = configs["evaluate"][0]
        (calibration,) = configs["calibrate"]  # the detector's evidence, measured on C's validation demonstrations
        assert calibration.checkpoint == tmp_path / "train" / p / "best.pt"
        assert calibration.data == tmp_path / "data" / "C-val"
        assert evaluated.checkpoint[-1] == ("C", calibration.out) == ("C", tmp_path / "train" / p / "calibrated.pt")
    parser = pipeline.build_parser()
    off = pipeline.stage_configs(pipeline.preset_of(parser, parser.parse_args(["--mapping-epochs", "0"])), tmp_path)
    assert off["mapping"] == [] and off["seen_map"] == [] and off["calibrate"] == []
    with pytest.raises(SystemExit):
        pipeline.preset_of(parser, parser.parse_args(["--mapping-epochs", "0", "--seen-map-epochs", "1"]))
    assert "--seen-map-epochs needs Task C's mapping" in capsys.readouterr().err
    assert pipeline.preset_of(parser, parser.parse_args(["--seen-map-epochs", "2"])).seen_map_epochs == 2
    assert str(off["evaluate"][0].checkpoint[-1][1]).endswith("train/C-dagger/best.pt")
    assert pipeline.stage_configs(preset, tmp_path, stages=("grid", "A", "B"))["mapping"] == []


def test_detector_rounds_drive_with_the_calibrated_network(tmp_path, capsys):
    preset = get_preset("small").replace(dagger_rounds={"C": 1}, mapping_epochs=3, detector_rounds=2,
                                         detector_epochs=5)
    configs = pipeline.stage_configs(preset, tmp_path)
    (calibration,) = configs["calibrate"]
    first, second = configs["detector"]
    assert first["generate"].learner == calibration.out  # the calibrated mapping network drives
    assert first["generate"].dagger_round == 2 and second["generate"].dagger_round == 3  # after C's DAgger round
    assert first["generate"].learner_temperature == preset.detector_temperature
    assert first["generate"].trajectories == preset.dagger_rollouts
    assert second["generate"].learner == first["calibrate"].out == tmp_path / "train" / "C-detector" / "calibrated.pt"
    demos = [tmp_path / "data" / n for n in ("C-train", "C-dagger")]
    assert first["train"].data == (*demos, first["generate"].out)
    assert second["train"].data == (*demos, first["generate"].out, second["generate"].out)  # every round's rollouts
    for step in (first, second):
        fine = step["train"]
        assert fine.train_only == ("obstacle_detector",) and fine.mapping and fine.epochs == 5
        assert fine.lr == preset.lr * preset.detector_lr_scale and fine.lr_schedule == "cosine"
        assert fine.init == step["generate"].learner and step["calibrate"].checkpoint == fine.out / "best.pt"
    assert configs["evaluate"][0].checkpoint[-1] == ("C", second["calibrate"].out)
    assert pipeline.stage_configs(preset.replace(detector_rounds=0), tmp_path)["detector"] == []
    with pytest.raises(ValueError, match="detector_rounds: needs mapping_epochs"):
        preset.replace(mapping_epochs=0)
    parser = pipeline.build_parser()
    args = parser.parse_args(["--preset", "tiny", "--mapping-epochs", "0"])
    assert pipeline.preset_of(parser, args).detector_rounds == 0  # no detector, no rounds
    with pytest.raises(SystemExit):
        pipeline.preset_of(parser, parser.parse_args(["--mapping-epochs", "0", "--detector-rounds", "1"]))
    assert "--detector-rounds needs Task C's mapping" in capsys.readouterr().err
    assert pipeline.preset_of(parser, parser.parse_args(["--detector-rounds", "3"])).detector_rounds == 3


def test_dagger_rounds_argument(capsys):
    parser = pipeline.build_parser()
    some = pipeline.preset_of(parser, parser.parse_args(["--preset", "small", "--dagger-rounds", "B=0", "C=3"]))
    assert some.dagger_rounds == {"A": get_preset("small").dagger_rounds["A"], "B": 0, "C": 3}  # A keeps the preset's
    args = parser.parse_args(["--dagger-rounds", "A=1", "C=3"])
    assert pipeline._rounds_of(parser, args.dagger_rounds) == {"A": 1, "C": 3}
    args = parser.parse_args(["--dagger-rounds", "2"])
    assert pipeline._rounds_of(parser, args.dagger_rounds) == {"A": 2, "B": 2, "C": 2}
    for bad, message in ((["--dagger-rounds", "grid=1"], "STAGE one of A, B, C"),
                         (["--dagger-rounds", "C=-1"], "expected an integer in [0, 100]"),
                         (["--dagger-rounds", "2", "C=3"], "not both")):
        with pytest.raises(SystemExit):
            args = parser.parse_args(bad)
            pipeline._rounds_of(parser, args.dagger_rounds)
        assert message in capsys.readouterr().err


@pytest.mark.slow
def test_full_pipeline_tiny(tmp_path, capsys):
    out = tmp_path / "run"
    summary = pipeline.main(["--preset", "tiny", "--out", str(out), "--no-progress", "--threads", "1",
                             "--device", "cpu"])
    printed = capsys.readouterr().out
    assert "| NavNet success rate |" in printed and "| QMDP success rate |" in printed
    for task in STAGES:
        ckpt = load_checkpoint(out / "train" / task / "last.pt")
        assert ckpt["epoch"] == 1 and ckpt["task"] == task
    for task in ("A", "B", "C"):  # one DAgger round per image stage
        assert load_checkpoint(out / "train" / f"{task}-dagger" / "last.pt")["epoch"] == 1
        rollouts = json.loads((out / "data" / f"{task}-dagger" / "manifest.json").read_text())
        assert rollouts["learner"]["checkpoint"].endswith(f"train/{task}/best.pt") and rollouts["complete"]
    init = json.loads((out / "train" / "C" / "summary.json").read_text())["init"]
    assert init["init"]["loaded"] > 0 and init["init_actor_visual"]["loaded"] > 0
    mapped = load_checkpoint(out / "train" / "C-map" / "last.pt")  # the tiny preset maps in Task C
    assert mapped["config"]["mapping"] and mapped["epoch"] == 1
    seen = load_checkpoint(out / "train" / "C-seen" / "last.pt")  # then trains the actor on seen-map plans
    assert seen["epoch"] == 1 and train_config_of(seen)["plan_on_seen_map"] == "final"
    assert train_config_of(seen)["train_only"] == ["actor"]
    calibrated = load_checkpoint(out / "train" / "C-seen" / "calibrated.pt")
    free, occupied = calibrated["config"]["map_evidence"]
    assert len(free) == len(occupied) == 9 and all(v > 0 for v in free + occupied)
    # One detector round: the calibrated network drove, the detector alone trained, calibrated again.
    rollouts = json.loads((out / "data" / "C-detector" / "manifest.json").read_text())
    assert rollouts["learner"]["checkpoint"].endswith("train/C-seen/calibrated.pt") and rollouts["complete"]
    detector = load_checkpoint(out / "train" / "C-detector" / "last.pt")
    assert detector["epoch"] == 1 and train_config_of(detector)["train_only"] == ["obstacle_detector"]
    assert load_checkpoint(out / "train" / "C-detector" / "calibrated.pt")["config"]["map_evidence"] is not None
    results = json.loads((out / "eval" / "results.json").read_text())
    assert results["checkpoints"]["C"].endswith("train/C-detector/calibrated.pt")
    assert set(results["tasks"]) == {"A", "B", "C"}
    for task, entry in results["tasks"].items():
        for who in ("navnet", "expert"):
            metrics = entry[who]
            assert metrics["episodes"] == 1
            assert 0.0 <= metrics["success_rate"] <= 1.0 and 0.0 <= metrics["collision_rate"] <= 1.0
            assert metrics["mean_steps"] is None or math.isfinite(metrics["mean_steps"])
    assert results["seeds"][0] == SPLIT_OFFSETS["test"]
    for task in ("A", "B", "C"):
        assert (out / "eval" / f"episode_{task}_0.gif").is_file()
        assert (out / "eval" / f"episode_{task}_0.png").is_file()
    assert (out / "eval" / "table.md").read_text().startswith("| | Task A | Task B | Task C |")
    assert summary["results"]["table_markdown"] == results["table_markdown"]
    assert set(summary["seconds"]) == {"generate", "train", "evaluate", "total"} and summary["seconds"]["total"] > 0
    seconds = json.loads((out / "pipeline.json").read_text())["seconds"]
    assert seconds["total"] > 0 and np.isfinite(seconds["total"])
    steps = json.loads((out / "steps.json").read_text())["steps"]  # every step's wall clock, as it ran
    kinds = [s["kind"] for s in steps]
    assert kinds.count("generate") == 8 and kinds.count("train") == 4 and kinds.count("dagger-train") == 3
    assert kinds[-6:] == ["mapping", "seen-map", "calibrate", "detector-generate", "detector", "calibrate"]
    assert all(s["seconds"] > 0 and s["runs"] == 1 for s in steps)
    assert steps[-1]["output"].endswith("train/C-detector/calibrated.pt")
    first_train = steps[kinds.index("train")]["config"]  # each step's config, not argv
    assert first_train["task"] == "grid" and first_train["resume"] and "command" not in steps[0]
    # Rerunning resumes: every stage is complete, so training does no further epochs.
    pipeline.main(["--preset", "tiny", "--out", str(out), "--no-progress", "--threads", "1", "--device", "cpu",
                   "--skip-eval"])
    assert load_checkpoint(out / "train" / "A" / "last.pt")["epoch"] == 1
    again = json.loads((out / "steps.json").read_text())["steps"]
    assert [s["output"] for s in again] == [s["output"] for s in steps]  # the same steps, their times added up
    assert all(a["runs"] == 2 and a["seconds"] >= s["seconds"] for a, s in zip(again, steps))


@pytest.mark.slow
def test_second_dagger_round_runs_from_the_first(tmp_path):
    out = tmp_path / "run"
    pipeline.main(["--preset", "tiny", "--out", str(out), "--stages", "A", "--dagger-rounds", "2", "--skip-eval",
                   "--no-progress", "--threads", "1", "--device", "cpu"])
    second = json.loads((out / "data" / "A-dagger2" / "manifest.json").read_text())
    assert second["complete"] and second["learner"]["round"] == 2
    assert second["learner"]["checkpoint"].endswith("train/A-dagger/best.pt")
    summary = json.loads((out / "train" / "A-dagger2" / "summary.json").read_text())
    assert summary["init"]["init"]["loaded"] > 0
    assert load_checkpoint(out / "train" / "A-dagger2" / "last.pt")["epoch"] == 1


def test_a_preset_file_changes_the_named_preset(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\nenvs = 7\nepochs = {A = 3}\ndagger_rounds = {C = 2}\nbelief_loss = 0\n')
    parser = pipeline.build_parser()
    preset = pipeline.preset_of(parser, parser.parse_args(["--preset-file", str(path)]))
    small = get_preset("small")
    assert (preset.name, preset.envs, preset.belief_loss, preset.dagger_rounds) == ("mine", 7, 0, {"C": 2})
    assert preset.epochs == {**small.epochs, "A": 3} and preset.batch_size == small.batch_size
    override = pipeline.preset_of(parser, parser.parse_args(["--preset-file", str(path), "--envs", "9"]))
    assert override.envs == 9  # the command line wins over the file
    assert {c.task: c.epochs for c in pipeline.stage_configs(preset, tmp_path)["train"]}["A"] == 3
    for text, message in (("envz = 3", "'envz' is no preset field (did you mean 'envs'?)"),
                          ('envs = "many"', "'envs': expected a value like"),
                          ("epochs = {D = 1}", "expected a table of stages"),
                          ("dagger_rounds = {A = -1}", "non-negative integers"),
                          ("envs = [", "not valid TOML")):
        path.write_text(text + "\n")
        with pytest.raises(SystemExit):
            pipeline.preset_of(parser, parser.parse_args(["--preset-file", str(path)]))
        assert message in capsys.readouterr().err
