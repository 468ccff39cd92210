"""The run folder: manifest.json plus one Parquet part file per finished stage and table.

Layout::

    DIR/manifest.json
    DIR/stages/<arm>-r<repeat>-s<step>.parquet
    DIR/generations/<arm>-r<repeat>-s<step>.parquet
    DIR/growth/<arm>-r<repeat>-s<step>.parquet      (growth steps only)

Every file is written to a hidden temporary file in its folder and renamed into place.
The ``stages`` part is written last: it is the stage's commit mark, so a stage counts as
finished exactly when its ``stages`` part exists. Hidden (``.``-prefixed) files are never
read as results by pyarrow, pandas, polars or duckdb globs of ``*.parquet``.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cache
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import ConfigError
from ..atomic import atomic_write_text, check_writable_folder, remove_temporaries
from ..fingerprint import cpu_flags, numerics_env
from ..folderlock import LOCK, folder_lock
from ..storage import write_table
from .config import PipelineConfig
from .schema import TABLES

MANIFEST = "manifest.json"
RUN_SUMMARY = "summary.json"  # what marks an `ncframe run` folder (its summary), which is no pipeline run
CORRUPT = "corrupt"  # DIR/corrupt/<table>/<part>: parts that could not be read, moved aside on resume
#: what ``ncframe report`` writes into a run folder (files, and folders with their patterns); --fresh removes them
REPORT_FILES = ("report.md", "report.html", "report.json", "table1.csv", "table1.tex", "tests.csv")
REPORT_FOLDERS = {"figures": ("*.png",), "routes": ("*.rrd", "*.json")}  # routes: recordings, their networks
MAIN_DEPENDENCIES = (
    "numpy", "scipy", "numba", "llvmlite", "mujoco", "pluggy", "click", "pyarrow", "rerun-sdk", "statsmodels", "dask",
)


def _why_mark(reasons: Iterable[str]) -> str:
    """Why a stage's commit mark moves with its unusable parts."""
    reasons = list(reasons)
    if set(reasons) == {"unreadable"}:
        return "its stage had an unreadable part"
    return f"its stage had an unusable part: {'; '.join(reasons)}"


def holds_single_run(root: Path) -> bool:
    """Whether ``root`` is an ``ncframe run`` folder (its summary, no pipeline manifest)."""
    return not (root / MANIFEST).exists() and (root / RUN_SUMMARY).is_file()


def part_name(arm: str, repeat: int, step: int) -> str:
    return f"{arm}-r{repeat:03d}-s{step}.parquet"


def config_difference(old: Any, new: dict[str, Any]) -> str:
    """What differs between a run's recorded config and this one, in a few words (for the refusal)."""
    if not isinstance(old, dict):
        return "the run folder's manifest records no config"
    out = []
    for key in sorted(set(old) | set(new)):
        if key == "arms":
            old_arms = {a.get("name"): a for a in old.get("arms") or [] if isinstance(a, dict)}
            new_arms = {a["name"]: a for a in new["arms"]}
            for name in sorted(set(old_arms) | set(new_arms), key=str):
                if name not in new_arms:
                    out.append(f"arm {name!r} only in the run folder")
                elif name not in old_arms:
                    out.append(f"arm {name!r} only in this config")
                else:
                    a, b = old_arms[name], new_arms[name]
                    same_file = bool(a.get("topology_sha256")) and a.get("topology_sha256") == b.get("topology_sha256")
                    fields = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k)
                                    and not (k == "topology" and same_file))  # a path only: not in the hash
                    if fields:
                        out.append(f"arm {name!r}: {', '.join(fields)}")
        elif isinstance(old.get(key), dict) and isinstance(new.get(key), dict):  # e.g. trainer_settings: the keys
            a, b = old[key], new[key]
            for k in sorted(k for k in set(a) | set(b) if a.get(k, ...) != b.get(k, ...)):
                out.append(f"{key}.{k}: {_short(a.get(k, '(unset)'))} there, {_short(b.get(k, '(unset)'))} here")
        elif old.get(key) != new.get(key):
            out.append(f"{key}: {_short(old.get(key))} there, {_short(new.get(key))} here")
    return "differs in " + "; ".join(out[:4]) + (f" and {len(out) - 4} more" if len(out) > 4 else "") if out else ""


