"""Compiled population evaluation vs a per-neuron Python loop, on the paper's topologies.

Prints JSON: for each topology, seconds per control step (population 25) of both, and the
ratio. Medians over repeats; both measured in this run, on the same networks and inputs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from ncframe import CompiledNetwork, Network, layered_network


def loop_forward(nets: list[Network], obs: np.ndarray) -> np.ndarray:
    """The baseline: each individual, each neuron in topological order, plain Python."""
    out = np.empty((len(nets), nets[0].n_outputs))
    for i, net in enumerate(nets):
        values = dict(zip(net.inputs, obs[i]))
        incoming: dict[int, list] = {}
        for c in net.enabled_connections:
            incoming.setdefault(c.target, []).append(c)
        for node in net.topological_order():
            neuron = net.neuron(node)
            if neuron.kind == "input":
                continue
            total = neuron.bias + sum(values[c.source] * c.weight for c in incoming.get(node, ()))
            values[node] = np.tanh(total)
        out[i] = [values[o] for o in net.outputs]
    return out


def timed(fn, steps: int) -> float:
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--population", type=int, default=25)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    results = {}
    for name, hidden in {"start": [], "benchmark1": [3], "benchmark2": [5], "deep": [8, 8]}.items():
        net = layered_network(5, hidden, 2)
        compiled = CompiledNetwork(net)
        params = rng.normal(size=(args.population, compiled.n_params))
        nets = [net.with_parameters(p) for p in params]
        policy = compiled.bind(params)
        obs = rng.uniform(-1, 1, size=(args.population, 5))
        np.testing.assert_allclose(policy.act(obs), loop_forward(nets, obs), atol=1e-12)
        fast = statistics.median(timed(lambda: policy.act(obs), args.steps) for _ in range(args.repeats))
        slow = statistics.median(
            timed(lambda: loop_forward(nets, obs), max(1, args.steps // 10)) for _ in range(args.repeats)
        )
        results[name] = {
            "params": compiled.n_params,
            "compiled_s_per_step": fast,
            "loop_s_per_step": slow,
            "speedup": slow / fast,
        }
    print(json.dumps({"population": args.population, "topologies": results}, indent=2))


if __name__ == "__main__":
    main()
