"""Training NavNet: the stage's config, the loop, epochs, data, losses, curriculum, processes, the log.

- :mod:`~examples.navnet.training.checked_run`: ``TrainConfig`` (one field per option) and ``run(config)``.
- :mod:`~examples.navnet.training.loop`: one run's network, optimiser, schedule, epochs and checkpoints.
- :mod:`~examples.navnet.training.epochs`: one pass over the batches (the whole network, or the detector alone).
- :mod:`~examples.navnet.training.datasets`: the run's datasets, split by environment seed, and their loaders.
- :mod:`~examples.navnet.training.batches`: a collated batch -> the network's inputs.
- :mod:`~examples.navnet.training.losses`: the imitation loss and the auxiliary belief and cone losses.
- :mod:`~examples.navnet.training.curriculum`: a stage starts from the weights of earlier ones.
- :mod:`~examples.navnet.training.distributed`: one process per core (``torchrun``) or one alone.
- :mod:`~examples.navnet.training.log`: ``log.jsonl`` and ``curve.png`` of a run.

``python -m examples.navnet.train`` is the command line generated from ``TrainConfig``.
"""
