"""ncframe growth strategy ``random``: the paper's randomised evolution.

One step replaces one or more of the network's connections by new neurons (each split
``s -> t`` becomes ``s -> h -> t``) and adds a random number of further neurons and
connections, the numbers drawn within the bounds of :class:`ncframe.growth.GrowthSettings`.
There is no acceptance test: whatever was drawn is kept. C_N before and after is still
recorded (with the same settings as the ``complexity`` strategy) so the two can be compared.

Uses only ncframe's public API, exactly as a third-party plugin would.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

import ncframe
from ncframe.api import GrowthResult, GrowthStrategy
from ncframe.growth import (
    ComplexityMeasure,
    GrowthSettings,
    random_step,
    refuse_unknown,
    setting_error,
    topology_summary,
)
from ncframe.network import Network

__version__ = "0.1.0"

OWN_KEYS = ("record_complexity", "weight", "method")


class RandomGrowth(GrowthStrategy):
    """Randomised evolution: split 1+ connections and add random neurons/connections; no acceptance test."""

    name: ClassVar[str] = "random"
    description: ClassVar[str] = (
        "randomised evolution: replace connections by new neurons and add random neurons and connections"
    )

    def __init__(self, **settings: Any):
        self.growth, rest = GrowthSettings.from_settings(settings, strategy=self.name)
        self.record_complexity = rest.pop("record_complexity", True)
        if not isinstance(self.record_complexity, bool):
            raise setting_error(self.name, "record_complexity", f"must be true or false, got {self.record_complexity!r}")
        self.measure = ComplexityMeasure.pop_from(rest, strategy=self.name)
        self.weight, self.method = self.measure.weight, self.measure.method
        refuse_unknown(self.name, rest, GrowthSettings.keys() + OWN_KEYS)

    def settings(self) -> dict[str, Any]:
        return {**self.growth.as_dict(), "record_complexity": self.record_complexity,
                "weight": self.weight, "method": self.method}

    def _cn(self, network: Network) -> float:
        return self.measure(network)

    def grow(self, network: Network, *, rng: np.random.Generator) -> GrowthResult:
        grown, ops, plan = random_step(network, self.growth, rng)
        accepted = any(not op.get("skipped") for op in ops)
        if not accepted:  # nothing could be placed anywhere: report it, keep the old network
            grown = network
        record: dict[str, Any] = {
            "strategy": self.name,
            "mode": "random",
            "accepted": accepted,
            "attempts": 1,
            "plan": plan.as_dict(),
            "operators": ops,
            "before": topology_summary(network),
            "after": topology_summary(grown),
        }
        if self.record_complexity:
            before, after = self._cn(network), self._cn(grown)
            record.update(cn_before=before, cn_after=after, percent_increase=_percent(before, after))
        return GrowthResult(grown, accepted, record)


def _percent(before: float, after: float) -> float | None:
    return None if before == 0 else 100.0 * (after - before) / before


@ncframe.hookimpl
def register_growth_strategies(register) -> None:
    register(RandomGrowth)
