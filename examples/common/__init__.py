"""Pieces that NavNet and the QMDP-net example share.

``shards``: dataset shards and their manifests; ``cards``: shipped weights and their model cards.
"""
