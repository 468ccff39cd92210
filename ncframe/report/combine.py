"""One report from several run folders of one experiment (``ncframe report DIR DIR2 ... --out OUT``).

Arms run one at a time (``--arms``), on several machines, or again after a code change each get a
folder of their own, while Table 1 and its tests need them side by side. Folders combine only when
they ran the same experiment: the same task, simulator settings, trainer and trainer settings. An arm
in two folders must have the same stages in both (as the same root seed gives); then it is used once.
``DIR:ARM,ARM`` takes only those arms of a folder (say, all but an arm rerun elsewhere).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import pandas as pd

from ..errors import ReportError
from ..pipeline.dataset import MANIFEST, holds_single_run
from .load import RunData, load_run

#: The config entries every arm of one Table 1 shares: folders that differ in one ran another experiment.
SHARED = ("task", "simulator", "trainer", "trainer_settings")
#: The stage columns that must agree for an arm found in two folders to count as one set of results.
RESULT_COLUMNS = ("repeat", "step", "final_fitness", "training_best_fitness", "evaluations", "network_json")
#: What a folder may hold to take a combined report: the files the report writes.
REPORT_FILES = {"report.md", "report.html", "report.json", "table1.csv", "table1.tex", "tests.csv", "figures",
                "routes"}


def combine_runs(dirs: Sequence[str | Path], out: str | Path) -> RunData:
    """Read every folder of ``dirs`` and return them as one run whose report goes into ``out``."""
    out = Path(out)
    chosen = [folder_and_arms(d) for d in dirs]
    roots = [root for root, _ in chosen]
    if len({r.resolve() for r in roots}) != len(roots):
        raise ReportError("a run folder is given twice; give each folder once (DIR:ARM,ARM for some of its arms)")
    check_report_folder(out, roots)
    runs = [_only(load_run(root), arms) for root, arms in chosen]
    given = [str(d) for d in dirs]
    for run in runs:
        if run.manifest is None or not run.manifest.get("config"):
            raise ReportError(f"{run.root} has no readable {MANIFEST}, so nothing says which experiment it ran; "
                              "only folders with their manifest combine into one report")
    first = runs[0]
    for run in runs[1:]:
        for key in SHARED:
            here, there = run.manifest["config"].get(key), first.manifest["config"].get(key)
            if here != there:
                raise ReportError(
                    f"{run.root} ran another experiment than {first.root}: its {key} is {here!r}, there {there!r}; "
                    "only runs of the same task, simulator, trainer and trainer settings combine into one Table 1")
    kept, notes = _arms_once(runs)
    merged = _merged(runs, kept, notes, out, given)
    out.mkdir(parents=True, exist_ok=True)  # only now: a refused combination leaves nothing behind
    return merged


def folder_and_arms(text: str | Path) -> tuple[Path, tuple[str, ...] | None]:
    """``DIR`` (every arm) or ``DIR:ARM,ARM`` (those arms); a folder whose name holds ':' is taken whole."""
    text = str(text)
    head, sep, tail = text.rpartition(":")
    if not sep or Path(text).exists() or not head:
        return Path(text), None
    arms = tuple(a.strip() for a in tail.split(","))
    if not all(arms):
        raise ReportError(f"{text}: give the arms after ':' as ARM,ARM (no empty names)")
    return Path(head), arms


def _only(run: RunData, arms: tuple[str, ...] | None) -> RunData:
    """The run with only ``arms`` (None: all of them), which it must hold."""
    if arms is None:
        return run
    unknown = [a for a in arms if run.arm(a) is None]
    if unknown:
        raise ReportError(f"{run.root} has no arm {', '.join(unknown)}; its arms: {', '.join(a.name for a in run.arms)}")

    def keep(frame: pd.DataFrame) -> pd.DataFrame:
        return frame[frame["arm"].isin(arms)].reset_index(drop=True)

    return replace(run, arms=[a for a in run.arms if a.name in arms], stages=keep(run.stages),
                   generations=keep(run.generations), growth=keep(run.growth),
                   missing_stages=[m for m in run.missing_stages if m[0] in arms],
                   missing_arms=[a for a in run.missing_arms if a in arms],
                   shared_starts=[s for s in run.shared_starts if s[0] in arms],
                   compare=run.compare if run.compare and set(run.compare) <= set(arms) else None,
                   notes=run.notes + [f"of its arms, only {', '.join(arms)} are used here"])


def check_report_folder(out: Path, roots: Sequence[Path]) -> None:
    """Refuse an output folder that is one of the runs, holds a run, or holds files other than a report's."""
    if out.resolve() in {r.resolve() for r in roots}:
        raise ReportError(f"--out {out} is one of the run folders; a combined report goes into a folder of its own "
                          "(the run's own report stays as `ncframe pipeline` wrote it)")
    if out.exists() and not out.is_dir():
        raise ReportError(f"--out {out} is a file; give a folder for the combined report")
    if out.is_dir():
        if (out / MANIFEST).exists() or holds_single_run(out) or (out / "stages").exists():
            raise ReportError(f"--out {out} holds a run; give a folder of its own for the combined report")
        other = sorted(p.name for p in out.iterdir() if p.name not in REPORT_FILES)
        if other:
            raise ReportError(f"--out {out} holds files a report does not write ({', '.join(other[:5])}); give an "
                              "empty or new folder, or one an earlier combined report wrote")