DESCRIPTIVE = {"description", "label", "paper_label"}  # words for readers, no input to any stage


def _descriptions_only(old: Any, new: dict[str, Any]) -> bool:
    """Whether two recorded configs differ in descriptive fields only (and do differ)."""
    def bare(config: dict[str, Any]) -> dict[str, Any]:
        out = {k: v for k, v in config.items() if k not in DESCRIPTIVE}
        out["arms"] = [{k: v for k, v in a.items() if k not in DESCRIPTIVE} if isinstance(a, dict) else a
                       for a in config.get("arms") or []]
        return out

    return isinstance(old, dict) and old != new and bare(old) == bare(new)


def _short(value: Any) -> str:
    text = json.dumps(value, sort_keys=True, default=str)
    return text if len(text) <= 60 else text[:57] + "..."


def _free_name(path: Path) -> Path:
    """``path``, or ``name.1``, ``name.2``, ... when taken: a file moved aside never replaces an earlier one."""
    candidate, n = path, 0
    while candidate.exists():
        n += 1
        candidate = path.with_name(f"{path.name}.{n}")
    return candidate


@dataclass
class RunFolder:
    root: Path

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    def table_dir(self, table: str) -> Path:
        return self.root / table

    def read_manifest(self) -> dict[str, Any] | None:
        if not self.manifest_path.exists():
            return None
        advice = ("Nothing was changed. Move it away (e.g. rename it to manifest.json.bad) and run the same command "
                  "again: the run resumes if its stages were made by this config (their config_hash column); "
                  "--fresh discards them instead")
        try:
            doc = json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            why = "nested too deeply" if isinstance(exc, RecursionError) else exc
            raise ConfigError(f"{self.manifest_path} is unreadable ({why}). {advice}") from None
        problem = manifest_problem(doc)
        if problem:
            raise ConfigError(f"{self.manifest_path} is not a run manifest ({problem}). {advice}")
        return doc

    def has_results(self) -> bool:
        return any(self._parts(t) for t in TABLES)

    def check(self, config: PipelineConfig, *, fresh: bool, resume: bool | None) -> bool:
        """Check the folder against ``config`` and return True when resuming earlier work.

        Changes nothing on disk. A folder holding another config is refused unless ``fresh`` (which
        does not even read it). A folder whose manifest is missing resumes only when its stages show
        that this config made them (:meth:`_check_without_manifest`).
        """
        if self.root.exists() and not self.root.is_dir():
            raise ConfigError(f"--out {self.root} exists and is not a folder; choose another --out")
        for name in (MANIFEST, LOCK):
            if (self.root / name).exists() and not (self.root / name).is_file():
                raise ConfigError(f"{self.root / name} is not a file; ncframe keeps its {name} there: move it away")
        if holds_single_run(self.root):
            raise ConfigError(f"{self.root} holds an `ncframe run` ({RUN_SUMMARY}), not a pipeline's run; choose "
                              "another --out DIR")
        if self.root.exists() and not self.manifest_path.exists() and not self.has_results():
            self._refuse_foreign_files()
        if fresh:
            return False
        manifest = self.read_manifest()
        if manifest is None and not (self.root.exists() and self.has_results()):
            return False
        if manifest is not None:
            old_hash = manifest.get("config_hash")
            if old_hash != config.config_hash:
                differs = config_difference(manifest.get("config"), config.to_dict())
                if old_hash is None:
                    raise ConfigError(f"{self.manifest_path} records no config_hash, so which config made this run "
                                      "is unknown; choose another --out DIR, or pass --fresh to discard it")
                if old_hash == config.hash_with_speed_settings:  # same config, hashed by older ncframe
                    speed = ", ".join(k for k in config.speed_settings if k in config.simulator_settings)
                    raise ConfigError(
                        f"{self.root} holds a run of this very config, hashed by an older ncframe that counted the "
                        f"simulator's speed setting ({speed}) in the hash (hash {str(old_hash)[:12]}, now "
                        f"{config.config_hash[:12]}); its stages carry the old hash, so resume it with the ncframe "
                        "that started it (up to session 11), or pass --fresh to run it again")
                if _descriptions_only(manifest.get("config"), config.to_dict()):
                    raise ConfigError(
                        f"{self.root} holds a run of this config but for its descriptions (hash {str(old_hash)[:12]}, "
                        f"this one {config.config_hash[:12]}; {differs}): they change no result but are part of the "
                        "config's hash, so undo that edit to resume the run (or choose another --out DIR)"
                    )
                if manifest.get("config") == config.to_dict():
                    raise ConfigError(
                        f"{self.manifest_path} records the config_hash {str(old_hash)[:12]} but holds this very config "
                        f"(hash {config.config_hash[:12]}): the manifest looks edited. Restore it, or move it away: the "
                        "run then resumes from its stages, which carry their own hash (--fresh would discard them)")
                raise ConfigError(
                    f"{self.root} holds a run of a different config (hash {str(old_hash)[:12]}, this one "
                    f"{config.config_hash[:12]}{'; ' + differs if differs else ''}); choose another --out DIR, "
                    "or pass --fresh to discard it"
                )
        else:
            self._check_without_manifest(config)
        if resume is False:
            raise ConfigError(f"{self.root} already holds this run; resume it (the default) or pass --fresh")
        return True

    def _refuse_foreign_files(self) -> None:
        """A folder that holds no run but other files (a user's notes, a report.md, another tool's output) is
        refused: the run's report, and ``--fresh``, would overwrite or delete files named like its own."""
        ours = {*TABLES, CORRUPT, *REPORT_FOLDERS}
        foreign = sorted(p.name for p in self.root.iterdir() if not p.name.startswith(".")
                         and not (p.is_dir() and p.name in ours and not any(p.iterdir())))
        if foreign:
            raise ConfigError(f"{self.root} holds no ncframe run but other files ({', '.join(foreign[:3])}"
                              f"{', ...' if len(foreign) > 3 else ''}); a run writes its report there and --fresh "
                              "deletes files named like its own: choose an empty or new --out DIR")

    def _check_without_manifest(self, config: PipelineConfig) -> None:
        """Adopt parts without a manifest only when every ``stages`` part says it is this config's (its
        ``config_hash`` column), there is at least one, and every part file is a stage of this config."""
        hashes: set[Any] = set()
        unknown = []
        for path in self._parts("stages"):
            try:
                hashes.update(pq.read_table(path, columns=["config_hash"]).column(0).to_pylist())
            except (OSError, KeyError, pa.ArrowException):
                unknown.append(path.name)
        expected = {part_name(a.name, r, s) for a in config.arms for r in range(config.repeats)
                    for s in a.step_numbers}
        strays = sorted({p.name for t in TABLES for p in self._parts(t)} - expected)
        if unknown:
            problem = f"stages part(s) {', '.join(unknown[:3])} cannot be read, so which config made them is unknown"
        elif not hashes:
            problem = "no finished stage to show which config made its part files"
        elif hashes != {config.config_hash}:
            other = ", ".join(str(h)[:12] for h in sorted(hashes - {config.config_hash}, key=str))
            problem = f"stages of a different config (hash {other}, this one {config.config_hash[:12]})"
        elif strays:
            problem = f"part files that are no stage of this config ({', '.join(strays[:3])})"
        else:
            return
        raise ConfigError(f"{self.root} has no manifest.json and holds {problem}; choose another --out DIR, or "
                          "pass --fresh to discard them")

    def lock(self):
        """Hold ``DIR/.ncframe.lock`` while a run writes here (:func:`ncframe.folderlock.folder_lock`)."""
        return folder_lock(self.root)

    def check_writable(self) -> None:
        """An unusable --out fails before any stage runs."""
        check_writable_folder(self.root)

    def prepare(self, *, fresh: bool, config_hash: str | None = None) -> list[tuple[Path, Path, str]]:
        """Clear what this run replaces, once its executor has started.

        With ``fresh``: every result, and the report made from them. Else stray temporaries; and a part
        file that is no usable part of this run (:meth:`unusable_parts`: unreadable, another table's,
        another stage's rows, another config's) is moved to ``DIR/corrupt/TABLE/`` after its stage's
        ``stages`` part (the commit mark, moved first so that an interruption never leaves a finished
        stage without its rows), so that the stage runs again. Returns (old path, new path, why) of every
        moved file.
        """
        if fresh:
            self._remove_results()
            return []
        self.remove_temporaries()
        bad = self.unusable_parts(config_hash)
        marks = [m for m in dict.fromkeys(self.table_dir("stages") / p.name for p in bad) if m.exists()]
        moves = [(m, bad[m] if m in bad else _why_mark(why for p, why in bad.items() if p.name == m.name))
                 for m in marks]
        moves += [(p, why) for p, why in bad.items() if p not in marks]
        done = []
        for path, why in moves:
            target = _free_name(self.root / CORRUPT / path.parent.name / path.name)
            try:
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(path, target)
            except OSError as exc:
                raise ConfigError(f"cannot move {path} ({why}) to {target}: {exc.strerror or exc}; move or delete "
                                  "it by hand and run the same command again") from None
            done.append((path, target, why))
        return done

    def remove_temporaries(self) -> None:
        """Remove what an interrupted write left (call with the folder locked)."""
        remove_temporaries(self.root, *(self.table_dir(table) for table in TABLES),
                           *(self.root / name for name in REPORT_FOLDERS))

    def _remove_results(self) -> None:
        """The manifest first (parts without one are never taken for this run), then the parts, then the
        report's own files (other files in its folders stay)."""
        self.manifest_path.unlink(missing_ok=True)
        for table in TABLES:
            for path in self._parts(table):
                path.unlink()
        self.remove_temporaries()
        for name in REPORT_FILES:  # made from the results just removed: stale from here on
            (self.root / name).unlink(missing_ok=True)
        for name in REPORT_FOLDERS:
            folder = self.root / name
            for path in report_folder_files(self.root, name):  # listed before any is removed (see there)
                path.unlink()
            if folder.is_dir() and not folder.is_symlink() and not any(folder.iterdir()):
                folder.rmdir()

    def _rows(self, columns: list[str]) -> list[dict[str, Any]]:
        """``columns`` of every readable committed ``stages`` part (unusable ones: :meth:`unusable_parts`)."""
        rows: list[dict[str, Any]] = []
        for path in self._parts("stages"):
            try:
                rows.extend(pq.read_table(path, columns=columns).to_pylist())
            except (OSError, pa.ArrowException):
                continue
        return rows

    def unusable_parts(self, config_hash: str | None = None) -> dict[Path, str]:
        """Part files of any table that are no usable part of this run, each with the reason: unreadable
        (truncated, damaged), not a part of its table (another file copied in under a part's name, columns of
        other types, not one stage's rows: :func:`checked_part`), rows of another stage than its name says, or
        (``config_hash`` given) a ``stages`` part of another config; and the ``stages`` part (the mark) of a
        finished stage whose ``generations`` rows are missing or short, or whose growth row is missing.

        Each is read in full, with the page checksums ncframe writes verified: a file whose footer
        survived can still hold a damaged page.
        """
        bad: dict[Path, str] = {}
        read: dict[str, dict[str, pa.Table]] = {table: {} for table in TABLES}  # the usable parts, by name
        for table, schema in TABLES.items():
            for path in self._parts(table):
                try:
                    data = pq.read_table(path, page_checksum_verification=True)
                except (OSError, pa.ArrowException):
                    bad[path] = "unreadable"
                    continue
                data, problem = checked_part(table, data)
                if problem is not None:
                    bad[path] = problem
                    continue
                stages = {part_name(a, r, s) for a, r, s in zip(*(data.column(c).to_pylist()
                                                                 for c in ("arm", "repeat", "step")))}
                if stages != {path.name}:
                    bad[path] = (f"rows of another stage ({', '.join(sorted(stages)[:2])})" if stages else
                                 "no rows")
                elif table == "stages" and config_hash is not None:
                    hashes = set(data.column("config_hash").to_pylist())
                    if hashes != {config_hash}:
                        other = ", ".join(str(h)[:12] for h in sorted(hashes - {config_hash}, key=str))
                        bad[path] = f"made by another config (hash {other}, this run {config_hash[:12]})"
                if path not in bad:
                    read[table][path.name] = data
        damaged = {p.name for p in bad}
        for name, mark in read["stages"].items():  # a finished stage has all its rows
            if name in damaged:  # one of its parts is already moving aside, and the mark with it
                continue
            row = mark.slice(0, 1).to_pylist()[0]
            generations = read["generations"].get(name)
            if generations is None or generations.num_rows != row["generations"]:
                found = "none" if generations is None else generations.num_rows
                bad[self.table_dir("stages") / name] = (f"its generations part holds {found} of its "
                                                        f"{row['generations']} generation rows")
            elif row["kind"] == "growth" and row["step"] >= 1 and name not in read["growth"]:
                bad[self.table_dir("stages") / name] = "its growth part is missing"
        return bad

    def _parts(self, table: str) -> list[Path]:
        """The committed part files of ``table`` (a folder named like one is not a part)."""
        return [p for p in sorted(self.table_dir(table).glob("*.parquet")) if p.is_file()]

    def finished(self) -> dict[tuple[str, int, int], str]:
        """(arm, repeat, step) -> trained network JSON of every finished stage."""
        return {(row["arm"], row["repeat"], row["step"]): row["network_json"]
                for row in self._rows(["arm", "repeat", "step", "network_json"])}

    def stage_seconds(self) -> dict[tuple[str, int], list[float]]:
        """(arm, step) -> wall seconds of its finished stages (for the progress display's ETA)."""
        costs: dict[tuple[str, int], list[float]] = {}
        for row in self._rows(["arm", "step", "wall_seconds"]):
            if row["wall_seconds"] is not None:
                costs.setdefault((row["arm"], row["step"]), []).append(float(row["wall_seconds"]))
        return costs

    def write_stage(self, arm: str, repeat: int, step: int, rows: dict[str, list[dict[str, Any]]]) -> None:
        """Write one stage's tables; ``stages`` last, as the commit mark."""
        name = part_name(arm, repeat, step)
        for table in ("growth", "generations", "stages"):
            if rows.get(table):
                data = pa.Table.from_pylist(rows[table], schema=TABLES[table])
                write_table(data, self.table_dir(table) / name)

    def write_manifest(
        self, config: PipelineConfig, *, started: str, finished: str | None, extra: dict[str, Any],
        sessions: list[dict[str, Any]],
    ) -> None:
        doc = {
            "ncframe_run": 1,
            "pipeline": config.name,
            "preset": config.preset,
            "source": config.source,
            "config_hash": config.config_hash,
            "root_seed": config.seed,
            "config": config.to_dict(),
            "versions": versions(),
            "code": code_info(),
            "platform": platform_info(),
            "sessions": sessions,
            "started": started,
            "finished": finished,
            # each topology file's text as the run read it (the config has its path and SHA-256 only): the
            # run can be made again when the file has moved or changed
            "topology_files": {arm.name: arm.topology_json for arm in config.arms if arm.topology_json},
            **extra,
        }
        atomic_write_text(self.manifest_path, json.dumps(doc, indent=2, sort_keys=True) + "\n")


