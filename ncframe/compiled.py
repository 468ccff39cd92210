"""The compiled form of a network: one topology, a whole population of weight vectors.

The GA trains many parameter vectors of one topology at once, and the simulator steps
all of them together, so evaluation is one vectorised call per layer per control step:
the whole population's forward pass is one compiled call (:mod:`ncframe.forward`).
"""

from __future__ import annotations

import numpy as np

from .activations import get_activation
from .forward import ACTIVATION_CODES, LOGISTIC_GAINS, forward
from .errors import NetworkError
from .network import Network


class CompiledNetwork:
    """A feed-forward topology prepared for batched evaluation.

    Parameter vectors follow :meth:`ncframe.network.Network.parameters`: enabled connection
    weights in connection order, then the biases of the non-input neurons in neuron order.
    Neurons are evaluated layer by layer (a neuron's layer is one more than its deepest
    source's), each summing its incoming connections in connection order and then adding its
    bias, in :func:`ncframe.forward.forward`.
    """

    def __init__(self, network: Network):
        if not network.feed_forward:
            raise NetworkError(
                "this network is recurrent (\"feed_forward\": false), and ncframe compiles feed-forward networks "
                "only (the GA and the simulators use the compiled form); remove its cycles and set "
                "\"feed_forward\": true"
            )
        self.network = network
        index = network.index_of()
        self.n_neurons = len(network.neurons)
        self.n_inputs = network.n_inputs
        self.n_outputs = network.n_outputs
        self.input_columns = np.array([index[i] for i in network.inputs], dtype=np.intp)
        self.output_columns = np.array([index[i] for i in network.outputs], dtype=np.intp)
        enabled = network.enabled_connections
        self.n_weights = len(enabled)
        non_inputs = [n for n in network.neurons if n.kind != "input"]
        self.n_params = self.n_weights + len(non_inputs)
        bias_param = {n.id: self.n_weights + k for k, n in enumerate(non_inputs)}
        incoming: dict[int, list[int]] = {i: [] for i in network.neuron_ids}  # parameter indices, connection order
        for k, c in enumerate(enabled):
            incoming[c.target].append(k)
        order = _evaluation_order(network, index, {i: [enabled[k].source for k in ks] for i, ks in incoming.items()})
        first = np.cumsum([0] + [len(incoming[i]) for i in order])
        codes, gains = [], []
        for i in order:
            name = network.neurons[index[i]].activation
            if name not in ACTIVATION_CODES:
                get_activation(name)  # raises, naming the known activations
                raise NetworkError(f"activation {name!r} has no compiled form; known: {', '.join(ACTIVATION_CODES)}")
            codes.append(ACTIVATION_CODES[name])
            gains.append(LOGISTIC_GAINS.get(name, 1.0))
        weights = [k for i in order for k in incoming[i]]
        self._kernel_args = (
            self.input_columns,
            self.output_columns,
            np.array([index[i] for i in order], dtype=np.intp),
            first.astype(np.intp),
            np.array([index[enabled[k].source] for k in weights], dtype=np.intp),
            np.array(weights, dtype=np.intp),
            np.array([bias_param[i] for i in order], dtype=np.intp),
            np.array(codes, dtype=np.intp),
            np.array(gains, dtype=float),
        )

    def bind(self, params: np.ndarray) -> "PopulationPolicy":
        """Prepare ``params`` (shape ``(population, n_params)`` or ``(n_params,)``) for evaluation."""
        return PopulationPolicy(self, np.atleast_2d(np.asarray(params, dtype=float)))


class PopulationPolicy:
    """A compiled network bound to a population of parameter vectors: the simulator's policy.

    ``act(observations, rows)`` evaluates individuals ``rows`` (all when ``None``) on their
    own observations in one compiled call.
    """

    def __init__(self, compiled: CompiledNetwork, params: np.ndarray):
        params = np.array(params, dtype=float, order="C")  # our own copy: the caller may reuse its array
        if params.ndim != 2 or params.shape[1] != compiled.n_params:
            raise NetworkError(
                f"parameters have shape {params.shape}; this topology needs (population, {compiled.n_params})"
            )
        params.flags.writeable = False  # the kernel indexes it unchecked: its shape must stay as checked
        self.compiled = compiled
        self.params = params
        self.size = params.shape[0]
        self.n_inputs = compiled.n_inputs
        self.n_outputs = compiled.n_outputs
        self._everyone = np.arange(self.size, dtype=np.intp)
        self._values = np.zeros(compiled.n_neurons)  # the kernel's scratch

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
            raise NetworkError(f"observations have shape {np.shape(observations)}; the network takes {self.n_inputs} "
                               f"inputs: expected (k, {self.n_inputs}), or (k, batch, {self.n_inputs}) for several "
                               "inputs per individual (the simulator's n_inputs must match what it passes)")
        k, batch, _ = obs.shape
        if rows is None:
            if k != self.size:
                raise NetworkError(f"got {k} observation rows for a population of {self.size}; pass rows=")
            select = self._everyone
        else:
            given = np.asarray(rows)
            if given.size and given.dtype.kind not in "iu":  # a bool mask or floats would be cast silently
                hint = " (for a boolean mask pass np.flatnonzero(mask))" if given.dtype.kind == "b" else ""
                raise NetworkError(f"rows has dtype {given.dtype}; expected integer indices of individuals{hint}")
            select = given.astype(np.intp, copy=False)
            if select.shape != (k,):
                raise NetworkError(f"rows has shape {select.shape}; expected ({k},), one per observation row")
        out = np.empty((k, batch, self.n_outputs))
        bad = forward(obs, select, self.params, *self.compiled._kernel_args, self._values, out)
        if bad >= 0:
            raise NetworkError(f"rows[{bad}] = {select[bad]} is not an individual of this population (0..{self.size - 1})")
        return out[:, 0, :] if squeeze else out

    def evaluate_all(self, inputs: np.ndarray) -> np.ndarray:
        """Every individual on the same inputs ``(batch, n_inputs)``: returns ``(P, batch, n_outputs)``."""
        inputs = np.asarray(inputs, dtype=float)
        return self.act(np.broadcast_to(inputs, (self.size, *inputs.shape)))


def _evaluation_order(network: Network, index: dict[int, int], sources: dict[int, list[int]]) -> list[int]:
    """The non-input neurons layer by layer (a layer is one more than its deepest source's), by column within one."""
    depth = {i: 0 for i in network.inputs}
    for node in network.topological_order():
        if network.neurons[index[node]].kind != "input":
            depth[node] = 1 + max((depth[s] for s in sources[node]), default=0)
    return sorted((i for i, d in depth.items() if d > 0), key=lambda i: (depth[i], index[i]))
