"""``ncframe run``: train one network, one growth lineage, or one topology-evolver (NEAT) run.

Everything is looked up and validated before any training starts (task, topology, trainer
settings, strategy, output folder), so a bad command costs nothing and writes nothing.
Every output file is written atomically; a lineage writes each stage as soon as it is done.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click
import pyarrow as pa
import pyarrow.parquet as pq

from ..api import (
    GenerationRecord,
    GrowthResult,
    GrowthStrategy,
    Simulator,
    TopologyEvolver,
    Trainer,
    TrainingResult,
    check_training_result,
    json_compatible,
    result_settings,
)
from ..errors import ConfigError, NcframeError, PluginError, PluginResultError, failure_text, plugin_frame
from . import out_folder, terminate_unwinds
from ..lineage import Stage, run_lineage
from ..atomic import atomic_write_text, check_writable_folder, remove_temporaries
from ..folderlock import LOCK, folder_lock
from .progress import Progress
from ..network import Network
from ..pipeline.config import MAX_STEPS  # the same bound as a pipeline arm's steps
from ..pipeline.dataset import MANIFEST, RUN_SUMMARY
from ..plugins import construct, get_growth_strategy, get_simulator, get_trainer
from ..testing import probe_reproducible
from ..storage import detail_means, evaluation_rows, history_rows, json_text, write_rows
from ..topologies import load_topology

# a topology evolver's default budget: NEAT's XOR protocol, 100 generations of 150 plus the champion's final episode
DEFAULT_EVALUATIONS = 15_001
DEFAULT_STEPS = 3  # the paper's lineages: start network plus three growth steps
MAX_SEED = 2**63 - 1  # seeds are stored in int64 Parquet columns
OVERWRITTEN = ".overwritten"  # OUT/.overwritten/: an earlier run's outputs while --overwrite runs


# ------------------------------------------------------------------ the plan
@dataclass
class Plan:
    """Everything resolved and checked before training starts."""

    task: str
    simulator: Simulator
    seed: int
    out: Path
    topology: str | None = None
    network: Network | None = None
    trainer: Trainer | None = None
    strategy_name: str | None = None
    strategy: GrowthStrategy | TopologyEvolver | None = None
    steps: int = 0
    evaluations: int | None = None
    warm_start: bool = False
    backup: Path | None = None  # with --overwrite: the earlier run's outputs, kept until this run succeeds
    start_step: int = 0  # with --resume: the first stage of the lineage not finished yet
    finished_rows: list[dict[str, Any]] = field(default_factory=list)  # with --resume: the finished stages' rows

    @property
    def outputs(self) -> list[Path]:
        return [self.out / name for name in RUN_OUTPUTS]

    @property
    def mode(self) -> str:
        if isinstance(self.strategy, TopologyEvolver):
            return "evolve"
        return "lineage" if self.strategy is not None else "train"

    def describe(self) -> str:
        """The plugins this run uses, for an error message."""
        parts = [f"task {self.task!r}"]
        if self.trainer is not None:
            parts.append(f"trainer {self.trainer.name!r}")
        if self.strategy_name is not None:
            parts.append(f"strategy {self.strategy_name!r}")
        return ", ".join(parts)


def make_plan(
    *,
    task: str,
    topology: str | None,
    trainer_name: str,
    generations: int | None,
    population: int | None,
    seed: int,
    out: Path | None,
    strategy: str | None,
    steps: int | None,
    evaluations: int | None,
    overwrite: bool,
    warm_start: bool = False,
    trainer_settings: dict[str, Any] | None = None,
    simulator_settings: dict[str, Any] | None = None,
    strategy_settings: dict[str, Any] | None = None,
) -> Plan:
    """Resolve names, build every object and check the output folder; raise before any work."""
    simulator = construct(get_simulator(task), simulator_settings or {}, f"simulator {task!r}")
    simulator.check_counts()
    probe_reproducible(simulator, where=f"--task {task}")  # a simulator drawing from the global random state
    if not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"--seed must be an integer from 0 to {MAX_SEED} (it is stored as a 64-bit integer), "
                          f"got {seed}")
    strategy_obj: GrowthStrategy | TopologyEvolver | None = None
    if strategy is not None:
        strategy_obj = construct(get_growth_strategy(strategy), strategy_settings or {}, f"growth strategy {strategy!r}")
    elif strategy_settings:
        raise ConfigError("--strategy-setting needs --strategy NAME (the growth strategy or topology evolver it sets)")
    if isinstance(strategy_obj, TopologyEvolver):
        given = [flag for flag, value in (("--topology", topology), ("--generations", generations),
                                          ("--population", population), ("--steps", steps),
                                          ("--warm-start", warm_start or None),
                                          ("--trainer-setting", trainer_settings or None)) if value is not None]
        if given:
            raise ConfigError(
                f"strategy {strategy!r} is a topology evolver (it builds its own networks); "
                f"{', '.join(given)} {'does' if len(given) == 1 else 'do'} not apply to it: give --evaluations "
                "instead, and its own settings as --strategy-setting KEY=VALUE (e.g. population=150)"
            )
        evaluations = DEFAULT_EVALUATIONS if evaluations is None else evaluations
        if evaluations < 1:
            raise ConfigError(f"--evaluations must be a positive integer, got {evaluations}")
        check_budget = getattr(strategy_obj, "check_budget", None)
        if check_budget is not None:  # e.g. NEAT refuses a budget below one generation
            check_budget(evaluations)
        out = out or Path("runs") / f"{task}-{strategy}-seed{seed}"
        plan = Plan(task, simulator, seed, out, strategy_name=strategy,
                    strategy=strategy_obj, evaluations=evaluations)
    else:
        if evaluations is not None:
            raise ConfigError("--evaluations applies to topology evolvers (e.g. --strategy neat) only")
        if steps is not None and strategy_obj is None:
            raise ConfigError("--steps needs --strategy NAME (the growth strategy that makes each step)")
        if steps is not None and not 0 <= steps <= MAX_STEPS:
            raise ConfigError(f"--steps must be an integer from 0 to {MAX_STEPS:,} (every step is a stage), got {steps}")
        network = load_topology(topology or "start")
        settings = dict(trainer_settings or {})
        flags = {k: v for k, v in (("generations", generations), ("population", population)) if v is not None}
        twice = sorted(set(flags) & set(settings))
        if twice:
            raise ConfigError(f"{twice[0]} is given twice, as --{twice[0]} and as --trainer-setting {twice[0]}=...; "
                              "give it once")
        settings.update(flags)
        trainer = construct(get_trainer(trainer_name), settings, f"trainer {trainer_name!r}")
        try:
            trainer.check_network(network, simulator)
        except NcframeError as exc:
            if topology is None:  # the default is the racecar's starting network
                raise ConfigError(f"{exc}. The default --topology start is the racecar's starting network; give "
                                  f"--topology FILE.json with a network for task {task!r}") from None
            raise ConfigError(f"--topology {topology}: {exc}") from None
        topology = topology or "start"
        label = Path(topology).stem if topology.endswith(".json") else topology
        if strategy_obj is None:
            out = out or Path("runs") / f"{task}-{label}-seed{seed}"
            n_steps = 0
        else:
            n_steps = DEFAULT_STEPS if steps is None else steps
            out = out or Path("runs") / f"{task}-{label}-{strategy}-seed{seed}"
        plan = Plan(task, simulator, seed, out, topology=topology, network=network, trainer=trainer,
                    strategy_name=strategy, strategy=strategy_obj, steps=n_steps, warm_start=warm_start)
    return plan


# What `ncframe run` writes, a single network's files and a lineage's: --overwrite sets all of them aside, so
# that a run of one kind over a folder of the other leaves none of the earlier run's files behind.
RUN_OUTPUTS = ("network.json", "history.parquet", "final_evaluation.parquet", "summary.json",
               "networks", "history", "final_evaluation", "stages", "plan.json")
PLAN = "plan.json"  # a lineage's resolved plan, written before its first stage: what --resume compares


def check_out(out: Path) -> None:
    """Refuse an --out that is a file or holds an ``ncframe pipeline`` run (before anything is created)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a folder; choose another --out")
    real = out.resolve()  # `..` and symbolic links resolved: the folder that would really be written
    for folder in (real, *real.parents):  # a pipeline run's folder, or one inside it (DIR/stages...)
        if (folder / MANIFEST).exists():
            where = "holds an" if folder == real else f"is inside {folder}, an"
            raise ConfigError(f"--out {out} {where} `ncframe pipeline` run ({MANIFEST}); `ncframe run` never writes "
                              "into one, --overwrite or not: choose another --out")


