"""One report from several run folders of one experiment (``ncframe report DIR DIR2 ... --out OUT``).

Arms run one at a time (``--arms``), on several machines, or again after a code change each get a
folder of their own, while Table 1 and its tests need them side by side. Folders combine only when
they ran the same experiment: the same task, simulator settings, trainer and trainer settings. An arm
in two folders must have the same stages in both (as the same root seed gives); then it is used once.
Lineages that continue from a fixed arm's networks (``start_from``) must all have grown the same ones.
``DIR:ARM,ARM`` takes only those arms of a folder (say, all but an arm rerun elsewhere).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import pandas as pd

from ..api import result_settings
from ..errors import ReportError
from ..pipeline.dataset import MANIFEST, REPORT_FILES, REPORT_FOLDERS, describe_code, holds_single_run, report_folder_files
from .load import ArmInfo, RunData, load_run, shared_start_note
from .reproduce import pipeline_command

#: The config entries every arm of one Table 1 shares: folders that differ in one ran another experiment.
SHARED = ("task", "simulator", "trainer", "trainer_settings")
#: The stage columns that must agree for an arm found in two folders to count as one set of results.
RESULT_COLUMNS = ("repeat", "step", "final_fitness", "training_best_fitness", "evaluations", "network_json")
#: Everything a report writes into its folder (so a combined report's folder holds nothing else).
REPORT_ENTRIES = (*REPORT_FILES, *REPORT_FOLDERS)
#: Left in a folder once a report with --out has been checked to go there, before anything else is written.
REPORT_MARK = ".ncframe-report"


@dataclass
class Folder:
    """One run folder as given, narrowed to the chosen arms, and which of them it contributes."""

    given: str  # as typed: DIR or DIR:ARM,ARM
    run: RunData
    kept: set[str]  # its arms that no earlier folder gave
    chosen: bool = False  # some of its arms only (DIR:ARM,ARM)


def combine_runs(dirs: Sequence[str | Path], out: str | Path) -> RunData:
    """Read every folder of ``dirs`` and return them as one run whose report goes into ``out``."""
    out = Path(out)
    chosen = [folder_and_arms(d) for d in dirs]
    roots = [root for root, _ in chosen]
    if len({r.resolve() for r in roots}) != len(roots):
        raise ReportError("a run folder is given twice; give each folder once (DIR:ARM,ARM for some of its arms)")
    _check_report_folder(out, roots)
    folders = [Folder(str(d), _only(load_run(root), arms), set(), chosen=arms is not None)
               for d, (root, arms) in zip(dirs, chosen)]
    for f in folders:
        if f.run.manifest is None or not f.run.manifest.get("config"):
            raise ReportError(f"{f.run.root} has no readable {MANIFEST}, so nothing says which experiment it ran; "
                              f"report it alone (`ncframe report {f.run.root}`), or leave it out")
    _check_same_experiment(folders)
    notes = _take_each_arm_once(folders)
    _check_shared_starts(folders)
    return _merged(folders, notes, out)


def mark_report_folder(out: Path) -> None:
    """Say that ``out`` (checked) now takes a report written with --out: an interrupted report leaves figures
    before its report.json, and the mark lets the same command go on there."""
    out.mkdir(parents=True, exist_ok=True)
    (out / REPORT_MARK).touch()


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
    """The run with only ``arms`` (None: all of them), which it must hold; what it says of others is dropped."""
    if arms is None:
        return run
    unknown = [a for a in arms if run.arm(a) is None]
    if unknown:
        raise ReportError(f"{run.root} has no arm {', '.join(unknown)}; its arms: {', '.join(a.name for a in run.arms)}")

    def keep(frame: pd.DataFrame) -> pd.DataFrame:
        return frame[frame["arm"].isin(arms)].reset_index(drop=True)

    parts = re.compile(r"(?:^|/)(" + "|".join(map(re.escape, arms)) + r")-r\d+-s\d+\.parquet$")
    missing = [m for m in run.missing_stages if m[0] in arms]
    return replace(run, arms=[a for a in run.arms if a.name in arms], stages=keep(run.stages),
                   generations=keep(run.generations), growth=keep(run.growth), missing_stages=missing,
                   missing_arms=[a for a in run.missing_arms if a in arms],
                   corrupted=[(path, why) for path, why in run.corrupted if parts.search(path)],
                   shared_starts=[s for s in run.shared_starts if s[0] in arms],
                   compare=run.compare if run.compare and set(run.compare) <= set(arms) else None)


def _check_report_folder(out: Path, roots: Sequence[Path]) -> None:
    """Refuse an output folder that is or lies in a run folder, holds a run, or holds files a report does not write."""
    for folder in (out.resolve(), *out.resolve().parents):
        if folder in {r.resolve() for r in roots} or (folder / MANIFEST).exists():
            raise ReportError(f"--out {out} is {'' if folder == out.resolve() else 'inside '}a run folder; a combined "
                              "report goes into a folder of its own (run folders are only read)")
    if out.exists() and not out.is_dir():
        raise ReportError(f"--out {out} is a file; give a folder for the combined report")
    if out.is_dir():
        if holds_single_run(out) or (out / "stages").exists():
            raise ReportError(f"--out {out} holds a run; give a folder of its own for the combined report")
        # hidden names (a temporary an interrupted write left, .DS_Store, the report's mark) are no one's results
        other = sorted(p.name for p in out.iterdir() if p.name not in REPORT_ENTRIES and not p.name.startswith("."))
        for name in REPORT_FOLDERS:  # a report's folders hold its figures and recordings only
            ours = set(report_folder_files(out, name))
            other += sorted(f"{name}/{p.relative_to(out / name)}" for p in (out / name).rglob("*")
                            if not (p.is_dir() or p.name.startswith(".") or p in ours))
        if other:
            raise ReportError(f"--out {out} holds files a report does not write ({', '.join(other[:5])}); give an "
                              "empty or new folder, or one an earlier combined report wrote")
        if any((out / name).exists() for name in REPORT_ENTRIES) and not _written_by_a_report(out):
            raise ReportError(f"--out {out} holds report files that no `ncframe report` wrote there (its report.json "
                              "is missing or is not a combined report's), and they would be overwritten; give an "
                              "empty or new folder, or one an earlier combined report wrote")


def _written_by_a_report(out: Path) -> bool:
    """Whether a report written with --out went into ``out`` before: its mark, or (older reports) its report.json
    listing its folders as sources."""
    import json

    if (out / REPORT_MARK).is_file():
        return True
    try:
        doc = json.loads((out / "report.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and "ncframe" in doc and isinstance(doc.get("sources"), list) and bool(doc["sources"])


def _speed_settings(task: Any) -> tuple[str, ...]:
    """The task's simulator's speed settings (api.Simulator.speed_settings: a thread count), which change no
    result, so runs that differ only in them are one experiment; none when the simulator is not installed."""
    from ..plugins import get_simulator

    try:
        return tuple(get_simulator(str(task)).speed_settings)
    except Exception:  # an uninstalled task: compare every setting
        return ()


def _check_same_experiment(folders: list[Folder]) -> None:
    first = folders[0].run
    speed = _speed_settings(first.manifest["config"].get("task"))
    for f in folders[1:]:
        for key in SHARED:
            here, there = f.run.manifest["config"].get(key), first.manifest["config"].get(key)
            if key == "simulator" and isinstance(here, dict) and isinstance(there, dict):
                here, there = result_settings(here, speed), result_settings(there, speed)
            if here != there:
                raise ReportError(
                    f"{f.run.root} ran another experiment than {first.root}: its {key} is {here!r}, there {there!r}; "
                    "only runs of the same task, simulator, trainer and trainer settings combine into one Table 1")


def _take_each_arm_once(folders: list[Folder]) -> list[str]:
    """Fill each folder's ``kept``: an arm in two folders is taken from the first, if their stages agree."""
    owner: dict[str, Folder] = {}
    notes = []
    for f in folders:
        for arm in f.run.arms:
            earlier = owner.get(arm.name)
            if earlier is None:
                owner[arm.name] = f
                f.kept.add(arm.name)
                continue
            if asdict(earlier.run.arm(arm.name)) != asdict(arm):
                raise ReportError(f"arm {arm.name} is in {earlier.run.root} and in {f.run.root} with different "
                                  f"settings; give it once (take the other arms of one folder with DIR:ARM,ARM)")
            difference = _difference(_results(earlier.run, arm.name), _results(f.run, arm.name))
            if difference:
                raise ReportError(
                    f"arm {arm.name} is in {earlier.run.root} ({_seed_and_repeats(earlier.run)}) and in {f.run.root} "
                    f"({_seed_and_repeats(f.run)}) with different stages ({difference}); give it once: take the other "
                    "arms of one of the folders with DIR:ARM,ARM")
            notes.append(f"arm `{arm.name}` is in `{earlier.run.root}` and `{f.run.root}` with the same stages: "
                         "used once")
    return notes


