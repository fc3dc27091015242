"""Privileged ablations: wrappers that give a :class:`~examples.navnet.model.NavNetPolicy` ground truth.

Each wrapper replaces one thing the network computes by what the simulator knows, to measure
what that part costs; none is a deployable policy. They stack (``TruePose(TrueCones(policy))``)
and pass everything else through to the policy they wrap (its ``beliefs``, ``replans``,
``reseed``, ...), the way ``gymnasium.Wrapper`` does for environments.

- :class:`TruePose`: a perfect localiser (the belief is the true pose).
- :class:`TrueCones`: a perfect obstacle detector (the map is written from the true cone readings).
- :class:`SensorLikelihood`: a perfect observation model (the filter uses the cone sensor's likelihood).

Example:
    >>> import numpy as np
    >>> from examples.navnet.model import NavNet, NavNetPolicy, config_for_task
    >>> policy = TruePose(NavNetPolicy(NavNet(config_for_task("grid", planning_steps=2)), record=True))
    >>> walls = np.zeros((19, 19), np.float32); walls[0] = walls[-1] = walls[:, 0] = walls[:, -1] = 1
    >>> goal = np.zeros((19, 19), np.float32); goal[5, 5] = 1
    >>> policy.reset(None, "grid", walls, goal)
    >>> action = policy.act({"cone": np.zeros(9, np.float32)}, {"pose": (3, 4, 1)})
    >>> float(policy.beliefs[-1][1, 3, 4])  # the readout used the true pose
    1.0
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import torch

from examples.navnet.world import sensing
from examples.navnet.model.mapping import EVIDENCE_LIMIT

__all__ = ["PolicyWrapper", "TruePose", "TrueCones", "SensorLikelihood", "ABLATIONS", "with_ablations", "pose_belief"]


class PolicyWrapper:
    """A policy around another: :meth:`act` may add privileged keyword arguments of
    :meth:`NavNetPolicy.act <examples.navnet.model.NavNetPolicy.act>`; every other attribute is the wrapped policy's.

    Args:
        policy: a :class:`~examples.navnet.model.NavNetPolicy` or another wrapper.
    """

    #: The command-line flag's name (``--true-pose`` sets ``true_pose``).
    name = ""

    def __init__(self, policy) -> None:
        self.policy = policy

    def __getattr__(self, attribute: str):
        if attribute == "policy":  # not set yet (e.g. while unpickling): no recursion
            raise AttributeError(attribute)
        return getattr(self.policy, attribute)

    def reset(self, layout, task: str, floor_map: np.ndarray, goal: np.ndarray) -> None:
        self.policy.reset(layout, task, floor_map, goal)

    def act(self, observation: dict, info: Optional[dict] = None, **privileged) -> int:
        return self.policy.act(observation, info, **privileged)

    def _cone_reading(self, observation: dict) -> torch.Tensor:
        """``(1, 9)`` the true cone reading, checked to be in ``observation`` with the network's own input."""
        needed = {self.observation_key, "cone"}
        if not needed <= set(observation):
            raise ValueError(f"observation must contain {sorted(needed)} for a {self.model.config.observation!r} "
                             f"model with {self.name}, got keys {sorted(observation)}")
        return torch.as_tensor(np.asarray(observation["cone"], np.float32), device=self.device)[None]


def pose_belief(info: Optional[dict], like: torch.Tensor) -> torch.Tensor:
    """A belief like ``like`` ``(1, L, M, N)`` with all its mass on ``info["pose"] = (i, j, l)``."""
    if not isinstance(info, dict) or "pose" not in info:
        raise ValueError("true_pose reads the true pose from info['pose']; info has no 'pose'")
    _, orientations, rows, cols = like.shape
    pose = tuple(int(v) for v in info["pose"])
    if len(pose) != 3 or not (0 <= pose[0] < rows and 0 <= pose[1] < cols and 0 <= pose[2] < orientations):
        raise ValueError(f"info['pose'] must be (i, j, l) inside the ({rows}, {cols}) grid with l in "
                         f"[0, {orientations}), got {info['pose']!r}")
    belief = torch.zeros(like.shape, dtype=like.dtype, device=like.device)
    belief[0, pose[2], pose[0], pose[1]] = 1.0
    return belief


class TruePose(PolicyWrapper):
    """A perfect localiser: the readout, the actor's plan section and the occupancy map use a
    belief with all its mass on the true pose (``info["pose"]``) instead of the filter's. The
    filter still runs and keeps its own belief; ``beliefs`` records the belief used."""

    name = "true_pose"

    def act(self, observation: dict, info: Optional[dict] = None, **privileged) -> int:
        if self.state is None:  # the wrapped policy says what is missing
            return super().act(observation, info, **privileged)
        return super().act(observation, info, belief=pose_belief(info, self.state.initial_belief), **privileged)


class TrueCones(PolicyWrapper):
    """A perfect obstacle detector for ``mapping`` networks: the occupancy map is written from the
    true cone readings (``observation["cone"]``, as evidence of +-``EVIDENCE_LIMIT``) instead of
    the obstacle detector's logits."""

    name = "true_cones"

    def __init__(self, policy) -> None:
        if not policy.model.config.mapping:
            raise ValueError("true_cones replaces the obstacle detector of a mapping network; this model has "
                             "config.mapping = False")
        super().__init__(policy)

    def act(self, observation: dict, info: Optional[dict] = None, **privileged) -> int:
        cone = self._cone_reading(observation)
        return super().act(observation, info, cone_logits=(2.0 * cone - 1.0) * EVIDENCE_LIMIT, **privileged)


class SensorLikelihood(PolicyWrapper):
    """A perfect observation model for image networks: the filter's ``z(s)`` is the cone sensor's
    likelihood of ``observation["cone"]`` on the floor map (the expert's observation model,
    bit-flip noise ``sensing.CONE_NOISE``) instead of f_Z on the camera image; the actor still
    sees the image."""

    name = "sensor_likelihood"

    def reset(self, layout, task: str, floor_map: np.ndarray, goal: np.ndarray) -> None:
        super().reset(layout, task, floor_map, goal)
        self._floor = np.asarray(floor_map, np.float32)
        self._expected = sensing.expected_cone_observations(self._floor)

    def act(self, observation: dict, info: Optional[dict] = None, **privileged) -> int:
        if self.state is None:  # the wrapped policy says what is missing
            return super().act(observation, info, **privileged)
        self._cone_reading(observation)
        z = sensing.cone_likelihood(observation["cone"], self._floor, noise=sensing.CONE_NOISE, expected=self._expected)
        log_z = torch.log(torch.as_tensor(z, device=self.device))[None]
        return super().act(observation, info, log_likelihood=log_z, **privileged)


#: The ablations by flag name, in the order :func:`with_ablations` wraps them.
ABLATIONS = {wrapper.name: wrapper for wrapper in (SensorLikelihood, TrueCones, TruePose)}


def with_ablations(policy, names) -> object:
    """``policy`` wrapped in the ablations ``names`` (e.g. ``["true_pose"]``; unknown names fail)."""
    unknown = sorted(set(names) - set(ABLATIONS))
    if unknown:
        raise ValueError(f"unknown ablations {unknown}; known: {sorted(ABLATIONS)}")
    for name, wrapper in ABLATIONS.items():
        if name in names:
            policy = wrapper(policy)
    return policy
