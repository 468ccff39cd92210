"""Wall time of a finished run's stages under the pipeline's scheduler, against the waves it replaced.

Replays the measured cost of every stage (DIR/stages, wall_seconds) on N simulated workers:
- ``chained`` (the runner now): every lineage's first stage queued (evolvers and growth lineages
  first, single-stage fixed arms last); each finished stage puts its lineage's next stage at the
  front of the queue; an idle worker takes the front item.
- ``waves`` (the runner before): stage k of every lineage (evolvers first), all queued in order;
  wave k+1 starts when the whole of wave k has finished.
Prints JSON: makespans, the workers' idle share, and chained / waves. A replay, not a timing: it
assumes each stage costs what it cost in the run, whatever else runs beside it.

    python benchmarks/schedule_pipeline.py data/runs/table1-paper --workers 2 4 8 16
"""

from __future__ import annotations

import argparse
import heapq
import json
from collections import deque
from pathlib import Path

import pandas as pd


def load(run_dir: Path) -> tuple[dict[tuple[str, int], list[float]], dict[str, str]]:
    """(arm, repeat) -> stage costs in step order; arm -> kind."""
    stages = pd.read_parquet(run_dir / "stages", columns=["arm", "repeat", "step", "kind", "wall_seconds"])
    stages = stages.sort_values(["arm", "repeat", "step"])
    lineages = {key: list(group["wall_seconds"]) for key, group in stages.groupby(["arm", "repeat"])}
    kinds = dict(zip(stages["arm"], stages["kind"]))
    return lineages, kinds


def chained(lineages, kinds, workers: int) -> float:
    def first_later(key):
        return kinds[key[0]] != "evolver" and len(lineages[key]) == 1

    ready = deque((key, 0) for key in sorted(lineages, key=first_later))
    running: list[tuple[float, tuple[str, int], int]] = []  # (finish time, lineage, step)
    clock = 0.0
    while ready or running:
        while ready and len(running) < workers:
            key, step = ready.popleft()
            heapq.heappush(running, (clock + lineages[key][step], key, step))
        clock, key, step = heapq.heappop(running)
        if step + 1 < len(lineages[key]):
            ready.appendleft((key, step + 1))
    return clock


def waves(lineages, kinds, workers: int) -> float:
    clock = 0.0
    depth = max(len(costs) for costs in lineages.values())
    for step in range(depth):
        wave = sorted((key for key in lineages if step < len(lineages[key])), key=lambda k: kinds[k[0]] != "evolver")
        free = [clock] * workers  # when each worker is next free
        for key in wave:
            start = heapq.heappop(free)
            heapq.heappush(free, start + lineages[key][step])
        clock = max(free)
    return clock


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--workers", type=int, nargs="+", default=[2, 4, 8, 16])
    args = parser.parse_args()
    lineages, kinds = load(args.run_dir)
    work = sum(sum(costs) for costs in lineages.values())
    longest = max(sum(costs) for costs in lineages.values())
    rows = []
    for n in args.workers:
        c, w = chained(lineages, kinds, n), waves(lineages, kinds, n)
        rows.append({"workers": n, "chained_h": round(c / 3600, 3), "waves_h": round(w / 3600, 3),
                     "chained_idle": round(1 - work / (n * c), 3), "waves_idle": round(1 - work / (n * w), 3),
                     "chained_over_waves": round(c / w, 3)})
    print(json.dumps({"run_dir": str(args.run_dir), "stages": sum(len(c) for c in lineages.values()),
                      "core_hours": round(work / 3600, 3), "longest_lineage_h": round(longest / 3600, 3),
                      "schedules": rows}, indent=2))


if __name__ == "__main__":
    main()
