"""Activation functions by name, vectorised over numpy arrays.

Networks store activations as names (so the JSON format stays plain); the compiled
form looks them up here once, never per step.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .errors import NetworkError

ActivationFn = Callable[[np.ndarray], np.ndarray]


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def _neat_sigmoid(x: np.ndarray) -> np.ndarray:
    """NEAT's steepened sigmoid 1 / (1 + exp(-4.9 x)), written through tanh to avoid overflow."""
    return 0.5 * (1.0 + np.tanh(2.45 * x))


ACTIVATIONS: dict[str, ActivationFn] = {
    "tanh": np.tanh,
    "sigmoid": _sigmoid,
    "neat_sigmoid": _neat_sigmoid,
    "relu": lambda x: np.maximum(x, 0.0),
    "identity": lambda x: x,
}


def get_activation(name: str) -> ActivationFn:
    """Return the activation called ``name``; the error lists the known names."""
    try:
        return ACTIVATIONS[name]
    except KeyError:
        known = ", ".join(sorted(ACTIVATIONS))
        raise NetworkError(f"unknown activation {name!r}; known activations: {known}") from None