def versions() -> dict[str, str | None]:
    """ncframe, every plugin distribution and the main dependencies."""
    from ..plugins import plugin_versions

    out: dict[str, str | None] = {}
    for dist in MAIN_DEPENDENCIES:
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = None
    out.update(plugin_versions())
    return out


@cache
def code_info() -> dict[str, Any]:
    """The git commit ncframe runs from, whether tracked files differ from it, and the digest of its source files.

    The package version alone does not say which code produced a dataset. ``commit`` and ``dirty`` are null
    outside ncframe's own checkout (a wheel install); ``source`` (``fingerprint.NCFRAME_SOURCE``) names the code
    there too. Asked once per process, at the run's start: that is the code the process imported, whatever HEAD
    does later.
    """
    from ..fingerprint import NCFRAME_SOURCE

    root = Path(__file__).resolve().parents[2]  # the checkout holding ncframe/, when it is one

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", "--no-optional-locks", "-C", str(root), *args],
                                  capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    top = git("rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != root:  # not ncframe's own checkout (e.g. a venv inside a project)
        return {"commit": None, "dirty": None, "source": NCFRAME_SOURCE}
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": git("rev-parse", "HEAD"), "dirty": None if status is None else bool(status),
            "source": NCFRAME_SOURCE}


def describe_code(code: dict[str, Any] | None) -> str:
    """A session's code in words: its git commit, else (installed from a wheel) the digest of its source."""
    code = code or {}
    if code.get("commit"):
        edits = (f" with uncommitted changes (source `{code['source']}`)" if code.get("source") else
                 " with uncommitted changes")
        return f"commit `{code['commit'][:12]}`" + (edits if code.get("dirty") else "")
    if code.get("source"):
        return f"source `{code['source']}` (installed, no git commit)"
    return "unrecorded code"


