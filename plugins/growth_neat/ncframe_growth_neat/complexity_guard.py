"""``complexity_guided = true``: a structural mutation is kept only if it raises the offspring's C_N.

C_N (Tononi, Sporns and Edelman) comes from :func:`ncframe.complexity.network_complexity`,
computed, as in the paper's complexification strategy, on the connection graph with every
enabled connection set to one constant weight, so it depends on the topology alone and is
cached by the genome's (present, enabled) gene bits. A rejected mutation is undone and
retried (``complexity_attempts`` tries in all); when none raises C_N the offspring keeps
its old structure.
"""

from __future__ import annotations

import numpy as np

import ncframe
from ncframe.complexity import DEFAULT_WEIGHT, network_complexity
from ncframe.errors import ComplexityError

from .config import NeatConfig
from .genome import Genomes, to_network
from .innovation import InnovationTracker


class ComplexityScore:
    """C_N of genome rows, cached by topology (cleared when gene columns are renumbered)."""

    def __init__(self, tracker: InnovationTracker, config: NeatConfig):
        self.tracker = tracker
        self.weight = config.complexity_weight or DEFAULT_WEIGHT
        self.activation = config.activation
        self.output_activation = config.output_activation_name
        self._cache: dict[bytes, float] = {}
        self.computed = 0
        self.unresolved = 0

    def __call__(self, genomes: Genomes, i: int) -> float:
        n = self.tracker.count
        key = np.packbits(genomes.present[i, :n]).tobytes() + b"|" + np.packbits(genomes.enabled[i, :n]).tobytes()
        value = self._cache.get(key)
        if value is None:
            network = to_network(
                genomes, i, self.tracker, activation=self.activation, output_activation=self.output_activation
            )
            try:
                value = self.of_network(network)
            except ComplexityError:  # float64 cannot resolve C_N here (large weight, deep graph): such a
                value = -np.inf      # genome never counts as raising C_N, instead of ending the whole run
                self.unresolved += 1
            self._cache[key] = value
            self.computed += 1
        return value

    def of_network(self, network: ncframe.Network) -> float:
        return float(network_complexity(network, self.weight))

    def clear(self) -> None:
        self._cache.clear()
