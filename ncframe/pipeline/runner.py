"""The pipeline driver: schedules stages on an executor and writes each as it finishes.

Every lineage's first unfinished stage starts; each finished stage brings its lineage's next
one (``Executor.run_chained``), so no worker waits for other lineages (fixed arms and evolvers
have one stage). Each stage's rows are written the moment it returns, so an
interrupted run loses only the stages in flight, and a resumed run picks up each lineage
after its last finished stage — with the same seeds, hence the same results.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from ..api import Executor, result_settings
from ..errors import ExecutorError, NcframeError
from ..plugins import get_simulator
from ..testing import probe_reproducible
from .config import PipelineConfig
from .dataset import MAIN_DEPENDENCIES, RunFolder, describe_code, now, part_name, session_entry
from .stage import StageOutput, StageTask, run_stage


@dataclass
class RunSummary:
    out: Path
    resumed: bool
    total_stages: int
    skipped: int
    ran: int
    wall_seconds: float
    stage_seconds: dict[str, list[float]] = field(default_factory=dict)


class Progress:
    """Stages done / running and an ETA: a live line on a terminal, periodic lines otherwise."""

    def __init__(self, total: int, done: int, stream: TextIO | None = None, interval: float = 10.0):
        self.stream = stream or sys.stderr
        self.live = bool(getattr(self.stream, "isatty", lambda: False)())
        self.total, self.done, self.start_done = total, done, done
        self.running = 0
        self.interval = interval
        self.started = time.monotonic()
        self.last = -1e9
        self.remaining_seconds: float | None = None
        self.remaining_at = 0.0

    def update(self, *, done: int | None = None, running: int | None = None, force: bool = False,
               remaining_seconds: float | None = None) -> None:
        """``remaining_seconds``: the wall time the unfinished stages are expected to need, when known."""
        if done is not None:
            self.done = done
        if running is not None:
            self.running = running
        if remaining_seconds is not None:
            self.remaining_seconds, self.remaining_at = remaining_seconds, time.monotonic()
        now_t = time.monotonic()
        if not (self.live or force or now_t - self.last >= self.interval):
            return
        self.last = now_t
        elapsed = now_t - self.started
        finished_here = self.done - self.start_done
        remaining = self.total - self.done
        if self.remaining_seconds is not None:  # from measured stage costs, counted down between stages
            eta = max(self.remaining_seconds - (now_t - self.remaining_at), 0.0)
        else:
            eta = elapsed / finished_here * remaining if finished_here else float("nan")
        eta_text = "--:--" if eta != eta else _clock(eta)
        line = (
            f"stages {self.done}/{self.total} done, {self.running} running, "
            f"elapsed {_clock(elapsed)}, ETA {eta_text}"
        )
        if self.live:
            self.stream.write("\r" + line.ljust(78))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        self.update(force=True)
        if self.live:
            self.stream.write("\n")


def _clock(seconds: float) -> str:
    seconds = int(seconds)
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def run_pipeline(
    config: PipelineConfig,
    out: Path,
    executor: Executor,
    *,
    fresh: bool = False,
    resume: bool | None = None,
    stream: TextIO | None = None,
    on_stage: Callable[[StageOutput], None] | None = None,
    then: Callable[[RunSummary], None] | None = None,
) -> RunSummary:
    """Run (or resume) ``config`` into ``out``; returns what was run and what was skipped. ``then`` (the report)
    runs with the folder still locked, so that no other run changes the folder while it is read."""
    folder = RunFolder(Path(out))
    err = stream or sys.stderr
    resumed = folder.check(config, fresh=fresh, resume=resume)  # nothing on disk changes before this passes
    previous = (folder.read_manifest() or {}) if resumed else {}
    total = sum(arm.stages * config.repeats for arm in config.arms)
    if resumed and previous.get("finished") and not folder.unusable_parts(config.config_hash) \
            and len(folder.finished()) == total:
        err.write(f"{out}: every stage of this run is finished; nothing to run\n")
        summary = RunSummary(Path(out), True, total, total, 0, 0.0)
        with folder.lock():
            folder.remove_temporaries()  # a report killed while writing left its temporaries in figures/, routes/
            if then is not None:
                then(summary)
        return summary
    # a simulator drawing from the global random state would make every stage irreproducible without a word
    probe_reproducible(get_simulator(config.task)(**config.simulator_settings), where=f"pipeline {config.name!r}")
    try:
        executor.start()  # an executor that cannot start (a cluster out of reach) fails here, before any change
    except NcframeError:
        raise
    except Exception as exc:  # a plugin's executor that did not say why in ncframe's terms
        raise ExecutorError(f"executor {executor.name!r} could not start: {type(exc).__name__}: {exc}; nothing in "
                            f"{out} was changed") from exc
    folder.check_writable()
    with folder.lock():  # one run per folder; checked again now that no other run can change it
        resumed = folder.check(config, fresh=fresh, resume=resume)
        previous = (folder.read_manifest() or {}) if resumed else {}
        summary = _run_locked(config, folder, executor, resumed, previous, fresh, stream, on_stage)
        if then is not None:
            then(summary)
        return summary


def _run_locked(config: PipelineConfig, folder: RunFolder, executor: Executor, resumed: bool, previous: dict,
                fresh: bool, stream: TextIO | None, on_stage: Callable[[StageOutput], None] | None) -> RunSummary:
    out, err = folder.root, stream or sys.stderr
    total = sum(arm.stages * config.repeats for arm in config.arms)
    planned = {part_name(arm.name, r, s) for arm in config.arms for r in range(config.repeats) for s in arm.step_numbers}
    for old, new, why in folder.prepare(fresh=fresh, config_hash=config.config_hash):
        then = "its stage runs again" if old.name in planned else "no stage of this run has that name"
        err.write(f"warning: {old.parent.name}/{old.name} ({why}) moved to {new}; {then}\n")
    if resumed and not previous:
        err.write(f"warning: {out} had no manifest.json; its stages were made by this config (their config_hash), "
                  "so the run resumes with a new manifest that does not record the earlier sessions\n")
    started = previous.get("started", now()) if resumed else now()
    extra = {"executor": executor.name, "executor_settings": executor.settings(),
             "resolved_settings": resolved_settings(config)}
    # each session's executor too: a run may be resumed on another one (the manifest's top level keeps the last)
    sessions = (list(previous.get("sessions") or []) if resumed else []) + [
        {**session_entry(now()), "executor": executor.name, "workers": _workers(executor),
         "resolved_settings": extra["resolved_settings"]}]  # a resume may run plugins with other defaults
    if resumed and previous:
        _warn_if_code_or_machine_changed(previous, sessions[-1], stream, used=_distributions(config))
        old = _without_speed(previous.get("resolved_settings"), config.speed_settings)
        new = _without_speed(extra["resolved_settings"], config.speed_settings)
        if old is not None and old != new:
            changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            err.write(f"warning: the defaults the components filled in changed since the last session ({', '.join(changed)}"
                      " in resolved_settings: a plugin or ncframe version with other defaults); stages run from here on "
                      "use the new ones. Use --fresh for a run made with one set of settings.\n")
    folder.write_manifest(config, started=started, finished=None, extra=extra, sessions=sessions)

    finished = folder.finished()
    skipped = len(finished)
    progress = Progress(total, skipped, stream)
    costs = folder.stage_seconds()  # (arm, step) -> wall seconds of its finished stages, this session's included
    workers = _workers(executor)
    begin = time.monotonic()
    ran = 0
    stage_seconds: dict[str, list[float]] = {}
    first = _first_unfinished(config, finished)
    in_flight = len(first)

    next_stages: dict[tuple[str, int, int], list[StageTask]] = {}  # of each stage written, until followed

    def follow(output: StageOutput) -> list[StageTask]:
        """The stages this one's network starts, now that it is written (see :func:`_follow_ups`), once."""
        if not isinstance(output, StageOutput):
            return []  # refused in the loop below
        if output.task_key not in finished:  # the next stage starts from this one's network, written when yielded
            raise ExecutorError(f"executor {executor.name!r} called follow(result) before yielding the result of "
                                f"stage {part_name(*output.task_key)}: yield a result first, then follow it; {KEPT}")
        return next_stages.pop(output.task_key, [])  # followed again: never submit a lineage's next stage twice

    progress.update(running=min(in_flight, workers), force=True,
                    remaining_seconds=_remaining_seconds(config, finished, costs, workers))
    for output in _checked(executor, first, follow):
        arm, repeat, step = output.task_key
        folder.write_stage(arm, repeat, step, {
            "stages": output.stages, "generations": output.generations, "growth": output.growth,
        })
        finished[output.task_key] = output.stages[0]["network_json"]
        stage_seconds.setdefault(arm, []).append(output.stages[0]["wall_seconds"])
        costs.setdefault((arm, step), []).append(output.stages[0]["wall_seconds"])
        ran += 1
        next_stages[output.task_key] = _follow_ups(config, finished, output.task_key)
        in_flight += len(next_stages[output.task_key]) - 1  # what follow() hands the executor next
        workers = _workers(executor)  # a cluster's workers may have come or gone
        if on_stage is not None:
            on_stage(output)
        progress.update(done=len(finished), running=min(in_flight, workers),
                        remaining_seconds=_remaining_seconds(config, finished, costs, workers))
    progress.close()
    missing = sorted(planned - {part_name(*key) for key in finished})
    if missing:  # the executor's iterator ended early: the run is not finished, whatever it says
        raise ExecutorError(f"executor {executor.name!r} ended without the results of {len(missing)} stage(s) "
                            f"({', '.join(missing[:5])}{', ...' if len(missing) > 5 else ''}): run(fn, items) must "
                            f"yield one result per item; {KEPT}")
    folder.write_manifest(config, started=started, finished=now(), extra=extra, sessions=sessions)
    return RunSummary(Path(out), resumed, total, skipped, ran, time.monotonic() - begin, stage_seconds)


