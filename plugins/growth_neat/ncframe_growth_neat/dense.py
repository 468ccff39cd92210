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
from ncframe.jit import kernel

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
        has_bias = bool(genomes.bias[:, n_in:].any())  # False for the zero-width matrix (biases not evolved)
        self._weights, self._bias, passes = _layout(
            genomes.enabled, genomes.weight, genomes.bias, tracker.source, tracker.target, tracker.count, n_in, fixed,
            tracker.next_node, has_bias,
        )
        if passes < 0:
            raise SimulationError("a NEAT genome has a cycle; the dense evaluation needs feed-forward genomes")
        self.n_neurons = self._weights.shape[1]
        self.passes = int(passes)
        self._has_bias = has_bias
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


@kernel
def _layout(enabled, weight, bias, source, target, count, n_in, fixed, next_node, has_bias):
    """Every genome's enabled genes scattered into ``weights[p, source column, target column - n_in]`` (and its
    evolved biases into ``biases[p, column - n_in]``); returns both and the forward passes needed (-1: a
    genome has a cycle).

    A genome's columns are its inputs, outputs, then its hidden neurons (the endpoints of its enabled
    genes) in id order, padded to the largest genome. The passes are the depth of the deepest genome
    (inputs 0, a computed neuron 1 + its deepest source's, at least 1): that many Jacobi passes
    ``values <- act(values @ W + b)`` reach the exact layer-by-layer values. In numpy the same took some
    thirty array operations per generation, more than the forward passes themselves.
    """
    p = enabled.shape[0]
    genes = np.empty(p * count, dtype=np.int64)  # genome i's enabled gene columns: genes[starts[i]:starts[i + 1]]
    starts = np.zeros(p + 1, dtype=np.int64)
    # its hidden neuron ids, sorted: hidden[first[i]:first[i + 1]] (at most two per gene, at most every hidden id)
    hidden = np.empty(p * min(2 * count, max(next_node - fixed, 0)), dtype=np.int64)
    first = np.zeros(p + 1, dtype=np.int64)
    stamp = np.zeros(next_node, dtype=np.int64)  # stamp[id] == i + 1: genome i's hidden neuron, already listed
    g = h = 0
    for i in range(p):
        for c in range(count):
            if enabled[i, c]:
                genes[g] = c
                g += 1
                s, t = source[c], target[c]
                if s >= fixed and stamp[s] != i + 1:
                    stamp[s] = i + 1
                    hidden[h] = s
                    h += 1
                if t >= fixed and stamp[t] != i + 1:
                    stamp[t] = i + 1
                    hidden[h] = t
                    h += 1
        for a in range(first[i] + 1, h):  # insertion sort: a genome has a handful of hidden neurons
            x, b = hidden[a], a - 1
            while b >= first[i] and hidden[b] > x:
                hidden[b + 1] = hidden[b]
                b -= 1
            hidden[b + 1] = x
        starts[i + 1], first[i + 1] = g, h
    n = fixed + (np.max(first[1:] - first[:-1]) if p else 0)
    weights = np.zeros((p, n, n - n_in))
    biases = np.zeros((p, n - n_in))
    local = np.arange(next_node)  # column of a node id in the genome at hand (inputs and outputs: their id)
    frm = np.empty(count, dtype=np.int64)
    to = np.empty(count, dtype=np.int64)
    depth = np.zeros(n, dtype=np.int64)
    waiting = np.zeros(n, dtype=np.int64)  # sources not yet placed, per column
    out_start = np.zeros(n + 1, dtype=np.int64)
    out_edges = np.empty(count, dtype=np.int64)
    ready = np.empty(n, dtype=np.int64)
    deepest = 1
    for i in range(p):
        m = fixed + first[i + 1] - first[i]
        for q in range(first[i], first[i + 1]):
            local[hidden[q]] = fixed + q - first[i]
        k = starts[i + 1] - starts[i]
        for e in range(k):
            c = genes[starts[i] + e]
            frm[e], to[e] = local[source[c]], local[target[c]]
            weights[i, frm[e], to[e] - n_in] += weight[i, c]
        if has_bias:
            for u in range(n_in, m):
                biases[i, u - n_in] = bias[i, u if u < fixed else hidden[first[i] + u - fixed]]
        # longest paths in topological order (Kahn): out-edges grouped by source column
        out_start[: m + 1] = 0
        waiting[:m] = 0
        for e in range(k):
            out_start[frm[e] + 1] += 1
            waiting[to[e]] += 1
        for u in range(m):
            out_start[u + 1] += out_start[u]
        for e in range(k):
            out_edges[out_start[frm[e]]] = e
            out_start[frm[e]] += 1
        for u in range(m - 1, -1, -1):  # back to each group's start
            out_start[u + 1] = out_start[u]
        out_start[0] = 0
        depth[:n_in] = 0
        depth[n_in:m] = 1
        top = placed = 0
        for u in range(m):
            if waiting[u] == 0:
                ready[top] = u
                top += 1
        while top:
            top -= 1
            u = ready[top]
            placed += 1
            for q in range(out_start[u], out_start[u + 1]):
                v = to[out_edges[q]]
                depth[v] = max(depth[v], depth[u] + 1)
                waiting[v] -= 1
                if waiting[v] == 0:
                    ready[top] = v
                    top += 1
        if placed < m:
            return weights, biases, -1
        for u in range(n_in, m):
            deepest = max(deepest, depth[u])
    return weights, biases, deepest
