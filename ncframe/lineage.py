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
    check_training_result,
)
from .errors import ConfigError, NcframeError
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
            growth = strategy.grow(current, rng=np.random.default_rng(grow_seed))
            if not isinstance(growth, GrowthResult):
                raise NcframeError(
                    f"growth strategy {strategy.name!r} returned {type(growth).__name__}; "
                    "grow() must return ncframe.api.GrowthResult"
                )
            _check_grown(strategy, current, growth)
            simulator.check_network(growth.network)
            if growth.accepted:
                growth = replace(growth, network=_grown_metadata(current, growth.network, strategy.name, step))
            current = growth.network
        warm = step > 0 or warm_start_first
        hook = None if progress is None else (lambda record, _step=step: progress(_step, record))
        result = check_training_result(
            trainer.train(current, simulator, seed=train_seed, warm_start=warm, progress=hook), f"trainer {trainer.name!r}")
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


def _check_grown(strategy: GrowthStrategy, before: Network, growth: GrowthResult) -> None:
    """The growth contract (docs/plugin-guide.md), checked on every step as ``ncframe.testing`` checks it once: a
    network of the same inputs and outputs (ids, kinds, labels) and wiring kind; accepted=True with a changed
    network, accepted=False with the old one. Otherwise the stage would train and record something else than
    its growth record says."""
    after, name = growth.network, strategy.name
    if not isinstance(after, Network):
        raise NcframeError(f"growth strategy {name!r} returned a {type(after).__name__} as its network; "
                           "GrowthResult.network must be an ncframe.network.Network")
    if not isinstance(growth.accepted, (bool, np.bool_)):
        raise NcframeError(f"growth strategy {name!r}: GrowthResult.accepted must be a bool, got {growth.accepted!r}")
    if _io_signature(after) != _io_signature(before):
        raise NcframeError(
            f"growth strategy {name!r} changed the network's inputs or outputs "
            f"({_io_signature(before)} -> {_io_signature(after)}, as (id, kind, label)); it must keep them"
        )
    if after.feed_forward != before.feed_forward:
        raise NcframeError(f"growth strategy {name!r} changed feed_forward from {before.feed_forward} to "
                           f"{after.feed_forward}; it must keep it")
    changed = (after.neurons, after.connections) != (before.neurons, before.connections)
    if growth.accepted and not changed:
        raise NcframeError(f"growth strategy {name!r} reported accepted=True but returned the network unchanged; "
                           "return accepted=False for a refused step")
    if not growth.accepted and changed:
        raise NcframeError(f"growth strategy {name!r} refused the step (accepted=False) but returned a changed "
                           "network; return the old network with accepted=False, or accepted=True with the new one")


def _io_signature(network: Network) -> list[tuple[int, str, str | None]]:
    return [(n.id, n.kind, n.label) for n in network.neurons if n.kind in ("input", "output")]