def _check_shared_starts(folders: list[Folder]) -> None:
    """Lineages that continue from one fixed arm (``start_from``) are paired by repeat: they, and that arm where
    it is shown, must hold the same trained start networks, which folders of another root seed do not."""
    starts: dict[str, list[tuple[str, Folder, pd.DataFrame]]] = {}
    for f in folders:
        for name, source in f.run.shared_starts:
            if name in f.kept:
                starts.setdefault(source, []).append((f"{name}'s step 0", f, _step_zero(f.run, name)))
        for arm in f.kept:
            if f.run.arm(arm).kind == "fixed":
                starts.setdefault(arm, []).append((arm, f, _step_zero(f.run, arm)))
    for source, found in starts.items():
        for what, f, rows in found[1:]:
            first_what, first, first_rows = found[0]
            common = set(first_rows["repeat"]) & set(rows["repeat"])  # a partial run lacks repeats; they pair nothing
            difference = _difference(first_rows[first_rows["repeat"].isin(common)].reset_index(drop=True),
                                     rows[rows["repeat"].isin(common)].reset_index(drop=True))
            if difference:
                raise ReportError(
                    f"{what} in {f.run.root} ({_seed_and_repeats(f.run)}) and {first_what} in {first.run.root} "
                    f"({_seed_and_repeats(first.run)}) are different {source} networks ({difference}): lineages "
                    f"continuing from {source} must all grow the same trained networks to be compared and paired by "
                    "repeat; take them from folders of the same root seed")


