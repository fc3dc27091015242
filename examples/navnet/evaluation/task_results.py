"""One task's Table I results: a network and the clairvoyant expert on the same episodes, compared pairwise.

``python -m examples.navnet.evaluate`` runs it for every task it evaluates, and the release tool
(:mod:`examples.navnet.pretrained.release`) for the file it ships; either in this process or in
``workers`` processes (the same results).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from examples.common.stats import paired_comparison
from examples.navnet.evaluation.closed_loop import PolicySpec, episode_metrics, evaluate, evaluate_in_workers
from examples.navnet.evaluation.pictures import policy_frames, save_pictures
from examples.navnet.world.tasks import MAX_STEPS

__all__ = ["expert_results", "network_results", "task_results"]


def task_results(task: str, seeds: Sequence[int], network: tuple | None = None, *, expert: bool = True,
                 workers: int = 1, episodes_per_env: int = 1, max_steps: int = MAX_STEPS, pictures: int = 0,
                 out_dir: Path | None = None, progress: bool = True) -> tuple[dict, list[str]]:
    """``({"navnet", "expert", "paired"}, picture files)`` of ``task`` on ``seeds``.

    Args:
        network: ``(spec, model, checkpoint dict)`` of the network (None: the expert alone);
            ``model`` is ``spec.load_model()[0]``, loaded once by the caller.
        expert: run the clairvoyant expert too; with a network, the two are compared pairwise.
        pictures: episodes of the network drawn into ``out_dir`` (none without one).
    """
    entry: dict = {}
    drawn: list[str] = []
    if network is not None:
        entry["navnet"], drawn = network_results(task, seeds, *network, workers=workers,
                                                 episodes_per_env=episodes_per_env, max_steps=max_steps,
                                                 pictures=pictures if out_dir is not None else 0, out_dir=out_dir,
                                                 progress=progress)
    if expert:
        entry["expert"] = expert_results(task, seeds, workers=workers, episodes_per_env=episodes_per_env,
                                         max_steps=max_steps, progress=progress)
    if "navnet" in entry and "expert" in entry:  # same environments and start poses: compare pairwise
        entry["paired"] = paired_comparison([o["success"] for o in entry["navnet"]["outcomes"]],
                                            [o["success"] for o in entry["expert"]["outcomes"]])
    return entry, drawn


def network_results(task: str, seeds: Sequence[int], spec: PolicySpec, model, checkpoint: dict, *, workers: int,
                    episodes_per_env: int, max_steps: int, pictures: int, out_dir: Path | None,
                    progress: bool) -> tuple[dict, list[str]]:
    """One network's metrics on ``seeds`` and the pictures it drew."""
    drawn: list[str] = []

    def on_episode(k, layout, result, policy):
        if k < pictures:
            drawn.extend(save_pictures(out_dir, f"episode_{task}_{k}", policy_frames(layout, task, result, policy)))

    render = model.config.observation == "image"
    start = time.perf_counter()
    if workers > 1:
        results, frames = evaluate_in_workers(
            spec, task, seeds, workers=workers, episodes_per_env=episodes_per_env, render=render,
            max_steps=max_steps, pictures=pictures, progress=progress, desc=f"NavNet {task}",
            sample_seed=spec.settings.sample_seed)
        for k in sorted(frames):
            drawn.extend(save_pictures(out_dir, f"episode_{task}_{k}", frames[k]))
    else:
        results = evaluate(lambda: spec.policy(model), task, seeds, episodes_per_env=episodes_per_env,
                           render=render, max_steps=max_steps, progress=progress, desc=f"NavNet {task}",
                           on_episode=on_episode, sample_seed=spec.settings.sample_seed)
    seconds = time.perf_counter() - start
    metrics = dict(episode_metrics(results, seeds, episodes_per_env), seconds=seconds,
                   episodes_per_second=len(results) / seconds, checkpoint=str(Path(spec.checkpoint)),
                   planning_steps=model.config.planning_steps, trained_epochs=int(checkpoint.get("epoch", 0)))
    return metrics, drawn


def expert_results(task: str, seeds: Sequence[int], *, workers: int, episodes_per_env: int, max_steps: int,
                   progress: bool) -> dict:
    """The clairvoyant expert's metrics on ``seeds`` (no rendering: it reads the cone sensor)."""
    from examples.navnet.expert import ClairvoyantExpert

    start = time.perf_counter()
    if workers > 1:
        results, _ = evaluate_in_workers(None, task, seeds, workers=workers, episodes_per_env=episodes_per_env,
                                         render=False, max_steps=max_steps, progress=progress, desc=f"QMDP {task}")
    else:
        results = evaluate(ClairvoyantExpert, task, seeds, episodes_per_env=episodes_per_env, render=False,
                           max_steps=max_steps, progress=progress, desc=f"QMDP {task}")
    seconds = time.perf_counter() - start
    return dict(episode_metrics(results, seeds, episodes_per_env), seconds=seconds,
                episodes_per_second=len(results) / seconds)
