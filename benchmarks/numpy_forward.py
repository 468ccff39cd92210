"""The numpy forward pass ncframe used up to commit 226b5f8: a baseline for bench_racecar.py.

``ncframe.compiled`` as it was then, unchanged but for its name: one batched matrix product per
layer over the population (OpenBLAS), the biases, numpy's in-place activations, the row-subset
weight cache. It gives ncframe's outputs up to the last bits (another summation order), so the
benchmark can measure what the compiled kernel (``ncframe.forward``) buys against it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ncframe.activations import get_activation
from ncframe.errors import NetworkError
from ncframe.network import Network


@dataclass(frozen=True)
class _Layer:
    targets: np.ndarray  # column indices of the neurons this layer computes
    target_index: slice | np.ndarray  # the same as a slice when they are consecutive (cheaper to index)
    groups: tuple[tuple[object, np.ndarray], ...]  # (in-place activation fn, positions within targets)
    weight_params: np.ndarray  # parameter indices of the weights into this layer
    weight_sources: np.ndarray  # their source columns
    weight_targets: np.ndarray  # their target positions within the layer
    bias_params: np.ndarray  # parameter index of each target's bias


class NumpyCompiledNetwork:
    """A feed-forward topology prepared for batched evaluation.

    Parameter vectors follow :meth:`ncframe.network.Network.parameters`: enabled connection
    weights in connection order, then the biases of the non-input neurons in neuron order.
    """

    def __init__(self, network: Network):
        if not network.feed_forward:
            raise NetworkError("the compiled form evaluates feed-forward networks only; this one is recurrent")
        self.network = network
        index = network.index_of()
        self.n_neurons = len(network.neurons)
        self.n_inputs = network.n_inputs
        self.n_outputs = network.n_outputs
        self.input_columns = np.array([index[i] for i in network.inputs], dtype=np.intp)
        self.output_columns = np.array([index[i] for i in network.outputs], dtype=np.intp)
        self.input_index, self.output_index = _as_index(self.input_columns), _as_index(self.output_columns)
        enabled = network.enabled_connections
        self.n_weights = len(enabled)
        self._weight_rows = np.array([index[c.target] for c in enabled], dtype=np.intp)
        self._weight_cols = np.array([index[c.source] for c in enabled], dtype=np.intp)
        self._bias_columns = np.array(
            [index[n.id] for n in network.neurons if n.kind != "input"], dtype=np.intp
        )
        self.n_params = self.n_weights + len(self._bias_columns)
        self.layers = self._layers(network, index)

    def _layers(self, network: Network, index: dict[int, int]) -> tuple[_Layer, ...]:
        neurons = {n.id: n for n in network.neurons}
        incoming: dict[int, list[int]] = {i: [] for i in network.neuron_ids}
        for c in network.enabled_connections:
            incoming[c.target].append(c.source)
        depth = {i: 0 for i in network.inputs}
        for node in network.topological_order():
            if neurons[node].kind != "input":
                depth[node] = 1 + max((depth[s] for s in incoming[node]), default=0)
        bias_param = {col: self.n_weights + k for k, col in enumerate(self._bias_columns.tolist())}
        layers = []
        for d in sorted({v for v in depth.values() if v > 0}):
            ids = sorted((i for i, v in depth.items() if v == d), key=lambda i: index[i])
            targets = np.array([index[i] for i in ids], dtype=np.intp)
            position = {col: k for k, col in enumerate(targets.tolist())}
            into = [k for k, row in enumerate(self._weight_rows.tolist()) if row in position]
            names = [neurons[i].activation for i in ids]
            groups = tuple(
                (get_activation(name, in_place=True), np.array([k for k, n in enumerate(names) if n == name], dtype=np.intp))
                for name in dict.fromkeys(names)
            )
            layers.append(
                _Layer(
                    targets=targets,
                    target_index=_as_index(targets),
                    groups=groups,
                    weight_params=np.array(into, dtype=np.intp),
                    weight_sources=self._weight_cols[into],
                    weight_targets=np.array([position[self._weight_rows[k]] for k in into], dtype=np.intp),
                    bias_params=np.array([bias_param[col] for col in targets.tolist()], dtype=np.intp),
                )
            )
        return tuple(layers)

    def bind(self, params: np.ndarray) -> "NumpyPopulationPolicy":
        """Prepare ``params`` (shape ``(population, n_params)`` or ``(n_params,)``) for evaluation."""
        params = np.atleast_2d(np.asarray(params, dtype=float))
        if params.ndim != 2 or params.shape[1] != self.n_params:
            raise NetworkError(
                f"parameters have shape {params.shape}; this topology needs (population, {self.n_params})"
            )
        return NumpyPopulationPolicy(self, params)


class NumpyPopulationPolicy:
    """A compiled network bound to a population of parameter vectors: the simulator's policy.

    ``act(observations, rows)`` evaluates individuals ``rows`` (all when ``None``) on their
    own observations in one vectorised call.
    """

    def __init__(self, compiled: NumpyCompiledNetwork, params: np.ndarray):
        self.compiled = compiled
        self.params = params
        self.size = params.shape[0]
        self.n_inputs = compiled.n_inputs
        self.n_outputs = compiled.n_outputs
        # Per layer: (P, n_neurons, n_targets), so that activations @ W gives the layer's inputs.
        self._layer_weights = []
        self._layer_biases = []
        for layer in compiled.layers:
            w = np.zeros((self.size, compiled.n_neurons, len(layer.targets)))
            w[:, layer.weight_sources, layer.weight_targets] = params[:, layer.weight_params]
            self._layer_weights.append(w)
            self._layer_biases.append(params[:, None, layer.bias_params])  # (P, 1, n_targets): broadcasts over batch
        self._rows_key: bytes | None = None
        self._rows_cached: tuple[list[np.ndarray], list[np.ndarray]] = ([], [])

    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Outputs for ``observations`` of shape ``(k, n_inputs)`` or ``(k, batch, n_inputs)``.

        ``rows`` (length ``k``) says which individuals the observations belong to; ``None``
        means all of them, in order (``k`` must then equal the population size).
        """
        obs = np.asarray(observations, dtype=float)
        squeeze = obs.ndim == 2
        if squeeze:
            obs = obs[:, None, :]
        if obs.ndim != 3 or obs.shape[-1] != self.n_inputs:
            raise NetworkError(f"observations have shape {observations.shape}; expected (k, {self.n_inputs})")
        k, batch, _ = obs.shape
        if rows is None:
            if k != self.size:
                raise NetworkError(f"got {k} observation rows for a population of {self.size}; pass rows=")
            weights, biases = self._layer_weights, self._layer_biases
        else:
            weights, biases = self._rows(np.asarray(rows, dtype=np.intp))
        compiled = self.compiled
        values = np.zeros((k, batch, compiled.n_neurons))
        values[:, :, compiled.input_index] = obs
        for layer, w, b in zip(compiled.layers, weights, biases):
            z = np.matmul(values, w)
            z += b
            if len(layer.groups) == 1:  # one activation for the whole layer: no per-group gather
                values[:, :, layer.target_index] = layer.groups[0][0](z)
                continue
            for fn, positions in layer.groups:
                values[:, :, layer.targets[positions]] = fn(z[:, :, positions])
        out = values[:, :, compiled.output_index]
        return out[:, 0, :] if squeeze else out

    def _rows(self, select: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The layers' weights and biases of individuals ``select``, gathered once per distinct set.

        A simulator asks for the same running rows step after step until an episode ends, and
        the gather costs more than the layer's product.
        """
        key = select.tobytes()
        if key != self._rows_key:
            self._rows_key = key
            self._rows_cached = ([w[select] for w in self._layer_weights], [b[select] for b in self._layer_biases])
        return self._rows_cached

    def evaluate_all(self, inputs: np.ndarray) -> np.ndarray:
        """Every individual on the same inputs ``(batch, n_inputs)``: returns ``(P, batch, n_outputs)``."""
        inputs = np.asarray(inputs, dtype=float)
        return self.act(np.broadcast_to(inputs, (self.size, *inputs.shape)))


def _as_index(columns: np.ndarray) -> slice | np.ndarray:
    """``columns`` as a slice when they are consecutive: the same elements, without a fancy-index gather."""
    if columns.size and np.array_equal(columns, np.arange(columns[0], columns[0] + columns.size)):
        return slice(int(columns[0]), int(columns[0]) + columns.size)
    return columns
