"""Pure-growth figures for docs/growth.md: C_N and topology size over 3 growth steps (no training).

For each strategy (random; complexity in random and greedy mode) and each C_N weight
(ncframe.complexity's default and the paper-matching calibration), run N seeded lineages
from the paper's 5x2 starting network and print JSON: the starting C_N, the mean
cumulative percentage increase of C_N after steps 1-3 (the paper's 15.32 / 38.12 / 71.16 %),
mean per-step increase, hidden neurons and enabled connections per step, attempts and
acceptance. Growth does not depend on weights, so no training is needed.

    python benchmarks/growth_figures.py [--lineages 100]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from ncframe.complexity import DEFAULT_WEIGHT, PAPER_MATCHING_WEIGHT, network_complexity
from ncframe.network import layered_network
from ncframe.plugins import get_growth_strategy

STEPS = 3


def lineages(name: str, settings: dict, weight: float, n: int) -> dict:
    strategy = get_growth_strategy(name)(**settings, weight=weight)
    start = layered_network(5, [], 2)
    c0 = float(network_complexity(start, weight=weight))
    cn = np.zeros((n, STEPS + 1))
    hidden = np.zeros((n, STEPS + 1))
    conns = np.zeros((n, STEPS + 1))
    attempts = np.zeros((n, STEPS))
    accepted = np.zeros((n, STEPS), dtype=bool)
    topologies = []
    t = time.perf_counter()
    for i in range(n):
        rng = np.random.default_rng(np.random.SeedSequence(i))
        net = start
        cn[i, 0], hidden[i, 0], conns[i, 0] = c0, 0, len(start.enabled_connections)
        for s in range(STEPS):
            result = strategy.grow(net, rng=rng)
            net = result.network
            cn[i, s + 1] = float(network_complexity(net, weight=weight))
            hidden[i, s + 1] = len(net.hidden)
            conns[i, s + 1] = len(net.enabled_connections)
            attempts[i, s] = result.record.get("attempts", 1)
            accepted[i, s] = result.accepted
        topologies.append(net.to_json())
    seconds = time.perf_counter() - t
    cumulative = 100.0 * (cn[:, 1:] / c0 - 1.0)
    per_step = 100.0 * (cn[:, 1:] / cn[:, :-1] - 1.0)
    return {
        "strategy": name,
        "settings": strategy.settings(),
        "lineages": n,
        "cn_start": c0,
        "mean_cn": cn.mean(axis=0).round(4).tolist(),
        "mean_cumulative_percent_increase": cumulative.mean(axis=0).round(2).tolist(),
        "sd_cumulative_percent_increase": cumulative.std(axis=0, ddof=1).round(2).tolist(),
        "mean_per_step_percent_increase": per_step.mean(axis=0).round(2).tolist(),
        "mean_hidden_neurons": hidden.mean(axis=0).round(2).tolist(),
        "mean_connections": conns.mean(axis=0).round(2).tolist(),
        "mean_attempts": attempts.mean(axis=0).round(3).tolist(),
        "accepted_fraction": accepted.mean(axis=0).round(3).tolist(),
        "seconds": round(seconds, 2),
        "_topologies": topologies,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--lineages", type=int, default=100)
    args = parser.parse_args()
    out = []
    for weight in (DEFAULT_WEIGHT, PAPER_MATCHING_WEIGHT):
        random_run = lineages("random", {"record_complexity": False}, weight, args.lineages)
        complexity_run = lineages("complexity", {}, weight, args.lineages)
        greedy_run = lineages("complexity", {"mode": "greedy"}, weight, args.lineages)
        same = sum(a == b for a, b in zip(random_run["_topologies"], complexity_run["_topologies"]))
        complexity_run["identical_to_random_lineage_same_seed"] = same
        for run in (random_run, complexity_run, greedy_run):
            run.pop("_topologies")
            out.append(run)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
