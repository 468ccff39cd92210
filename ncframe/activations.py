"""Activation functions by name, vectorised over numpy arrays.

Networks store activations as names (so the JSON format stays plain). These numpy forms serve
evaluators that work on whole arrays (a plugin's own batched evaluator); the compiled form computes
the same functions in its own kernel (``ncframe.forward``), and validates names here. numpy picks its
SIMD loops by CPU, so these can round another way on another machine; the kernels do not (the NEAT
plugin's dense mode moved to a kernel of its own for that reason). Each
activation also has an in-place form
(``get_activation(name, in_place=True)``) that overwrites its argument, a fresh float array
the caller owns, and returns it: batched evaluators call them on the products they just
made, saving an allocation per layer. Both forms compute the same operations in the same
order, so they give identical results.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .errors import NetworkError

ActivationFn = Callable[[np.ndarray], np.ndarray]


def _logistic_in_place(gain: float) -> ActivationFn:
    """1 / (1 + exp(-2 gain x)) written through tanh (no overflow): 0.5 (1 + tanh(gain x))."""

    def fn(z: np.ndarray) -> np.ndarray:
        z *= gain
        np.tanh(z, out=z)
        z += 1.0
        z *= 0.5
        return z

    return fn


IN_PLACE_ACTIVATIONS: dict[str, ActivationFn] = {
    "tanh": lambda z: np.tanh(z, out=z),
    "sigmoid": _logistic_in_place(0.5),  # 1 / (1 + exp(-x))
    "neat_sigmoid": _logistic_in_place(2.45),  # NEAT's steepened 1 / (1 + exp(-4.9 x))
    "relu": lambda z: np.maximum(z, 0.0, out=z),
    "identity": lambda z: z,
}


def _copying(fn: ActivationFn) -> ActivationFn:
    return lambda x: fn(np.array(x, dtype=float))


ACTIVATIONS: dict[str, ActivationFn] = {name: _copying(fn) for name, fn in IN_PLACE_ACTIVATIONS.items()}


def get_activation(name: str, *, in_place: bool = False) -> ActivationFn:
    """Return the activation called ``name`` (its in-place form if asked); the error lists the known names."""
    table = IN_PLACE_ACTIVATIONS if in_place else ACTIVATIONS
    try:
        return table[name]
    except KeyError:
        known = ", ".join(sorted(ACTIVATIONS))
        raise NetworkError(f"unknown activation {name!r}; known activations: {known}") from None
