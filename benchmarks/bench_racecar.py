"""Racecar evaluator throughput against bare batched MuJoCo stepping, and per-generation cost.

Prints JSON. Physics steps per second count only running cars (each running car advanced by
one MuJoCo step is one step). The bare baseline steps the same model in a ``mujoco.batch.Batch``
of the same size with fixed controls and no sensors, rules or network: the ceiling the
evaluator can approach. Every figure is the median of ``--repeats`` runs in this process.

    python benchmarks/bench_racecar.py [--repeats 5] [--population 25]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import mujoco
import mujoco.batch
import numpy as np

from ncframe.compiled import CompiledNetwork
from ncframe.network import layered_network
from ncframe.racecar import RacecarSimulator, ReferenceController


class CountingPolicy:
    """Wraps a policy and counts the running cars it is asked about (= cars stepped next)."""

    def __init__(self, policy):
        self.policy = policy
        self.size, self.n_inputs, self.n_outputs = policy.size, policy.n_inputs, policy.n_outputs
        self.car_steps = 0

    def act(self, observations, rows=None):
        self.car_steps += len(observations)
        return self.policy.act(observations, rows)


def evaluator_rate(sim: RacecarSimulator, make_policy, population: int, seed: int) -> tuple[float, float]:
    """(physics steps per second, seconds for the generation) of one evaluation."""
    policy = CountingPolicy(make_policy())
    seeds = [np.random.SeedSequence([seed, i]) for i in range(population)]
    t0 = time.perf_counter()
    sim.evaluate(policy, seeds=seeds)
    wall = time.perf_counter() - t0
    return policy.car_steps * sim.substeps / wall, wall


def bare_rate(sim: RacecarSimulator, population: int, threads: int, control_steps: int) -> float:
    """Steps per second of plain ``Batch.step`` on the racecar model, fixed controls, all cars."""
    batch = mujoco.batch.Batch(sim.model, population, nthread=threads)
    batch.reset()
    ctrl = batch.bind("ctrl")
    ctrl[:, 0] = 0.4 * sim._omega_max
    ctrl[:, 1] = 0.05
    t0 = time.perf_counter()
    for _ in range(control_steps):
        batch.step(nstep=sim.substeps)
    wall = time.perf_counter() - t0
    return population * sim.substeps * control_steps / wall


def random_network_policy(hidden: list[int], population: int, seed: int):
    compiled = CompiledNetwork(layered_network(5, hidden, 2))
    rng = np.random.default_rng(seed)
    return lambda: compiled.bind(rng.normal(0.0, 1.0, (population, compiled.n_params)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--population", type=int, default=25)
    args = parser.parse_args()
    P, R = args.population, args.repeats
    cores = os.cpu_count() or 1
    out: dict = {"population": P, "repeats": R, "cores": cores, "mujoco": mujoco.__version__,
                 "machine": platform.processor() or platform.machine(), "threads": {}}
    for threads in sorted({1, cores}):
        sim = RacecarSimulator(threads=threads)
        ref = lambda: ReferenceController(size=P)  # noqa: E731
        evaluate(sim, ref, P, 0)  # warm-up
        ev_rates, ref_walls, bare_rates = [], [], []
        for r in range(R):
            rate, wall = evaluate(sim, ref, P, r)
            ev_rates.append(rate)
            ref_walls.append(wall)
            # bare stepping for as many control periods as the reference episode lasts
            steps = int(round(26.0 / sim.control_dt))
            bare_rates.append(bare_rate(sim, P, threads, steps))
        row = {
            "evaluator_steps_per_s": statistics.median(ev_rates),
            "bare_steps_per_s": statistics.median(bare_rates),
            "reference_generation_s": statistics.median(ref_walls),
        }
        row["evaluator_over_bare"] = row["evaluator_steps_per_s"] / row["bare_steps_per_s"]
        for name, hidden in (("random_start_topology", []), ("random_benchmark1", [3])):
            walls, fits = [], []
            for r in range(R):
                make = random_network_policy(hidden, P, 100 + r)
                _, wall = evaluate(sim, make, P, r)
                walls.append(wall)
            row[f"{name}_generation_s"] = statistics.median(walls)
        out["threads"][str(threads)] = row
    if cores > 1:
        one, many = out["threads"]["1"], out["threads"][str(cores)]
        out["evaluator_speedup_all_cores_over_1"] = many["evaluator_steps_per_s"] / one["evaluator_steps_per_s"]
        out["bare_speedup_all_cores_over_1"] = many["bare_steps_per_s"] / one["bare_steps_per_s"]
    out["settings"] = RacecarSimulator().settings()
    print(json.dumps(out, indent=2))


evaluate = evaluator_rate

if __name__ == "__main__":
    main()
