"""Training NavNet: batches, losses, curriculum initialisation, distributed processes, the log.

- :mod:`~examples.navnet.training.batches`: a collated batch -> the network's inputs.
- :mod:`~examples.navnet.training.losses`: the imitation loss and the auxiliary belief and cone losses.
- :mod:`~examples.navnet.training.curriculum`: a stage starts from the weights of earlier ones.
- :mod:`~examples.navnet.training.distributed`: one process per core (``torchrun``) or one alone.
- :mod:`~examples.navnet.training.log`: ``log.csv`` and ``curve.png`` of a run.

``python -m examples.navnet.train`` is the command that puts them together.
"""
