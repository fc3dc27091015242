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

from typing import Optional

import torch
from torch import nn

from algoprior import GridTransition, HistogramFilter, QMDPLayer, histogram_update, log_histogram_update

from .actor import HistoryActor, LinearActor
from .config import NavNetConfig
from .encoders import ConeEncoder, ImageEncoder, MapEncoder, RewardModel
from .mapping import ObstacleDetector
from .plan_section import cell_values, plan_section as egocentric_plan_section

__all__ = ["NavNet", "LIKELIHOOD_FLOOR"]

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

    # ----------------------------------------------------------------- whole sequences
    def forward(self, floor_map: torch.Tensor, goal: torch.Tensor, observations: torch.Tensor,
                actions: torch.Tensor, mask: Optional[torch.Tensor] = None, *,
                tbptt: Optional[int] = None, return_beliefs: bool = False, return_cone_logits: bool = False,
                plan_map: Optional[torch.Tensor] = None):
        """Action logits for demonstrated trajectories (teacher forcing on the actions).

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
        features = self._scatter(self.encode_observations(valid_obs), index, b * t).view(b, t, -1)

        per_step = plan_map is not None and plan_map.dim() == 4
        q_values = self.plan_each_step(plan_map, goal) if per_step else self.plan(
            floor_map if plan_map is None else plan_map, goal)
        log_z = self.log_likelihood(self.map_encoder(floor_map), features)  # (B, T, L, M, N)
        z = self.likelihood_input(log_z).transpose(0, 1)  # time first for the filter
        beliefs = self._filter(self.initial_belief(floor_map), actions.t(), z, tbptt)  # (T, B, L, M, N)

        probabilities = self.belief_probabilities(beliefs)
        q = torch.stack([self.planner.readout(probabilities[k], q_values[:, k] if per_step else q_values)
                         for k in range(t)], dim=1)

        image_features = None
        if c.actor == "history":
            image_features = self._scatter(self.actor.image_encoder(valid_obs), index, b * t).view(b, t, -1)
        logits = self.act_logits(q, image_features, actions, self.plan_section(probabilities.transpose(0, 1), q_values))
        outputs = [logits]
        if return_beliefs:
            outputs.append(probabilities.transpose(0, 1))
        if return_cone_logits:
            outputs.append(self._scatter(self.obstacle_detector(valid_obs), index, b * t).view(b, t, -1))
        return outputs[0] if len(outputs) == 1 else tuple(outputs)

    def _filter(self, initial_belief, actions_tb, z_tb, tbptt):
        t = z_tb.shape[0]
        first = self.first_update(initial_belief, z_tb[0])
        chunks = [first.unsqueeze(0)]
        window = t if tbptt is None else int(tbptt)
        belief, start = first, 1
        while start < t:
            stop = min(start + window, t)
            if tbptt is not None and start > 1:
                belief = belief.detach()
            seq = self.filter.forward_sequence(belief, actions_tb[start - 1 : stop - 1], z_tb[start:stop])
            chunks.append(seq)
            belief, start = seq[-1], stop
        return torch.cat(chunks, dim=0)

    @staticmethod
    def _scatter(values: torch.Tensor, index: torch.Tensor, size: int) -> torch.Tensor:
        out = values.new_zeros(size, values.shape[1])
        return out.index_copy(0, index, values)
