"""Read a run folder robustly: every readable part file, and a list of what was not readable.

The report must say what it could not use rather than crash on it, so each Parquet part is
read on its own: a corrupted part is named and skipped, a stage the manifest promises but
the folder lacks is listed as missing, and an arm with no finished stage at all is reported.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import ReportError
from ..pipeline.dataset import checked_part, holds_single_run, manifest_problem
from ..pipeline.schema import TABLES


@dataclass(frozen=True)
class ArmInfo:
    """What the manifest says about one arm (or what the data implies when there is no manifest)."""

    name: str
    label: str
    kind: str
    steps: int
    paper_label: str | None = None
    strategy: str | None = None
    start_from: str | None = None  # the fixed arm whose stage is this lineage's step 0 (not in the data twice)

    @property
    def stages(self) -> int:
        return self.steps + 1 if self.kind == "growth" else 1

    @property
    def own_steps(self) -> range:
        """The steps whose stages this arm's own part files hold (step 0 of a start_from lineage is its source's)."""
        return range(1 if self.kind == "growth" and self.start_from else 0, self.stages)


@dataclass
class RunData:
    """The dataset of one run folder plus every problem met while reading it."""

    root: Path
    manifest: dict[str, Any] | None
    arms: list[ArmInfo]
    repeats: int | None
    stages: pd.DataFrame
    generations: pd.DataFrame
    growth: pd.DataFrame
    corrupted: list[tuple[str, str]] = field(default_factory=list)  # (relative path, reason)
    missing_stages: list[tuple[str, int, int]] = field(default_factory=list)  # (arm, repeat, step)
    missing_arms: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    compare: tuple[str, str] | None = None  # the pipeline's [report] compare (treatment, baseline), if it set one
    shared_starts: list[tuple[str, str]] = field(default_factory=list)  # (arm, start_from): step 0 rows copied
    sources: list[dict[str, Any]] = field(default_factory=list)  # the run folders of a combined report (combine.py)
    combination: list[str] = field(default_factory=list)  # how those folders were put together (not problems)

    @property
    def own_stages(self) -> pd.DataFrame:
        """``stages`` without the copied step 0 rows of ``start_from`` lineages: each stage once."""
        copied = self.stages["arm"].isin([arm for arm, _ in self.shared_starts]) & (self.stages["step"] == 0)
        return self.stages[~copied]

    @property
    def without_fitness(self) -> list[str]:
        """Stages whose final fitness was not a finite number (NaN once read): left out of Table 1 and the tests."""
        rows = self.own_stages[self.own_stages["final_fitness"].isna()]
        return [f"{a} r{r} s{st}" for a, r, st in rows[["arm", "repeat", "step"]].itertuples(index=False)]

    @property
    def stages_read(self) -> int:
        return len(self.own_stages)

    def arm(self, name: str) -> ArmInfo | None:
        return next((a for a in self.arms if a.name == name), None)

    def label(self, arm: str, step: int) -> str:
        info = self.arm(arm)
        base = info.label if info else arm
        if info is not None and info.kind == "growth":
            return f"{base} step {step}" if step else f"{base} step 0 (trained start)"
        return base

    @property
    def task(self) -> str | None:
        return ((self.manifest or {}).get("config") or {}).get("task")

    @property
    def trainer(self) -> str:
        """The trainer's name ("ga" where a manifest does not say: the only one before plugins could add one)."""
        return str(((self.manifest or {}).get("config") or {}).get("trainer") or "ga")

    @property
    def is_paper_task(self) -> bool:
        """The paper's figures apply: the racecar task (or a run that does not say its task)."""
        return self.task in (None, "racecar")

    @property
    def finished(self) -> bool:
        return bool((self.manifest or {}).get("finished"))


