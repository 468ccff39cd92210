"""How much of Table 1's spread is the final evaluation's own noise: every stage's trained network re-driven on
many fresh episodes, beside its stored final fitness (the mean of `final_episodes`, 5 in the paper preset).

A car either learns to take the turns or stops at one, so a network's episodes are close to all-or-nothing and a
5-episode mean is a coarse estimate of what the network does on average. This script drives each stage's network
(`stages.network_json`) on EPISODES episodes whose seeds no stage ever used (the same seeds for every network, so
arm-to-arm differences are paired on the noise) and prints JSON: per (arm, step) the mean over repeats of the
stored final fitness and of the re-driven mean, and the tests of the pipeline's `[report] compare` pair (Welch's,
both ways of measuring); per stage both numbers, so any table can be rebuilt.

    python benchmarks/reevaluate_finals.py DIR [--episodes 100] [--arms random,complexity]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pandas as pd
from scipy import stats

from ncframe.compiled import CompiledNetwork
from ncframe.network import Network
from ncframe.plugins import get_simulator
from ncframe.report import load_run

#: Root of the re-driven episodes' seeds: a key no pipeline stage, report drive or test uses.
SEED = 2026_12_13


def redrive(sim, network_json: str, episodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Fitness of one network on ``episodes`` fresh episodes, driven as one batch, and which finished the laps."""
    net = Network.from_json(network_json)
    params = np.tile(net.parameters(), (episodes, 1))
    seeds = [np.random.SeedSequence(SEED, spawn_key=(i,)) for i in range(episodes)]
    ev = sim.evaluate(CompiledNetwork(net).bind(params), seeds=seeds)
    return np.asarray(ev.fitness, dtype=float), np.asarray(ev.details["reason"]) == "finished"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--arms", default=None, help="comma-separated arms (default: all)")
    args = parser.parse_args()
    run = load_run(args.folder)
    if run.task != "racecar":
        raise SystemExit(f"{args.folder}: task {run.task!r}; this script re-drives racecar networks")
    settings = (run.manifest.get("config") or {}).get("simulator") or {}
    sim = get_simulator("racecar")(**settings)
    stages = run.own_stages
    if args.arms:
        stages = stages[stages["arm"].isin(args.arms.split(","))]
    started = time.perf_counter()
    rows = []
    for row in stages.sort_values(["arm", "repeat", "step"]).itertuples():
        fitness, finished = redrive(sim, row.network_json, args.episodes)
        rows.append({"arm": row.arm, "repeat": int(row.repeat), "step": int(row.step),
                     "stored_final_fitness": float(row.final_fitness), "redriven_mean": float(fitness.mean()),
                     "redriven_sd": float(fitness.std(ddof=1)), "finished_share": float(finished.mean())})
    frame = pd.DataFrame(rows)
    cells = frame.groupby(["arm", "step"]).agg(
        n=("repeat", "size"), stored_mean=("stored_final_fitness", "mean"), stored_sd=("stored_final_fitness", "std"),
        redriven_mean=("redriven_mean", "mean"), redriven_sd=("redriven_mean", "std"),
        within_network_sd=("redriven_sd", "mean")).reset_index()
    tests = []
    treatment, baseline = run.compare or ("complexity", "random")
    for step in sorted(set(frame.loc[frame["arm"] == treatment, "step"]) & set(frame.loc[frame["arm"] == baseline,
                                                                                        "step"])):
        if step == 0:
            continue
        a = frame[(frame["arm"] == treatment) & (frame["step"] == step)].sort_values("repeat")
        b = frame[(frame["arm"] == baseline) & (frame["step"] == step)].sort_values("repeat")
        tests.append({"step": int(step), "treatment": treatment, "baseline": baseline,
                      "stored_welch_p": float(stats.ttest_ind(a["stored_final_fitness"], b["stored_final_fitness"],
                                                              equal_var=False).pvalue),
                      "redriven_welch_p": float(stats.ttest_ind(a["redriven_mean"], b["redriven_mean"],
                                                                equal_var=False).pvalue),
                      "stored_diff": float(a["stored_final_fitness"].mean() - b["stored_final_fitness"].mean()),
                      "redriven_diff": float(a["redriven_mean"].mean() - b["redriven_mean"].mean())})
    print(json.dumps({
        "folder": str(args.folder), "episodes": args.episodes, "seed_root": SEED, "stages": len(frame),
        "seconds": round(time.perf_counter() - started, 1),
        "correlation_stored_vs_redriven": float(np.corrcoef(frame["stored_final_fitness"],
                                                            frame["redriven_mean"])[0, 1]),
        "cells": cells.to_dict(orient="records"), "tests": tests, "per_stage": rows,
    }, indent=2))


if __name__ == "__main__":
    main()
