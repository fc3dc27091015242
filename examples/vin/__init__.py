"""Value Iteration Networks (Tamar et al., NeurIPS 2016) on algoprior's layers, on the paper's grid worlds.

* ``gridworld.py``: maps, moves, the shortest-path expert (scipy), greedy rollouts;
* ``data.py`` / ``generate.py``: sharded, resumable demonstration datasets from seeds;
* ``model.py``: VIN from :func:`algoprior.value_iteration` and :class:`algoprior.SignedGridKernel`;
  ``plain.py``: the same network with plain ``conv2d`` (the benchmark's and the tests' reference);
* ``train.py``, ``metrics.py``, ``evaluate.py``, ``pictures.py``: the paper's recipe and metrics;
* ``release.py`` / ``pretrained/``: the shipped networks and their model cards.
"""