KEPT = "the stages written so far are kept, and the same command resumes"


def _checked(executor: Executor, first: list[StageTask],
             follow: Callable[[StageOutput], list[StageTask]]) -> Iterator[StageOutput]:
    """The executor's results, each checked before it is written: an executor (a plugin's, say) that raises
    something other than an ncframe error, yields something else than run_stage's output, or yields a stage twice
    is stopped with an error naming it, instead of a traceback from inside ncframe or a lineage run twice over."""
    who = f"executor {executor.name!r}"
    written: set[tuple[str, int, int]] = set()
    outputs = None
    try:
        outputs = iter(executor.run_chained(run_stage, first, follow))
        while True:
            try:
                output = next(outputs)
            except StopIteration:
                return
            if not isinstance(output, StageOutput):
                raise ExecutorError(f"{who} yielded a {type(output).__name__}, not what run_stage returned: "
                                    f"run(fn, items) must yield fn(item) unchanged, once per item; {KEPT}")
            if output.task_key in written:
                raise ExecutorError(f"{who} yielded stage {part_name(*output.task_key)} twice: each item must be "
                                    f"run and yielded exactly once; {KEPT}")
            written.add(output.task_key)
            yield output
    except NcframeError:
        raise
    except Exception as exc:
        raise ExecutorError(f"{who} failed: {type(exc).__name__}: {exc}; {KEPT}") from exc
    finally:  # stopped early (an error while writing, Ctrl-C): the executor's own clean-up runs now
        close = getattr(outputs, "close", None)
        if close is not None:
            close()


