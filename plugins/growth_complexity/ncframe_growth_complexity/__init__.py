"""ncframe growth strategy ``complexity``: the paper's complexification.

``mode = "random"`` (default, the paper's method): draw a random step with the same
operators and the same random numbers of additions as the ``random`` strategy, and keep
it only if the neural complexity C_N strictly increases; otherwise undo it (keep the old
network) and draw again, up to ``max_attempts`` times, after which the step reports
failure (``accepted = False``, network unchanged).

``mode = "greedy"`` (the paper's "fully optimised" alternative): draw the numbers of
additions the same way, then make each addition at the place that raises C_N most among
every candidate of that kind (every enabled connection to split, every valid new
connection, every one-input/one-output new neuron). An addition is skipped when no
candidate raises C_N; the step fails when none was made.

"Strictly increases" means ``C_after > C_before + max(min_increase, 1e-9 * max(1, |C_before|))``:
the relative epsilon keeps floating-point noise from passing as an increase.

Uses only ncframe's public API, exactly as a third-party plugin would.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

import ncframe
from ncframe.api import GrowthResult, GrowthStrategy
from ncframe.errors import NcframeError
from ncframe.growth import (
    ComplexityMeasure,
    GrowthSettings,
    add_connection,
    add_neuron,
    check_float,
    check_int,
    connection_candidates,
    neuron_target_candidates,
    random_step,
    refuse_unknown,
    setting_error,
    source_candidates,
    split_candidates,
    split_connection,
    topology_summary,
)
from ncframe.network import Network

__version__ = "0.1.0"

MODES = ("random", "greedy")
OWN_KEYS = ("max_attempts", "mode", "min_increase", "weight", "method")
RELATIVE_EPS = 1e-9


class ComplexityGrowth(GrowthStrategy):
    """Complexification: keep a random growth step only if neural complexity C_N strictly rises."""

    name: ClassVar[str] = "complexity"
    description: ClassVar[str] = (
        "complexification: a random growth step is kept only if neural complexity C_N rises (retried otherwise)"
    )

    def __init__(self, **settings: Any):
        self.growth, rest = GrowthSettings.from_settings(settings, strategy=self.name)
        self.max_attempts = check_int(self.name, "max_attempts", rest.pop("max_attempts", 20), 1)
        self.mode = rest.pop("mode", "random")
        if self.mode not in MODES:
            raise setting_error(self.name, "mode", f"must be one of {', '.join(MODES)}, got {self.mode!r}")
        self.min_increase = check_float(self.name, "min_increase", rest.pop("min_increase", 0.0))
        self.measure = ComplexityMeasure.pop_from(rest, strategy=self.name)
        self.weight, self.method = self.measure.weight, self.measure.method
        refuse_unknown(self.name, rest, GrowthSettings.keys() + OWN_KEYS)

    def settings(self) -> dict[str, Any]:
        return {**self.growth.as_dict(), "max_attempts": self.max_attempts, "mode": self.mode,
                "min_increase": self.min_increase, "weight": self.weight, "method": self.method}

    # ------------------------------------------------------------------ helpers
    def complexity(self, network: Network) -> float:
        """C_N of ``network`` under this strategy's weight and method."""
        return self.measure(network)

    def _threshold(self, cn: float) -> float:
        return cn + max(self.min_increase, RELATIVE_EPS * max(1.0, abs(cn)))

    # --------------------------------------------------------------------- grow
    def grow(self, network: Network, *, rng: np.random.Generator) -> GrowthResult:
        cn_before = self.complexity(network)
        if self.mode == "greedy":
            grown, record = self._greedy(network, cn_before, rng)
        else:
            grown, record = self._random(network, cn_before, rng)
        accepted = grown is not network
        cn_after = record.pop("_cn_after") if accepted else cn_before
        record = {
            "strategy": self.name,
            "mode": self.mode,
            "accepted": accepted,
            "cn_before": cn_before,
            "cn_after": cn_after,
            "percent_increase": None if cn_before == 0 else 100.0 * (cn_after - cn_before) / cn_before,
            **record,
            "before": topology_summary(network),
            "after": topology_summary(grown),
        }
        record.pop("_cn_after", None)
        return GrowthResult(grown, accepted, record)

    def _random(self, network: Network, cn_before: float, rng: np.random.Generator):
        threshold = self._threshold(cn_before)
        rejected: list[dict[str, Any]] = []
        for attempt in range(1, self.max_attempts + 1):
            candidate, ops, plan = random_step(network, self.growth, rng)
            if not any(not op.get("skipped") for op in ops):
                rejected.append({"attempt": attempt, "plan": plan.as_dict(), "cn": cn_before, "reason": "nothing added"})
                continue
            try:
                cn = self.complexity(candidate)
            except NcframeError as exc:  # e.g. a recurrent candidate without a stationary covariance
                rejected.append({"attempt": attempt, "plan": plan.as_dict(), "cn": None, "reason": str(exc)})
                continue
            if cn > threshold:
                return candidate, {"attempts": attempt, "plan": plan.as_dict(), "operators": ops,
                                   "rejected": rejected, "_cn_after": cn}
            rejected.append({"attempt": attempt, "plan": plan.as_dict(), "cn": cn, "reason": "C_N did not rise"})
        return network, {"attempts": self.max_attempts, "plan": None, "operators": [], "rejected": rejected}

    def _greedy(self, network: Network, cn_before: float, rng: np.random.Generator):
        plan = self.growth.draw(rng)
        kinds = ["split_connection"] * plan.replacements + ["add_neuron"] * plan.new_neurons
        kinds += ["add_connection"] * plan.new_connections
        current, cn = network, cn_before
        ops: list[dict[str, Any]] = []
        evaluated = 0
        originals = {(c.source, c.target) for c in split_candidates(network)}
        for kind in kinds:
            best = self.best_addition(current, kind, originals=originals)
            evaluated += best[2]
            if best[0] is None or best[1] <= self._threshold(cn):
                ops.append({"op": kind, "skipped": True, "reason": "no candidate raises C_N"})
                continue
            current, op = self._make(current, kind, best[0], rng)
            if kind == "split_connection":
                originals.discard(best[0])
            cn = best[1]
            ops.append({**op, "cn": cn})
        if current is network:
            return network, {"attempts": 1, "plan": plan.as_dict(), "operators": ops, "candidates_evaluated": evaluated}
        return current, {"attempts": 1, "plan": plan.as_dict(), "operators": ops,
                         "candidates_evaluated": evaluated, "_cn_after": cn}

    def candidates(self, network: Network, kind: str, *, originals: set[tuple[int, int]] | None = None) -> list[Any]:
        """Every place a single ``kind`` addition can go, in a fixed order (what greedy mode searches)."""
        if kind == "split_connection":
            pairs = [(c.source, c.target) for c in split_candidates(network)]
            return [p for p in pairs if originals is None or p in originals]
        if kind == "add_connection":
            return connection_candidates(network)
        if kind == "add_neuron":
            return [(s, t) for s in source_candidates(network) for t in neuron_target_candidates(network, [s])]
        raise ValueError(f"unknown addition kind {kind!r}")

    def best_addition(self, network: Network, kind: str, *, originals: set[tuple[int, int]] | None = None):
        """``(place, C_N, n_evaluated)`` of the candidate with the highest C_N (first one on ties)."""
        best_place, best_cn, n = None, -np.inf, 0
        for place in self.candidates(network, kind, originals=originals):
            grown, _ = self._make(network, kind, place, None)
            try:
                cn = self.complexity(grown)
            except NcframeError:
                continue
            n += 1
            if cn > best_cn:
                best_place, best_cn = place, cn
        return best_place, best_cn, n

    def _make(self, network: Network, kind: str, place: tuple[int, int], rng: np.random.Generator | None):
        """Apply one addition at ``place``; weights are drawn only once a place is chosen (rng given)."""
        sd = self.growth.weight_sd

        def draw() -> float:
            return 0.0 if rng is None else float(rng.normal(0.0, sd))

        if kind == "split_connection":
            return split_connection(network, place, activation=self.growth.activation)
        if kind == "add_connection":
            return add_connection(network, place[0], place[1], weight=draw())
        return add_neuron(network, [place[0]], [place[1]], weights_in=[draw()], weights_out=[draw()],
                          activation=self.growth.activation)


@ncframe.hookimpl
def register_growth_strategies(register) -> None:
    register(ComplexityGrowth)