def _prepare_out(plan: Plan, overwrite: bool) -> None:
    """Set an earlier run's outputs aside (``--overwrite``) or refuse them; :func:`check_out` has passed."""
    existing = [p for p in plan.outputs if p.exists()]
    if existing and not overwrite:
        names = ", ".join(p.name for p in existing)
        raise ConfigError(
            f"{plan.out} already holds outputs of a run ({names}); pass --overwrite to replace them"
            + (", --resume to go on with the lineage there (the same options)" if plan.mode == "lineage" else "")
            + ", or choose another --out"
        )
    check_writable_folder(plan.out)
    if existing:  # only our own output names, and only with --overwrite: kept aside until this run succeeds
        backup = plan.out / OVERWRITTEN
        if backup.exists():
            raise ConfigError(
                f"{backup} holds the outputs of an earlier run that a killed --overwrite run set aside; "
                f"{plan.out} holds what the killed run wrote. Delete those and move these back, or delete "
                f"{backup}, before overwriting again"
            )
        backup.mkdir()
        moved: list[Path] = []
        try:
            for path in existing:
                os.replace(path, backup / path.name)
                moved.append(path)
        except BaseException as exc:  # interrupted or refused while setting aside: put back only what moved
            for done in reversed(moved):
                os.replace(backup / done.name, done)
            backup.rmdir()
            if isinstance(exc, OSError):
                raise ConfigError(f"--overwrite: cannot set {path} aside into {backup} ({exc.strerror or exc}); "
                                  f"nothing in {plan.out} was changed: make it writable, or choose another --out") from None
            raise
        plan.backup = backup


