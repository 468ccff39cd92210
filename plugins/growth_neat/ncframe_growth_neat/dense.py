"""The whole population as one policy over padded weight matrices (``batch_mode = "dense"``).

Why: building and compiling an ncframe network for the generation's topologies costs more
than evaluating 150 small networks. Here every genome's enabled genes are scattered into one
``(P, neurons, non-input neurons)`` matrix, padded to the largest genome, from which a compiled kernel
evaluates each genome's neurons once each in a topological order of its own graph. Every genome has its own
neuron columns, so the union of the population's graphs may well contain cycles: only each genome must be
acyclic.

The evaluation has a fixed order (each neuron sums its non-zero weights in row order, then adds its bias, then
applies the C library's ``tanh``), as ncframe's own evaluator does. Until session 14 it was batched numpy
products, ``values <- act(values @ W + b)`` repeated as often as the deepest genome is deep (the same values,
the layer-by-layer ones): their BLAS kernels and numpy's SIMD loops are chosen by CPU at run time and round
another way on another machine, and NEAT's selection turns a last-bit difference into other networks. The
activations are ncframe's (``ncframe.activations``) computed with the same operations; a config naming one this
kernel does not know falls back to ``union``.
"""

from __future__ import annotations

import math

import numpy as np

from ncframe.errors import SimulationError
from ncframe.jit import kernel

from .genome import Genomes
from .innovation import InnovationTracker


#: activation name -> (code, gain) of :func:`_forward`: ncframe's functions (``ncframe.activations``), the logistic
#: ones as 0.5 (1 + tanh(gain x)) like its in-place forms (gain 0.5: 1/(1+e^-x); 2.45: NEAT's 1/(1+e^-4.9x))
KERNEL_ACTIVATIONS = {"identity": (0, 0.0), "tanh": (1, 0.0), "sigmoid": (2, 0.5), "neat_sigmoid": (2, 2.45),
                      "relu": (3, 0.0)}


def supports(activation: str, output_activation: str) -> bool:
    """Whether the dense mode knows both activations (else the evolver uses ``union``)."""
    return activation in KERNEL_ACTIVATIONS and output_activation in KERNEL_ACTIVATIONS


class DensePolicy:
    """Genomes ``0..P-1`` as one :class:`ncframe.api.Policy`.

    Each genome gets its own neuron columns, padded to the largest genome: inputs, outputs,
    then its hidden neurons in id order. ``W[p, source column, target column - n_inputs]`` holds
    genome ``p``'s enabled weights; the kernel reads each column's non-zero ones (:func:`_incoming`) and
    evaluates the genome's own columns only. ``passes`` is the depth of the deepest genome.
    """

    def __init__(self, genomes: Genomes, tracker: InnovationTracker, activation: str, output_activation: str):
        n_in, n_out = tracker.n_inputs, tracker.n_outputs
        fixed = n_in + n_out
        self.size = p = len(genomes)
        self.n_inputs = n_in
        self.n_outputs = n_out
        has_bias = bool(genomes.bias[:, n_in:].any())  # False for the zero-width matrix (biases not evolved)
        self._weights, self._bias, passes, self._sizes, self._order = _layout(
            genomes.enabled, genomes.weight, genomes.bias, tracker.source, tracker.target, tracker.count, n_in, fixed,
            tracker.next_node, has_bias,
        )
        if passes < 0:
            raise SimulationError("a NEAT genome has a cycle; the dense evaluation needs feed-forward genomes")
        self.n_neurons = self._weights.shape[1]
        self._first, self._sources, self._edge_weights = _incoming(self._weights, self._sizes, n_in)
        self.passes = int(passes)
        self._has_bias = has_bias
        self._hidden = KERNEL_ACTIVATIONS[activation]
        self._output = KERNEL_ACTIVATIONS[output_activation]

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
            rows = np.arange(k)
        else:
            rows = np.asarray(rows)
            if rows.dtype.kind not in "iu":
                raise SimulationError(f"rows has dtype {rows.dtype}; give the individuals' indices as integers")
            rows = rows.astype(np.int64)
            if rows.shape != (k,) or (k and (rows.min() < 0 or rows.max() >= self.size)):
                raise SimulationError(f"rows must be {k} indices in 0..{self.size - 1}")
        out = np.empty((k, batch, self.n_outputs))
        _forward(obs, rows, self._first, self._sources, self._edge_weights, self._bias, self._sizes, self._order,
                 self.n_inputs, self.n_outputs,
                 self._hidden[0], self._hidden[1], self._output[0], self._output[1], self._has_bias,
                 np.empty(self.n_neurons), out)
        return out[:, 0, :] if squeeze else out


