"""One pipeline stage, run wherever the executor puts it.

A stage is (arm, repeat, step): stage 0 trains the arm's topology (or runs the evolver),
stage k > 0 grows stage k-1's trained network and retrains it. Its seeds are pure functions
of the root seed and the stage's identity, never of scheduling order, so any executor and
any worker count give the same rows. The function returns rows; the driver writes them.
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..api import GrowthResult, TrainingResult, check_training_result, json_compatible
from ..errors import StageError, failure_text
from ..lineage import run_lineage
from ..network import Network
from ..plugins import get_growth_strategy, get_simulator, get_trainer
from .config import Arm, PipelineConfig


@dataclass(frozen=True)
class StageTask:
    """Everything a worker needs: the resolved config and, for step > 0, the previous network."""

    config: PipelineConfig
    arm: str
    repeat: int
    step: int
    previous_network: str | None = None  # JSON of the network this stage grows: step-1's, or start_from's stage

    @property
    def key(self) -> tuple[str, int, int]:
        return (self.arm, self.repeat, self.step)


@dataclass
class StageOutput:
    task_key: tuple[str, int, int]
    stages: list[dict[str, Any]]
    generations: list[dict[str, Any]]
    growth: list[dict[str, Any]]


def lineage_seed(config: PipelineConfig, arm: str, repeat: int) -> np.random.SeedSequence:
    """The seed of one lineage: the root seed and the lineage's identity (arm name, repeat)."""
    digest = hashlib.sha256(arm.encode("utf-8")).digest()
    arm_key = int.from_bytes(digest[:4], "little")
    return np.random.SeedSequence(config.seed, spawn_key=(arm_key, repeat))


def seed_label(seed: np.random.SeedSequence) -> str:
    """A readable, reproducible name of a seed: entropy and spawn key."""
    return f"{seed.entropy}:{'/'.join(map(str, seed.spawn_key))}"


#: per thread, not per process: a simulator holds mutable state (the racecar's MuJoCo batches), and a Dask worker
#: with several threads (`dask worker ADDR` starts one per core) runs two stages of one arm at once in one process
_THREAD = threading.local()


def _components(config: PipelineConfig, arm_name: str) -> tuple[Any, Any, Any]:
    """Simulator, trainer and strategy of an arm, built once per worker thread."""
    if not hasattr(_THREAD, "components"):
        _THREAD.components = {}
    built: dict[tuple[str, str], tuple[Any, Any, Any]] = _THREAD.components
    key = (config.config_hash, arm_name)
    if key not in built:
        arm = config.arm(arm_name)
        simulator = get_simulator(config.task)(**config.simulator_settings)
        trainer = get_trainer(config.trainer)(**config.trainer_settings)
        strategy = get_growth_strategy(arm.strategy)(**arm.strategy_settings) if arm.strategy else None
        built[key] = (simulator, trainer, strategy)
    return built[key]


def run_stage(task: StageTask) -> StageOutput:
    """Run one stage and return its rows (picklable, top-level: executors ship it to workers).

    A failure is raised as :class:`StageError` naming the stage and its plugins (the original's
    type, message and last frames in the text, since executors carry it across processes).
    """
    try:
        return _run_stage(task)
    except (Exception, SystemExit) as exc:  # SystemExit: a plugin calling sys.exit; Ctrl-C and kill pass
        arm = task.config.arm(task.arm)
        parts = [f"strategy {arm.strategy!r}" if arm.strategy else f"topology {arm.topology!r}",
                 f"trainer {task.config.trainer!r}", f"task {task.config.task!r}"]
        where = failure_text(exc)
        raise StageError(
            f"stage {task.arm} repeat {task.repeat} step {task.step} ({', '.join(parts)}) failed; the stages "
            f"finished before it are kept, and the same command resumes once the cause is fixed.\n{where}"
        ) from None


