"""Benchmark: ``torch.compile`` against eager for :class:`~algoprior.ValueIteration`; prints JSON.

Usage::

    nice python benchmarks/compile.py [--threads 1] [--rounds 21] [--out FILE]

For each backward mode (``unrolled``, ``checkpoint``, ``implicit``) and each shape below, one
``ValueIteration`` with a learned grid kernel runs eagerly and through ``torch.compile``:

* ``B16 A4 L4 16x16 K20``: NavNet-like (4 actions, 4 orientations);
* ``B128 A10 L1 16x16 K20``: the VIN shape of ``layers.py``;
* ``B1 A4 L4 8x8 K1``: a tiny call, where a fixed per-call cost shows.

Method: three warm-up calls each (compiling happens there), then ``--rounds`` rounds in which
eager, compiled and eager again run in an order that rotates every round; medians of
forward+backward (``Q_K.sum().backward()``) wall clock. ``eager_over_compiled`` above 1: the
compiled call is faster (the target is at least 1). ``eager_over_eager_again`` is the same
code timed twice, the noise floor of the comparison on this machine.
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

import algoprior as ap  # noqa: E402

SHAPES = {  # name: (B, A, L, M = N, K)
    "B16 A4 L4 16x16 K20": (16, 4, 4, 16, 20),
    "B128 A10 L1 16x16 K20": (128, 10, 1, 16, 20),
    "B1 A4 L4 8x8 K1": (1, 4, 4, 8, 1),
}
MODES = ("unrolled", "checkpoint", "implicit")


def _step(vi, reward: torch.Tensor) -> None:
    vi(reward)[0].sum().backward()


def measure(shape: tuple[int, int, int, int, int], mode: str, rounds: int) -> dict:
    bsz, a, l, m, k = shape
    torch.manual_seed(0)
    vi = ap.ValueIteration(ap.GridTransition(a, l, 3), gamma=0.9, num_iterations=k, backward=mode)
    reward = torch.randn(bsz, a, l, m, m, requires_grad=True)
    runs = [("eager", vi), ("compiled", torch.compile(vi)), ("eager_again", vi)]
    for _ in range(3):
        for _, fn in runs:
            _step(fn, reward)
    times: dict[str, list[float]] = {name: [] for name, _ in runs}
    for r in range(rounds):
        for name, fn in runs[r % 3:] + runs[: r % 3]:
            start = time.perf_counter()
            _step(fn, reward)
            times[name].append(time.perf_counter() - start)
    med = {name: statistics.median(ts) for name, ts in times.items()}
    return {**{f"{name}_ms": round(1e3 * t, 3) for name, t in med.items()},
            "eager_over_compiled": round(med["eager"] / med["compiled"], 3),
            "eager_over_eager_again": round(med["eager"] / med["eager_again"], 3)}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--rounds", type=int, default=21, help="timed rounds (after three warm-up calls)")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    if args.threads < 1 or args.rounds < 1:
        parser.error("--threads and --rounds must be >= 1")
    torch.set_num_threads(args.threads)
    start, load = time.perf_counter(), list(os.getloadavg())
    result: dict = {"benchmark": "compile", "threads": args.threads, "rounds": args.rounds,
                    "torch": torch.__version__, "machine": platform.machine(), "load_average_start": load}
    for name, shape in SHAPES.items():
        result[name] = {}
        for mode in MODES:
            result[name][mode] = measure(shape, mode, args.rounds)
            print(f"timed {name} {mode}", file=sys.stderr, flush=True)
    result["load_average_end"] = list(os.getloadavg())
    result["wall_s"] = round(time.perf_counter() - start, 1)
    emit(result, args.out)
    return result


if __name__ == "__main__":
    main()
