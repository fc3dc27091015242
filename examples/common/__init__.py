"""Pieces that NavNet, the VIN and the QMDP-net examples share.

``splits``: the disjoint seeds of train, val and test; ``shards``: dataset shards and their
manifests; ``integrity``: checksums and atomic writes; ``cards``: shipped weights and their
model cards; ``cli`` and ``config_cli``: command lines.
"""