def load_run(root: str | Path) -> RunData:
    """Read ``root`` (a pipeline's output folder); raises ReportError when it holds no results."""
    root = Path(root)
    if not root.exists():
        raise ReportError(f"{root} does not exist; give the folder a pipeline wrote (its --out DIR)")
    if not root.is_dir():
        raise ReportError(f"{root} is not a folder; give the folder a pipeline wrote (its --out DIR)")
    if holds_single_run(root):
        raise ReportError(f"{root} holds an `ncframe run` (summary.json, its own network and history files); "
                          "`ncframe report` reads the folder of an `ncframe pipeline` run")
    manifest, notes = _manifest(root)
    frames: dict[str, pd.DataFrame] = {}
    corrupted: list[tuple[str, str]] = []
    for table, schema in TABLES.items():
        frames[table], bad = _read_parts(root, table, schema)
        corrupted += bad
    stages = frames["stages"]
    if stages.empty:
        what = "no readable stage results" if corrupted else "no results"
        hint = " (corrupted: " + ", ".join(p for p, _ in corrupted) + ")" if corrupted else ""
        raise ReportError(
            f"{root} holds {what}{hint}: expected Parquet parts under {root / 'stages'}; "
            "run `ncframe pipeline NAME --out DIR` first (or resume it)"
        )
    run_hash = (manifest or {}).get("config_hash")
    if run_hash and "config_hash" in stages and (stages["config_hash"] != run_hash).any():
        other = stages[stages["config_hash"] != run_hash]
        which = ", ".join(f"{a} r{r} s{st}" for a, r, st in other[["arm", "repeat", "step"]].itertuples(index=False))
        raise ReportError(
            f"{root}: stage(s) {which} were made by another config (hash {str(other['config_hash'].iloc[0])[:12]}) "
            f"than this run's ({str(run_hash)[:12]}, manifest.json), so a report would mix two experiments; run the "
            "same `ncframe pipeline` command again (it moves them to corrupt/ and runs those stages again), or "
            "remove them"
        )
    # A stage counts only when its stages part is there (the commit mark); drop orphans.
    keys = set(zip(stages["arm"], stages["repeat"], stages["step"]))
    for table in ("generations", "growth"):
        frame = frames[table]
        if not frame.empty:
            mask = [k in keys for k in zip(frame["arm"], frame["repeat"], frame["step"])]
            frames[table] = frame[mask].reset_index(drop=True)
    gens = frames["generations"]
    have = gens.groupby(["arm", "repeat", "step"]).size().to_dict() if not gens.empty else {}
    short = [f"{a} r{r} s{st}" for a, r, st, n in stages[["arm", "repeat", "step", "generations"]].itertuples(index=False)
             if have.get((a, r, st), 0) != n]
    if short:
        notes.append(f"{len(short)} stage(s) lack generation rows ({', '.join(short[:5])}"
                     f"{', ...' if len(short) > 5 else ''}): their learning curves are incomplete; the same "
                     "`ncframe pipeline` command on this folder runs those stages again")
    bad_fitness = ~np.isfinite(stages["final_fitness"].astype(float))
    if bad_fitness.any():  # NaN or inf: one value in one place, so that Table 1, the tests and the best step agree
        which = ", ".join(f"{a} r{r} s{st}" for a, r, st in
                          stages.loc[bad_fitness, ["arm", "repeat", "step"]].itertuples(index=False))
        notes.append(f"{int(bad_fitness.sum())} stage(s) have a final fitness that is not a finite number ({which}): "
                     "they are left out of Table 1 and the tests")
        stages = stages.assign(final_fitness=stages["final_fitness"].astype(float).where(~bad_fitness))
    arms, repeats = _arms(manifest, stages)
    listed = {a.get("name") for a in ((manifest or {}).get("config") or {}).get("arms") or [] if isinstance(a, dict)}
    if not listed:  # no manifest: nothing says which lineages start from a fixed arm's stage
        startless = [a.name for a in arms if a.kind == "growth"
                     and not ((stages["arm"] == a.name) & (stages["step"] == 0)).any()]
        if startless:
            notes.append(f"growth arm(s) {', '.join(startless)} have no step-0 stage: if the run gave them "
                         "start_from, their step 0 is a fixed arm's stage, which only the missing manifest names, so "
                         "their C_N increases and step-0 rows are left out")
    stages, frames["generations"], shared = _with_shared_starts(arms, stages, frames["generations"])
    unlisted = sorted({str(a) for a in stages["arm"]} - listed) if listed else []
    if unlisted:
        notes.append(f"arm(s) {', '.join(unlisted)} are in the data but not in the manifest's config: shown with "
                     "the labels and steps their stages carry")
    missing_stages, missing_arms = _missing(arms, repeats, keys)
    return RunData(
        root=root,
        manifest=manifest,
        arms=arms,
        repeats=repeats,
        stages=stages,
        generations=frames["generations"],
        growth=frames["growth"],
        corrupted=corrupted,
        missing_stages=missing_stages,
        missing_arms=missing_arms,
        notes=notes,
        compare=_compare(manifest),
        shared_starts=shared,
    )


