"""Closed-loop evaluation: a policy drives the robot on held-out environments, from fixed start poses.

Every policy (each trained network, the clairvoyant expert) runs on the same environments
(seeds of the test or validation split, never used for training) from the same start poses,
so outcomes compare episode by episode. :func:`evaluate` runs in this process,
:func:`evaluate_in_workers` spreads environments over processes with the same results;
:class:`PolicySpec` is what a worker needs to build a NavNet policy.
"""

from __future__ import annotations

import math
import multiprocessing as mp
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
import torch

from examples.common.splits import SPLIT_OFFSETS, SPLIT_SIZE
from examples.common.stats import success_interval
from examples.navnet.evaluation.ablations import ABLATIONS, with_ablations
from examples.navnet.evaluation.pictures import policy_frames
from examples.navnet.model import TestTimeSettings, load_model
from examples.navnet.world.episodes import GRID_TASK, make_layout, sample_start, sampling_seed
from examples.navnet.world.rollout import EpisodeResult, run_episode, summarize
from examples.navnet.world.tasks import MAX_STEPS

__all__ = [
    "PolicySpec",
    "episode_metrics",
    "evaluate",
    "evaluate_in_workers",
    "held_out_seeds",
    "json_safe",
    "start_pose",
]


def held_out_seeds(envs: int, offset: int = 0, split: str = "test") -> list[int]:
    """Seeds of held-out environments: the test split, or the validation split for model selection."""
    if envs < 1 or offset < 0 or offset + envs > SPLIT_SIZE:
        raise ValueError(f"envs must be >= 1 and offset >= 0 with offset + envs <= {SPLIT_SIZE}, got {envs}, {offset}")
    if split not in ("test", "val"):
        raise ValueError(f"split must be 'test' or 'val', got {split!r}")
    return [SPLIT_OFFSETS[split] + offset + k for k in range(envs)]


def start_pose(layout, task: str, seed: int, episode: int) -> tuple[int, int, int]:
    """The start pose of episode ``episode`` in environment ``seed`` (the same for every policy)."""
    rng = np.random.default_rng([int(seed), 0x74657374, int(episode)])
    return sample_start(layout, task, rng)


def _open_scene(layout, task):
    from examples.navnet.world.scene import Scene

    return Scene(layout)


def evaluate(make_policy: Callable[[], object], task: str, seeds: Sequence[int], *, episodes_per_env: int = 1,
             render: bool = True, max_steps: int = MAX_STEPS, progress: bool = True, desc: str = "",
             on_episode: Callable[[int, object, EpisodeResult, object], None] | None = None,
             sample_seed: int = 0) -> list[EpisodeResult]:
    """Run a policy on every (environment, episode) pair.

    Args:
        make_policy: returns the policy (called once).
        task: "grid", "A", "B" or "C".
        seeds: environment seeds.
        episodes_per_env: start poses per environment.
        render: render camera images (needed by image-based networks).
        max_steps: step limit.
        progress: show a progress bar.
        desc: progress-bar label.
        on_episode: optional callback ``(index, layout, result, policy)`` after each episode.
        sample_seed: stream of :func:`sampling_seed`; a policy with a ``reseed`` method (a
            sampling :class:`NavNetPolicy`) is reseeded before every episode.

    Returns:
        One ``EpisodeResult`` per episode, environment-major.
    """
    from tqdm.auto import tqdm

    policy = make_policy()
    reseed = getattr(policy, "reseed", None)
    results = []
    total = len(seeds) * episodes_per_env
    bar = tqdm(total=total, desc=desc or task, unit="ep", disable=not progress, dynamic_ncols=True, leave=False)
    for seed in seeds:
        layout = make_layout(task, seed)
        scene = _open_scene(layout, task) if render and task != GRID_TASK else None
        try:
            for e in range(episodes_per_env):
                if reseed is not None:
                    reseed(sampling_seed(seed, e, sample_seed))
                result = run_episode(layout, task, policy, start_pose(layout, task, seed, e), max_steps=max_steps,
                                     render=scene.render if scene is not None else None)
                if on_episode is not None:
                    on_episode(len(results), layout, result, policy)
                results.append(result)
                bar.update(1)
        finally:
            if scene is not None and hasattr(scene, "close"):
                scene.close()
    bar.close()
    return results


