"""NEAT on XOR: evaluations to solve over seeded runs, and throughput against neat-python.

Prints one JSON document. Figures (all measured in this run, on this machine):

- ``ncframe_neat``: over ``--runs`` seeds, mean / median evaluations to solve (whole
  generations), failures (not solved within 100 generations of 150) with the exact 95 % interval
  of the failure rate, mean hidden neurons of the solutions, beside the NEAT paper's 4,755
  evaluations, 2.35 hidden nodes, 0 failures (``failures_against_paper``: Fisher's exact test); and
  ``mean_evaluations_sequential``, the count up to the first solver within its generation (NEAT's
  own XOR code reports ``pop_size * (gen - 1) + winner id``, less than whole generations).
- ``neat_python``: the same protocol with neat-python (a benchmark-only dependency, the
  ``bench`` extra) configured as closely to the paper as it allows;
  ``neat_python_example_config``: neat-python with the settings of its own XOR example.
- ``throughput_fixed_100_generations``: evaluations per second of whole runs (evaluation *and*
  reproduction, speciation, bookkeeping) of exactly 100 generations of 150 for both libraries,
  median over ``--repeats`` seeds, and the ratio ncframe / neat-python (the headline figure);
  ``throughput_runs_to_solve``: the same over the runs above (which stop when solved, so the
  libraries run different numbers of generations).
- ``batch_modes``: evaluations per second of ncframe's four evaluation modes (``dense``, the
  default, and the compiled-network modes ``union``, ``composite``, ``per_topology``) on the
  same fixed 100-generation runs (median of ``--repeats``).

    python benchmarks/bench_neat_xor.py --runs 100            # seeds 0-99
    python benchmarks/bench_neat_xor.py --runs 100 --first-seed 100 --skip-neat-python   # seeds 100-199
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time

import numpy as np

from ncframe.xor import XorSimulator
from ncframe_growth_neat import NeatEvolver

POPULATION = 150
GENERATIONS = 100
PAPER = {"mean_evaluations": 4755, "hidden_nodes": 2.35, "failures": 0, "runs": 100}

NEAT_PYTHON_CONFIG = """
[NEAT]
fitness_criterion     = max
fitness_threshold     = 1000.0
pop_size              = {population}
reset_on_extinction   = True
no_fitness_termination = True

[DefaultGenome]
activation_default      = sigmoid
activation_mutate_rate  = 0.0
activation_options      = sigmoid
aggregation_default     = sum
aggregation_mutate_rate = 0.0
aggregation_options     = sum
bias_init_mean          = 0.0
bias_init_stdev         = 0.0
bias_max_value          = 8.0
bias_min_value          = -8.0
bias_mutate_power       = 0.0
bias_mutate_rate        = 0.0
bias_replace_rate       = 0.0
compatibility_disjoint_coefficient = 1.0
compatibility_weight_coefficient   = 0.4
conn_add_prob           = 0.05
conn_delete_prob        = 0.0
enabled_default         = True
enabled_mutate_rate     = 0.0
feed_forward            = True
initial_connection      = full
node_add_prob           = 0.03
node_delete_prob        = 0.0
num_hidden              = 0
num_inputs              = 3
num_outputs             = 1
response_init_mean      = 1.0
response_init_stdev     = 0.0
response_max_value      = 1.0
response_min_value      = 1.0
response_mutate_power   = 0.0
response_mutate_rate    = 0.0
response_replace_rate   = 0.0
weight_init_mean        = 0.0
weight_init_stdev       = 1.0
weight_max_value        = 8.0
weight_min_value        = -8.0
weight_mutate_power     = 2.5
weight_mutate_rate      = 0.8
weight_replace_rate     = 0.08

[DefaultSpeciesSet]
compatibility_threshold = 3.0

[DefaultStagnation]
species_fitness_func = max
max_stagnation       = 15
species_elitism      = 1