def _results(run: RunData, arm: str) -> pd.DataFrame:
    """An arm's own stages, for comparison."""
    rows = run.own_stages[run.own_stages["arm"] == arm]
    return rows[list(RESULT_COLUMNS)].sort_values(["repeat", "step"]).reset_index(drop=True)


def _step_zero(run: RunData, arm: str) -> pd.DataFrame:
    """An arm's trained start networks: a fixed arm's stages, or a lineage's step 0 (copied from its start arm)."""
    rows = run.stages[(run.stages["arm"] == arm) & (run.stages["step"] == 0)]
    columns = [c for c in RESULT_COLUMNS if c != "step"]
    return rows[columns].sort_values("repeat").reset_index(drop=True)


def _difference(a: pd.DataFrame, b: pd.DataFrame) -> str:
    """Which (repeat, step) rows differ between two arms' results, in a few words ('' when none)."""
    keys = [c for c in ("repeat", "step") if c in a.columns]
    merged = a.merge(b, on=keys, how="outer", suffixes=("_a", "_b"), indicator=True)
    both = merged["_merge"] == "both"
    equal = pd.DataFrame({c: merged[f"{c}_a"].eq(merged[f"{c}_b"]) | (merged[f"{c}_a"].isna() & merged[f"{c}_b"].isna())
                          for c in a.columns if c not in keys})
    changed = merged[both & ~equal.all(axis=1)]
    columns = [c for c in equal.columns if not equal.loc[both, c].all()]

    def name(rows: pd.DataFrame) -> str:
        items = [f"r{int(r.repeat)}" + (f"s{int(r.step)}" if "step" in keys else "") for r in rows.itertuples()]
        return ", ".join(items[:4]) + (f" and {len(items) - 4} more" if len(items) > 4 else "")

    words = []
    for label, rows in ((f"differ (in {', '.join(columns)})", changed),
                        ("only in the first", merged[merged["_merge"] == "left_only"]),
                        ("only in the second", merged[merged["_merge"] == "right_only"])):
        if len(rows):
            words.append(f"{name(rows)} {label}")
    return "; ".join(words)


def _seed_and_repeats(run: RunData) -> str:
    return f"root seed {run.manifest.get('root_seed')}, {run.repeats} repeats"


