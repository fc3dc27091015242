"""Evaluating NavNet: closed-loop episodes, their statistics and tables, pictures, ablations, and offline checks.

One episode of any policy, and the Table I metrics, are :mod:`examples.navnet.world.rollout`'s
(below this package and :mod:`examples.navnet.data`, whose generation runs episodes too).

- :mod:`~examples.navnet.evaluation.closed_loop`: every policy on the same held-out environments and starts.
- :mod:`~examples.navnet.evaluation.task_results`: a network and the expert on the same episodes, compared pairwise.
- :mod:`~examples.navnet.evaluation.table`: the results as the paper's Table I.
- :mod:`~examples.navnet.evaluation.pictures`: camera, map and belief of an episode, step by step.
- :mod:`~examples.navnet.evaluation.ablations`: privileged wrappers (true pose, true cones, true sensor model).
- :mod:`~examples.navnet.evaluation.calibration`: the obstacle detector's evidence per cone cell.
- :mod:`~examples.navnet.evaluation.calibrated_checkpoint`: ``CalibrateConfig`` and ``run(config)``, the calibrated checkpoint.
- :mod:`~examples.navnet.evaluation.diagnosis`: why episodes fail, from replayed DAgger rollouts (``DiagnoseConfig``).
- :mod:`~examples.navnet.evaluation.expert_evaluation`: the clairvoyant expert alone (``EvaluateExpertConfig``).

``python -m examples.navnet.evaluate`` (:mod:`examples.navnet.evaluate`: ``EvaluateConfig`` and ``run(config)``)
puts them together with the shipped policies of :mod:`examples.navnet.pretrained`, a package above
this one (its release tool measures with :mod:`~examples.navnet.evaluation.task_results`); the
success rates' intervals and paired tests are :mod:`examples.common.stats`'.
"""
