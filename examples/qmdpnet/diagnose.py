"""Where a QMDP-net falls short of the expert: module swaps and model oracles, closed loop on validation episodes.

* ``--weights CKPT``: the network with its belief or its action values swapped for the expert's
  (the expert's belief is the Bayes filter on the true POMDP; its values are QMDP's ``Q`` and the
  argmax, without ``f_pi``): four rows, net/net, net/expert, expert/net, expert/expert.
* ``--oracles``: QMDP on the true reward and observation model with the kernel QMDP-net can
  represent, one 3 x 3 kernel for every cell (moves succeed with ``p_move``), in the planner, the
  filter or both, and with obstacles blocked or moves into them staying put
  (:class:`~examples.qmdpnet.model.StayAtObstacles`), and with the shared kernel in both and a
  reward of ``-c`` for every action at obstacle cells (``--penalties``, the penalty ``f_R`` can
  learn from the map): what the architecture allows, before learning.

Example::

    python -m examples.qmdpnet.diagnose --val data/qmdpnet/grid10/val --oracles
    python -m examples.qmdpnet.diagnose --val data/qmdpnet/grid10/val --weights runs/qmdpnet/grid10/best.pt
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import torch

import algoprior as ap
from algoprior import GridTransition, belief_readout, histogram_step, value_iteration
from examples.common.cli import positive_float, run_cli, threads_count
from examples.common.config_cli import build_parser as parser_of
from examples.common.config_cli import check_field, check_fields, option, parse_config
from examples.common.integrity import DataError
from examples.qmdpnet.data import GridDataset, episodes_of
from examples.qmdpnet.expert import QMDPExpert
from examples.qmdpnet.model import NetPolicy, StayAtObstacles
from examples.qmdpnet.pomdp import MOVES, GridConfig, neighbour_bits, observation_likelihood, true_kernel, true_reward
from examples.qmdpnet.rollout import rollout, summarise

__all__ = ["DiagnoseConfig", "SwapPolicy", "InvariantQMDP", "invariant_kernel", "obstacle_penalty_reward",
           "build_parser", "main"]

PROG = "python -m examples.qmdpnet.diagnose"
#: Obstacle penalties of ``--penalties``: each is a closed-loop run on every validation episode.
MAX_PENALTIES = 100


class SwapPolicy:
    """A network and the expert run side by side; acts on the belief of one and the values of the other."""

    def __init__(self, net, config: GridConfig, belief: str = "net", values: str = "net") -> None:
        self.net, self.expert, self.belief, self.values = NetPolicy(net), QMDPExpert(config), belief, values

    def reset(self, grid, goal, b0, env_index=None) -> None:
        self.net.reset(grid, goal, b0, env_index)
        self.expert.reset(grid, goal, b0, env_index)

    def act(self, last_action, observation):
        self.net.act(last_action, observation)
        self.expert.act(last_action, observation)
        b = self.net.belief if self.belief == "net" else self.expert.belief.float()
        if self.values == "net":
            return self.net.net.f_pi(belief_readout(b, self.net.q)).argmax(1)
        return belief_readout(b.double(), self.expert.q_values).argmax(1)


def invariant_kernel(config: GridConfig, dtype=torch.float64) -> torch.Tensor:
    """The POMDP's moves as one shared kernel ``(5, 1, 1, 3, 3)``: the intended cell ``p_move``, the centre the rest."""
    kernel = torch.zeros((5, 1, 1, 3, 3), dtype=dtype)
    for a, (di, dj) in enumerate(MOVES):
        kernel[a, 0, 0, 1, 1] = 1.0 - config.p_move if (di, dj) != (0, 0) else 1.0
        if (di, dj) != (0, 0):
            kernel[a, 0, 0, 1 + di, 1 + dj] = config.p_move
    return kernel


def obstacle_penalty_reward(grid: torch.Tensor, goal: torch.Tensor, config: GridConfig, penalty: float) -> torch.Tensor:
    """The true reward with ``-penalty`` for every action at the obstacle cells: ``(B, A, 1, N, N)``.

    A reward ``f_R`` can represent (it sees the map). Under one shared kernel a move into a wall
    enters the obstacle cell, so the penalty there is what keeps the planner's values out of walls.

    Example:
        >>> grid = torch.zeros(1, 4, 4, dtype=torch.bool); grid[:, 0] = grid[:, -1] = grid[:, :, 0] = grid[:, :, -1] = True
        >>> r = obstacle_penalty_reward(grid, torch.tensor([[1, 1]]), GridConfig(size=4), 100.0)
        >>> r[0, :, 0, 0, 0].tolist(), float(r[0, 4, 0, 2, 2])
        ([-100.0, -100.0, -100.0, -100.0, -100.0], -0.1)
    """
    if not penalty >= 0:
        raise ValueError(f"penalty must be >= 0, got {penalty}")
    reward = true_reward(grid, goal, config)
    return reward.masked_fill(grid[:, None, None], -float(penalty))