def plan_record(plan: Plan) -> dict[str, Any]:
    """Everything that decides a lineage's stages, resolved (defaults filled in): what --resume must find again."""
    assert plan.network is not None and plan.trainer is not None and plan.strategy is not None
    return _jsonable({
        "task": plan.task, "simulator_settings": plan.simulator.settings(), "seed": plan.seed,
        "topology": plan.topology, "network": plan.network.to_dict(), "warm_start": plan.warm_start,
        "trainer": plan.trainer.name, "trainer_settings": plan.trainer.settings(),
        "strategy": plan.strategy_name, "strategy_settings": plan.strategy.settings(), "steps": plan.steps,
    })


MADE_BY = "made_by"  # plan.json's record of the code that started the lineage: compared, but not refused


def made_by(plan: Plan) -> dict[str, Any]:
    """The source digests of ncframe and of the plugins this plan uses, in this process."""
    from ..fingerprint import NCFRAME_SOURCE
    from ..pipeline.dataset import plugin_sources
    from ..plugins import distributions

    used = distributions([("simulator", plan.task), ("growth_strategy", plan.strategy_name),
                          ("trainer", plan.trainer.name if plan.trainer else None)])
    return {"ncframe": NCFRAME_SOURCE, **{d: v for d, v in plugin_sources().items() if d in used}}


def _reported(record: Any, who: str) -> GenerationRecord:
    """What a plugin passed to its ``progress`` callback, which must be a GenerationRecord (it is read here)."""
    if not isinstance(record, GenerationRecord):
        raise PluginResultError(f"{who} called progress with a {type(record).__name__}, not an "
                                "ncframe.api.GenerationRecord (one per generation, as in its history)")
    return record


def _identity(record: dict[str, Any], simulator: Any) -> dict[str, Any]:
    """What a plan must keep to be resumed: all but its number of steps (which may grow) and the simulator's
    speed settings (api.Simulator.speed_settings: a thread count changes no result)."""
    out = {k: v for k, v in record.items() if k != "steps"}
    if isinstance(out.get("simulator_settings"), dict):
        out["simulator_settings"] = result_settings(out["simulator_settings"], simulator.speed_settings)
    return out


