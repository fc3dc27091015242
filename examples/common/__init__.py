"""Pieces that NavNet and the QMDP-net example share (dataset shards and their manifests)."""