def _arms_once(runs: list[RunData]) -> tuple[dict[int, set[str]], list[str]]:
    """Which arms each run contributes (index -> names): an arm in two folders is taken from the first."""
    owner: dict[str, RunData] = {}
    kept: dict[int, set[str]] = {}
    notes = []
    for k, run in enumerate(runs):
        kept[k] = set()
        for arm in run.arms:
            earlier = owner.get(arm.name)
            if earlier is None:
                owner[arm.name] = run
                kept[k].add(arm.name)
                continue
            mine, theirs = _results(run, arm.name), _results(earlier, arm.name)
            if asdict(earlier.arm(arm.name)) != asdict(arm) or not mine.equals(theirs):
                raise ReportError(
                    f"arm {arm.name} is in {earlier.root} and in {run.root} with different "
                    f"{'settings' if asdict(earlier.arm(arm.name)) != asdict(arm) else 'results'}; give each arm "
                    "once (leave one of the folders out, or run its arms without this one)")
            notes.append(f"arm `{arm.name}` is in `{earlier.root}` and `{run.root}` with the same stages: used once")
    return kept, notes


def _results(run: RunData, arm: str) -> pd.DataFrame:
    rows = run.own_stages[run.own_stages["arm"] == arm]
    return rows[list(RESULT_COLUMNS)].sort_values(["repeat", "step"]).reset_index(drop=True)


def _merged(runs: list[RunData], kept: dict[int, set[str]], notes: list[str], out: Path,
            given: list[str]) -> RunData:
    def pick(frame_of, k: int) -> pd.DataFrame:
        frame = frame_of(runs[k])
        return frame[frame["arm"].isin(kept[k])]

    def concat(frame_of, order: list[str]) -> pd.DataFrame:
        frame = pd.concat([pick(frame_of, k) for k in range(len(runs))], ignore_index=True)
        return frame.sort_values(order, kind="stable").reset_index(drop=True)

    keys = ["arm", "step", "repeat"]
    repeats = {run.repeats for run in runs}
    if len(repeats) > 1:
        notes.append("the folders ran different numbers of repeats (" + ", ".join(
            f"`{run.root}`: {run.repeats if run.repeats is not None else '?'}" for run in runs) + "): each arm has its "
            "own folder's")
    for part in ("simulator", "trainer"):
        resolved = [((run.manifest.get("resolved_settings") or {}).get(part)) for run in runs]
        known = [r for r in resolved if r is not None]
        differing = sorted({key for r in known for key in {*r, *known[0]} if r.get(key) != known[0].get(key)})
        if differing:
            notes.append(f"the {part}'s resolved settings differ between the folders (its defaults changed between "
                         "the commits that made them), although their configs agree: " + "; ".join(
                             f"`{run.root}`: " + ", ".join(f"{key} {r.get(key)}" for key in differing)
                             for run, r in zip(runs, resolved) if r is not None))
    for run in runs:
        notes += [f"`{run.root}`: {note}" for note in run.notes]
    return RunData(
        root=out,
        manifest=_manifest(runs, kept),
        arms=[arm for k, run in enumerate(runs) for arm in run.arms if arm.name in kept[k]],
        repeats=repeats.pop() if len(repeats) == 1 else None,
        stages=concat(lambda r: r.stages, keys),
        generations=concat(lambda r: r.generations, keys + ["generation"]),
        growth=concat(lambda r: r.growth, keys),
        corrupted=[(str(run.root / path), reason) for run in runs for path, reason in run.corrupted],
        missing_stages=[m for k, run in enumerate(runs) for m in run.missing_stages if m[0] in kept[k]],
        missing_arms=[a for k, run in enumerate(runs) for a in run.missing_arms if a in kept[k]],
        notes=notes,
        compare=next((run.compare for run in runs if run.compare), None),
        shared_starts=[s for k, run in enumerate(runs) for s in run.shared_starts if s[0] in kept[k]],
        sources=[_source(run, kept[k], given[k]) for k, run in enumerate(runs)],
    )


def _manifest(runs: list[RunData], kept: dict[int, set[str]]) -> dict[str, Any]:
    """A manifest for the whole: the shared config with every arm, every session, one value where all agree."""
    first = runs[0].manifest
    ends = [run.manifest.get("finished") for run in runs]
    arms = [a for k, run in enumerate(runs) for a in run.manifest["config"].get("arms") or []
            if isinstance(a, dict) and a.get("name") in kept[k]]
    return {
        **{key: common_value([run.manifest.get(key) for run in runs])
           for key in ("pipeline", "source", "root_seed", "preset")},
        "config": {**first["config"], "arms": arms,
                   "repeats": common_value([run.manifest["config"].get("repeats") for run in runs])},
        "config_hash": None,
        "started": min((run.manifest.get("started") or "" for run in runs)) or None,
        "finished": max(ends) if all(ends) else None,
        "sessions": [s for run in runs for s in run.manifest.get("sessions") or []],
        "resolved_settings": first.get("resolved_settings"),
    }


def common_value(values: list[Any]) -> Any:
    """The value all agree on, else None (said per folder in the report's list of sources)."""
    return values[0] if all(v == values[0] for v in values) else None


def _source(run: RunData, arms: set[str], given: str) -> dict[str, Any]:
    m = run.manifest
    commits = list(dict.fromkeys((s.get("code") or {}).get("commit") or "unknown" for s in m.get("sessions") or []))
    names = [a.name for a in run.arms]
    starts = [a.start_from for a in run.arms if a.start_from and a.start_from not in names]
    return {"folder": str(run.root), "given_as": given, "arms": names, "arms_to_run": list(dict.fromkeys(names + starts)),
            "taken_from_an_earlier_folder": [a.name for a in run.arms if a.name not in arms],
            "pipeline": m.get("pipeline"), "source": m.get("source"), "preset": m.get("preset"), "root_seed": m.get("root_seed"),
            "repeats": run.repeats, "config_hash": m.get("config_hash"), "commits": commits,
            "finished": m.get("finished")}