def _differences(before: dict[str, Any], now: dict[str, Any], prefix: str = "") -> list[str]:
    """``key: then -> now`` for every entry that differs, nested settings by their own keys."""
    out = []
    for key in sorted(set(before) | set(now)):
        a, b = before.get(key), now.get(key)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict) and key != "network":
            out += _differences(a, b, f"{prefix}{key}.")
        else:
            shown = (lambda v: "(a network)" if key == "network" else json.dumps(v))
            out.append(f"{prefix}{key}: {shown(a)} then, {shown(b)} now")
    return out


def _stage_finished(out: Path, step: int) -> dict[str, Any] | None:
    """Stage ``step``'s ``stages`` row when every file of the stage reads back (its mark is written last), else
    None: such a stage runs again."""
    name = f"stage-{step:02d}"
    try:
        row = pq.read_table(out / "stages" / f"{name}.parquet").to_pylist()[0]
        for table in ("history", "final_evaluation"):
            pq.read_table(out / table / f"{name}.parquet")
        Network.load(out / "networks" / f"{name}.json")
    except (OSError, pa.ArrowException, IndexError, NcframeError):
        return None
    return row


def _prepare_resume(plan: Plan) -> None:
    """With --resume: find the lineage's finished stages in --out and go on after the last of them.

    Refused unless --out holds a lineage started with this plan (its plan.json; the number of steps may grow):
    stage k's seeds are pure functions of the run's seed and k, so the resumed stages are the ones an
    uninterrupted run makes."""
    if plan.mode != "lineage":
        raise ConfigError("--resume continues a growth lineage (--strategy NAME with a growth strategy); a single "
                          "network or a topology evolver's run is not resumed, run it again with --overwrite")
    if (plan.out / OVERWRITTEN).exists():
        raise ConfigError(f"--resume: {plan.out / OVERWRITTEN} holds the outputs a killed --overwrite run set aside, "
                          f"and {plan.out} what that run wrote. Delete {OVERWRITTEN} to go on with the new lineage "
                          "(then --resume), or move its contents back to keep the old one")
    path = plan.out / PLAN
    if not path.is_file():
        raise ConfigError(f"--resume: {plan.out} holds no {PLAN}, so no lineage of this ncframe was started there "
                          "(or it was started before runs recorded their plan); run with --overwrite to start the "
                          "lineage again, or choose another --out")
    try:
        before = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--resume: {path} is unreadable ({exc}); run with --overwrite to start again") from None
    if not isinstance(before, dict):
        raise ConfigError(f"--resume: {path} is not a plan (a JSON object); run with --overwrite to start again")
    earlier_code = before.pop(MADE_BY, None)
    now_plan = plan_record(plan)
    differing = _differences(_identity(before, plan.simulator), _identity(now_plan, plan.simulator))
    if differing:
        raise ConfigError(f"--resume: {plan.out} holds a lineage of another plan ({'; '.join(differing)}); give the "
                          "same options as the run that started it, or --overwrite to replace it")
    remove_temporaries(plan.out, *(plan.out / name for name in ("networks", "history", "final_evaluation", "stages")))
    rows = []  # the finished stages, in order, up to the first that is not (the lineage may have had more steps)
    for step in range(max(plan.steps, int(before.get("steps") or 0)) + 1):
        row = _stage_finished(plan.out, step)
        if row is None:
            break
        rows.append(row)
    if before.get("steps") != plan.steps:  # more steps (or fewer, down to those already finished)
        if plan.steps + 1 < len(rows):
            raise ConfigError(f"--resume: {plan.out} holds {len(rows)} finished stages, more than --steps {plan.steps} "
                              f"asks for; give --steps {len(rows) - 1} or more")
        atomic_write_text(path, json.dumps({**now_plan, MADE_BY: earlier_code}, indent=2, sort_keys=True) + "\n")
    now = made_by(plan)
    if earlier_code is not None and earlier_code != now:
        changed = ", ".join(f"{k} {earlier_code.get(k)} -> {now.get(k)}" for k in sorted(set(earlier_code) | set(now))
                            if earlier_code.get(k) != now.get(k))
        click.echo(f"warning: resuming a lineage started by other code (source files of {changed}); stages run from "
                   "here on may differ from an uninterrupted run (in the last bits, which later selection can amplify). "
                   "Use --overwrite for a lineage made by one code version.", err=True)
    plan.start_step, plan.finished_rows = len(rows), rows
    if rows:  # growth goes on from the trained network of the last finished stage
        plan.network = Network.load(plan.out / "networks" / f"stage-{len(rows) - 1:02d}.json")