def _merged(folders: list[Folder], notes: list[str], out: Path) -> RunData:
    def concat(table: str, order: list[str]) -> pd.DataFrame:
        frames = [getattr(f.run, table) for f in folders]
        frame = pd.concat([fr[fr["arm"].isin(f.kept)] for fr, f in zip(frames, folders)], ignore_index=True)
        return frame.sort_values(order, kind="stable").reset_index(drop=True)

    runs = [f.run for f in folders]
    keys = ["arm", "step", "repeat"]
    repeats = {run.repeats for run in runs}
    shared = [s for f in folders for s in f.run.shared_starts if s[0] in f.kept]
    sources = [_source(f) for f in folders]
    combination = notes + _code_differences(sources) + _setting_differences(runs)
    combination += [shared_start_note(shared)] if shared else []
    combination += _design_differences([arm for f in folders for arm in f.run.arms if arm.name in f.kept])
    combination += [f"`{f.given}`: of its arms, only {', '.join(a.name for a in f.run.arms)} "
                    f"{'is' if len(f.run.arms) == 1 else 'are'} used here" for f in folders if f.chosen]
    return RunData(
        root=out,
        manifest=_manifest(folders),
        arms=[arm for f in folders for arm in f.run.arms if arm.name in f.kept],
        repeats=repeats.pop() if len(repeats) == 1 else None,
        stages=concat("stages", keys),
        generations=concat("generations", keys + ["generation"]),
        growth=concat("growth", keys),
        corrupted=[(str(f.run.root / path), why) for f in folders for path, why in f.run.corrupted],
        missing_stages=[m for f in folders for m in f.run.missing_stages if m[0] in f.kept],
        missing_arms=[a for f in folders for a in f.run.missing_arms if a in f.kept],
        notes=[f"`{f.run.root}`: {note}" for f in folders for note in f.run.notes],
        compare=next((run.compare for run in runs if run.compare), None),
        shared_starts=shared,
        sources=sources,
        combination=combination,
    )


def _design_differences(arms: list[ArmInfo]) -> list[str]:
    """Said when growth lineages from different folders differ in how they start: comparing them then compares
    the two designs as well (one grows a fixed arm's networks, the other trains its own step 0)."""
    growth = [a for a in arms if a.kind == "growth"]
    starts = {a.start_from for a in growth}
    if len(starts) < 2:
        return []
    said = [f"{a.name} continues from {a.start_from}'s networks" if a.start_from else f"{a.name} trains its own step 0"
            for a in growth]
    return [f"the growth lineages start differently ({', '.join(said)}): comparing them compares the two designs too"]


def _code_differences(sources: list[dict[str, Any]]) -> list[str]:
    """Said when the folders were made by different code or libraries: their arms may differ for that reason too."""
    notes = []
    codes = {tuple(s["code"]) for s in sources}
    if len(codes) > 1:
        notes.append("the folders were made by different ncframe code (listed above): where the code changed in "
                     "between, arms from different folders differ for that reason as well as by their method")
    for library in ("mujoco", "numpy"):
        versions = {s["versions"].get(library) for s in sources if s["versions"].get(library)}
        if len(versions) > 1:
            notes.append(f"the folders ran on different {library} versions ({', '.join(sorted(versions))})")
    return notes


def _setting_differences(runs: list[RunData]) -> list[str]:
    """Where the folders' resolved settings differ although their configs agree (defaults changed in between)."""
    notes = []
    unrecorded = [f"`{run.root}`" for run in runs if not run.manifest.get("resolved_settings")]
    if unrecorded:
        one = len(unrecorded) == 1
        notes.append(f"{', '.join(unrecorded)} record{'s' if one else ''} no resolved settings (made before manifests "
                     f"had them): {'its' if one else 'their'} defaults cannot be compared with the other folders'")
    resolved = [(run.root, run.manifest.get("resolved_settings") or {}, {a.name for a in run.arms}) for run in runs]
    parts = [("simulator", "the simulator", None), ("trainer", "the trainer", None)] + [
        (f"strategies.{name}", f"arm {name}'s strategy", name)
        for name in sorted({n for _, r, _ in resolved for n in (r.get("strategies") or {})})]
    speed = _speed_settings(runs[0].manifest.get("config", {}).get("task")) if runs else ()
    for key, what, arm in parts:  # an arm's strategy only where the arm is taken from (DIR:ARM leaves others out)
        found = [(root, _lookup(r, key)) for root, r, arms in resolved
                 if _lookup(r, key) is not None and (arm is None or arm in arms)]
        if key == "simulator":
            found = [(root, result_settings(s, speed)) for root, s in found]
        differing = sorted({k for _, s in found for k in {*s, *found[0][1]} if s.get(k) != found[0][1].get(k)})
        if differing:
            notes.append(f"{what}'s resolved settings differ between the folders although their configs agree (a "
                         "default changed between the commits that made them): " + "; ".join(
                             f"`{root}`: " + ", ".join(f"{k} {s.get(k)}" for k in differing) for root, s in found))
    return notes