def _without_speed(resolved: Any, speed_settings: tuple[str, ...]) -> Any:
    """``resolved_settings`` less the simulator's speed settings (a thread count is no default that changed)."""
    if not isinstance(resolved, dict) or not isinstance(resolved.get("simulator"), dict):
        return resolved
    return {**resolved, "simulator": result_settings(resolved["simulator"], speed_settings)}


def resolved_settings(config: PipelineConfig) -> dict[str, Any]:
    """Every component's ``settings()``, defaults filled in: what ran, beyond the keys the file gave."""
    from ..plugins import get_growth_strategy, get_simulator, get_trainer
    from ..storage import json_text

    def plain(obj: Any) -> Any:
        return json.loads(json_text(obj.settings()))

    return {
        "simulator": plain(get_simulator(config.task)(**config.simulator_settings)),
        "trainer": plain(get_trainer(config.trainer)(**config.trainer_settings)),
        "strategies": {arm.name: plain(get_growth_strategy(arm.strategy)(**arm.strategy_settings))
                       for arm in config.arms if arm.strategy},
    }


def _distributions(config: PipelineConfig) -> set[str]:
    """The distributions providing the run's simulator, trainer and growth strategies."""
    from ..plugins import distributions

    return distributions([("simulator", config.task), ("trainer", config.trainer)]
                         + [("growth_strategy", arm.strategy) for arm in config.arms])