class InvariantQMDP:
    """QMDP on the true reward and observation model; ``planner`` and ``filter`` each "true" (the
    spatial kernel), "shared" (one kernel for every cell), "blocked" (shared, obstacles held at the
    lowest value; planner only) or "stay" (:class:`~examples.qmdpnet.model.StayAtObstacles`).

    ``penalty``: if given, the planner's reward is :func:`obstacle_penalty_reward` with it."""

    def __init__(self, config: GridConfig, planner: str, filter: str, num_iterations: int | None = None,
                 penalty: float | None = None) -> None:
        for name, kind, allowed in (("planner", planner, ("true", "shared", "blocked", "stay")),
                                    ("filter", filter, ("true", "shared", "stay"))):
            if kind not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {kind!r}")
        self.config, self.planner, self.filter, self.penalty = config, planner, filter, penalty
        self.k = 3 * config.size if num_iterations is None else num_iterations

    def _model(self, kind, grid, goal):
        if kind == "true":
            return GridTransition.from_kernel(true_kernel(grid, goal, self.config.p_move))
        shared = GridTransition.from_kernel(invariant_kernel(self.config))
        return StayAtObstacles(shared, grid.double()) if kind == "stay" else shared

    def reset(self, grid, goal, b0, env_index=None) -> None:
        blocked = grid[:, None] if self.planner == "blocked" else None
        model = self._model("shared" if self.planner == "blocked" else self.planner, grid, goal)
        reward = (true_reward(grid, goal, self.config) if self.penalty is None
                  else obstacle_penalty_reward(grid, goal, self.config, self.penalty))
        self.q = value_iteration(reward, model, gamma=self.config.gamma,
                                 num_iterations=self.k, blocked=blocked)[0]
        self.transition = self._model(self.filter, grid, goal)
        self.bits = neighbour_bits(grid)
        b = b0.double()[:, None]
        self.b = b / b.sum((1, 2, 3), keepdim=True)

    def act(self, last_action, observation):
        z = observation_likelihood(self.bits, observation, self.config.p_obs)
        self.b = histogram_step(self.b, self.transition, last_action, z, zero_mass="uniform")
        return belief_readout(self.b, self.q).argmax(1)


def _row(name, s) -> str:
    return (f"| {name} | {100 * s['success_rate']:.1f} % | {100 * s['collision_rate']:.1f} % | "
            f"{s['mean_steps']:.1f} |")


@dataclass(frozen=True)
class DiagnoseConfig:
    """Where a QMDP-net falls short of the expert."""

    val: Path | None = option(None, "validation dataset directory", required=True, type=Path)
    weights: Path | None = option(None, "a checkpoint: module swaps with the expert", type=Path)
    oracles: bool = option(False, "QMDP with QMDP-net's kernel form on the true models")
    penalties: tuple[float, ...] | None = option(
        None, "with --oracles: also the shared kernel with reward -C at obstacle cells (default 10 50 100)",
        type=positive_float, nargs="*", metavar="C")
    threads: int = option(1, "torch threads", type=threads_count)

    def __post_init__(self) -> None:
        check_fields(self, required=("val",), paths=("val", "weights"), numbers=(("threads", threads_count),),
                     switches=("oracles",))
        if self.penalties is not None:
            if isinstance(self.penalties, (str, bytes)) or not hasattr(self.penalties, "__len__"):
                raise ValueError(f"--penalties: expected a list of numbers, got {self.penalties!r}")
            if len(self.penalties) > MAX_PENALTIES:
                raise ValueError(f"--penalties: at most {MAX_PENALTIES} (a closed-loop run each), "
                                 f"got {len(self.penalties)}")
            object.__setattr__(self, "penalties", tuple(check_field(positive_float, c, "penalties")
                                                        for c in self.penalties))


def build_parser() -> argparse.ArgumentParser:
    return parser_of(DiagnoseConfig, prog=PROG, description=__doc__.split("\n")[0])


def main(argv=None) -> int:
    from examples.qmdpnet.train import load_weights

    args = parse_config(build_parser(), DiagnoseConfig, argv)
    torch.set_num_threads(args.threads)
    val = GridDataset(args.val)
    if val.manifest["split"] != "val":
        raise DataError(f"--val {args.val} is the {val.manifest['split']!r} split; diagnose on validation data")
    config, episodes = val.config, episodes_of(val)
    header = ["| policy | success | collisions | steps (successes) |", "|---|---|---|---|"]
    with ap.validation(False), torch.no_grad():
        if args.oracles:
            print("\n".join(header))
            for planner, filt in (("true", "true"), ("shared", "shared"), ("shared", "true"), ("true", "shared"),
                                  ("blocked", "shared"), ("stay", "stay")):
                s = summarise(rollout(InvariantQMDP(config, planner, filt), episodes, config))
                print(_row(f"planner {planner}, filter {filt}", s))
            for c in (10.0, 50.0, 100.0) if args.penalties is None else args.penalties:
                s = summarise(rollout(InvariantQMDP(config, "shared", "shared", penalty=c), episodes, config))
                print(_row(f"planner shared, filter shared, reward -{c:g} at obstacles", s))
        if args.weights:
            net = load_weights(args.weights)
            print("\n".join(header))
            for belief, values in (("net", "net"), ("net", "expert"), ("expert", "net"), ("expert", "expert")):
                s = summarise(rollout(SwapPolicy(net, config, belief, values), episodes, config))
                print(_row(f"belief {belief}, values {values}", s))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main, PROG))