# --------------------------------------------------------------------------- worker processes
class PolicySpec(NamedTuple):
    """What a worker process needs to build a NavNet policy (picklable, hashable)."""

    checkpoint: str
    device: str = "cpu"
    #: How the network plans and acts (K, obstacle rule, action rule).
    settings: TestTimeSettings = TestTimeSettings()
    #: Keep every belief, for pictures.
    record: bool = False
    #: The privileged ablations (``evaluation.ablations``): true cones, true sensor model, true pose.
    true_cones: bool = False
    sensor_likelihood: bool = False
    true_pose: bool = False

    def load_model(self):
        """``(model, checkpoint dict)``, the network changed as the settings say (K, obstacle rule)."""
        return load_model(self.checkpoint, map_location=self.device,
                          config_changes=self.settings.network_changes() or None)

    def policy(self, model=None):
        """The policy around ``model`` (loaded from the checkpoint if not given), in its ablations' wrappers."""
        policy = self.settings.policy(self.load_model()[0] if model is None else model, self.device,
                                      record=self.record)
        return with_ablations(policy, [name for name in ABLATIONS if getattr(self, name)])


_POLICIES: dict = {}


def _worker_policy(spec: PolicySpec | None):
    """The policy of a worker: the expert (``spec`` None) or the NavNet ``spec`` describes."""
    if spec is None:
        from examples.navnet.expert import ClairvoyantExpert

        return ClairvoyantExpert()
    if spec not in _POLICIES:  # load the network once per worker process
        _POLICIES[spec] = spec.policy()
    return _POLICIES[spec]


def _evaluate_env(job: dict) -> tuple[int, list[EpisodeResult], dict[int, list[np.ndarray]]]:
    """Every episode of one environment, in a worker; camera images are dropped except in pictures.

    Returns:
        ``(index of the environment's first episode, results, {episode index: frames})``.
    """
    torch.set_num_threads(1)
    policy = _worker_policy(job["policy"])
    frames: dict[int, list[np.ndarray]] = {}

    def keep(k, layout, result, policy):
        if k + job["first"] < job["pictures"]:
            frames[k + job["first"]] = policy_frames(layout, job["task"], result, policy)

    results = evaluate(lambda: policy, job["task"], [job["seed"]], episodes_per_env=job["episodes_per_env"],
                       render=job["render"], max_steps=job["max_steps"], progress=False, on_episode=keep,
                       sample_seed=job["sample_seed"])
    for r in results:
        r.images = None  # not needed by the metrics; keeps the transfer small
    return job["first"], results, frames


def evaluate_in_workers(policy: PolicySpec | None, task: str, seeds: Sequence[int], *, workers: int,
                        episodes_per_env: int = 1, render: bool = True, max_steps: int = MAX_STEPS,
                        pictures: int = 0, progress: bool = True, desc: str = "", sample_seed: int = 0,
                        ) -> tuple[list[EpisodeResult], dict[int, list[np.ndarray]]]:
    """``evaluate`` spread over ``workers`` processes, one environment per job.

    Args:
        policy: None for the clairvoyant expert, or a ``PolicySpec`` for a NavNet (each worker
            loads the checkpoint once).
        pictures: draw the first ``pictures`` episodes (``record`` must be True for beliefs).

    Returns:
        ``(results in the order of `evaluate`, {episode index: frames})``. Camera images are
        not returned. The results equal ``evaluate``'s, sampled actions included (they are
        seeded per episode).
    """
    from tqdm.auto import tqdm

    jobs = [{"policy": policy, "task": task, "seed": int(seed), "first": k * episodes_per_env,
             "episodes_per_env": episodes_per_env, "render": render, "max_steps": max_steps, "pictures": pictures,
             "sample_seed": sample_seed}
            for k, seed in enumerate(seeds)]
    bar = tqdm(total=len(jobs) * episodes_per_env, desc=desc or task, unit="ep", disable=not progress,
               dynamic_ncols=True, leave=False)
    chunks, frames = {}, {}
    with mp.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
        for first, results, pics in pool.imap_unordered(_evaluate_env, jobs):
            chunks[first] = results
            frames.update(pics)
            bar.update(len(results))
        pool.close()  # a clean shutdown: leaving the block alone terminates the workers
        pool.join()
    bar.close()
    return [r for first in sorted(chunks) for r in chunks[first]], frames


# --------------------------------------------------------------------------- results
def episode_metrics(results: Sequence[EpisodeResult], seeds: Sequence[int], episodes_per_env: int) -> dict:
    """Table I metrics, the success rate's 95 % interval and every episode's outcome."""
    metrics = summarize(results)
    metrics["success_ci95"] = list(success_interval(sum(r.success for r in results), len(results)))
    metrics["outcomes"] = [
        {"seed": int(seeds[k // episodes_per_env]), "episode": k % episodes_per_env, "success": bool(r.success),
         "collisions": int(r.collisions), "steps": int(r.steps)}
        for k, r in enumerate(results)
    ]
    return metrics


def json_safe(value):
    """NaN/inf -> None (strict JSON), recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value
