"""Closed-loop NavNet policy implementing the rollout ``Policy`` protocol.

It runs exactly the computations of :meth:`NavNet.forward`, one step at a time: plan once on
``reset`` (f_R + K value-iteration steps), then every step encode the observation, update
the belief (predicting with the action the policy itself took last), read out q(a) and act.
A network with ``mapping`` also adds what its obstacle detector sees to an occupancy map
after each belief update and plans again whenever the map's occupied cells change
(:mod:`~examples.navnet.model.mapping`). With ``detect_blocked`` the policy also notices, from
the camera alone, a forward move that failed.
"""

from __future__ import annotations

from typing import Optional, Union

import numpy as np
import torch

from .. import sensing
from ..world.grid import FORWARD
from .mapping import CELL_AHEAD, EVIDENCE_LIMIT, LOG_ODDS_LIMIT, planning_map, update_log_odds
from .navnet import NavNet

__all__ = ["NavNetPolicy", "BLOCKED_IMAGE_TOLERANCE"]

#: A forward move after which the camera image changed by at most this mean absolute
#: difference (of 255) did not happen: the robot stands where it stood. The renderer is
#: deterministic (an unchanged pose gives the same image) while a move that did happen can
#: change the image by less than 0.5 on average (measured: a far, plain wall ahead), so only
#: an identical image counts here; a real camera would need a bump sensor instead.
BLOCKED_IMAGE_TOLERANCE = 0.0