def _warn_if_code_or_machine_changed(previous: dict, current: dict, stream: TextIO | None,
                                     used: set[str] = frozenset()) -> None:
    """Say so when a run is resumed from other code or on another machine.

    Its stages then may not equal an uninterrupted run's (docs/output-schema.md, "Determinism");
    the manifest's ``sessions`` keep every invocation, so the dataset still says what made it.
    """
    if not previous.get("sessions"):
        (stream or sys.stderr).write(
            "warning: resuming a run whose manifest does not say which code made it (written before manifests recorded "
            "their code); if the code changed since, its stages and the new ones may differ in the last "
            "bits. Use --fresh for a run made by one code version.\n"
        )
        return
    earlier = previous["sessions"][-1]
    changes = []
    old_code, new_code = earlier.get("code") or {}, current["code"]
    old_commit, new_commit = old_code.get("commit"), new_code["commit"]
    old_source, new_source = old_code.get("source"), new_code.get("source")
    if old_commit and new_commit and old_commit != new_commit:
        changes.append(f"ncframe commit {old_commit[:12]} -> {new_commit[:12]}")
    elif old_source and new_source:  # the digest of the files themselves: uncommitted edits, or an install
        if old_source != new_source:
            changes.append(f"ncframe {describe_code(old_code)} -> {describe_code(new_code)}, source files "
                           f"{old_source} -> {new_source}")
    elif old_code.get("dirty") or new_code["dirty"]:  # same commit, but uncommitted edits on one side
        changes.append(f"ncframe commit {str(new_commit)[:12]} with uncommitted changes")
    for key in ("processor", "numpy_simd", "blas", "libc", "cpu_flags", "numerics_env"):  # older sessions: fewer
        if earlier.get(key) is not None and current[key] is not None and earlier[key] != current[key]:
            changes.append(f"{key} {earlier[key]} -> {current[key]}")
    old_sources, new_sources = earlier.get("plugin_sources") or {}, current.get("plugin_sources") or {}
    for dist in sorted(used & set(old_sources) & set(new_sources)):  # older sessions recorded none
        if old_sources[dist] != new_sources[dist]:
            changes.append(f"{dist}'s source files {old_sources[dist]} -> {new_sources[dist]}")
    old_versions, new_versions = earlier.get("versions") or {}, current.get("versions") or {}
    if old_versions:  # sessions recorded before versions were have none to compare
        for dist in sorted(set(old_versions) | set(new_versions)):
            if dist in MAIN_DEPENDENCIES and dist not in old_versions:
                continue  # a dependency sessions began to record later (llvmlite), not a new one
            if dist != "ncframe" and old_versions.get(dist) != new_versions.get(dist):
                changes.append(f"{dist} {old_versions.get(dist) or '(absent)'} -> {new_versions.get(dist) or '(absent)'}")
    if changes:
        (stream or sys.stderr).write(
            "warning: resuming a run on other code or another machine than its last session's (" + "; ".join(changes)
            + "). Stages run from here on may differ from an uninterrupted run's: in the last bits for the GA's, "
            "entirely for an evolver's such as NEAT's, whose selection amplifies them; the manifest's `sessions` "
            "record both. "
            "Use --fresh for a run made by one code version on one machine.\n"
        )


