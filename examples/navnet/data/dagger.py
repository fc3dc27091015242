"""Dataset aggregation (DAgger): the expert labels the states the learner drives into.

Demonstrations show the network only the states the expert visits. A trained NavNet drifts
off them (next to a wall, facing the wrong way, mislocalised) and has never been shown what to
do there, so its mistakes compound: it collides where the expert never does. DAgger (Ross,
Gordon and Bagnell, AISTATS 2011) lets the learner drive, asks the expert what it would have
done at every visited state, and trains on the union of both datasets.

``ExpertLabelledPolicy`` is the driver of such rollouts: at each step the clairvoyant expert
chooses its action (the label) and the learner chooses its own; with probability
``expert_probability`` the expert's is executed, otherwise the learner's. Both policies are then
told which action was executed, so each filter predicts with the robot's real motion.
``python -m examples.navnet.generate --learner CHECKPOINT`` writes these rollouts as a dataset
whose shards carry the labels next to the executed actions (``data.py``).

Example:
    >>> import numpy as np
    >>> from examples.navnet.expert import ClairvoyantExpert
    >>> from examples.navnet.evaluation.rollout import run_episode
    >>> from examples.navnet.world.layout import Layout
    >>> walls = np.ones((5, 7), bool); walls[1:4, 1:6] = False
    >>> class Spin:  # a learner that only turns left
    ...     def reset(self, *args): pass
    ...     def act(self, observation, info): return 2
    ...     def executed(self, action): pass
    >>> driver = ExpertLabelledPolicy(Spin(), ClairvoyantExpert())
    >>> result = run_episode(Layout(0, walls, goal=(2, 5)), "grid", driver, (2, 1, 0), max_steps=5)
    >>> result.actions.tolist(), len(driver.labels)
    ([2, 2, 2, 2, 2], 5)
"""

from __future__ import annotations

import numpy as np

__all__ = ["ExpertLabelledPolicy"]


class ExpertLabelledPolicy:
    """Drive with a learner (or a per-step mixture with the expert), label with the expert.

    Args:
        learner: a rollout ``Policy`` with an ``executed(action)`` method (``NavNetPolicy``).
        expert: the labelling policy, with ``executed(action)`` (``ClairvoyantExpert``).
        expert_probability: probability that a step executes the expert's action (DAgger's
            beta); 0 lets the learner drive every step.
        seed: seed of the mixing draws.

    After an episode, :attr:`labels` holds the expert's action at every step.
    """

    def __init__(self, learner, expert, *, expert_probability: float = 0.0, seed=0) -> None:
        if not 0.0 <= float(expert_probability) <= 1.0:
            raise ValueError(f"expert_probability must be in [0, 1], got {expert_probability}")
        for name, policy in (("learner", learner), ("expert", expert)):
            if not callable(getattr(policy, "executed", None)):
                raise TypeError(f"{name} must have an executed(action) method, got {type(policy).__name__}")
        self.learner, self.expert = learner, expert
        self.expert_probability = float(expert_probability)
        self.rng = np.random.default_rng(seed)
        self.labels: list[int] = []

    def reset(self, layout, task: str, floor_map: np.ndarray, goal: np.ndarray) -> None:
        self.learner.reset(layout, task, floor_map, goal)
        self.expert.reset(layout, task, floor_map, goal)
        self.labels = []

    def act(self, observation: dict, info: dict) -> int:
        label = int(self.expert.act(observation, info))
        action = int(self.learner.act(observation, info))
        if self.expert_probability > 0 and self.rng.random() < self.expert_probability:
            action = label
        self.learner.executed(action)
        self.expert.executed(action)
        self.labels.append(label)
        return action