def _summary_if_finished(plan: Plan) -> dict[str, Any] | None:
    """A finished lineage's own summary.json, left as it is (nothing to resume); None when there is more to do."""
    if plan.start_step <= plan.steps:
        return None
    try:
        summary = json.loads((plan.out / RUN_SUMMARY).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None  # finished but its summary is missing or cut short: written again from the stages
    if not isinstance(summary, dict) or len(summary.get("stages") or []) != plan.steps + 1:
        return None
    click.echo(f"the lineage in {plan.out} is finished: nothing to resume", err=True)
    return summary


def _finished_stage_summary(row: dict[str, Any]) -> dict[str, Any]:
    """A stage's summary as the run that finished it wrote it, from its ``stages`` row."""
    keys = ("stage", "final_fitness", "final_fitness_sd", "training_best_fitness", "evaluations", "generations",
            "hidden", "connections", "accepted")
    out = {k: row.get(k) for k in keys}
    out["growth"] = json.loads(row["growth"]) if row.get("growth") else None
    out.update({k: v for k, v in row.items() if k.startswith("final_") and k not in out})
    return _jsonable(out)


@contextmanager
def _removed_if_left_empty(out: Path, created: bool) -> Iterator[None]:
    """A folder this command created is removed again when the run fails before writing anything into it
    (a refused network, a trainer's refusal): a refused command leaves nothing behind."""
    try:
        yield
    except BaseException:
        if created and {p.name for p in out.iterdir()} <= {LOCK}:
            (out / LOCK).unlink(missing_ok=True)
            out.rmdir()
        raise


def _finish_overwrite(plan: Plan, succeeded: bool) -> None:
    """Drop the earlier outputs after a successful run; after a failed one, put them back in place."""
    if plan.backup is None:
        return
    if succeeded:
        shutil.rmtree(plan.backup)
        return
    for path in plan.outputs:
        if path.exists():
            shutil.rmtree(path) if path.is_dir() else path.unlink()
    for kept in plan.backup.iterdir():
        os.replace(kept, plan.out / kept.name)
    plan.backup.rmdir()
    click.echo(f"the run did not finish; the earlier outputs in {plan.out} are back in place", err=True)


# ------------------------------------------------------------------ summaries and files
STAGE_TYPES = {"accepted": pa.bool_(), "growth": pa.string()}  # null at stage 0, typed in every part file


def stage_summary(step: int, result: TrainingResult, growth: GrowthResult | None = None) -> dict[str, Any]:
    """The one-row record of a trained network: fitness, cost, size, growth record."""
    network = result.network
    return {
        "stage": step,
        "final_fitness": result.final_fitness,
        "final_fitness_sd": float(result.final_evaluation.fitness.std()),
        "training_best_fitness": result.training_best_fitness,
        "evaluations": result.evaluations,
        "generations": len(result.history),
        "hidden": len(network.hidden),
        "connections": len(network.enabled_connections),
        "accepted": None if growth is None else bool(growth.accepted),
        "growth": None if growth is None else growth.record,
        **detail_means(result.final_evaluation),
    }


def run_summary(result: TrainingResult) -> dict[str, Any]:
    """:func:`stage_summary` of a run that is not part of a lineage (no stage, no growth)."""
    row = stage_summary(0, result)
    for key in ("stage", "accepted", "growth"):
        del row[key]
    return row


def write_single(out: Path, result: TrainingResult, constants: dict[str, Any]) -> None:
    result.network.save(out / "network.json")
    write_rows(history_rows(result.history, **constants), out / "history.parquet")
    write_rows(evaluation_rows(result.final_evaluation, **constants), out / "final_evaluation.parquet")


def write_stage(out: Path, stage: Stage, constants: dict[str, Any]) -> None:
    """A finished stage's four files; the ``stages`` row is written last, so it marks a complete stage."""
    name = f"stage-{stage.step:02d}"
    keys = {**constants, "stage": stage.step}
    stage.network.save(out / "networks" / f"{name}.json")
    write_rows(history_rows(stage.result.history, **keys), out / "history" / f"{name}.parquet")
    write_rows(evaluation_rows(stage.result.final_evaluation, **keys), out / "final_evaluation" / f"{name}.parquet")
    row = {**constants, **stage_summary(stage.step, stage.result, stage.growth)}
    row["growth"] = json_text(_jsonable(row["growth"]))
    row["network"] = stage.network.to_json(indent=None)
    write_rows([row], out / "stages" / f"{name}.parquet", types=STAGE_TYPES)


def solved_of(result: TrainingResult) -> bool | None:
    """``extra["solved"]`` when the evolver reports it, else all final episodes' ``solved`` detail."""
    if "solved" in result.extra:
        return bool(result.extra["solved"])
    solved = result.final_evaluation.details.get("solved")
    return None if solved is None else bool(all(solved))


def _jsonable(value: Any) -> Any:
    """Plain JSON values; NaN and infinities become None (null), as in a pipeline's records: strict JSON has no
    such numbers, and summary.json must parse anywhere."""
    return json.loads(json_text(json_compatible(value, non_finite_as_none=True))) if value is not None else None


# ------------------------------------------------------------------ execution
def execute(plan: Plan, *, quiet: bool = False) -> dict[str, Any]:
    """Run the plan, write its files, and return the summary (also written to summary.json)."""
    started = time.monotonic()
    constants = {"task": plan.task, "seed": plan.seed}
    summary: dict[str, Any] = {"task": plan.task, "seed": plan.seed, "mode": plan.mode, "out": str(plan.out),
                               "simulator_settings": _jsonable(plan.simulator.settings())}
    if plan.mode == "evolve":
        assert isinstance(plan.strategy, TopologyEvolver) and plan.evaluations is not None
        with Progress(plan.evaluations, f"{plan.strategy_name} on {plan.task}", quiet=quiet) as bar:
            def on_generation(record: GenerationRecord) -> None:
                record = _reported(record, f"strategy {plan.strategy_name!r}")
                bar.advance(record.evaluations - bar.done, f"gen {record.generation} best {record.best:.3f}")

            result = check_training_result(
                plan.strategy.evolve(plan.simulator, seed=plan.seed, max_evaluations=plan.evaluations,
                                     progress=on_generation), f"strategy {plan.strategy_name!r}")
        constants["strategy"] = plan.strategy_name
        write_single(plan.out, result, constants)
        summary.update(
            strategy=plan.strategy_name,
            strategy_settings=_jsonable(plan.strategy.settings()),
            solved=solved_of(result),
            hidden_neurons=len(result.network.hidden),
            **run_summary(result),
            extra=_jsonable({k: v for k, v in result.extra.items() if k != "final_details"}),
        )
    else:
        assert plan.trainer is not None and plan.network is not None
        generations = getattr(plan.trainer, "generations", None)
        per_stage = (generations + 1) if isinstance(generations, int) else 1
        total = per_stage * max(1, plan.steps + 1 - plan.start_step)
        summary.update(topology=plan.topology, trainer=plan.trainer.name, warm_start=plan.warm_start,
                       trainer_settings=_jsonable(plan.trainer.settings()))
        constants["topology"] = plan.topology
        assert plan.topology is not None
        label = Path(plan.topology).stem if plan.topology.endswith(".json") else plan.topology
        with Progress(total, f"{plan.task}/{label}", quiet=quiet) as bar:
            if plan.mode == "train":
                def on_generation(record: GenerationRecord) -> None:
                    record = _reported(record, f"trainer {plan.trainer.name!r}")
                    bar.advance(1, f"gen {record.generation} best {record.best:.3f} mean {record.mean:.3f}")

                result = check_training_result(
                    plan.trainer.train(plan.network, plan.simulator, seed=plan.seed, warm_start=plan.warm_start,
                                       progress=on_generation), f"trainer {plan.trainer.name!r}", trained=plan.network)
                write_single(plan.out, result, constants)
                summary.update(run_summary(result))
            else:
                assert isinstance(plan.strategy, GrowthStrategy)
                constants["strategy"] = plan.strategy_name
                summary.update(strategy=plan.strategy_name, steps=plan.steps,
                               strategy_settings=_jsonable(plan.strategy.settings()))

                def on_stage_generation(step: int, record: GenerationRecord) -> None:
                    record = _reported(record, f"trainer {plan.trainer.name!r}")
                    bar.advance(1, f"stage {step} gen {record.generation} best {record.best:.3f}")

                if plan.start_step == 0:  # what --resume compares, written before the first stage
                    doc = {**plan_record(plan), MADE_BY: made_by(plan)}
                    atomic_write_text(plan.out / PLAN, json.dumps(doc, indent=2, sort_keys=True) + "\n")
                stages = run_lineage(
                    plan.network, plan.simulator, plan.trainer, plan.strategy, steps=plan.steps, seed=plan.seed,
                    start_step=plan.start_step, warm_start_first=plan.warm_start,
                    on_stage=lambda stage: write_stage(plan.out, stage, constants), progress=on_stage_generation,
                )
                summary["stages"] = [_finished_stage_summary(r) for r in plan.finished_rows] + [
                    _jsonable(stage_summary(s.step, s.result, s.growth)) for s in stages]
                if 0 < plan.start_step <= plan.steps:
                    summary["resumed_at_stage"] = plan.start_step
    summary["wall_s"] = round(time.monotonic() - started, 3)
    summary = _jsonable(summary)
    atomic_write_text(plan.out / RUN_SUMMARY, json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return summary


def parse_settings(pairs: tuple[str, ...], option: str) -> dict[str, Any]:
    """``KEY=VALUE`` pairs to a dict; values are JSON when they parse (0.3, true, [1, 2]), else strings."""
    settings: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{option} expects KEY=VALUE, got {pair!r}")
        try:
            value: Any = json.loads(text)
        except json.JSONDecodeError:
            value = text
        if key.strip() in settings:  # the last would win silently, as a typo in the first would pass
            raise ConfigError(f"{option} {key.strip()}=... is given twice ({settings[key.strip()]!r} and {value!r}); "
                              "give it once")
        settings[key.strip()] = value
    return settings


def _f4(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.4f}"  # None: a non-finite number, stored as null


def _print_human(summary: dict[str, Any]) -> None:
    if summary["mode"] == "lineage":
        for s in summary["stages"]:
            accepted = "" if s["accepted"] is None else f" accepted={s['accepted']}"
            click.echo(
                f"stage {s['stage']}: final fitness {_f4(s['final_fitness'])} (training best "
                f"{_f4(s['training_best_fitness'])}), {s['hidden']} hidden, {s['connections']} connections{accepted}"
            )
    else:
        line = (f"final fitness {_f4(summary['final_fitness'])} (training best "
                f"{_f4(summary['training_best_fitness'])}), {summary['hidden']} hidden, "
                f"{summary['connections']} connections, {summary['evaluations']} evaluations")
        if summary["mode"] == "evolve":
            line += f", solved={summary['solved']}"
        click.echo(line)
    click.echo(f"wrote {summary['out']} in {summary['wall_s']:.1f}s")


@click.command("run", short_help="Train one network, one growth lineage or one NEAT run.")
@click.option("--task", required=True, help="Simulator name (see `ncframe plugins`), e.g. racecar or xor.")
@click.option("--topology", default=None,
              help="start | benchmark1 | benchmark2 | path of a network JSON file (default: start).")
@click.option("--trainer", "trainer_name", default="ga", show_default=True, help="Weight trainer name.")
@click.option("--generations", type=int, default=None, help="Generations per stage, for the trainer (the GA's default: 500).")
@click.option("--population", type=int, default=None, help="Population size, for the trainer (the GA's default: 25).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the whole run.")
@click.option("--out", type=str, default=None, callback=out_folder,
              help="Output folder (default: runs/<task>-<topology>[-<strategy>]-seed<N>).")
@click.option("--strategy", default=None,
              help="Growth strategy (runs a lineage) or topology evolver such as neat (see `ncframe plugins`).")
@click.option("--steps", type=int, default=None, help=f"Growth steps of a lineage (default {DEFAULT_STEPS}).")
@click.option("--evaluations", type=int, default=None,
              help=f"Episode budget of a topology evolver (default {DEFAULT_EVALUATIONS}).")
@click.option("--warm-start", is_flag=True,
              help="Start from the topology file's own weights (kept as one individual) instead of random ones.")
@click.option("--trainer-setting", "trainer_setting", multiple=True, metavar="KEY=VALUE",
              help="A trainer setting (value read as JSON, else as text), e.g. sigma=0.3; repeatable.")
@click.option("--sim-setting", "sim_setting", multiple=True, metavar="KEY=VALUE",
              help="A simulator setting, e.g. noise=0; repeatable.")
@click.option("--strategy-setting", "strategy_setting", multiple=True, metavar="KEY=VALUE",
              help="A setting of the --strategy (a growth strategy or topology evolver), e.g. complexity_guided=true "
                   "for neat; repeatable.")
@click.option("--overwrite", is_flag=True, help="Replace the outputs of an earlier run in --out.")
@click.option("--resume", is_flag=True,
              help="Go on with the growth lineage in --out after its last finished stage (the same options as the "
                   "run that started it); the result equals an uninterrupted run's.")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable JSON summary on stdout.")
@click.option("--quiet", is_flag=True, help="No progress output.")
def command(
    task: str,
    topology: str | None,
    trainer_name: str,
    generations: int | None,
    population: int | None,
    seed: int,
    out: Path | None,
    strategy: str | None,
    steps: int | None,
    evaluations: int | None,
    warm_start: bool,
    trainer_setting: tuple[str, ...],
    sim_setting: tuple[str, ...],
    strategy_setting: tuple[str, ...],
    overwrite: bool,
    resume: bool,
    as_json: bool,
    quiet: bool,
) -> None:
    """Train one network (or one lineage / one NEAT run) and write network, history and final evaluation."""
    with terminate_unwinds():  # a plain kill unwinds like Ctrl-C, so --overwrite can put the old outputs back
        plan = make_plan(task=task, topology=topology, trainer_name=trainer_name, generations=generations,
                         population=population, seed=seed, out=out, strategy=strategy, steps=steps,
                         evaluations=evaluations, overwrite=overwrite, warm_start=warm_start,
                         trainer_settings=parse_settings(trainer_setting, "--trainer-setting"),
                         simulator_settings=parse_settings(sim_setting, "--sim-setting"),
                         strategy_settings=parse_settings(strategy_setting, "--strategy-setting"))
        check_out(plan.out)
        if resume and overwrite:
            raise ConfigError("--resume goes on with the lineage in --out and --overwrite replaces it: give one")
        created = not plan.out.exists()
        if resume and created and plan.mode == "lineage":  # (other modes: _prepare_resume says they never resume)
            raise ConfigError(f"--resume: {plan.out} does not exist, so there is no lineage to go on with; run the "
                              "same command without --resume to start it (or check --out)")
        check_writable_folder(plan.out)
        with _removed_if_left_empty(plan.out, created), folder_lock(plan.out):  # a second `ncframe run` into
            # this folder is refused while this one runs
            _prepare_resume(plan) if resume else _prepare_out(plan, overwrite)
            try:
                summary = (_summary_if_finished(plan) if resume else None) or execute(plan, quiet=quiet)
            except BaseException as exc:  # an error, Ctrl-C or a plain kill: nothing of the earlier run is lost
                _finish_overwrite(plan, succeeded=False)
                if plan.mode == "lineage" and plan.backup is None and any((plan.out / "stages").glob("stage-*.parquet")):
                    click.echo(f"the finished stages in {plan.out} are kept: the same command with --resume goes on "
                               "after the last of them", err=True)
                if isinstance(exc, (Exception, SystemExit)) and (
                        not isinstance(exc, NcframeError) or plugin_frame(exc) is not None):
                    raise PluginError(f"the run failed inside a plugin or in ncframe ({plan.describe()}):\n"
                                      f"{failure_text(exc)}") \
                        from None  # a bug in a plugin (or in ncframe): its type, message and last frames
                raise
            _finish_overwrite(plan, succeeded=True)
    if as_json:
        click.echo(json.dumps(summary, indent=2, allow_nan=False))
    else:
        _print_human(summary)
