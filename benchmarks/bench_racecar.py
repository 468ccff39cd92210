"""Racecar evaluator throughput against bare batched MuJoCo stepping, and per-generation cost.

Prints JSON. Physics steps per second count only running cars (each running car advanced by
one MuJoCo step is one step). The bare baseline *replays* the evaluator's own episode: a fresh
``mujoco.batch.Batch`` of the same size and thread count, from the same start state, is given
the same controls for the same running cars at every control step and stepped with
``Batch.step(ids=...)`` -- the same physics work with no sensors, rules, noise or network in
between, i.e. the ceiling the evaluator can approach. The log holds the controls and floor-drag
forces the evaluator applied (noise included, so every car drives its own episode), and the
replay is checked to end in exactly the evaluator's final state. Every figure is the median of
``--repeats`` runs in this process; the ratios (evaluator / bare, all cores / one thread) are
medians of per-repeat ratios, each repeat measuring every thread count back to back.

    python benchmarks/bench_racecar.py [--repeats 5] [--population 25]

Controllers: the trained network (compiled forward pass), the same network through the numpy
forward pass ncframe used before (``numpy_forward.py``, the baseline for the kernel's gain), and
the hand-written reference controller. ``disabled_mujoco_features``: the same evaluations with MuJoCo's
constraint islands and collision midphase back on (MuJoCo's defaults; ncframe's model disables both) against
ncframe's model, one thread, checked to give identical results.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import mujoco
import mujoco.batch
import numpy as np

from ncframe.compiled import CompiledNetwork
from ncframe.network import Network, layered_network
from ncframe.racecar import RacecarSimulator, ReferenceController

from numpy_forward import NumpyCompiledNetwork


TRAINED = Path(__file__).parent / "data" / "trained_complexity_step3.json"


class CountingPolicy:
    """Wraps a policy; counts the running cars it is asked about."""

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


def replay_pair(sim: RacecarSimulator, make_policy, population: int, seed: int) -> tuple[float, float]:
    """(evaluator steps/s, bare replay steps/s) for one episode of the population, noise as configured.

    A first, logged run records what the evaluator hands MuJoCo before every ``Batch.step``: which
    simulations, their controls, and the floor-drag forces whenever they change. A second,
    identical run is timed. The replay applies the log to a fresh batch from the same start state
    and must end in the very same state: the same physics work with nothing in between.
    """
    seeds = [np.random.SeedSequence([seed, i]) for i in range(population)]
    batch = sim._batch(population)
    ctrl, xfrc = batch.bind("ctrl"), batch.bind("xfrc_applied")
    log: list = []
    step, last_forces = batch.step, [None]

    def logged(ids=None, nstep=1, **kwargs):
        rows = None if ids is None else np.array(ids)
        forces = xfrc.copy()
        changed = last_forces[0] is None or not np.array_equal(forces, last_forces[0])
        last_forces[0] = forces
        log.append((rows, ctrl.copy() if rows is None else ctrl[rows], forces if changed else None))
        return step(ids=ids, nstep=nstep, **kwargs)

    batch.step = logged  # this instance only
    try:
        sim.evaluate(make_policy(), seeds=seeds)
    finally:
        del batch.step
    end_state = batch.state.copy()
    steps = sum(population if rows is None else len(rows) for rows, _, _ in log) * sim.substeps
    t0 = time.perf_counter()
    sim.evaluate(make_policy(), seeds=seeds)
    wall = time.perf_counter() - t0
    if not np.array_equal(batch.state, end_state, equal_nan=True):
        raise RuntimeError("the evaluator is not deterministic: the timed run ended elsewhere")
    from ncframe.racecar.simulator import _Episode  # the evaluator's start state: reset and place the cars

    _Episode(sim, make_policy(), seeds, False, None)
    bare = mujoco.batch.Batch(sim.model, population, nthread=sim.settings()["threads"])
    bare.state[:] = batch.state
    bare_ctrl, bare_xfrc = bare.bind("ctrl"), bare.bind("xfrc_applied")
    t0 = time.perf_counter()
    for rows, controls, forces in log:
        if forces is not None:
            bare_xfrc[:] = forces
        if rows is None:
            bare_ctrl[:] = controls
        else:
            bare_ctrl[rows] = controls
        bare.step(ids=rows, nstep=sim.substeps)
    bare_wall = time.perf_counter() - t0
    if not np.array_equal(bare.state, end_state, equal_nan=True):
        raise RuntimeError("the bare replay did not reproduce the evaluator's episode")
    return steps / wall, steps / bare_wall


def python_us_per_control_step(sim: RacecarSimulator, make_policy, population: int, seed: int) -> float:
    """Main-thread CPU time per control step spent outside ``Batch.step`` (sensors, rules, noise, policy).

    CPU time of this thread rather than wall time, so that other load on the machine inflates it less.
    """
    batch = sim._batch(population)
    step, spent, calls = batch.step, [0.0], [0]

    def timed(*args, **kwargs):
        t0 = time.thread_time()
        try:
            return step(*args, **kwargs)
        finally:
            spent[0] += time.thread_time() - t0
            calls[0] += 1

    batch.step = timed  # this instance only
    try:
        seeds = [np.random.SeedSequence([seed, i]) for i in range(population)]
        t0 = time.thread_time()
        sim.evaluate(make_policy(), seeds=seeds)
        total = time.thread_time() - t0
    finally:
        del batch.step
    return (total - spent[0]) / max(calls[0], 1) * 1e6


def random_network_policy(hidden: list[int], population: int, seed: int):
    compiled = CompiledNetwork(layered_network(5, hidden, 2))
    rng = np.random.default_rng(seed)
    return lambda: compiled.bind(rng.normal(0.0, 1.0, (population, compiled.n_params)))


def trained_network_policy(population: int, compile_network=CompiledNetwork):
    """The network in the loop: a GA-trained controller (data/), one copy per individual, own noise each."""
    network = Network.from_json(TRAINED.read_text())
    compiled = compile_network(network)
    params = np.tile(network.parameters(), (population, 1))
    return lambda: compiled.bind(params)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--population", type=int, default=25)
    args = parser.parse_args()
    P, R = args.population, args.repeats
    cores = os.cpu_count() or 1
    out: dict = {"population": P, "repeats": R, "cores": cores, "mujoco": mujoco.__version__,
                 "machine": platform.processor() or platform.machine(), "trained_network": TRAINED.name,
                 "threads": {}}
    controllers = {
        "trained_network": trained_network_policy(P),
        # the same network through the numpy forward pass ncframe used before ncframe.forward (baseline)
        "trained_network_numpy_forward": trained_network_policy(P, NumpyCompiledNetwork),
        "reference": lambda: ReferenceController(size=P),
    }
    counts = sorted({1, cores})
    noisy = {t: RacecarSimulator(threads=t) for t in counts}
    rows: dict = {str(t): {} for t in counts}
    for name, make in controllers.items():
        ev_rates: dict = {t: [] for t in counts}
        bare_rates: dict = {t: [] for t in counts}
        for t in counts:
            evaluate(noisy[t], make, P, 0)  # warm-up
        # every repeat measures all thread counts back to back, so that the per-repeat ratios
        # (evaluator / bare, many threads / one) compare runs made under the same load
        for r in range(R):
            for t in counts:
                rate, bare = replay_pair(noisy[t], make, P, r)
                ev_rates[t].append(rate)
                bare_rates[t].append(bare)
        for t in counts:
            rows[str(t)][name] = {
                "python_us_per_control_step": statistics.median(
                    python_us_per_control_step(noisy[t], make, P, r) for r in range(R)),
                "evaluator_steps_per_s": statistics.median(ev_rates[t]),
                "bare_steps_per_s": statistics.median(bare_rates[t]),
                "evaluator_over_bare": statistics.median(e / b for e, b in zip(ev_rates[t], bare_rates[t])),
                "generation_s": statistics.median(evaluate(noisy[t], make, P, r)[1] for r in range(R)),
            }
        if cores > 1:
            out[f"{name}_speedup_all_cores_over_1"] = {
                kind: statistics.median(m / o for m, o in zip(rates[cores], rates[1]))
                for kind, rates in (("evaluator", ev_rates), ("bare", bare_rates))
            }
    for t in counts:
        for name, hidden in (("random_start_topology", []), ("random_benchmark1", [3])):
            rows[str(t)][f"{name}_generation_s"] = statistics.median(
                evaluate(noisy[t], random_network_policy(hidden, P, 100 + r), P, r)[1] for r in range(R))
    out["threads"] = rows
    out["disabled_mujoco_features"] = disabled_features_gain(controllers["trained_network"], P, R)
    out["load_average_1min"] = os.getloadavg()[0]
    out["settings"] = RacecarSimulator().settings()
    print(json.dumps(out, indent=2))


def disabled_features_gain(make_trained, population: int, repeats: int) -> dict:
    """One thread: generation time with MuJoCo's constraint islands and collision midphase back on (MuJoCo's
    defaults, the baseline) over ncframe's model, which disables both; alternating order, and every pair of
    evaluations must give identical fitness and details (the change is for speed only)."""
    ours = RacecarSimulator(threads=1)
    defaults = RacecarSimulator(threads=1)
    defaults.model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_ISLAND | mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    controllers = {"trained_network": make_trained, "reference": lambda: ReferenceController(size=population)}
    out: dict = {"disabled": ["island", "midphase"]}
    for name, make in list(controllers.items()) + [("random_benchmark1", None)]:
        ratios, times = [], {"defaults": [], "ncframe": []}
        for r in range(repeats + 1):  # the first pair warms both batches up and is not counted
            pair = {}
            for label, sim in (("defaults", defaults), ("ncframe", ours))[:: 1 if r % 2 else -1]:
                policy = make() if make else random_network_policy([3], population, 200 + r)()
                seeds = [np.random.SeedSequence([r, i]) for i in range(population)]
                started = time.thread_time()
                evaluation = sim.evaluate(policy, seeds=seeds)
                pair[label] = (time.thread_time() - started, evaluation)
            (t_def, e_def), (t_ours, e_ours) = pair["defaults"], pair["ncframe"]
            if not (np.array_equal(e_def.fitness, e_ours.fitness) and repr(e_def.details) == repr(e_ours.details)):
                raise SystemExit(f"{name}, repeat {r}: disabling island/midphase changed the results")
            if r:
                ratios.append(t_def / t_ours)
                times["defaults"].append(t_def)
                times["ncframe"].append(t_ours)
        out[name] = {"generation_s_mujoco_defaults": statistics.median(times["defaults"]),
                     "generation_s_ncframe": statistics.median(times["ncframe"]),
                     "speedup": statistics.median(ratios), "results_identical": True}
    return out


evaluate = evaluator_rate

if __name__ == "__main__":
    main()
