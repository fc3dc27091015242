"""Benchmark: the log-space filter step against the linear one on beliefs a shipped NavNet meets; prints JSON.

Usage::

    nice python benchmarks/navnet_filter.py [--policy A] [--envs 2] [--threads 1] [--repeats 15] [--out FILE]

The synthetic beliefs of ``benchmarks/layers.py`` span a few nats; a localising robot's belief
spans far more (most cells are ruled out), which is where the log-space push-forward leaves its
fast shifted ``conv2d`` for the exact fallback (``docs/conventions``). This benchmark drives a
shipped policy (``examples/navnet/pretrained``) in closed loop on ``--envs`` validation
environments, records the log belief ``log b_{t-1}``, the action ``a_{t-1}`` and the
likelihood ``log z_t`` of every step, and times the network's own filter step on them, all
steps as one batch:

* ``log``: ``log_histogram_step(log b, T, a, log z)``, what NavNet trains and runs;
* ``linear``: ``histogram_step(exp(log b), T, a, z)`` with ``z = exp(log z - max) + 1e-30``, as
  NavNet feeds a linear filter.

Method: median wall clock over ``--repeats`` rounds after one warm-up, the two alternating in
each round; ``forward`` under ``no_grad``, ``forward_backward`` with the belief, the
likelihood and the transition's logits requiring grad. ``log_over_linear`` above 1: log space
is slower (the target is under 2).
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

from algoprior import histogram_step, log_histogram_step  # noqa: E402
from examples.navnet import pretrained  # noqa: E402
from examples.navnet.evaluation.closed_loop import evaluate, held_out_seeds  # noqa: E402


class _Recorder:
    """A policy wrapper that keeps, per episode, the filter's inputs at every step."""

    def __init__(self, policy) -> None:
        self.policy, self.episodes = policy, []
        observe = policy.model.observe

        def recording_observe(state, observation, **kwargs):
            evidence = observe(state, observation, **kwargs)
            belief = None if state.belief is None else state.belief.detach().clone()  # None before b_0
            self.episodes[-1]["inputs"].append((belief, evidence.likelihood.detach().clone()))
            return evidence

        policy.model.observe = recording_observe

    def reset(self, *args, **kwargs):
        self.episodes.append({"inputs": [], "actions": []})
        return self.policy.reset(*args, **kwargs)

    def act(self, observation, info):
        action = self.policy.act(observation, info)
        self.episodes[-1]["actions"].append(int(action))
        return action


def record(policy_name: str, envs: int):
    """``(net, log b_{t-1}, a_{t-1}, log z_t)`` of every step but each episode's first, from closed-loop episodes."""
    policy = pretrained.load(policy_name)
    if not policy.model.config.log_space:
        raise SystemExit(f"{policy_name} filters in linear space; this benchmark needs a log-space network")
    recorder = _Recorder(policy)
    evaluate(lambda: recorder, pretrained.card(policy_name).task, held_out_seeds(envs, split="val"), progress=False)
    beliefs, actions, likelihoods = [], [], []
    for episode in recorder.episodes:  # step t >= 1 predicts b_{t-1} with a_{t-1}, then multiplies in z_t
        for t in range(1, len(episode["inputs"])):
            belief, likelihood = episode["inputs"][t]
            beliefs.append(belief)
            likelihoods.append(likelihood)
            actions.append(episode["actions"][t - 1])
    return policy.model, torch.cat(beliefs), torch.tensor(actions), torch.cat(likelihoods)


def _seconds(run) -> float:
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


def measure(net, log_belief, action, log_z, repeats: int) -> dict:
    transition = net.transition
    belief = log_belief.exp()
    z = torch.exp(log_z - log_z.flatten(1).amax(1)[:, None, None, None]) + 1e-30
    runs = {"log": lambda b, zz: log_histogram_step(b, transition, action, zz, zero_mass="uniform"),
            "linear": lambda b, zz: histogram_step(b, transition, action, zz, zero_mass="uniform")}
    inputs = {"log": (log_belief, log_z), "linear": (belief, z)}
    times = {name: {"forward": [], "forward_backward": []} for name in runs}
    for rounds in range(repeats + 1):
        for name, step in runs.items():
            b, zz = inputs[name]
            with torch.no_grad():
                fwd = _seconds(lambda: step(b, zz))
            bg, zg = b.clone().requires_grad_(), zz.clone().requires_grad_()
            both = _seconds(lambda: step(bg, zg).sum().backward())
            net.zero_grad(set_to_none=True)
            if rounds:  # the first round warms up
                times[name]["forward"].append(fwd)
                times[name]["forward_backward"].append(both)
    out = {}
    for mode in ("forward", "forward_backward"):
        med = {name: statistics.median(times[name][mode]) for name in runs}
        out[mode] = {"log_ms": med["log"] * 1e3, "linear_ms": med["linear"] * 1e3,
                     "log_over_linear": med["log"] / med["linear"]}
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--policy", default="A", help="a shipped policy that filters in log space")
    parser.add_argument("--envs", type=int, default=2, help="validation environments driven to record beliefs")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--repeats", type=int, default=15, help="timed rounds (after one warm-up)")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args(argv)
    if args.envs < 1 or args.threads < 1 or args.repeats < 1:
        parser.error("--envs, --threads and --repeats must be >= 1")
    torch.set_num_threads(args.threads)
    net, log_belief, action, log_z = record(args.policy, args.envs)
    flat = log_belief.flatten(1)
    spans = flat.amax(1) - flat.masked_fill(~torch.isfinite(flat), float("inf")).amin(1)
    result = {
        "benchmark": "navnet_filter", "policy": args.policy, "envs": args.envs, "threads": args.threads,
        "repeats": args.repeats, "steps": int(log_belief.shape[0]), "state_shape": list(log_belief.shape[1:]),
        "dtype": str(log_belief.dtype).removeprefix("torch."),
        "belief_span_nats": {"median": float(spans.median()), "max": float(spans.max())},
        "load_average": list(os.getloadavg()), "torch": torch.__version__, "machine": platform.machine(),
        **measure(net, log_belief, action, log_z, args.repeats),
    }
    emit(result, args.out)
    return result


if __name__ == "__main__":
    main()
