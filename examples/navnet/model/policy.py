"""Closed-loop NavNet policy implementing the rollout ``Policy`` protocol.

It runs :meth:`NavNet.step`, the step :meth:`NavNet.forward` loops over: plan once on
``reset`` (f_R + K value-iteration steps), then every step encode the observation, update
the belief (predicting with the action the policy itself took last), read out q(a) and act.
A network with ``mapping`` also adds what its obstacle detector sees to an occupancy map
after each belief update and plans again whenever the map's occupied cells change
(:mod:`~examples.navnet.model.mapping`). With ``detect_blocked`` the policy also notices, from
the camera alone, a forward move that failed.

Privileged ablations (a perfect localiser, detector or observation model) are wrappers around
this policy (:mod:`examples.navnet.evaluation.ablations`): they hand :meth:`NavNetPolicy.act`
what they know instead of what the network would compute.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional, Union

import numpy as np
import torch

from ..world.grid import FORWARD
from .mapping import CELL_AHEAD, LOG_ODDS_LIMIT, planning_map, update_log_odds
from .navnet import NavNet
from .state import NavNetState

__all__ = ["NavNetPolicy", "OccupancyState", "BLOCKED_IMAGE_TOLERANCE"]

#: A forward move after which the camera image changed by at most this mean absolute
#: difference (of 255) did not happen: the robot stands where it stood. The renderer is
#: deterministic (an unchanged pose gives the same image) while a move that did happen can
#: change the image by less than 0.5 on average (measured: a far, plain wall ahead), so only
#: an identical image counts here; a real camera would need a bump sensor instead.
BLOCKED_IMAGE_TOLERANCE = 0.0


@dataclass(frozen=True)
class OccupancyState:
    """A ``mapping`` policy's map of one episode (all ``(1, M, N)``).

    Attributes:
        floor: the floor map the episode started from (walls), 1 = occupied.
        goal: the one-hot goal cell.
        log_odds: the occupancy log-odds written so far.
        writable: cells the map may mark (free on the floor map and not the goal).
        planning_map: the map the current plan was made on (floor plus marked cells).
    """

    floor: torch.Tensor
    goal: torch.Tensor
    log_odds: torch.Tensor
    writable: torch.Tensor
    planning_map: torch.Tensor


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
        detect_blocked: notice forward moves that failed, from the camera alone: after a
            forward move that left the image unchanged (``BLOCKED_IMAGE_TOLERANCE``) the next
            action is not forward again (nothing changed that would let it succeed; a network
            otherwise sees the same inputs and pushes on), and a ``mapping`` network writes the
            cell ahead of every pose the belief allows as occupied with full confidence
            (``LOG_ODDS_LIMIT``: the robot has run into it). Image networks only.

    The observation dict must hold ``"image"`` (uint8 ``(60, 80, 3)``) for image models and
    ``"cone"`` (``(9,)``) for the grid-stage model; ``info`` is not read (no ground truth is used).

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
                 temperature: float = 1.0, seed: int = 0, record: bool = False, detect_blocked: bool = False) -> None:
        if not isinstance(model, NavNet):
            raise TypeError(f"model must be a NavNet, got {type(model).__name__}")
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
        self.detect_blocked = bool(detect_blocked)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.beliefs: list[np.ndarray] = []
        self.planning_maps: list[np.ndarray] = []
        #: Re-plans of the current episode (``mapping`` only).
        self.replans = 0
        #: Forward moves of the current episode seen to fail (``detect_blocked`` only).
        self.blocked_moves = 0
        #: Action logits ``(A,)`` of the latest step.
        self.last_logits: Optional[torch.Tensor] = None
        #: The network's state within the current episode (None before :meth:`reset`).
        self.state: Optional[NavNetState] = None
        #: The occupancy map of the current episode (``mapping`` only).
        self.occupancy: Optional[OccupancyState] = None
        self._previous_action: Optional[int] = None
        self._previous_image: Optional[np.ndarray] = None

    @property
    def observation_key(self) -> str:
        """The observation the network reads: ``"image"`` or ``"cone"``."""
        return "image" if self.model.config.observation == "image" else "cone"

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
        self.state = m.initial_state(floor, goal_t)
        self.occupancy = None
        if m.config.mapping:
            self.occupancy = OccupancyState(floor=floor, goal=goal_t, log_odds=torch.zeros_like(floor),
                                            writable=(floor < 0.5) & (goal_t < 0.5), planning_map=floor)
        self._previous_action, self._previous_image = None, None
        self.beliefs, self.planning_maps, self.replans, self.blocked_moves = [], [], 0, 0

    @torch.no_grad()
    def act(self, observation: dict, info: Optional[dict] = None, *, log_likelihood: Optional[torch.Tensor] = None,
            belief: Optional[torch.Tensor] = None, cone_logits: Optional[torch.Tensor] = None) -> int:
        """One :meth:`NavNet.step` (with mapping and re-planning); returns the action in ``[0, A)``.

        The keyword arguments are for privileged ablations
        (:mod:`examples.navnet.evaluation.ablations`), each replacing one thing the network computes:

        Args:
            observation: the rollout's observation dict.
            info: the rollout's info dict (not read).
            log_likelihood: ``(1, L, M, N)`` an unnormalised ``log z(s)`` instead of f_Z's.
            belief: ``(1, L, M, N)`` probabilities the readout, the plan section and the map use
                instead of the filter's (the filter still runs and keeps its own belief);
                :attr:`beliefs` records the belief used.
            cone_logits: ``(1, 9)`` occupancy logits of the cone ahead instead of the obstacle
                detector's (``mapping`` only); they count as exact, not bounded by the
                detector's calibration ``map_evidence``.
        """
        if self.state is None:
            raise RuntimeError("call reset() before act()")
        m = self.model
        key = self.observation_key
        if key not in observation:
            raise ValueError(f"observation must contain [{key!r}] for a {m.config.observation!r} model, "
                             f"got keys {sorted(observation)}")
        if cone_logits is not None and not m.config.mapping:
            raise ValueError("cone_logits replace the obstacle detector of a mapping network; this model has "
                             "config.mapping = False")
        obs = torch.as_tensor(np.asarray(observation[key]), device=self.device)[None]
        if key == "cone":
            obs = obs.float()
        blocked = self.detect_blocked and self._was_blocked(observation["image"])
        evidence = m.observe(self.state, obs, log_likelihood=log_likelihood)
        previous = None if self._previous_action is None else torch.tensor([self._previous_action], device=self.device)

        def before_readout(state: NavNetState, probabilities: torch.Tensor):
            if belief is not None:
                probabilities = belief
            if m.config.mapping:
                detected = m.obstacle_detector(obs) if cone_logits is None else cone_logits
                state = self._map_and_replan(state, probabilities, detected, exact=cone_logits is not None,
                                             blocked=blocked)
            if self.record:
                self.beliefs.append(probabilities[0].cpu().numpy())
                if m.config.mapping:
                    self.planning_maps.append(self.occupancy.planning_map[0].cpu().numpy())
            return state, probabilities

        self.state, logits = m.step(self.state, evidence, previous, before_readout=before_readout)
        logits = logits[0]
        self.last_logits = logits
        if blocked:
            logits = logits.clone()
            logits[FORWARD] = -float("inf")
        if self.sample:
            action = int(torch.multinomial(torch.softmax(logits.cpu() / self.temperature, -1), 1, generator=self.generator))
        else:
            action = int(torch.argmax(logits))
        self._previous_action = action
        return action

    def _was_blocked(self, image) -> bool:
        """Did the last action, a forward move, leave the camera image as it was?"""
        image = np.asarray(image)
        previous, self._previous_image = self._previous_image, image
        if previous is None or self._previous_action != FORWARD:
            return False
        blocked = float(np.abs(image.astype(np.int16) - previous).mean()) <= BLOCKED_IMAGE_TOLERANCE
        self.blocked_moves += blocked
        return blocked

    def _map_and_replan(self, state: NavNetState, probabilities: torch.Tensor, cone_logits: torch.Tensor, *,
                        exact: bool, blocked: bool) -> NavNetState:
        """Write the cone ahead into the occupancy map; plan again if its occupied cells changed."""
        m, occ = self.model, self.occupancy
        # Exact readings (an ablation's true cones) are not bounded by the detector's calibration.
        limits = None if exact else m.config.map_evidence
        log_odds = update_log_odds(occ.log_odds, probabilities, cone_logits, occ.writable, m.config.map_confidence, limits)
        if blocked:  # the robot ran into the cell ahead: certain evidence there, nowhere else
            bump = torch.zeros_like(cone_logits)
            bump[:, CELL_AHEAD] = LOG_ODDS_LIMIT
            full = ([LOG_ODDS_LIMIT] * bump.shape[1],) * 2
            log_odds = update_log_odds(log_odds, probabilities, bump, occ.writable, m.config.map_confidence, full)
        new_map = planning_map(occ.floor, log_odds, m.config.map_threshold, keep_connected=m.config.map_connected)
        self.occupancy = replace(occ, log_odds=log_odds)
        if not torch.equal(new_map, occ.planning_map):
            self.occupancy = replace(self.occupancy, planning_map=new_map)
            state = replace(state, q_values=m.plan(new_map, occ.goal))
            self.replans += 1
        return state

    def executed(self, action: int) -> None:
        """Record that ``action``, not the one :meth:`act` returned, was executed (DAgger mixing)."""
        if self.state is None or self._previous_action is None:
            raise RuntimeError("executed() follows an act() call")
        self._previous_action = int(action)