def same_code(a: dict[str, Any] | None, b: dict[str, Any] | None) -> bool:
    """Whether two sessions ran the same ncframe code, as far as their records tell (unknown counts as not)."""
    a, b = a or {}, b or {}
    if a.get("source") and b.get("source"):
        return a["source"] == b["source"]
    return bool(a.get("commit")) and a.get("commit") == b.get("commit") and not a.get("dirty") and not b.get("dirty")


def report_folder_files(root: Path, name: str) -> list[Path]:
    """The report's own files in its folder ``root/name`` (one of :data:`REPORT_FOLDERS`): those matching its
    patterns, a route's network JSON only beside its recording (a network file of the user's own kept in routes/
    is not the report's). Judged all at once, so that removing them does not change the answer half-way."""
    folder = root / name
    if not folder.is_dir():
        return []
    matching = sorted({p for pattern in REPORT_FOLDERS[name] for p in folder.glob(pattern) if p.is_file()})
    return [p for p in matching if p.suffix != ".json" or p.with_suffix(".rrd").is_file()]


def checked_part(table: str, data: pa.Table) -> tuple[pa.Table, str | None]:
    """A part read from ``table``'s folder, as the schema's columns and types, and what makes it no part of its
    table (None if nothing): a missing column, a column whose values do not convert losslessly to the schema's
    type (older parts may hold other integer widths), a ``stages`` or ``growth`` part not of one row, a
    ``generations`` part that records a generation twice."""
    schema = TABLES[table]
    try:
        names = data.column_names
    except UnicodeDecodeError:  # a damaged footer: its column names are no longer text
        return data, "unreadable (a column name in its footer is damaged)"
    missing = [name for name in schema.names if name not in names]
    if missing:
        return data, f"not a {table} part (no column {missing[0]!r})"
    try:
        data = data.select(schema.names).cast(schema)
    except (pa.ArrowException, ValueError) as exc:
        return data, f"not a {table} part (columns of other types: {str(exc).splitlines()[0][:120]})"
    if table in ("stages", "growth") and data.num_rows != 1:
        return data, f"{data.num_rows} rows where a stage has one"
    if table == "generations" and len(set(data.column("generation").to_pylist())) != data.num_rows:
        return data, "a generation recorded twice"
    return data, None