def _follow_ups(config: PipelineConfig, finished: dict, key: tuple[str, int, int]) -> list[StageTask]:
    """The stages that can start now that ``key`` is finished: its lineage's next unfinished step, and
    the first step of every lineage that starts from this arm's network (``start_from``) if that step
    has not finished. A stage rerun because its parts were unreadable may have finished stages after
    it: they are skipped (and a start_from lineage past its first step never waited for this one)."""
    arm, repeat, step = key
    out = []
    for other in config.arms:
        if other.name == arm:
            later = [s for s in other.step_numbers if s > step]
        elif other.start_from == arm:
            later = [other.step_numbers[0]]
        else:
            continue
        for nxt in later:
            if (other.name, repeat, nxt) not in finished:
                out.append(StageTask(config, other.name, repeat, nxt, _previous_network(config, finished,
                                                                                       other.name, repeat, nxt)))
                break
    return out


def _previous_network(config: PipelineConfig, finished: dict, arm: str, repeat: int, step: int) -> str | None:
    """JSON of the network stage (arm, repeat, step) grows from; None when that stage has not finished (or at
    step 0 of a lineage that trains its own start)."""
    this = config.arm(arm)
    if step == 0:
        return None
    if step == this.step_numbers[0]:  # step 1 of a lineage whose step 0 is another arm's stage
        return finished.get((this.start_from, repeat, 0))
    return finished.get((arm, repeat, step - 1))


def _first_unfinished(config: PipelineConfig, finished: dict[tuple[str, int, int], str]) -> list[StageTask]:
    """The first unfinished stage of every lineage (its previous stage is done); long arms first.

    Each finished stage then brings its lineage's next one (``run_chained``), so no worker waits
    for other lineages to catch up; a lineage whose step 0 is another arm's stage (``start_from``)
    starts when that stage finishes.
    """
    tasks = []
    for arm in config.arms:
        for repeat in range(config.repeats):
            for step in arm.step_numbers:
                if (arm.name, repeat, step) in finished:
                    continue
                previous = _previous_network(config, finished, arm.name, repeat, step)
                if step == 0 or previous is not None:  # else the stage it grows from brings it (follow-ups)
                    tasks.append(StageTask(config, arm.name, repeat, step, previous))
                break
    # Evolvers spend a whole lineage's budget in one stage, and growth lineages have several stages
    # in a row: start both before the single-stage fixed arms, which fill the gaps at the end; a fixed
    # arm that growth lineages start from (start_from) goes first, since they wait for it.
    sources = {arm.start_from for arm in config.arms if arm.start_from}

    def order(task: StageTask) -> int:
        arm = config.arm(task.arm)
        if arm.name in sources:
            return 0
        return 1 if arm.kind == "evolver" or arm.stages > 1 else 2

    tasks.sort(key=order)
    return tasks


def _remaining_seconds(config: PipelineConfig, finished: dict, costs: dict[tuple[str, int], list[float]],
                       workers: int) -> float | None:
    """Wall time the unfinished stages should need; None until a cost is known.

    Each stage is priced at the median measured cost of its arm and step, else of its arm, else of
    all stages (costs differ tenfold between arms: a NEAT run is a whole lineage, so counting stages
    misleads). The total is spread over the workers, but never below the longest lineage still
    to run, whose stages follow one another (a ``start_from`` lineage counted with its source stage).
    """
    if not costs:
        return None
    overall = statistics.median(c for values in costs.values() for c in values)
    work = longest = 0.0
    for arm in config.arms:
        of_arm = [c for (name, _), values in costs.items() if name == arm.name for c in values]
        price = {step: statistics.median(costs.get((arm.name, step)) or of_arm or [overall])
                 for step in arm.step_numbers}
        for repeat in range(config.repeats):
            chain = sum(price[step] for step in arm.step_numbers if (arm.name, repeat, step) not in finished)
            work += chain
            source = config.arm(arm.start_from) if arm.start_from else None
            if source is not None and (source.name, repeat, 0) not in finished:
                source_price = costs.get((source.name, 0)) or [overall]
                chain += statistics.median(source_price)  # already in `work` through the source arm
            longest = max(longest, chain)
    return max(work / max(workers, 1), longest)


def _workers(executor: Executor) -> int:
    try:
        return max(1, int(executor.capacity()))
    except Exception:  # a plugin's count is a nicety for the progress line, never a reason to stop a run
        return 1