[DefaultReproduction]
elitism            = 1
survival_threshold = 0.2
"""


# neat-python's own XOR example settings (2 inputs, evolved node biases, frequent structural
# mutation with deletions): how its users run XOR, for context beside the paper-like settings.
NEAT_PYTHON_EXAMPLE_OVERRIDES = {
    "num_inputs": "2",
    "bias_init_stdev": "1.0",
    "bias_max_value": "30.0",
    "bias_min_value": "-30.0",
    "bias_mutate_power": "0.5",
    "bias_mutate_rate": "0.7",
    "bias_replace_rate": "0.1",
    "compatibility_weight_coefficient": "0.5",
    "conn_add_prob": "0.5",
    "conn_delete_prob": "0.5",
    "enabled_mutate_rate": "0.01",
    "node_add_prob": "0.2",
    "node_delete_prob": "0.2",
    "weight_max_value": "30",
    "weight_min_value": "-30",
    "weight_mutate_power": "0.5",
    "weight_replace_rate": "0.1",
    "max_stagnation": "20",
    "species_elitism": "2",
    "elitism": "2",
}


def _neat_python_config_text(example: bool) -> str:
    text = NEAT_PYTHON_CONFIG.format(population=POPULATION)
    if not example:
        return text
    lines = []
    for line in text.splitlines():
        key = line.split("=")[0].strip()
        if "=" in line and key in NEAT_PYTHON_EXAMPLE_OVERRIDES:
            line = f"{key} = {NEAT_PYTHON_EXAMPLE_OVERRIDES[key]}"
        lines.append(line)
    return "\n".join(lines) + "\n"


def ncframe_runner(stop_when_solved: bool = True):
    """One seeded ncframe NEAT run -> (run summary, evaluations per second)."""
    simulator = XorSimulator()
    evolver = NeatEvolver(population=POPULATION, max_generations=GENERATIONS, stop_when_solved=stop_when_solved)

    def run(seed: int) -> tuple[dict, float]:
        start = time.perf_counter()
        result = evolver.evolve(simulator, seed=seed, max_evaluations=POPULATION * GENERATIONS + 1)
        elapsed = time.perf_counter() - start
        used = result.history[-1].evaluations
        summary = {
            "solved": result.extra["solved"],
            "evaluations": result.extra["evaluations_to_solve"] or used,
            "evaluations_sequential": result.extra["evaluations_to_first_solved"] or used,
            "hidden": len(result.network.hidden),
        }
        return summary, used / elapsed

    return run


class _Solved(Exception):
    pass


def neat_python_runner(stop_when_solved: bool = True, example: bool = False):
    """One seeded neat-python run -> (run summary, evaluations per second)."""
    import neat  # benchmark-only dependency: pip install 'ncframe-growth-neat[bench]'

    cases = [((0.0, 0.0, 1.0), 0.0), ((0.0, 1.0, 1.0), 1.0), ((1.0, 0.0, 1.0), 1.0), ((1.0, 1.0, 1.0), 0.0)]
    if example:  # no bias input: neat-python's example evolves node biases instead
        cases = [(x[:2], y) for x, y in cases]
    with tempfile.NamedTemporaryFile("w", suffix=".ini", delete=False) as handle:
        handle.write(_neat_python_config_text(example))
        path = handle.name
    try:
        config = neat.Config(
            neat.DefaultGenome, neat.DefaultReproduction, neat.DefaultSpeciesSet, neat.DefaultStagnation, path
        )
    finally:
        os.unlink(path)

    def run(seed: int) -> tuple[dict, float]:
        state = {"evaluations": 0, "solution": None}

        def evaluate(genomes, cfg):
            for _, genome in genomes:
                net = neat.nn.FeedForwardNetwork.create(genome, cfg)
                outputs = [net.activate(x)[0] for x, _ in cases]
                genome.fitness = (4.0 - sum(abs(o - y) for o, (_, y) in zip(outputs, cases))) ** 2
                state["evaluations"] += 1
                if state["solution"] is None and all((o > 0.5) == (y > 0.5) for o, (_, y) in zip(outputs, cases)):
                    state["solution"] = genome
            if stop_when_solved and state["solution"] is not None:
                raise _Solved

        population = neat.Population(config, seed=seed)
        start = time.perf_counter()
        try:
            population.run(evaluate, GENERATIONS)
        except _Solved:
            pass
        elapsed = time.perf_counter() - start
        solution = state["solution"]
        hidden = None
        if solution is not None:
            hidden = len([k for k in solution.nodes if k not in config.genome_config.output_keys])
        summary = {"solved": solution is not None, "evaluations": state["evaluations"], "hidden": hidden}
        return summary, state["evaluations"] / elapsed

    return run


def failure_rate_ci95(failures: int, runs: int) -> list[float]:
    """Clopper-Pearson (exact) 95 % interval of the failure rate: what ``failures`` in ``runs`` says about it."""
    from scipy.stats import binomtest

    interval = binomtest(failures, runs).proportion_ci(confidence_level=0.95, method="exact")
    return [float(interval.low), float(interval.high)]


def failures_against_paper(failures: int, runs: int) -> dict:
    """Fisher's exact test of these failures against the NEAT paper's 0 of 100: are the two failure rates told apart?"""
    from scipy.stats import fisher_exact

    table = [[failures, runs - failures], [PAPER["failures"], PAPER["runs"] - PAPER["failures"]]]
    return {"fisher_exact_p": float(fisher_exact(table).pvalue),
            "paper_failure_rate_ci95": failure_rate_ci95(PAPER["failures"], PAPER["runs"])}


def summarise(runs: list[dict], rates: list[float]) -> dict:
    solved = [r for r in runs if r["solved"]]
    evaluations = [r["evaluations"] for r in solved]
    return {
        "runs": len(runs),
        "failures": len(runs) - len(solved),
        "failure_rate_ci95": failure_rate_ci95(len(runs) - len(solved), len(runs)),
        "mean_evaluations": statistics.fmean(evaluations) if evaluations else None,
        "median_evaluations": statistics.median(evaluations) if evaluations else None,
        "sd_evaluations": statistics.pstdev(evaluations) if evaluations else None,
        "mean_hidden_neurons": statistics.fmean(r["hidden"] for r in solved) if solved else None,
        # ncframe only: evaluations until the first solver had genomes been evaluated one by one in
        # population order (NEAT's XOR code counts pop_size * (gen - 1) + the winner's id)
        **({"mean_evaluations_sequential": statistics.fmean(r["evaluations_sequential"] for r in solved)}
           if solved and "evaluations_sequential" in solved[0] else {}),
        "median_evaluations_per_second": statistics.median(rates),
    }


def fixed_budget_throughput(repeats: int) -> dict:
    """Both libraries run exactly 100 generations (no stop when solved), alternating seed by seed."""
    ours, theirs = ncframe_runner(stop_when_solved=False), neat_python_runner(stop_when_solved=False)
    rates: dict[str, list[float]] = {"ncframe_neat": [], "neat_python": []}
    for seed in range(repeats):
        rates["ncframe_neat"].append(ours(seed)[1])
        rates["neat_python"].append(theirs(seed)[1])
    a, b = statistics.median(rates["ncframe_neat"]), statistics.median(rates["neat_python"])
    return {
        "generations": GENERATIONS,
        "repeats": repeats,
        "ncframe_median_evaluations_per_second": a,
        "neat_python_median_evaluations_per_second": b,
        "ratio": a / b,
        "target_ratio": 5.0,
    }


def batch_modes(repeats: int) -> dict:
    simulator = XorSimulator()
    out = {}
    for mode in ("dense", "union", "composite", "per_topology"):
        evolver = NeatEvolver(max_generations=GENERATIONS, stop_when_solved=False, batch_mode=mode)
        rates = []
        for seed in range(repeats):
            start = time.perf_counter()
            result = evolver.evolve(simulator, seed=seed, max_evaluations=POPULATION * GENERATIONS + 1)
            rates.append(result.history[-1].evaluations / (time.perf_counter() - start))
        out[mode] = {"median_evaluations_per_second": statistics.median(rates), "repeats": repeats}
    base = out["composite"]["median_evaluations_per_second"]
    out["union_over_composite"] = out["union"]["median_evaluations_per_second"] / base
    out["dense_over_union"] = out["dense"]["median_evaluations_per_second"] / out["union"]["median_evaluations_per_second"]
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100, help="seeded runs per library (default 100)")
    parser.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + runs - 1 (default 0)")
    parser.add_argument("--neat-python-runs", type=int, default=None, help="neat-python runs (default: --runs)")
    parser.add_argument("--repeats", type=int, default=3, help="repeats of the batch-mode comparison")
    parser.add_argument("--skip-neat-python", action="store_true")
    args = parser.parse_args(argv)

    # The two libraries alternate seed by seed, so both see the same (shared-machine) load.
    runners = {"ncframe_neat": ncframe_runner()}
    if not args.skip_neat_python:
        try:
            runners["neat_python"] = neat_python_runner()
            runners["neat_python_example_config"] = neat_python_runner(example=True)
        except ImportError:
            pass
    n_np = args.neat_python_runs or args.runs
    counts = {"ncframe_neat": args.runs, "neat_python": n_np, "neat_python_example_config": n_np}
    results: dict[str, tuple[list, list]] = {name: ([], []) for name in runners}
    for k in range(max(counts[name] for name in runners)):
        for name, run in runners.items():
            if k < counts[name]:
                summary, rate = run(args.first_seed + k)
                results[name][0].append(summary)
                results[name][1].append(rate)
    ours = summarise(*results["ncframe_neat"])
    report: dict = {
        "machine": {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count()},
        "protocol": {"population": POPULATION, "max_generations": GENERATIONS, "task": "xor (inputs a, b, bias)",
                     "seeds": [args.first_seed, args.first_seed + args.runs - 1]},
        "paper": PAPER,
        "ncframe_neat": ours,
        "failures_against_paper": failures_against_paper(ours["failures"], ours["runs"]),
    }
    if not args.skip_neat_python:
        if "neat_python" not in runners:
            report["neat_python"] = "not installed: pip install 'ncframe-growth-neat[bench]'"
        else:
            theirs = summarise(*results["neat_python"])
            report["neat_python"] = theirs
            report["neat_python_example_config"] = summarise(*results["neat_python_example_config"])
            report["throughput_runs_to_solve"] = {
                "ncframe_median_evaluations_per_second": ours["median_evaluations_per_second"],
                "neat_python_median_evaluations_per_second": theirs["median_evaluations_per_second"],
                "ratio": ours["median_evaluations_per_second"] / theirs["median_evaluations_per_second"],
            }
            report["throughput_fixed_100_generations"] = fixed_budget_throughput(args.repeats)
    report["batch_modes"] = batch_modes(args.repeats)
    json.dump(report, sys.stdout, indent=2)
    print()


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