def manifest_problem(doc: Any) -> str | None:
    """What makes ``doc`` no run manifest, in words, or None: the shapes the code reading a manifest relies on
    (a JSON object; ``sessions`` a list of objects; ``config`` an object whose ``arms`` is a list of objects)."""
    if not isinstance(doc, dict):
        return f"a JSON object is expected, this is a {type(doc).__name__}"
    sessions = doc.get("sessions", [])
    if not isinstance(sessions, list) or not all(isinstance(s, dict) for s in sessions):
        return "its 'sessions' must be a list of objects"
    if any(not isinstance(s.get("code") or {}, dict) or not isinstance(s.get("versions") or {}, dict)
           for s in sessions):
        return "a session's 'code' and 'versions' must be objects"
    config = doc.get("config", {})
    if not isinstance(config, dict):
        return "its 'config' must be an object"
    arms = config.get("arms", [])
    if not isinstance(arms, list) or not all(isinstance(a, dict) for a in arms):
        return "its 'config.arms' must be a list of objects"
    for key in ("code", "platform", "resolved_settings"):
        if doc.get(key) is not None and not isinstance(doc[key], dict):
            return f"its {key!r} must be an object"
    return None


def session_entry(started: str) -> dict[str, Any]:
    """One invocation of a run: when, from which code, on which machine (a resumed run has several)."""
    machine = platform_info()
    return {
        "started": started,
        "code": code_info(),
        "ncframe": versions().get("ncframe"),
        "versions": versions(),  # plugins and dependencies of this session: a resume may run other ones
        "plugin_sources": plugin_sources(),  # their files' digests: an edited plugin keeps its version number
        "processor": machine["processor"],
        "numpy_simd": machine["numpy_simd"],
        "blas": machine["blas"],
        "libc": machine["libc"],
        "cpu_flags": machine["cpu_flags"],
        "numerics_env": machine["numerics_env"],
    }