def shared_start_note(shared: list[tuple[str, str]]) -> str:
    """What the report says of lineages whose step 0 is a fixed arm's stage (``start_from``)."""
    return ("; ".join(f"{name} continues from {source}'s trained networks (start_from): its step 0 is "
                      f"{source}'s stage of the same repeat" for name, source in shared)
            + (": lineages of one repeat share their start, so their results are paired by repeat, which "
               "the two-sample tests ignore (a paired test goes beside them)"
               if len(shared) > len({source for _, source in shared}) else ""))


def _with_shared_starts(arms: list[ArmInfo], stages: pd.DataFrame,
                        generations: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame, list[tuple[str, str]]]:
    """Give every lineage whose step 0 is another arm's stage (``start_from``) that stage as its own step 0,
    so that its learning curve, C_N increases and Table 1 rows read as any lineage's."""
    shared = [(a.name, a.start_from) for a in arms if a.kind == "growth" and a.start_from]
    new_stages, new_generations = [stages], [generations]
    for name, source in shared:
        rows = stages[(stages["arm"] == source) & (stages["step"] == 0)]
        info = next(a for a in arms if a.name == name)
        new_stages.append(rows.assign(arm=name, label=info.label, kind="growth", strategy=info.strategy))
        if not generations.empty:
            new_generations.append(generations[(generations["arm"] == source) & (generations["step"] == 0)]
                                   .assign(arm=name))
    if not shared:
        return stages, generations, shared
    order = ["arm", "step", "repeat"]
    return (pd.concat(new_stages, ignore_index=True).sort_values(order, kind="stable").reset_index(drop=True),
            pd.concat(new_generations, ignore_index=True).sort_values(order + ["generation"], kind="stable")
            .reset_index(drop=True), shared)


def _compare(manifest: dict[str, Any] | None) -> tuple[str, str] | None:
    value = (((manifest or {}).get("config") or {}).get("report") or {}).get("compare")
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, str) for v in value):
        return (value[0], value[1])
    return None


def _manifest(root: Path) -> tuple[dict[str, Any] | None, list[str]]:
    path = root / "manifest.json"
    if not path.exists():
        return None, [f"{path.name} is missing: arm labels and the expected stages are inferred from the data"]
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        why = "nested too deeply" if isinstance(exc, RecursionError) else exc
        return None, [f"{path.name} is unreadable ({why}): arm labels and expected stages are inferred from the data"]
    problem = manifest_problem(doc)
    if problem:
        return None, [f"{path.name} is not a run manifest ({problem}): ignored; arm labels and expected stages are "
                      "inferred from the data"]
    return doc, []