def _run_stage(task: StageTask) -> StageOutput:
    config = task.config
    arm = config.arm(task.arm)
    simulator, trainer, strategy = _components(config, task.arm)
    seed = lineage_seed(config, task.arm, task.repeat)
    started = time.perf_counter()
    growth: GrowthResult | None = None
    network: Network | None = None
    if arm.kind == "evolver":
        result = check_training_result(strategy.evolve(simulator, seed=seed, max_evaluations=arm.evaluations),
                                       f"strategy {arm.strategy!r}")
    else:
        from ..topologies import load_topology

        if task.step == 0:  # a file's text as the config read (and hashed) it, else a shipped topology
            network = (Network.from_json(arm.topology_json, source=arm.topology) if arm.topology_json
                       else load_topology(arm.topology))
        else:
            first = task.step == arm.step_numbers[0]  # of a start_from lineage: grows the other arm's stage
            grown_from = f"arm {arm.start_from} step 0" if first else f"step {task.step - 1}"
            network = Network.from_json(task.previous_network,
                                        source=f"{grown_from}, repeat {task.repeat} (the start of stage {task.key})")
        if arm.kind == "fixed":
            result = check_training_result(trainer.train(network, simulator, seed=seed),
                                           f"trainer {config.trainer!r}", trained=network)
        else:
            [stage] = run_lineage(
                network, simulator, trainer, strategy, steps=task.step, start_step=task.step, seed=seed
            )
            result, growth = stage.result, stage.growth
    wall = time.perf_counter() - started
    return _rows(task, arm, result, growth, seed, wall, previous=network if task.step > 0 else None)


def _rows(
    task: StageTask,
    arm: Arm,
    result: TrainingResult,
    growth: GrowthResult | None,
    seed: np.random.SeedSequence,
    wall: float,
    previous: Network | None = None,
) -> StageOutput:
    config = task.config
    key = {"arm": task.arm, "step": task.step, "repeat": task.repeat}
    details = result.final_evaluation.details
    network = result.network
    generations_per_stage = len(result.history)
    stage_row = {
        **key,
        "label": arm.label,
        "kind": arm.kind,
        "strategy": arm.strategy,
        "seed": seed_label(seed),
        "final_fitness": float(result.final_fitness),
        "final_fitness_sd": float(np.std(result.final_evaluation.fitness)),
        "training_best_fitness": float(result.training_best_fitness),
        "sections": _mean(details.get("sections")),
        "laps": _mean(details.get("laps")),
        "time": _mean(details.get("time")),
        "reason": _mode(details.get("reason")),
        "neurons": len(network.neurons),
        "hidden": len(network.hidden),
        "connections": len(network.enabled_connections),
        "complexity": _complexity(network),
        "evaluations": int(result.evaluations),
        "generations": generations_per_stage,
        "wall_seconds": float(wall),
        "network_json": network.to_json(indent=None),
        "extra_json": json.dumps(_jsonable(_with_final_details(result)), sort_keys=True),
        "config_hash": config.config_hash,
    }
    offset = task.step * (generations_per_stage if arm.kind == "growth" else 0)
    generation_rows = [
        {
            **key,
            "generation": int(r.generation),
            "lineage_generation": int(offset + r.generation),
            "best": float(r.best),
            "mean": float(r.mean),
            "sd": float(r.sd),
            "evaluations": int(r.evaluations),
        }
        for r in result.history
    ]
    growth_rows = []
    if growth is not None and previous is not None:
        record = growth.record if growth.record is not None else {}
        # Measured here, the same way for every strategy, so arms are comparable.
        before, after = _complexity(previous), _complexity(growth.network)
        growth_rows.append(
            {
                **key,
                "strategy": arm.strategy,
                "accepted": bool(growth.accepted),
                "complexity_before": before,
                "complexity_after": after,
                "increase_pct": 100.0 * (after - before) / before if before else None,
                "attempts": _int_or_none(record.get("attempts")),
                "operators": json.dumps(_jsonable(record.get("operators", [])), sort_keys=True),
                "record_json": json.dumps(_jsonable(record), sort_keys=True),
            }
        )
    return StageOutput(task.key, [stage_row], generation_rows, growth_rows)


def _with_final_details(result: TrainingResult) -> dict[str, Any]:
    """The trainer's ``extra``, plus the final episodes' details (``final_details``, one dict per episode) when
    the trainer did not store them itself (the GA and NEAT do): a task's own details, beyond the racecar columns
    of the stage row, are kept whatever the trainer."""
    if "final_details" in result.extra:
        return result.extra
    final = result.final_evaluation
    return {**result.extra, "final_details": [final.row(i) for i in range(len(final.fitness))]}


def _complexity(network: Network) -> float | None:
    try:
        from ..complexity import network_complexity
    except ImportError:  # pragma: no cover - the module ships with ncframe
        return None
    value = network_complexity(network)
    return float(getattr(value, "value", value))


def _mean(values: Any) -> float | None:
    if values is None or len(values) == 0:
        return None
    return float(np.mean(np.asarray(values, dtype=float)))


def _mode(values: Any) -> str | None:
    if values is None or len(values) == 0:
        return None
    return str(Counter(str(v) for v in values).most_common(1)[0][0])


def _int_or_none(value: Any) -> int | None:
    return None if value is None else int(value)


def _jsonable(value: Any) -> Any:
    return json_compatible(value, non_finite_as_none=True)
