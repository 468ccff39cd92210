"""The whole population as one policy over padded weight matrices (``batch_mode = "dense"``).

Why: building and compiling an ncframe network for the generation's topologies costs more
than evaluating 150 small networks. Here every genome's enabled genes are scattered into one
``(P, neurons, non-input neurons)`` matrix, padded to the largest genome, and a forward pass is a few batched matrix products:
``values <- act(values @ W + b)`` repeated as often as the deepest genome is deep. On a
feed-forward network that Jacobi iteration reaches the exact layer-by-layer values once the
number of passes equals the longest path, so each genome's outputs are its own network's
(up to floating-point summation order). Every genome has its own neuron columns, so the
union of the population's graphs may well contain cycles: only each genome must be acyclic.

Activations are ncframe's own in-place forms (``ncframe.activations``), applied to the
products just computed; a config naming an activation without one falls back to ``union``.
"""

from __future__ import annotations

import numpy as np

from ncframe.activations import IN_PLACE_ACTIVATIONS
from ncframe.errors import SimulationError

from .genome import Genomes
from .innovation import InnovationTracker


def supports(activation: str, output_activation: str) -> bool:
    """Whether the dense mode knows both activations (else the evolver uses ``union``)."""
    return activation in IN_PLACE_ACTIVATIONS and output_activation in IN_PLACE_ACTIVATIONS


class DensePolicy:
    """Genomes ``0..P-1`` as one :class:`ncframe.api.Policy`.

    Each genome gets its own neuron columns, padded to the largest genome: inputs, outputs,
    then its hidden neurons in id order. ``W[p, source column, target column - n_inputs]`` holds
    genome ``p``'s enabled weights, so one forward pass of the whole population is one batched
    ``values @ W``; padding columns only ever meet zero weights.
    """

    def __init__(self, genomes: Genomes, tracker: InnovationTracker, activation: str, output_activation: str):
        n_in, n_out = tracker.n_inputs, tracker.n_outputs
        fixed = n_in + n_out
        self.size = p = len(genomes)
        self.n_inputs = n_in
        self.n_outputs = n_out
        count = tracker.count
        on = genomes.enabled[:, :count]
        rows, cols = np.nonzero(on)  # every enabled gene of every genome
        # node ids in use, renumbered 0..u-1 (inputs and outputs first, then hidden by id)
        used = np.flatnonzero(on.any(axis=0))
        mark = np.zeros(tracker.next_node, dtype=bool)
        mark[:fixed] = True
        mark[tracker.source[used]] = True
        mark[tracker.target[used]] = True
        nodes = np.flatnonzero(mark)
        lookup = np.zeros(tracker.next_node, dtype=np.intp)
        lookup[nodes] = np.arange(nodes.size)
        src, tgt = lookup[tracker.source[cols]], lookup[tracker.target[cols]]
        # each genome's hidden neurons (endpoints of its enabled genes), numbered in id order
        has = np.zeros((p, nodes.size), dtype=bool)
        has[rows, src] = True
        has[rows, tgt] = True
        has[:, :fixed] = True
        local = np.cumsum(has, axis=1) - 1  # column of node (renumbered) u in genome p (where has[p, u])
        self.n_neurons = n = int(has.sum(axis=1).max())
        m = n - n_in
        flat = (rows * n + local[rows, src]) * m + (local[rows, tgt] - n_in)
        weights = np.bincount(flat, weights=genomes.weight[rows, cols], minlength=p * n * m)
        self._weights = weights.reshape(p, n, m)
        # biases by (genome, column); only evolved biases are non-zero
        self._has_bias = bool(genomes.bias[:, n_in:].any())
        self._bias = np.zeros((p, m))
        if self._has_bias:
            r, u = np.nonzero(has[:, n_in:])
            u += n_in
            self._bias[r, local[r, u] - n_in] = genomes.bias[r, nodes[u]]
        adjacency = np.bincount(flat, minlength=p * n * m).astype(float).reshape(p, n, m)
        self.passes = _passes(adjacency, n_in)
        self._hidden_fn = IN_PLACE_ACTIVATIONS[activation]
        self._output_fn = IN_PLACE_ACTIVATIONS[output_activation]
        self._same_fn = activation == output_activation

    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        obs = np.asarray(observations, dtype=float)
        squeeze = obs.ndim == 2
        if squeeze:
            obs = obs[:, None, :]
        if obs.ndim != 3 or obs.shape[-1] != self.n_inputs:
            raise SimulationError(f"observations have shape {observations.shape}; expected (k, {self.n_inputs})")
        k, batch, _ = obs.shape
        if rows is None:
            if k != self.size:
                raise SimulationError(f"got {k} observation rows for a population of {self.size}; pass rows=")
            weights, bias = self._weights, self._bias
        else:
            rows = np.asarray(rows, dtype=np.intp)
            weights, bias = self._weights[rows], self._bias[rows]
        n_in, n_out = self.n_inputs, self.n_outputs
        values = np.zeros((k, batch, self.n_neurons))
        values[:, :, :n_in] = obs
        for _ in range(self.passes):
            z = np.matmul(values, weights)
            if self._has_bias:
                z += bias[:, None, :]
            if self._same_fn:
                values[:, :, n_in:] = self._hidden_fn(z)
            else:
                values[:, :, n_in : n_in + n_out] = self._output_fn(z[:, :, :n_out])
                values[:, :, n_in + n_out :] = self._hidden_fn(z[:, :, n_out:])
        out = values[:, :, n_in : n_in + n_out]
        return out[:, 0, :] if squeeze else out


def _passes(adjacency: np.ndarray, n_in: int) -> int:
    """Forward passes needed: the depth of the deepest genome (inputs 0, other neurons 1 + sources').

    ``adjacency[p, s, t]`` > 0: genome ``p`` connects column ``s`` to computed column ``t``. The
    neurons of depth >= k + 1 are those fed by a neuron of depth >= k: one batched product per
    level, the same work as one forward pass.
    """
    p, n, m = adjacency.shape
    deep = np.zeros((p, 1, n))
    deep[:, :, n_in:] = 1.0  # every computed neuron has depth >= 1
    for passes in range(1, n + 2):
        deeper = np.matmul(deep, adjacency) > 0.0
        if not deeper.any():
            return passes
        deep[:, :, :n_in] = 0.0
        deep[:, :, n_in:] = deeper
    raise SimulationError("a NEAT genome has a cycle; the dense evaluation needs feed-forward genomes")