def _lookup(settings: dict[str, Any], dotted: str) -> dict[str, Any] | None:
    for part in dotted.split("."):
        settings = settings.get(part) if isinstance(settings, dict) else None
    return settings if isinstance(settings, dict) else None


def _manifest(folders: list[Folder]) -> dict[str, Any]:
    """A manifest for the whole: the shared config with every arm used, every session, values all agree on."""
    runs = [f.run for f in folders]
    first = runs[0].manifest
    complete = all(run.finished or not run.missing_stages for run in runs)
    ends = [run.manifest.get("finished") or "" for run in runs]
    arms = [a for f in folders for a in f.run.manifest["config"].get("arms") or []
            if isinstance(a, dict) and a.get("name") in f.kept]
    return {
        **{key: _agreed([run.manifest.get(key) for run in runs]) for key in ("pipeline", "source", "root_seed", "preset")},
        "config": {**first["config"], "arms": arms, "repeats": _agreed([run.repeats for run in runs])},
        "config_hash": None,
        "started": min((run.manifest.get("started") or "" for run in runs)) or None,
        "finished": (max(ends) or None) if complete else None,
        "sessions": [s for run in runs for s in run.manifest.get("sessions") or []],
        "resolved_settings": _resolved(folders),
        **_agreed_entries(runs, "versions"),
        **_agreed_entries(runs, "platform"),
    }


def _agreed_entries(runs: list[RunData], key: str) -> dict[str, Any]:
    """``{key: entries all folders agree on, key_differing: names of the others}`` of a manifest's dict ``key``."""
    tables = [run.manifest.get(key) if isinstance(run.manifest.get(key), dict) else {} for run in runs]
    names = sorted({name for table in tables for name in table})
    agreed = {n: tables[0].get(n) for n in names if all(t.get(n) == tables[0].get(n) for t in tables)}
    return {key: agreed, f"{key}_differing": [n for n in names if n not in agreed]}


def _resolved(folders: list[Folder]) -> dict[str, Any] | None:
    """The first folder's resolved simulator and trainer (differences are noted), each used arm's strategy from its
    own folder."""
    first = folders[0].run.manifest.get("resolved_settings")
    strategies = {}
    for f in folders:  # also when the first folder predates resolved settings: the others' still count
        theirs = (f.run.manifest.get("resolved_settings") or {}).get("strategies") or {}
        strategies.update({arm: settings for arm, settings in theirs.items() if arm in f.kept})
    if not isinstance(first, dict) and not strategies:
        return None
    return {**(first if isinstance(first, dict) else {}), "strategies": strategies}


def _agreed(values: list[Any]) -> Any:
    """The value all agree on, else None (the report then lists it per folder)."""
    return values[0] if all(v == values[0] for v in values) else None


def _source(f: Folder) -> dict[str, Any]:
    m = f.run.manifest
    sessions = m.get("sessions") or []
    commits = list(dict.fromkeys((s.get("code") or {}).get("commit") or "unknown" for s in sessions))
    code = list(dict.fromkeys(describe_code(s.get("code")) for s in sessions))
    versions = m.get("versions") or {}
    return {"folder": str(f.run.root), "given_as": f.given, "arms": [a.name for a in f.run.arms],
            "taken_from_an_earlier_folder": [a.name for a in f.run.arms if a.name not in f.kept],
            "pipeline": m.get("pipeline"), "preset": m.get("preset"), "root_seed": m.get("root_seed"),
            "repeats": f.run.repeats, "config_hash": m.get("config_hash"), "commits": commits, "code": code,
            "versions": {k: versions.get(k) for k in ("ncframe", "mujoco", "numpy") if k in versions},
            "finished": m.get("finished"), "command": pipeline_command(m, f.run.root)}
