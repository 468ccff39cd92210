"""The XOR task: the classic check that a topology-growing method can find a hidden neuron.

Inputs are the two operands plus a constant bias input of 1; the single output is read
as true above 0.5. Fitness is NEAT's ``(4 - sum |error|)^2`` (maximum 16), with each output
clipped to [0, 1] first: NEAT's sigmoid never leaves that range, and an unbounded activation
(relu, identity) must not score again by being far wrong (error above 4).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from .api import Evaluation, Policy, Simulator
from .errors import ConfigError

XOR_INPUTS = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
XOR_TARGETS = np.array([0.0, 1.0, 1.0, 0.0])


class XorSimulator(Simulator):
    """XOR of two inputs (plus a bias input); solved when all four outputs fall on the right side of 0.5."""

    name: ClassVar[str] = "xor"
    description: ClassVar[str] = "XOR of two inputs plus bias; NEAT's classic benchmark"
    n_inputs: ClassVar[int] = 3
    n_outputs: ClassVar[int] = 1
    input_labels: ClassVar[tuple[str, ...]] = ("a", "b", "bias")
    output_labels: ClassVar[tuple[str, ...]] = ("a_xor_b",)

    def __init__(self, **settings: Any):
        if settings:
            raise ConfigError(f"simulator 'xor' takes no settings; got {sorted(settings)}")

    def evaluate(
        self, policy: Policy, *, seeds: Sequence[np.random.SeedSequence], record: bool = False
    ) -> Evaluation:
        if len(seeds) != policy.size:
            raise ConfigError(f"got {len(seeds)} seeds for a batch of {policy.size}")
        # the four patterns as a batch axis: one policy call, (size, 4, 3) -> (size, 4, 1)
        outputs = np.asarray(policy.act(np.broadcast_to(XOR_INPUTS, (policy.size, 4, 3))))[:, :, 0]
        finite = np.isfinite(outputs).all(axis=1)
        outputs = np.where(np.isfinite(outputs), outputs, 0.5)
        error = np.abs(np.clip(outputs, 0.0, 1.0) - XOR_TARGETS).sum(axis=1)  # at most 4
        fitness = np.where(finite, (4.0 - error) ** 2, 0.0)
        solved = finite & ((outputs > 0.5) == (XOR_TARGETS > 0.5)).all(axis=1)
        return Evaluation(fitness=fitness, details={"solved": solved, "error": error})
