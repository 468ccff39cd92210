"""Project a pipeline's wall time from the per-stage costs measured in an earlier run.

Reads DIR/stages of one or more run folders (wall_seconds of every finished stage), takes the median stage cost per
(arm, step), scales it by the ratio of evaluations per stage when the target budget differs
from the measured one, and divides the total by the worker count. Prints JSON.

    python benchmarks/project_pipeline_time.py data/runs/table1-quick --pipeline table1 --preset paper --workers 2
    python benchmarks/project_pipeline_time.py runs/growth3 runs/fixed3 --workers 2   # arms measured apart

The projection is only as good as its input: a stage's cost per episode grows as controllers
improve (a car that finishes drives longer than one stopped early), so a short-budget run
under-predicts a long one. Prefer measurements at the target budget.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

from ncframe.pipeline import load_pipeline
from ncframe.plugins import get_trainer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", type=Path, nargs="+", metavar="RUN_DIR")
    parser.add_argument("--pipeline", default="table1")
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    stages = pd.concat([pd.read_parquet(d / "stages") for d in args.run_dirs], ignore_index=True)
    target = load_pipeline(args.pipeline, preset=args.preset)
    rows = []
    total = 0.0
    for arm in target.arms:
        measured = stages[stages["arm"] == arm.name]
        for step in arm.step_numbers:  # a start_from lineage has no step 0 of its own
            at_step = measured[measured["step"] == step]
            if at_step.empty:
                rows.append({"arm": arm.name, "step": step, "measured": 0, "projected_s_per_stage": None})
                continue
            median = float(at_step["wall_seconds"].median())
            evaluations = float(at_step["evaluations"].median())
            wanted = _evaluations(target, arm)
            per_stage = median * wanted / evaluations
            total += per_stage * target.repeats
            rows.append({"arm": arm.name, "step": step, "measured": int(len(at_step)),
                         "measured_median_s": round(median, 2), "measured_evaluations": int(evaluations),
                         "target_evaluations": int(wanted), "projected_s_per_stage": round(per_stage, 2)})
    missing = [f"{r['arm']} step {r['step']}" for r in rows if r["projected_s_per_stage"] is None]
    print(json.dumps({
        "run_dirs": [str(d) for d in args.run_dirs],
        "target": f"{target.name} ({target.preset}), {target.repeats} repeats",
        "stages": rows,
        "missing": missing,
        "projected_core_seconds": round(total, 1),
        "workers": args.workers,
        "projected_wall_hours": round(total / args.workers / 3600, 2),
    }, indent=2))


def _evaluations(config, arm) -> float:
    """Episodes one stage of ``arm`` spends under ``config`` (training plus the final re-evaluation)."""
    if arm.kind == "evolver":
        return float(arm.evaluations)
    settings = get_trainer(config.trainer)(**config.trainer_settings).settings()
    return float(settings["population"] * (settings["generations"] + 1) + settings.get("final_episodes", 0))


if __name__ == "__main__":
    main()
