"""The NavNet: histogram filter + QMDP planner + actor, all learned end to end.

Data flow for one trajectory of ``T`` steps (paper Figs. 3-5, eqs. 1-5)::

    map, goal --f_R--> R (B, A, L, M, N) --QMDPLayer.plan (K steps)--> Q (B, A, L, M, N)   once
    map --psi--> (B, L, C, M, N);  o_t --F_o--> phi_t (B, C)
    log z_t(s) = <phi_t, psi(s)>                                            every step
    b_0 = eta z_0 b_init,  b_t = HistogramFilter(b_{t-1}, a_{t-1}, z_t)     every step
    q_t(a) = QMDPLayer.readout(b_t, Q)  --actor-->  logits_t                every step

``b_init`` is uniform over the free cells of the floor map (every orientation). The filter
and the planner share one learned ``GridTransition`` f_T.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable, Optional, Union

import torch
from torch import nn

from algoprior import (GridTransition, HistogramFilter, QMDPLayer, histogram_update, log_histogram_update, validation,
                       validation_enabled)

from .actor import HistoryActor, LinearActor
from .config import NavNetConfig
from .encoders import ConeEncoder, ImageEncoder, MapEncoder, RewardModel
from .mapping import ObstacleDetector
from .plan_section import cell_values, plan_section as egocentric_plan_section
from .state import NavNetState, StepEvidence

__all__ = ["NavNet", "LIKELIHOOD_FLOOR", "BeforeReadout"]

#: ``(state, belief probabilities) -> (state, probabilities)``: see :meth:`NavNet.step`.
BeforeReadout = Callable[[NavNetState, torch.Tensor], tuple[NavNetState, torch.Tensor]]

#: Added to z(s) = exp(log z - max log z) so the belief update never divides by zero.
LIKELIHOOD_FLOOR = 1e-12


class NavNet(nn.Module):
    """A Navigation Network for the grid stage or Tasks A, B, C (see :class:`NavNetConfig`).

    Submodules (the names the curriculum copies weights by):

    - ``map_encoder`` (psi) and ``observation_encoder`` (F_o) + ``observation_head`` (phi): f_Z
    - ``transition``: f_T, a learned ``GridTransition`` shared by ``filter`` and ``planner``
    - ``reward_model``: f_R
    - ``filter``: ``HistogramFilter``; ``planner``: ``QMDPLayer``
    - ``actor``: ``LinearActor`` or ``HistoryActor`` (with ``actor.image_encoder``)
    - ``obstacle_detector`` (only with ``mapping``): :class:`~.mapping.ObstacleDetector`

    Example:
        >>> from examples.navnet.model.config import config_for_task
        >>> net = NavNet(config_for_task("grid", planning_steps=3))
        >>> B, T = 2, 5
        >>> out = net(torch.zeros(B, 19, 19), torch.zeros(B, 19, 19), torch.zeros(B, T, 9),
        ...           torch.zeros(B, T, dtype=torch.long))
        >>> out.shape
        torch.Size([2, 5, 4])
    """

    def __init__(self, config: NavNetConfig) -> None:
        super().__init__()
        if not isinstance(config, NavNetConfig):
            raise TypeError(f"config must be a NavNetConfig, got {type(config).__name__}")
        self.config = config
        c = config
        self.map_encoder = MapEncoder(c.num_orientations, c.match_channels, c.map_channels)
        if c.observation == "image":
            self.observation_encoder = ImageEncoder(c.image_shape, c.image_channels, c.image_features)
        else:
            self.observation_encoder = ConeEncoder(c.cone_bits, c.image_features)
        self.observation_head = nn.Linear(c.image_features, c.match_channels)
        self.transition = GridTransition(c.num_actions, c.num_orientations, kernel_size=c.transition_kernel)
        self.reward_model = RewardModel(c.num_actions, c.num_orientations, c.reward_channels)
        self.filter = HistogramFilter(self.transition, log_space=c.log_space, zero_mass="uniform")
        self.planner = QMDPLayer(self.transition, gamma=c.gamma, num_iterations=c.planning_steps,
                                 backward=c.backward)
        if c.actor == "linear":
            self.actor = LinearActor(c.num_actions)
        else:
            self.actor = HistoryActor(
                c.num_actions, c.history, c.actor_hidden,
                image_encoder=ImageEncoder(c.image_shape, c.image_channels, c.image_features),
                features=c.image_features, image_history=c.image_history, plan_window=c.plan_window,
            )
        if c.mapping:
            self.obstacle_detector = ObstacleDetector(c.image_shape, c.image_channels, c.image_features)

    # ----------------------------------------------------------------- per environment
    def initial_belief(self, floor_map: torch.Tensor) -> torch.Tensor:
        """Uniform belief over the free cells of the map, every orientation: ``(B, L, M, N)``."""
        free = (floor_map < 0.5).float()
        empty = free.flatten(1).sum(1) == 0
        free = torch.where(empty.view(-1, 1, 1), torch.ones_like(free), free)  # no free cell: uniform
        belief = free.unsqueeze(1).expand(-1, self.config.num_orientations, -1, -1)
        return belief / belief.flatten(1).sum(1).view(-1, 1, 1, 1)

    def plan(self, floor_map: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """f_R then K steps of value iteration: Q ``(B, A, L, M, N)`` (once per environment).

        With ``block_obstacles`` the occupied cells of ``floor_map`` (in closed loop: the
        planner's map, walls plus marks) are blocked states of the value iteration.
        """
        blocked = None
        if self.config.block_obstacles:
            blocked = (floor_map > 0.5).unsqueeze(1).expand(-1, self.config.num_orientations, -1, -1)
        return self.planner.plan(self.reward_model(floor_map, goal), blocked=blocked)

    def plan_each_step(self, plan_maps: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Q ``(B, T, A, L, M, N)`` for a map per step ``(B, T, M, N)``, each distinct map planned once.

        A map seen step by step changes a few times per trajectory, so planning the distinct
        (map, goal) pairs alone costs a few plans per trajectory instead of ``T``.
        """
        b, t, m, n = plan_maps.shape
        keys = torch.cat([plan_maps.reshape(b * t, m * n), goal[:, None].expand(b, t, m, n).reshape(b * t, m * n)], 1)
        distinct, which = torch.unique(keys, dim=0, return_inverse=True)
        q = self.plan(distinct[:, : m * n].view(-1, m, n), distinct[:, m * n :].view(-1, m, n))
        return q[which].view(b, t, *q.shape[1:])

    # ----------------------------------------------------------------- per step
    def encode_observations(self, observations: torch.Tensor) -> torch.Tensor:
        """F_o on a flat batch: images uint8 ``(n, H, W, 3)`` or cones ``(n, bits)`` -> ``(n, F)``."""
        return self.observation_encoder(observations)

    def log_likelihood(self, map_embedding: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """Unnormalised ``log z(s)``: ``(B, L, C, M, N)`` x ``(B, T, F)`` -> ``(B, T, L, M, N)``."""
        phi = self.observation_head(features)
        return torch.einsum("btc,blcmn->btlmn", phi, map_embedding)

    def likelihood_input(self, log_z: torch.Tensor) -> torch.Tensor:
        """What the filter multiplies in: ``log z`` (log space) or ``z`` scaled to max 1 (plus a floor)."""
        if self.config.log_space:
            return log_z
        shift = log_z.detach().flatten(-3).amax(-1)[..., None, None, None]
        return torch.exp(log_z - shift) + LIKELIHOOD_FLOOR

    def first_update(self, initial_belief: torch.Tensor, z0: torch.Tensor) -> torch.Tensor:
        """``b_0 = eta z_0 b_init`` (no prediction before the first observation)."""
        if self.config.log_space:
            return log_histogram_update(torch.log(initial_belief.clamp_min(1e-30)), z0, zero_mass="uniform")
        return histogram_update(initial_belief, z0, zero_mass="uniform")

    def belief_probabilities(self, belief: torch.Tensor) -> torch.Tensor:
        """Filter state -> probabilities (``exp`` in log space)."""
        return belief.exp() if self.config.log_space else belief

    def act_logits(self, q_values: torch.Tensor, image_features: Optional[torch.Tensor],
                   actions: torch.Tensor, plan_section: Optional[torch.Tensor] = None) -> torch.Tensor:
        """Actor: ``q (B, T, A)`` -> logits ``(B, T, A)``."""
        return self.actor(q_values, image_features=image_features, actions=actions, plan_section=plan_section)

    def plan_section(self, probabilities: torch.Tensor, q_values: torch.Tensor) -> Optional[torch.Tensor]:
        """The egocentric plan section ``(B, T, w * w)`` for beliefs ``(B, T, L, M, N)`` (None if off).

        ``q_values`` is one plan per trajectory ``(B, A, L, M, N)`` or one per step ``(B, T, A, L, M, N)``.
        """
        if not self.config.plan_window:
            return None
        if q_values.dim() == 5:
            return egocentric_plan_section(probabilities, cell_values(q_values), self.config.plan_window)
        b, t = q_values.shape[:2]
        section = egocentric_plan_section(probabilities.flatten(0, 1), cell_values(q_values.flatten(0, 1)),
                                          self.config.plan_window)
        return section.view(b, t, -1)

    # ----------------------------------------------------------------- one step
    def initial_state(self, floor_map: torch.Tensor, goal: torch.Tensor,
                      q_values: Optional[torch.Tensor] = None) -> NavNetState:
        """The state before the first observation: plan (unless ``q_values`` is given), psi, b_init.

        Args:
            floor_map: ``(B, M, N)``, 1 = occupied.
            goal: ``(B, M, N)`` one-hot goal cell.
            q_values: ``(B, A, L, M, N)`` a plan made elsewhere (e.g. on another map), or None
                to plan on ``floor_map``.
        """
        return NavNetState(
            q_values=self.plan(floor_map, goal) if q_values is None else q_values,
            map_embedding=self.map_encoder(floor_map),
            initial_belief=self.initial_belief(floor_map),
        )

    def observe(self, state: NavNetState, observation: torch.Tensor, *,
                log_likelihood: Optional[torch.Tensor] = None) -> StepEvidence:
        """What one observation ``(B, H, W, 3)`` uint8 or ``(B, bits)`` contributes to a step.

        Args:
            state: gives the map embedding f_Z matches the observation against.
            observation: this step's images or cone readings.
            log_likelihood: ``(B, L, M, N)`` an unnormalised ``log z(s)`` to use instead of
                f_Z's (an ablation's true sensor model); f_Z's image CNN then does not run.
        """
        if log_likelihood is None:
            features = self.encode_observations(observation)  # (B, F)
            log_likelihood = self.log_likelihood(state.map_embedding, features[:, None])[:, 0]
        image_features = self.actor.image_encoder(observation) if self.config.actor == "history" else None
        return StepEvidence(self.likelihood_input(log_likelihood), image_features)

    def step(self, state: NavNetState, observation: Union[torch.Tensor, StepEvidence],
             previous_action: Optional[torch.Tensor] = None, *,
             before_readout: Optional[BeforeReadout] = None) -> tuple[NavNetState, torch.Tensor]:
        """One step: filter update with ``a_{t-1}`` and ``z_t``, QMDP readout, actor.

        Args:
            state: :meth:`initial_state` or the state the previous step returned.
            observation: this step's observation ``(B, H, W, 3)`` uint8 or ``(B, bits)``, or its
                :class:`StepEvidence` (from :meth:`observe`, or computed for a whole sequence).
            previous_action: int64 ``(B,)`` the action taken before this step; None at the
                first step, which updates b_init without a prediction (``b_0 = eta z_0 b_init``).
            before_readout: ``(state, probabilities) -> (state, probabilities)``, called
                between the filter and the readout: a closed-loop policy maps and re-plans there
                (a new ``state.q_values``), an ablation replaces the belief the readout uses.

        Returns:
            ``(state after this step, logits (B, A))``.
        """
        first = state.belief is None
        if first != (previous_action is None):
            raise ValueError("previous_action must be None exactly at the first step (state.belief is None), got "
                             f"belief {'None' if first else 'set'} and previous_action "
                             f"{'None' if previous_action is None else 'set'}")
        evidence = observation if isinstance(observation, StepEvidence) else self.observe(state, observation)
        if first:
            belief = self.first_update(state.initial_belief, evidence.likelihood)
        else:
            belief = self.filter(state.belief, previous_action, evidence.likelihood)
        state = replace(state, belief=belief)
        probabilities = self.belief_probabilities(belief)
        if before_readout is not None:
            state, probabilities = before_readout(state, probabilities)
        return self._decide(state, probabilities, evidence.image_features, previous_action)

    def _decide(self, state: NavNetState, probabilities: torch.Tensor, image_features: Optional[torch.Tensor],
                previous_action: Optional[torch.Tensor]) -> tuple[NavNetState, torch.Tensor]:
        """Readout and actor on the latest ``history + 1`` steps; the logits of the newest."""
        c = self.config
        keep = c.history + 1
        q = self.planner.readout(probabilities, state.q_values)  # (B, A)
        section = self.plan_section(probabilities[:, None], state.q_values)[:, 0] if c.plan_window else None
        state = replace(
            state,
            values=_latest(state.values + (q,), keep),
            image_features=_latest(state.image_features + (image_features,), keep) if c.actor == "history" else (),
            plan_sections=_latest(state.plan_sections + (section,), keep) if c.plan_window else (),
        )
        values = torch.stack(state.values, dim=1)  # (B, t', A)
        # The actor sees the previous actions; the current step's is a placeholder (shifted out).
        past = state.previous_actions + (() if previous_action is None else (previous_action,))
        past = _latest(past, values.shape[1] - 1)
        actions = torch.stack(past + (torch.zeros_like(q[:, 0], dtype=torch.long),), dim=1)
        images = torch.stack(state.image_features, dim=1) if state.image_features else None
        sections = torch.stack(state.plan_sections, dim=1) if state.plan_sections else None
        logits = self.act_logits(values, images, actions, sections)[:, -1]
        return replace(state, previous_actions=_latest(past, c.history)), logits

    # ----------------------------------------------------------------- whole sequences
    def forward(self, floor_map: torch.Tensor, goal: torch.Tensor, observations: torch.Tensor,
                actions: torch.Tensor, mask: Optional[torch.Tensor] = None, *,
                tbptt: Optional[int] = None, return_beliefs: bool = False, return_cone_logits: bool = False,
                plan_map: Optional[torch.Tensor] = None):
        """Action logits for demonstrated trajectories (teacher forcing on the actions).

        The loop over :meth:`step`: the observations' :class:`StepEvidence` is computed for
        every step in one batch (no recurrence there), then each step runs in turn.

        Args:
            floor_map: ``(B, M, N)``, 1 = occupied.
            goal: ``(B, M, N)`` one-hot goal cell.
            observations: uint8 images ``(B, T, H, W, 3)`` or cone readings ``(B, T, bits)``.
            actions: int64 ``(B, T)`` demonstrated actions; ``a_{t-1}`` drives the filter's
                prediction into step ``t`` and the history actor's pi_t.
            mask: bool ``(B, T)``, True on real (not padding) steps; padding skips the image CNNs.
            tbptt: if set, gradients through the belief are cut every ``tbptt`` steps.
            return_beliefs: also return the beliefs ``(B, T, L, M, N)``.
            return_cone_logits: also return the obstacle detector's cone logits ``(B, T, 9)``
                (zero on padding; needs ``mapping``). In training the plan stays the floor
                map's: the map is built and re-planned on only in closed loop (:class:`NavNetPolicy`).
            plan_map: ``(B, M, N)`` map the planner plans on instead of ``floor_map``, e.g. a
                teacher-forced map (:func:`~examples.navnet.model.mapping.seen_obstacles`), or
                ``(B, T, M, N)``, a map per step (step ``t``'s readout and actor use the plan
                made on ``plan_map[:, t]``, as a re-planning policy's do); f_Z and the initial
                belief still read ``floor_map``.

        Returns:
            logits ``(B, T, A)``, then the beliefs and the cone logits if asked, in that order.
        """
        b, t = actions.shape
        c = self.config
        if floor_map.shape != (b, c.grid_size, c.grid_size) or goal.shape != floor_map.shape:
            raise ValueError(f"floor_map and goal must have shape (B, M, N) = ({b}, {c.grid_size}, {c.grid_size}), "
                             f"got {tuple(floor_map.shape)} and {tuple(goal.shape)}")
        want = (b, t, *c.image_shape) if c.observation == "image" else (b, t, c.cone_bits)
        if tuple(observations.shape) != want:
            raise ValueError(f"observations must have shape {want} for observation={c.observation!r}, "
                             f"got {tuple(observations.shape)}")
        if mask is None:
            mask = torch.ones(b, t, dtype=torch.bool, device=actions.device)
        if mask.shape != (b, t):
            raise ValueError(f"mask must have shape (B, T) = ({b}, {t}), got {tuple(mask.shape)}")
        if return_cone_logits and not c.mapping:
            raise ValueError("return_cone_logits needs a network with mapping=True (it has no obstacle detector)")
        if plan_map is not None and plan_map.shape not in (floor_map.shape, (b, t, *floor_map.shape[1:])):
            raise ValueError(f"plan_map must have floor_map's shape {tuple(floor_map.shape)} or (B, T, M, N) = "
                             f"{(b, t, *floor_map.shape[1:])}, got {tuple(plan_map.shape)}")
        if tbptt is not None and (isinstance(tbptt, bool) or int(tbptt) < 1):
            raise ValueError(f"tbptt must be a positive int or None, got {tbptt!r}")
        actions = actions.clamp(0, c.num_actions - 1)  # padding may carry -1

        flat_obs = observations.reshape(b * t, *observations.shape[2:])
        index = mask.reshape(-1).nonzero().squeeze(1)
        valid_obs = flat_obs.index_select(0, index)

        per_step = plan_map is not None and plan_map.dim() == 4
        q_values = self.plan_each_step(plan_map, goal) if per_step else self.plan(
            floor_map if plan_map is None else plan_map, goal)
        state = self.initial_state(floor_map, goal, q_values[:, 0] if per_step else q_values)
        evidence = self._sequence_evidence(state, valid_obs, index, b, t)

        logits, beliefs = [], []
        checked = validation_enabled()
        for k in range(t):
            # Truncated BPTT: the belief entering steps 1 + tbptt, 1 + 2 tbptt, ... is a constant.
            if tbptt is not None and k > 1 and (k - 1) % int(tbptt) == 0:
                state = replace(state, belief=state.belief.detach())
            if per_step:
                state = replace(state, q_values=q_values[:, k])
            # The filter checks the first step's inputs; the later ones are made by the same code
            # from tensors of the same shapes, and each check is a host synchronisation per step.
            with validation(checked and k == 0):
                state, step_logits = self.step(state, evidence(k), None if k == 0 else actions[:, k - 1])
            logits.append(step_logits)
            if return_beliefs:
                beliefs.append(self.belief_probabilities(state.belief))
        outputs = [torch.stack(logits, dim=1)]
        if return_beliefs:
            outputs.append(torch.stack(beliefs, dim=1))
        if return_cone_logits:
            outputs.append(self._scatter(self.obstacle_detector(valid_obs), index, b * t).view(b, t, -1))
        return outputs[0] if len(outputs) == 1 else tuple(outputs)

    def _sequence_evidence(self, state: NavNetState, valid_obs: torch.Tensor, index: torch.Tensor,
                           b: int, t: int) -> Callable[[int], StepEvidence]:
        """Every step's evidence in one batch (padding steps get zero features); ``k -> StepEvidence``."""
        features = self._scatter(self.encode_observations(valid_obs), index, b * t).view(b, t, -1)
        likelihood = self.likelihood_input(self.log_likelihood(state.map_embedding, features))  # (B, T, L, M, N)
        image_features = None
        if self.config.actor == "history":
            image_features = self._scatter(self.actor.image_encoder(valid_obs), index, b * t).view(b, t, -1)
        return lambda k: StepEvidence(likelihood[:, k], None if image_features is None else image_features[:, k])

    @staticmethod
    def _scatter(values: torch.Tensor, index: torch.Tensor, size: int) -> torch.Tensor:
        out = values.new_zeros(size, values.shape[1])
        return out.index_copy(0, index, values)


def _latest(items: tuple, count: int) -> tuple:
    """The last ``count`` items (none for ``count <= 0``)."""
    return items[max(len(items) - count, 0):] if count > 0 else ()
