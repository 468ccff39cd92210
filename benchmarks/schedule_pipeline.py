"""Wall time of a finished run's stages under the pipeline's scheduler, against the waves it replaced.

Replays the measured cost of every stage (DIR/stages, wall_seconds) on N simulated workers:
- ``chained`` (the runner now): every lineage's first stage queued (evolvers and growth lineages
  first, single-stage fixed arms last); each finished stage puts its lineage's next stage at the
  front of the queue; an idle worker takes the front item.
- ``waves`` (the runner before): stage k of every lineage (evolvers first), all queued in order;
  wave k+1 starts when the whole of wave k has finished.
Prints JSON: makespans, the workers' idle share, and chained / waves. A replay, not a timing: it
assumes each stage costs what it cost in the run, whatever else runs beside it.

``--shared-start ARM`` replays the run as if its growth arms had ``start_from = "ARM"`` (docs/pipelines.md):
their step 0 is dropped and each of their lineages starts when ARM's stage of its repeat finishes (ARM's
stages first in the queue, as the runner orders them); arms a folder's manifest says ran with ``start_from``
are replayed that way anyway. ``--speedup F`` divides every stage cost by F, and ``DIR:F`` one folder's, a
speed-up measured since that run was made (say which measurement it is when quoting the result).

    python benchmarks/schedule_pipeline.py data/runs/table1-paper --workers 2 4 8 16
    python benchmarks/schedule_pipeline.py data/runs/table1-paper --workers 2 --shared-start start
    python benchmarks/schedule_pipeline.py data/runs/table1-paper data/runs/table1-paper-neat --workers 2
    python benchmarks/schedule_pipeline.py data/runs/table1-paper:1.09 data/runs/table1-shared-start-ARMS --workers 2
"""

from __future__ import annotations

import argparse
import heapq
import json
from collections import deque
from pathlib import Path

import pandas as pd


def load(run_dirs: list[str]) -> tuple[dict[tuple[str, int], list[float]], dict[str, str], dict[str, str]]:
    """(arm, repeat) -> stage costs in step order; arm -> kind; arm -> start_from (from the folders' manifests).

    An arm found in a later folder replaces the earlier folders' stages of that arm (an arm rerun on its own).
    ``DIR:F`` divides that folder's costs by F (a speed-up measured since that folder's run)."""
    frames: dict[str, pd.DataFrame] = {}
    sources: dict[str, str] = {}
    for spec in run_dirs:
        head, _, factor = spec.rpartition(":")
        run_dir, speedup = (Path(head), float(factor)) if head and _is_number(factor) else (Path(spec), 1.0)
        stages = pd.read_parquet(run_dir / "stages", columns=["arm", "repeat", "step", "kind", "wall_seconds"])
        stages["wall_seconds"] /= speedup
        frames.update({str(arm): group for arm, group in stages.groupby("arm")})
        manifest = run_dir / "manifest.json"
        arms = json.loads(manifest.read_text()).get("config", {}).get("arms", []) if manifest.exists() else []
        sources.update({a["name"]: a["start_from"] for a in arms if a.get("start_from")})
    stages = pd.concat(frames.values(), ignore_index=True)
    stages = stages.sort_values(["arm", "repeat", "step"])
    lineages = {key: list(group["wall_seconds"]) for key, group in stages.groupby(["arm", "repeat"])}
    kinds = dict(zip(stages["arm"], stages["kind"]))
    return lineages, kinds, {arm: src for arm, src in sources.items() if arm in kinds}


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def share_start(lineages, kinds, sources: dict[str, str],
                source: str | None) -> dict[tuple[str, int], list[tuple[str, int]]]:
    """Source lineage -> the lineages that start after it: growth arms run with start_from (``sources``, no step 0
    in their data), and with ``source`` every other growth arm, whose measured step 0 is dropped."""
    after: dict[tuple[str, int], list[tuple[str, int]]] = {}
    for key in sorted(lineages):
        arm = key[0]
        if arm in sources:
            after.setdefault((sources[arm], key[1]), []).append(key)
        elif source and kinds[arm] == "growth":
            lineages[key] = lineages[key][1:]
            after.setdefault((source, key[1]), []).append(key)
    return after


def chained(lineages, kinds, workers: int, after=None) -> float:
    after = after or {}
    waiting = {key for keys in after.values() for key in keys}

    def order(key):  # the runner's order: sources of shared starts, evolvers and growth lineages, fixed arms
        if key in after:
            return 0
        return 1 if kinds[key[0]] == "evolver" or len(lineages[key]) > 1 else 2

    ready = deque((key, 0) for key in sorted((k for k in lineages if k not in waiting), key=order))
    running: list[tuple[float, tuple[str, int], int]] = []  # (finish time, lineage, step)
    clock = 0.0
    while ready or running:
        while ready and len(running) < workers:
            key, step = ready.popleft()
            heapq.heappush(running, (clock + lineages[key][step], key, step))
        clock, key, step = heapq.heappop(running)
        follow = [(key, step + 1)] if step + 1 < len(lineages[key]) else []
        follow += [(child, 0) for child in after.get(key, [])] if step == 0 else []
        ready.extendleft(reversed(follow))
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
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR[:SPEEDUP]")
    parser.add_argument("--workers", type=int, nargs="+", default=[2, 4, 8, 16])
    parser.add_argument("--shared-start", metavar="ARM", help="replay as if the growth arms had start_from = ARM")
    parser.add_argument("--speedup", type=float, default=1.0, help="divide every stage cost by this")
    args = parser.parse_args()
    lineages, kinds, sources = load(args.run_dirs)
    lineages = {key: [c / args.speedup for c in costs] for key, costs in lineages.items()}
    after = share_start(lineages, kinds, sources, args.shared_start)
    work = sum(sum(costs) for costs in lineages.values())
    longest = max(sum(costs) for costs in lineages.values())
    rows = []
    for n in args.workers:
        c = chained(lineages, kinds, n, after)
        row = {"workers": n, "chained_h": round(c / 3600, 3), "chained_idle": round(1 - work / (n * c), 3)}
        if not after:  # the waves scheduler predates shared starts
            w = waves(lineages, kinds, n)
            row.update(waves_h=round(w / 3600, 3), waves_idle=round(1 - work / (n * w), 3),
                       chained_over_waves=round(c / w, 3))
        rows.append(row)
    print(json.dumps({"run_dirs": args.run_dirs, "shared_start": args.shared_start or sources or None,
                      "speedup": args.speedup,
                      "stages": sum(len(c) for c in lineages.values()),
                      "core_hours": round(work / 3600, 3), "longest_lineage_h": round(longest / 3600, 3),
                      "schedules": rows}, indent=2))


if __name__ == "__main__":
    main()
