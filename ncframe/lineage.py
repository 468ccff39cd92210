"""A growth lineage: train the starting network, then grow and retrain, stage by stage.

Stage 0 trains the start network; stage k (1..steps) grows stage k-1's trained network
with the strategy and retrains it with a warm start, so what was learned carries over.
Each finished stage goes to ``on_stage`` at once (the caller writes it to disk), so a
crash loses at most the stage in flight. Seeds depend only on (lineage seed, stage), so
a lineage resumed at stage k continues exactly as an uninterrupted one would.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from .api import (
    GenerationRecord,
    GrowthResult,
    GrowthStrategy,
    SeedLike,
    Simulator,
    Trainer,
    TrainingResult,
    as_seed_sequence,
    check_growth_result,
    check_training_result,
)
from .errors import ConfigError
from .ga import derive_seed
from .network import Network

_TRAIN = 0
_GROW = 1


@dataclass
class Stage:
    """One finished stage: the growth that made its topology (None at stage 0) and its training."""

    step: int
    growth: GrowthResult | None
    result: TrainingResult

    @property
    def network(self) -> Network:
        """The trained network of this stage."""
        return self.result.network


StageCallback = Callable[[Stage], None]
StageProgress = Callable[[int, GenerationRecord], None]


def stage_seeds(seed: SeedLike, step: int) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """(training seed, growth seed) of ``step``: pure functions of the lineage seed and the step."""
    root = as_seed_sequence(seed)
    return derive_seed(root, _TRAIN, step), derive_seed(root, _GROW, step)


def run_lineage(
    network: Network,
    simulator: Simulator,
    trainer: Trainer,
    strategy: GrowthStrategy,
    *,
    steps: int,
    seed: SeedLike,
    start_step: int = 0,
    warm_start_first: bool = False,
    on_stage: StageCallback | None = None,
    progress: StageProgress | None = None,
) -> list[Stage]:
    """Run stages ``start_step..steps`` and return them in order.

    With ``start_step == 0`` ``network`` is the starting topology (trained cold unless
    ``warm_start_first``). With ``start_step == k > 0`` (resuming) ``network`` must be the
    trained network of stage k-1; growth happens first.

    A growth step that is not accepted (e.g. complexity found no increase within its
    attempts) keeps the previous topology; the stage is still retrained and recorded with
    ``growth.accepted == False``.
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ConfigError(f"lineage: steps must be a non-negative integer, got {steps!r}")
    if isinstance(start_step, bool) or not isinstance(start_step, int) or not 0 <= start_step <= steps + 1:
        raise ConfigError(f"lineage: start_step must be an integer in [0, {steps + 1}], got {start_step!r}")
    simulator.check_network(network)
    stages: list[Stage] = []
    current = network
    for step in range(start_step, steps + 1):
        train_seed, grow_seed = stage_seeds(seed, step)
        growth: GrowthResult | None = None
        if step > 0:
            grown = strategy.grow(current, rng=np.random.default_rng(grow_seed))
            growth = check_growth_result(strategy.name, current, grown)
            simulator.check_network(growth.network)
            if growth.accepted:
                growth = replace(growth, network=_grown_metadata(current, growth.network, strategy.name, step))
            current = growth.network
        warm = step > 0 or warm_start_first
        hook = None if progress is None else (lambda record, _step=step: progress(_step, record))
        result = check_training_result(
            trainer.train(current, simulator, seed=train_seed, warm_start=warm, progress=hook), f"trainer {trainer.name!r}",
            trained=current)
        stage = Stage(step=step, growth=growth, result=result)
        stages.append(stage)
        if on_stage is not None:
            on_stage(stage)
        current = result.network
    return stages


def _grown_metadata(before: Network, after: Network, strategy: str, step: int) -> Network:
    """``after`` saying where it came from. Strategies copy the network they grow, metadata included, so a
    grown network would otherwise still call itself the start topology (its name and description)."""
    inherited = {key for key in ("name", "description") if after.metadata.get(key) == before.metadata.get(key)}
    metadata = {key: value for key, value in after.metadata.items() if key not in inherited}
    origin = before.metadata.get("grown_from", before.metadata.get("name"))
    metadata.update({**({"grown_from": origin} if origin is not None else {}), "grown_by": strategy,
                     "grown_at_step": step})
    return Network(after.neurons, after.connections, feed_forward=after.feed_forward, metadata=metadata)
