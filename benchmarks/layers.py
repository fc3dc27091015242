"""Benchmark of the algoprior layers against per-action loop references; prints one JSON object.

Usage::

    nice python benchmarks/layers.py [--quick] [--threads 1] [--repeats 7] [--out FILE]

Workloads (NavNet sizes: B=64, L=4 orientations, 19 x 19 grid, |A|=4, 3 x 3 kernels, float32):

* ``filter_step``: :class:`~algoprior.HistogramFilter` step (predict under int64 actions, update);
* ``readout``: :func:`~algoprior.belief_readout`;
* ``value_iteration``: :class:`~algoprior.ValueIteration` for K in {25, 50, 100, 200} and each
  backward mode (unrolled, checkpoint, implicit), and unrolled with a quarter of the cells
  ``blocked``; learned kernel and reward both require grad.

Each is measured side by side in one run with a straightforward reference: a Python loop over
the actions doing one ``conv2d`` / ``conv_transpose2d`` (or one product-sum) per action, the
way one would write it without the library.

Method:

* time: median wall-clock over ``--repeats`` runs (after one warm-up) of the forward alone
  (under ``no_grad``) and of forward + backward (loss = a fixed random projection of the
  outputs). The implementations of a workload are interleaved run by run, so that all of them
  see the same machine load;
* memory, measured after all timings, each workload in a fresh process (``--memory-worker``):
  ``peak_rss_mb`` is the rise of the process's peak resident set (``VmHWM``, reset through
  ``/proc/self/clear_refs`` after ``malloc_trim``) during one forward + backward (the least of
  three runs), with glibc's mmap threshold fixed at 64 KiB so that freed tensors leave the
  resident set at once (about 1 MB of noise); ``saved_mb`` is the bytes of the tensors
  autograd saves for backward during the forward, counted with
  ``torch.autograd.graph.saved_tensors_hooks`` (exact graph memory; checkpointed chunks count
  only what the checkpoint itself keeps);
* ``gflops``: useful floating point work (2 flops per multiply-add with the transition kernels)
  per second of forward; ``machine.ceiling_gflops`` is a dense float32 matmul in the same run.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

import algoprior as ap  # noqa: E402

B, L, M, N, A, KSIZE = 64, 4, 19, 19, 4, 3
GAMMA = 0.97
M_MMAP_THRESHOLD = -3  # glibc mallopt parameter

try:
    _LIBC = ctypes.CDLL("libc.so.6")
except OSError:  # not glibc: no trimming, the RSS numbers get noisier
    _LIBC = None


# --------------------------------------------------------------------------- measurement
def _median_time(fn: Callable[[], object], repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _status_kb(field: str) -> int | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _peak_rss_mb(fn: Callable[[], object]) -> float | None:
    """Rise of the peak RSS while ``fn`` runs (Linux only, else None)."""
    if _LIBC is not None:
        _LIBC.malloc_trim(0)
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return None
    before = _status_kb("VmRSS")
    fn()
    peak = _status_kb("VmHWM")
    if before is None or peak is None:
        return None
    return round(max(0, peak - before) / 1024, 1)


def _saved_mb(forward: Callable[[], object]) -> float:
    """MB of tensors saved for backward while ``forward`` runs (storage counted once)."""
    seen: dict[int, int] = {}

    def pack(t: torch.Tensor) -> torch.Tensor:
        s = t.untyped_storage()
        seen[s.data_ptr()] = s.nbytes()
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        out = forward()
    del out
    return round(sum(seen.values()) / 2**20, 2)


def _matmul_gflops(size: int, repeats: int) -> float:
    a, b = torch.randn(size, size), torch.randn(size, size)
    t = _median_time(lambda: a @ b, repeats)
    return round(2 * size**3 / t / 1e9, 2)


class Impl:
    """One implementation of a workload: forward closure, tensors whose grads to clear, flops."""

    def __init__(self, forward: Callable[[], torch.Tensor | tuple], params: list[torch.Tensor], flops: float):
        self.forward, self.params, self.flops = forward, params, flops
        self._proj: dict[int, torch.Tensor] = {}

    def _loss(self, out: torch.Tensor | tuple) -> torch.Tensor:
        outs = out if isinstance(out, tuple) else (out,)
        total = torch.zeros(())
        for i, o in enumerate(outs):
            if i not in self._proj:
                g = torch.Generator().manual_seed(i)
                self._proj[i] = torch.randn(o.shape, generator=g, dtype=o.dtype)
            total = total + (o * self._proj[i]).sum()
        return total

    def fwd(self) -> None:
        with torch.no_grad():
            self.forward()

    def fwd_bwd(self) -> None:
        for p in self.params:
            p.grad = None
        self._loss(self.forward()).backward()


def time_group(impls: dict[str, Impl], repeats: int) -> dict[str, dict]:
    """Median forward and forward+backward times, the implementations interleaved."""
    res: dict[str, dict] = {name: {} for name in impls}
    for kind, key in (("fwd", "forward_ms"), ("fwd_bwd", "forward_backward_ms")):
        samples: dict[str, list[float]] = {name: [] for name in impls}
        for impl in impls.values():
            getattr(impl, kind)()  # warm-up
        for _ in range(repeats):
            for name, impl in impls.items():
                t0 = time.perf_counter()
                getattr(impl, kind)()
                samples[name].append(time.perf_counter() - t0)
        for name, ts in samples.items():
            res[name][key] = round(1e3 * statistics.median(ts), 3)
    for name, impl in impls.items():
        res[name]["gflops"] = round(impl.flops / (res[name]["forward_ms"] / 1e3) / 1e9, 2)
    return res


def memory_group(impls: dict[str, Impl]) -> dict[str, dict]:
    """Peak RSS rise of one forward+backward, and autograd-saved MB, per implementation."""
    res = {}
    for name, impl in impls.items():
        impl.fwd_bwd()  # warm-up under the memory-phase allocator settings
        peaks = []
        for _ in range(3):
            # Old gradients and garbage go before the baseline is read, so that freeing them
            # during the run cannot hide part of its peak.
            for p in impl.params:
                p.grad = None
            gc.collect()
            peaks.append(_peak_rss_mb(impl.fwd_bwd))
        # Noise (heap growth, other allocations) only ever adds: the least of three runs is
        # the closest to the memory the computation itself needs.
        peak = None if None in peaks else min(peaks)  # type: ignore[type-var]
        res[name] = {"peak_rss_mb": peak, "saved_mb": _saved_mb(impl.forward)}
    return res


# --------------------------------------------------------------------------- references
def _loop_predict(belief: torch.Tensor, kernel: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    out = torch.zeros_like(belief)
    for a in range(kernel.shape[0]):
        # kernel[a] is (L, L2, k, k) = conv_transpose2d's (in, out, kH, kW)
        pred = F.conv_transpose2d(belief, kernel[a], padding=KSIZE // 2)
        out = torch.where((action == a).view(-1, 1, 1, 1), pred, out)
    return out


def _loop_filter_step(belief, kernel, action, likelihood):  # type: ignore[no-untyped-def]
    post = _loop_predict(belief, kernel, action) * likelihood
    return post / post.sum((1, 2, 3), keepdim=True)


def _loop_value_iteration(reward: torch.Tensor, kernel: torch.Tensor, k_iter: int):  # type: ignore[no-untyped-def]
    values = torch.zeros_like(reward[:, 0])
    for _ in range(k_iter):
        q = torch.stack(
            [reward[:, a] + GAMMA * F.conv2d(values, kernel[a], padding=KSIZE // 2) for a in range(A)], 1
        )
        values = q.max(1).values
    return q, values


def _loop_readout(belief: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    return torch.stack([(q[:, a] * belief).sum((1, 2, 3)) for a in range(q.shape[1])], 1)


# --------------------------------------------------------------------------- workloads
def filter_impls() -> dict[str, Impl]:
    g = torch.Generator().manual_seed(0)
    transition = ap.GridTransition(A, L, KSIZE)
    filt = ap.HistogramFilter(transition)
    belief = torch.softmax(torch.randn(B, L * M * N, generator=g), -1).view(B, L, M, N).requires_grad_()
    likelihood = torch.rand(B, L, M, N, generator=g)
    action = torch.randint(0, A, (B,), generator=g)
    flops = 2 * B * A * L * L * KSIZE * KSIZE * M * N  # both push every action forward
    params = [belief, transition.logits]
    return {
        "algoprior": Impl(lambda: filt(belief, action, likelihood), params, flops),
        "loop_reference": Impl(lambda: _loop_filter_step(belief, transition.kernel, action, likelihood), params, flops),
    }


def readout_impls() -> dict[str, Impl]:
    g = torch.Generator().manual_seed(2)
    belief = torch.softmax(torch.randn(B, L * M * N, generator=g), -1).view(B, L, M, N).requires_grad_()
    q = torch.randn(B, A, L, M, N, generator=g).requires_grad_()
    flops = 2 * B * A * L * M * N
    return {
        "algoprior": Impl(lambda: ap.belief_readout(belief, q), [belief, q], flops),
        "loop_reference": Impl(lambda: _loop_readout(belief, q), [belief, q], flops),
    }


def value_iteration_impls(k_iter: int) -> dict[str, Impl]:
    g = torch.Generator().manual_seed(1)
    transition = ap.GridTransition(A, L, KSIZE)
    reward = torch.randn(B, A, L, M, N, generator=g).requires_grad_()
    params = [reward, transition.logits]
    flops = 2 * k_iter * B * A * L * L * KSIZE * KSIZE * M * N
    impls = {}
    for mode in ("unrolled", "checkpoint", "implicit"):
        vi = ap.ValueIteration(transition, gamma=GAMMA, num_iterations=k_iter, backward=mode)
        impls[mode] = Impl(lambda vi=vi: vi(reward), params, flops)
    # The cost of blocked states (obstacle cells held at the lowest free value), a quarter of the cells.
    blocked = (torch.rand(B, 1, M, N, generator=g) < 0.25).expand(-1, L, -1, -1)
    unrolled = ap.ValueIteration(transition, gamma=GAMMA, num_iterations=k_iter)
    impls["unrolled_blocked"] = Impl(lambda: unrolled(reward, blocked=blocked), params, flops)
    impls["loop_reference"] = Impl(lambda: _loop_value_iteration(reward, transition.kernel, k_iter), params, flops)
    return impls


def _memory_growth(vi: dict) -> dict:
    ks = sorted(vi, key=lambda s: int(s.split("=")[1]))
    lo, hi = vi[ks[0]], vi[ks[-1]]
    res: dict = {"from": ks[0], "to": ks[-1]}
    for mode in ("unrolled", "checkpoint", "implicit", "loop_reference"):
        for key in ("peak_rss_mb", "saved_mb"):
            a, b = lo[mode].get(key), hi[mode].get(key)
            if a and b:
                res[f"{mode}_{key}_ratio"] = round(b / a, 2)
    return res


def _group(name: str) -> dict[str, Impl]:
    if name == "filter_step":
        return filter_impls()
    if name == "readout":
        return readout_impls()
    return value_iteration_impls(int(name.split("=")[1]))


def _memory_in_subprocess(name: str, threads: int) -> dict[str, dict]:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--memory-worker", name, "--threads", str(threads)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def _memory_worker(name: str) -> int:
    # Large blocks always mmapped: a freed tensor leaves the resident set at once.
    if _LIBC is not None:
        _LIBC.mallopt(M_MMAP_THRESHOLD, 64 * 1024)
    print(json.dumps(memory_group(_group(name))))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--memory-worker", default=None, help=argparse.SUPPRESS)
    p.add_argument("--quick", action="store_true", help="smoke run: K in {5, 10}, 2 repeats")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats per measurement (default 7, quick 2)")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON to this file")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.memory_worker is not None:
        return _memory_worker(args.memory_worker)
    repeats = args.repeats or (2 if args.quick else 7)
    ks = [5, 10] if args.quick else [25, 50, 100, 200]
    t0 = time.perf_counter()
    result: dict = {
        "benchmark": "algoprior layers",
        "config": {"B": B, "L": L, "M": M, "N": N, "A": A, "kernel_size": KSIZE, "gamma": GAMMA,
                   "dtype": "float32", "threads": args.threads, "repeats": repeats, "quick": args.quick},
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpu_count": os.cpu_count(), "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
                    "torch": torch.__version__,
                    "ceiling_gflops": _matmul_gflops(256 if args.quick else 1024, repeats)},
    }
    groups = {"filter_step": filter_impls(), "readout": readout_impls()}
    for k_iter in ks:
        groups[f"value_iteration/K={k_iter}"] = value_iteration_impls(k_iter)
    # Phase 1: every timing, with the default allocator settings.
    rows: dict[str, dict] = {}
    for name, impls in groups.items():
        rows[name] = time_group(impls, repeats)
        print(f"timed {name}", file=sys.stderr, flush=True)
    # Phase 2: memory, each workload in a fresh process so that no earlier run's heap state
    # shows up in its resident set.
    for name in groups:
        for impl_name, mem in _memory_in_subprocess(name, args.threads).items():
            rows[name][impl_name].update(mem)
    vi: dict = {}
    for name, row in rows.items():
        if not name.startswith("value_iteration/"):
            row["speedup_vs_loop"] = {
                key: round(row["loop_reference"][key] / row["algoprior"][key], 2)
                for key in ("forward_ms", "forward_backward_ms")
            }
            result[name] = row
            continue
        ref = row["loop_reference"]
        row["speedup_vs_loop"] = {
            mode: {key: round(ref[key] / row[mode][key], 2) for key in ("forward_ms", "forward_backward_ms")}
            for mode in ("unrolled", "checkpoint", "implicit")
        }
        vi[name.split("/")[1]] = row
    result["value_iteration"] = vi
    result["value_iteration_memory_growth"] = _memory_growth(vi)
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