class NavNetPolicy:
    """Greedy (argmax) or sampled actions from a trained :class:`NavNet`.

    Args:
        model: the network (put in eval mode here).
        device: where to run.
        sample: sample from the action distribution instead of taking the argmax.
        temperature: sampled actions come from ``softmax(logits / temperature)``; lower is
            greedier (the argmax in the limit). Must be positive.
        seed: seed of the sampling generator (see :meth:`reseed`).
        record: keep every belief (for episode pictures) in :attr:`beliefs` (and, with
            ``mapping``, the planner's map of every step in :attr:`planning_maps`).
        true_cones: an ablation for ``mapping`` networks: the occupancy map is written from the
            true cone readings (``observation["cone"]``, as evidence of +-``EVIDENCE_LIMIT``)
            instead of the obstacle detector's logits, i.e. with a perfect detector. Privileged:
            it measures what the detector costs, it is not a deployable policy.
        sensor_likelihood: an ablation for image networks: the filter's ``z(s)`` is the cone
            sensor's likelihood of ``observation["cone"]`` on the floor map (the expert's
            observation model, bit-flip noise ``sensing.CONE_NOISE``) instead of ``f_Z`` on the camera
            image; the actor still sees the image. Privileged: it measures what the learned
            observation model costs.
        detect_blocked: notice forward moves that failed, from the camera alone: after a
            forward move that left the image unchanged (``BLOCKED_IMAGE_TOLERANCE``) the next
            action is not forward again (nothing changed that would let it succeed; a network
            otherwise sees the same inputs and pushes on), and a ``mapping`` network writes the
            cell ahead of every pose the belief allows as occupied with full confidence
            (``LOG_ODDS_LIMIT``: the robot has run into it). Image networks only.
        true_pose: an ablation: the readout, the actor's plan section and the occupancy map use a
            belief with all its mass on the true pose (``info["pose"]``) instead of the filter's,
            i.e. a perfect localiser. The filter still runs and keeps its own belief. Privileged:
            it measures what localisation costs. :attr:`beliefs` records the belief used.

    The observation dict must hold ``"image"`` (uint8 ``(60, 80, 3)``) for image models and
    ``"cone"`` (``(9,)``) for the grid-stage model (and with the cone ablations); ``info`` is
    read only by ``true_pose`` (otherwise no ground truth is used).

    Example:
        >>> from examples.navnet.model.config import config_for_task
        >>> import numpy as np
        >>> policy = NavNetPolicy(NavNet(config_for_task("grid", planning_steps=2)))
        >>> walls = np.zeros((19, 19), np.float32); walls[0] = walls[-1] = walls[:, 0] = walls[:, -1] = 1
        >>> goal = np.zeros((19, 19), np.float32); goal[5, 5] = 1
        >>> policy.reset(None, "grid", walls, goal)
        >>> policy.act({"cone": np.zeros(9, np.float32)}, {}) in range(4)
        True
    """

    def __init__(self, model: NavNet, device: Union[str, torch.device] = "cpu", *, sample: bool = False,
                 temperature: float = 1.0, seed: int = 0, record: bool = False, true_cones: bool = False,
                 sensor_likelihood: bool = False, detect_blocked: bool = False, true_pose: bool = False) -> None:
        if not isinstance(model, NavNet):
            raise TypeError(f"model must be a NavNet, got {type(model).__name__}")
        if true_cones and not model.config.mapping:
            raise ValueError("true_cones replaces the obstacle detector of a mapping network; this model has "
                             "config.mapping = False")
        if detect_blocked and model.config.observation != "image":
            raise ValueError("detect_blocked compares camera images; this model reads "
                             f"{model.config.observation!r} observations")
        if not (isinstance(temperature, (int, float)) and np.isfinite(temperature) and temperature > 0):
            raise ValueError(f"temperature must be a finite number > 0, got {temperature!r}")
        self.model = model.to(device).eval()
        self.device = torch.device(device)
        self.sample = bool(sample)
        self.temperature = float(temperature)
        self.record = bool(record)
        self.true_cones = bool(true_cones)
        self.sensor_likelihood = bool(sensor_likelihood)
        self.detect_blocked = bool(detect_blocked)
        self.true_pose = bool(true_pose)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.beliefs: list[np.ndarray] = []
        self.planning_maps: list[np.ndarray] = []
        #: Re-plans of the current episode (``mapping`` only).
        self.replans = 0
        #: Forward moves of the current episode seen to fail (``detect_blocked`` only).
        self.blocked_moves = 0
        #: Action logits ``(A,)`` of the latest step.
        self.last_logits: Optional[torch.Tensor] = None
        self._state: Optional[dict] = None

    def reseed(self, seed: int) -> None:
        """Restart the sampling generator, e.g. once per episode so that sampled episodes do not
        depend on which episodes the same policy object ran before."""
        self.generator.manual_seed(int(seed))

    @torch.no_grad()
    def reset(self, layout, task: str, floor_map: np.ndarray, goal: np.ndarray) -> None:
        """Plan once for the environment; the layout itself is never read (no privileged state)."""
        m = self.model
        n = m.config.grid_size
        floor = torch.as_tensor(np.asarray(floor_map, np.float32), device=self.device)
        goal_t = torch.as_tensor(np.asarray(goal, np.float32), device=self.device)
        if floor.shape != (n, n) or goal_t.shape != (n, n):
            raise ValueError(f"floor_map and goal must have shape ({n}, {n}), got {tuple(floor.shape)} "
                             f"and {tuple(goal_t.shape)}")
        floor, goal_t = floor[None], goal_t[None]
        self._state = {
            "q_values": m.plan(floor, goal_t),
            "map_embedding": m.map_encoder(floor),
            "initial": m.initial_belief(floor),
            "belief": None,
            "q_history": [],
            "action_history": [],
            "image_history": [],
            "section_history": [],
            "previous_image": None,
        }
        if m.config.mapping:
            s = self._state
            s["floor"], s["goal"] = floor, goal_t
            s["log_odds"] = torch.zeros_like(floor)
            s["writable"] = (floor < 0.5) & (goal_t < 0.5)
            s["planning_map"] = floor
        if self.sensor_likelihood:
            self._state["floor_np"] = np.asarray(floor_map, np.float32)
            self._state["expected"] = sensing.expected_cone_observations(self._state["floor_np"])
        self.beliefs, self.planning_maps, self.replans, self.blocked_moves = [], [], 0, 0

    @torch.no_grad()
    def act(self, observation: dict, info: Optional[dict] = None) -> int:
        """One filter step, readout and actor; returns the action in ``[0, A)``."""
        if self._state is None:
            raise RuntimeError("call reset() before act()")
        m, s = self.model, self._state
        key = "image" if m.config.observation == "image" else "cone"
        ablations = [name for name in ("true_cones", "sensor_likelihood") if getattr(self, name)]
        needed = {key, "cone"} if ablations else {key}
        if not needed <= set(observation):
            raise ValueError(f"observation must contain {sorted(needed)} for a {m.config.observation!r} model"
                             f"{' with ' + ', '.join(ablations) if ablations else ''}, got keys {sorted(observation)}")
        obs = torch.as_tensor(np.asarray(observation[key]), device=self.device)[None]
        if key == "cone":
            obs = obs.float()
        # Checked before any state changes, like the observation.
        true_belief = self._pose_belief(info, s["initial"]) if self.true_pose else None
        blocked = self.detect_blocked and self._was_blocked(observation["image"])
        z = m.likelihood_input(self._log_likelihood(obs, observation))
        if s["belief"] is None:
            belief = m.first_update(s["initial"], z)
        else:
            action = torch.tensor([s["action_history"][-1]], device=self.device)
            belief = m.filter(s["belief"], action, z)
        s["belief"] = belief
        probabilities = m.belief_probabilities(belief)
        if true_belief is not None:
            probabilities = true_belief
        if m.config.mapping:
            self._map_and_replan(probabilities, self._cone_logits(obs, observation), blocked)
        if self.record:
            self.beliefs.append(probabilities[0].cpu().numpy())
            if m.config.mapping:
                self.planning_maps.append(s["planning_map"][0].cpu().numpy())
        q = m.planner.readout(probabilities, s["q_values"])  # (1, A)

        keep = m.config.history + 1
        s["q_history"] = (s["q_history"] + [q])[-keep:]
        image_features = None
        if m.config.actor == "history":
            s["image_history"] = (s["image_history"] + [m.actor.image_encoder(obs)])[-keep:]
            image_features = torch.stack(s["image_history"], dim=1)
        section = None
        if m.config.plan_window:
            s["section_history"] = (s["section_history"] + [m.plan_section(probabilities[:, None], s["q_values"])[:, 0]])[-keep:]
            section = torch.stack(s["section_history"], dim=1)
        q_seq = torch.stack(s["q_history"], dim=1)  # (1, t', A)
        # The actor sees previous actions; the one of the current step is a placeholder (shifted out).
        past = s["action_history"][-(q_seq.shape[1] - 1):] if q_seq.shape[1] > 1 else []
        actions = torch.tensor([past + [0]], dtype=torch.long, device=self.device)
        logits = m.act_logits(q_seq, image_features, actions, section)[0, -1]
        self.last_logits = logits
        if blocked:
            logits = logits.clone()
            logits[FORWARD] = -float("inf")
        if self.sample:
            action = int(torch.multinomial(torch.softmax(logits.cpu() / self.temperature, -1), 1, generator=self.generator))
        else:
            action = int(torch.argmax(logits))
        s["action_history"].append(action)
        return action

    @staticmethod
    def _pose_belief(info: Optional[dict], like: torch.Tensor) -> torch.Tensor:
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

    def _log_likelihood(self, obs: torch.Tensor, observation: dict) -> torch.Tensor:
        """``(1, L, M, N)`` unnormalised ``log z(s)``: f_Z's, or the cone sensor's with ``sensor_likelihood``."""
        s = self._state
        if self.sensor_likelihood:
            z = sensing.cone_likelihood(observation["cone"], s["floor_np"], noise=sensing.CONE_NOISE,
                                        expected=s["expected"])
            return torch.log(torch.as_tensor(z, device=self.device))[None]
        features = self.model.encode_observations(obs)  # (1, F)
        return self.model.log_likelihood(s["map_embedding"], features[:, None])[:, 0]

    def _cone_logits(self, obs: torch.Tensor, observation: dict) -> torch.Tensor:
        """``(1, 9)`` occupancy logits of the cone ahead: the detector's, or the sensor's with ``true_cones``."""
        if not self.true_cones:
            return self.model.obstacle_detector(obs)
        cone = torch.as_tensor(np.asarray(observation["cone"], np.float32), device=self.device)[None]
        return (2.0 * cone - 1.0) * EVIDENCE_LIMIT

    def _was_blocked(self, image) -> bool:
        """Did the last action, a forward move, leave the camera image as it was?"""
        s = self._state
        image = np.asarray(image)
        previous, s["previous_image"] = s["previous_image"], image
        if previous is None or not s["action_history"] or s["action_history"][-1] != FORWARD:
            return False
        blocked = float(np.abs(image.astype(np.int16) - previous).mean()) <= BLOCKED_IMAGE_TOLERANCE
        self.blocked_moves += blocked
        return blocked

    def _map_and_replan(self, probabilities: torch.Tensor, cone_logits: torch.Tensor, blocked: bool = False) -> None:
        m, s = self.model, self._state
        # The sensor's own readings (true_cones) are exact: only the detector's are bounded by its calibration.
        limits = None if self.true_cones else m.config.map_evidence
        s["log_odds"] = update_log_odds(s["log_odds"], probabilities, cone_logits, s["writable"],
                                        m.config.map_confidence, limits)
        if blocked:  # the robot ran into the cell ahead: certain evidence there, nowhere else
            bump = torch.zeros_like(cone_logits)
            bump[:, CELL_AHEAD] = LOG_ODDS_LIMIT
            full = ([LOG_ODDS_LIMIT] * bump.shape[1],) * 2
            s["log_odds"] = update_log_odds(s["log_odds"], probabilities, bump, s["writable"], m.config.map_confidence, full)
        new_map = planning_map(s["floor"], s["log_odds"], m.config.map_threshold, keep_connected=m.config.map_connected)
        if not torch.equal(new_map, s["planning_map"]):
            s["planning_map"] = new_map
            s["q_values"] = m.plan(new_map, s["goal"])
            self.replans += 1

    def executed(self, action: int) -> None:
        """Record that ``action``, not the one :meth:`act` returned, was executed (DAgger mixing)."""
        if self._state is None or not self._state["action_history"]:
            raise RuntimeError("executed() follows an act() call")
        self._state["action_history"][-1] = int(action)
