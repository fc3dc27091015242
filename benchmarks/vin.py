"""Benchmark: VIN built from algoprior's layers against VIN written with plain ``conv2d``; prints JSON.

Usage::

    nice python benchmarks/vin.py [--quick] [--threads 1] [--repeats 7] [--out FILE]

Both networks are the whole VIN of ``examples/vin`` (``l_h = 150``, ``l_q = 10``, 3 x 3, float32),
with the same weights: :class:`examples.vin.model.VIN` (value iteration by
:func:`algoprior.value_iteration` with a :class:`algoprior.SignedGridKernel`, default
``backward="unrolled"``) and :class:`examples.vin.plain.PlainVIN` (the reference PyTorch VIN's
arithmetic: ``q = conv2d(cat(r, v), cat(w_r, w))``, ``v = torch.max(q, 1)``, ``K`` times), and
the same with ``v = q.amax(1)`` (values only, faster on CPU; ``ratio_amax``). Shapes: the
paper's 16x16 K20 and 28x28 K36 at 128 maps, and 64x64 K100 at 16 maps (``--quick``: the first
two), one agent cell per map.

Method: median wall clock over ``--repeats`` runs after one warm-up, of the forward alone
(``no_grad``) and of forward + backward of the cross-entropy of the logits; the two networks
alternate run by run, so both see the same machine load. ``ratio`` = plain time / algoprior
time (above 1: algoprior faster).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks._report import emit  # noqa: E402

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from examples.vin.data import network_inputs  # noqa: E402
from examples.vin.model import VIN, VINConfig  # noqa: E402
from examples.vin.plain import PlainVIN, copy_weights  # noqa: E402

SHAPES = [(128, 16, 20), (128, 28, 36), (16, 64, 100)]


def _inputs(bsz: int, size: int):
    g = torch.Generator().manual_seed(0)
    grids = (torch.rand(bsz, size, size, generator=g) > 0.8).float()
    goals = torch.randint(0, size, (bsz, 2), generator=g)
    positions = torch.randint(0, size, (bsz, 2), generator=g)
    labels = torch.randint(0, 8, (bsz,), generator=g)
    return grids, goals, torch.arange(bsz), positions, labels


def measure_shape(bsz: int, size: int, k: int, repeats: int) -> dict:
    torch.manual_seed(0)
    plain, ours = PlainVIN(k=k), VIN(VINConfig(k=k))
    copy_weights(plain, ours)
    amax = PlainVIN(k=k, values_only_max=True)
    amax.load_state_dict(plain.state_dict())
    grids, goals, env, positions, labels = _inputs(bsz, size)
    image = network_inputs(grids, goals)
    runs = {
        "algoprior": lambda: ours(grids, goals, env, positions),
        "plain_conv2d": lambda: plain(image, env, positions),
        "plain_conv2d_amax": lambda: amax(image, env, positions),
    }
    with torch.no_grad():
        diff = float((runs["algoprior"]() - runs["plain_conv2d"]()).abs().max())
    times: dict[str, dict[str, list[float]]] = {name: {"forward": [], "forward_backward": []} for name in runs}
    for rep in range(repeats + 1):
        for name, run in runs.items():
            with torch.no_grad():
                t = time.perf_counter()
                run()
                fwd = time.perf_counter() - t
            t = time.perf_counter()
            F.cross_entropy(run(), labels).backward()
            both = time.perf_counter() - t
            if rep:  # the first round warms up
                times[name]["forward"].append(fwd)
                times[name]["forward_backward"].append(both)
    med = {name: {mode: statistics.median(v) for mode, v in modes.items()} for name, modes in times.items()}
    return {
        "shape": f"B{bsz} {size}x{size} K{k}",
        "max_abs_logit_difference": diff,
        "median_seconds": med,
        "ratio": {mode: med["plain_conv2d"][mode] / med["algoprior"][mode] for mode in ("forward", "forward_backward")},
        "ratio_amax": {mode: med["plain_conv2d_amax"][mode] / med["algoprior"][mode]
                       for mode in ("forward", "forward_backward")},
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="the 16x16 and 28x28 shapes only")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--out", help="also write the JSON here")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    shapes = SHAPES[:2] if args.quick else SHAPES
    report = {
        "benchmark": "vin",
        "machine": {"python": platform.python_version(), "torch": torch.__version__, "threads": args.threads,
                    "cpus": os.cpu_count(), "load_average": os.getloadavg()},
        "repeats": args.repeats,
        "results": [measure_shape(b, s, k, args.repeats) for b, s, k in shapes],
    }
    emit(report, args.out or None)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