def plugin_sources() -> dict[str, str]:
    """Each plugin distribution's source digest as this process loaded it (ncframe's own is ``code.source``)."""
    from ..fingerprint import environment_fingerprint

    return {dist: info["source"] for dist, info in sorted(environment_fingerprint()["plugins"].items())}


def platform_info() -> dict[str, Any]:
    """The machine, including what may decide the last bits of a result on it.

    numpy's SIMD loops, OpenBLAS's kernels and the C library's maths variants are all chosen by
    CPU at run time; the racecar evaluation avoids the first two, not the third
    (docs/output-schema.md, "Determinism").
    """
    return {
        "python": sys.version.split()[0],
        "system": platform.platform(),
        "machine": platform.machine(),
        "processor": _processor(),
        "cpus": os.cpu_count(),
        "numpy_simd": _numpy_simd(),
        "blas": _numpy_blas(),
        "libc": " ".join(platform.libc_ver()).strip() or None,
        "cpu_flags": cpu_flags(),  # the features the kernels are picked by (numpy_simd can be narrowed by a variable)
        "numerics_env": numerics_env(),  # OPENBLAS_CORETYPE, NPY_DISABLE_CPU_FEATURES... where set
    }


def _processor() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _numpy_simd() -> list[str] | None:
    """The SIMD extensions numpy dispatches to on this CPU (``numpy.show_runtime``'s "found")."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # numpy's private module moved: record nothing rather than fail a run
        return None
    return sorted(name for name in __cpu_dispatch__ if __cpu_features__.get(name))


def _numpy_blas() -> str | None:
    try:
        import numpy

        blas = numpy.show_config(mode="dicts")["Build Dependencies"]["blas"]
        return f"{blas['name']} {blas['version']}"
    except Exception:  # build information is a nicety; its layout is numpy's, not ours
        return None


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")