def _read_parts(root: Path, table: str, schema: pa.Schema) -> tuple[pd.DataFrame, list[tuple[str, str]]]:
    folder = root / table
    frames, bad = [], []
    for path in sorted(folder.glob("*.parquet")) if folder.is_dir() else []:
        rel = str(path.relative_to(root))
        try:
            data = pq.read_table(path, page_checksum_verification=True)
        except Exception as exc:  # pyarrow raises several types for damaged files
            bad.append((rel, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'unreadable'}"))
            continue
        data, problem = checked_part(table, data)
        if problem is not None:
            bad.append((rel, problem))
            continue
        frames.append(data.to_pandas())
    if not frames:
        return pd.DataFrame({f.name: pd.Series(dtype=_dtype(f.type)) for f in schema}), bad
    frame = pd.concat(frames, ignore_index=True)
    order = [c for c in ("arm", "step", "repeat", "generation") if c in frame.columns]
    return frame.sort_values(order, kind="stable").reset_index(drop=True), bad


def _dtype(kind: pa.DataType) -> str:
    if pa.types.is_integer(kind):
        return "int64"
    if pa.types.is_floating(kind):
        return "float64"
    if pa.types.is_boolean(kind):
        return "bool"
    return "object"


def _arms(manifest: dict[str, Any] | None, stages: pd.DataFrame) -> tuple[list[ArmInfo], int | None]:
    config = (manifest or {}).get("config") or {}
    raw = config.get("arms")
    if isinstance(raw, list) and raw:
        arms = [
            ArmInfo(
                name=str(a.get("name")),
                label=str(a.get("label") or a.get("name")),
                kind=str(a.get("kind") or "fixed"),
                steps=_count(a.get("steps"), 0),
                paper_label=a.get("paper_label"),
                strategy=a.get("strategy"),
                start_from=a.get("start_from") if isinstance(a.get("start_from"), str) else None,
            )
            for a in raw
            if isinstance(a, dict) and a.get("name")
        ]
        named = {a.name for a in arms}
        arms += [a for a in _arms_from_data(stages) if a.name not in named]  # in the data, not in the config
        repeats = _count(config.get("repeats"), None)
        return arms, repeats if repeats is None or 1 <= repeats <= MAX_REPEATS else None
    return _arms_from_data(stages), None


MAX_REPEATS = 100_000  # a manifest claiming more is not believed (the expected-stage list would not fit)


def _count(value: Any, default: int | None) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else default


def _arms_from_data(stages: pd.DataFrame) -> list[ArmInfo]:
    arms = []
    for name, group in stages.groupby("arm", sort=False):
        kind = str(group["kind"].dropna().iloc[0]) if group["kind"].notna().any() else "fixed"
        label = str(group["label"].dropna().iloc[0]) if group["label"].notna().any() else str(name)
        arms.append(ArmInfo(str(name), label, kind, int(group["step"].max()), None,
                            group["strategy"].dropna().iloc[0] if group["strategy"].notna().any() else None))
    return arms


def _missing(arms: list[ArmInfo], repeats: int | None, keys: set[tuple[str, int, int]]):
    present_arms = {k[0] for k in keys}
    missing_arms = [a.name for a in arms if a.name not in present_arms]
    missing_stages = []
    if repeats is not None:
        for arm in arms:
            for repeat in range(repeats):
                for step in arm.own_steps:
                    if (arm.name, repeat, step) not in keys:
                        missing_stages.append((arm.name, repeat, step))
    return missing_stages, missing_arms


def curve_rows(run: RunData, arm: ArmInfo, gens: pd.DataFrame) -> pd.DataFrame:
    """An arm's generation rows to draw as its learning curve (Fig. 7 and learning_curves.rrd): a lineage growing
    another arm's trained networks shares that arm's step 0, which is drawn once, by that arm."""
    return gens[gens["step"] >= 1] if arm.start_from and run.arm(arm.start_from) is not None else gens


def with_episodes(run: RunData, gens: pd.DataFrame) -> pd.DataFrame:
    """``gens`` with a column ``episodes``: the episodes its lineage had spent by the end of that generation,
    across its stages (Fig. 7's right panel, and the learning curves' second timeline in Rerun)."""
    st = run.stages[["arm", "repeat", "step", "evaluations"]].sort_values(["arm", "repeat", "step"])
    before = st.groupby(["arm", "repeat"])["evaluations"].cumsum() - st["evaluations"]
    offsets = pd.Series(before.to_numpy(), index=pd.MultiIndex.from_frame(st[["arm", "repeat", "step"]]))
    key = pd.MultiIndex.from_frame(gens[["arm", "repeat", "step"]])
    return gens.assign(episodes=offsets.reindex(key).fillna(0).to_numpy() + gens["evaluations"].to_numpy())