@kernel
def _activate(code, gain, z):
    if code == 1:
        return math.tanh(z)
    if code == 2:
        return (math.tanh(z * gain) + 1.0) * 0.5
    if code == 3 and z < 0.0:  # a NaN stays NaN, as np.maximum keeps it
        return 0.0
    return z


@kernel
def _forward(obs, rows, first, sources, edge_weights, biases, sizes, order, n_in, n_out, hidden_code, hidden_gain,
             output_code, output_gain, has_bias, values, out):
    """``out[r, b]`` = the outputs of genome ``g = rows[r]`` on inputs ``obs[r, b]``: its ``sizes[g]`` columns
    computed once each, in the topological ``order[g]`` (:func:`_layout`), each summing its non-zero weights in
    row order (:func:`_incoming`), adding its bias, applying its activation (``values`` is scratch). That is what
    ``depth`` Jacobi passes ``values <- act(values @ W + b)`` converge to, bit for bit, with one activation per
    neuron instead of one per neuron and pass."""
    for r in range(rows.shape[0]):
        g = rows[r]
        n = sizes[g]
        for b in range(obs.shape[1]):
            for i in range(n_in):
                values[i] = obs[r, b, i]
            for q in range(n - n_in):
                t = order[g, q]
                j = t - n_in
                s = 0.0
                for e in range(first[g, j], first[g, j + 1]):
                    s += values[sources[e]] * edge_weights[e]
                if has_bias:
                    s += biases[g, j]
                if j < n_out:
                    values[t] = _activate(output_code, output_gain, s)
                else:
                    values[t] = _activate(hidden_code, hidden_gain, s)
            for j in range(n_out):
                out[r, b, j] = values[n_in + j]


@kernel
def _incoming(weights, sizes, n_in):
    """Each genome's non-zero weights by target column, sources in row order: target ``j`` of genome ``g`` sums
    ``sources[e]`` times ``edge_weights[e]`` for ``e`` in ``first[g, j]:first[g, j + 1]``."""
    p, n, m = weights.shape
    first = np.zeros((p, m + 1), dtype=np.int64)
    total = 0
    for g in range(p):
        for j in range(sizes[g] - n_in):
            for i in range(sizes[g]):
                if weights[g, i, j] != 0.0:
                    total += 1
    sources = np.empty(total, dtype=np.int64)
    edge_weights = np.empty(total)
    e = 0
    for g in range(p):
        for j in range(m):
            first[g, j] = e
            if j < sizes[g] - n_in:
                for i in range(sizes[g]):
                    if weights[g, i, j] != 0.0:
                        sources[e] = i
                        edge_weights[e] = weights[g, i, j]
                        e += 1
        first[g, m] = e
    return first, sources, edge_weights


@kernel
def _layout(enabled, weight, bias, source, target, count, n_in, fixed, next_node, has_bias):
    """Every genome's enabled genes scattered into ``weights[p, source column, target column - n_in]`` (and its
    evolved biases into ``biases[p, column - n_in]``); returns both, the forward passes needed (-1: a
    genome has a cycle), and each genome's own columns and depth.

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
    sizes = np.zeros(p, dtype=np.int64)
    order = np.zeros((p, n - n_in), dtype=np.int64)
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
        top = placed = computed = 0
        for u in range(m):
            if waiting[u] == 0:
                ready[top] = u
                top += 1
        while top:
            top -= 1
            u = ready[top]
            placed += 1
            if u >= n_in:  # Kahn's order is a topological one: each neuron after all of its sources
                order[i, computed] = u
                computed += 1
            for q in range(out_start[u], out_start[u + 1]):
                v = to[out_edges[q]]
                depth[v] = max(depth[v], depth[u] + 1)
                waiting[v] -= 1
                if waiting[v] == 0:
                    ready[top] = v
                    top += 1
        if placed < m:
            return weights, biases, -1, sizes, order
        sizes[i] = m
        for u in range(n_in, m):
            deepest = max(deepest, depth[u])
    return weights, biases, deepest, sizes, order
