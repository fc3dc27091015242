"""Pieces that NavNet and the QMDP-net example share: dataset shards and their manifests (`shards`), shipped weights and their model cards (`cards`)."""
