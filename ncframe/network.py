"""The network model: neurons, connections, validation and the versioned JSON format.

A :class:`Network` is immutable: growth operators return new networks, so a rejected
growth step can be undone by simply keeping the old object.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .activations import ACTIVATIONS
from .atomic import atomic_write_text
from .errors import NetworkError, NetworkFormatError

NeuronKind = Literal["input", "output", "hidden"]
NEURON_KINDS: tuple[str, ...] = ("input", "output", "hidden")

FORMAT_NAME = "ncframe.network"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class Neuron:
    """One neuron. Inputs pass their value through unchanged; bias and activation apply to the rest."""

    id: int
    kind: NeuronKind
    bias: float = 0.0
    activation: str = "tanh"
    label: str | None = None


@dataclass(frozen=True)
class Connection:
    """A directed connection ``source -> target``; ``innovation`` tracks its history (NEAT-style)."""

    source: int
    target: int
    weight: float = 0.0
    enabled: bool = True
    innovation: int = 0


@dataclass(frozen=True)
class Network:
    """Inputs, outputs, hidden neurons and connections, checked on construction.

    Neuron order is the order of ``neurons`` (inputs first, then outputs, then hidden, as
    built by the helpers); matrices such as :meth:`adjacency` follow that order.
    """

    neurons: tuple[Neuron, ...]
    connections: tuple[Connection, ...]
    feed_forward: bool = True
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Inputs pass values through: normalise them so JSON round-trips exactly.
        neurons = tuple(
            replace(n, bias=0.0, activation="identity") if n.kind == "input" else n for n in self.neurons
        )
        object.__setattr__(self, "neurons", neurons)
        object.__setattr__(self, "connections", tuple(self.connections))
        object.__setattr__(self, "metadata", dict(self.metadata))
        self.validate()

    # ----------------------------------------------------------------- views
    @property
    def neuron_ids(self) -> list[int]:
        return [n.id for n in self.neurons]

    def ids_of(self, kind: str) -> list[int]:
        return [n.id for n in self.neurons if n.kind == kind]

    @property
    def inputs(self) -> list[int]:
        return self.ids_of("input")

    @property
    def outputs(self) -> list[int]:
        return self.ids_of("output")

    @property
    def hidden(self) -> list[int]:
        return self.ids_of("hidden")

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_outputs(self) -> int:
        return len(self.outputs)

    @property
    def enabled_connections(self) -> list[Connection]:
        return [c for c in self.connections if c.enabled]

    def neuron(self, neuron_id: int) -> Neuron:
        for n in self.neurons:
            if n.id == neuron_id:
                return n
        raise NetworkError(f"no neuron with id {neuron_id}")

    def index_of(self) -> dict[int, int]:
        """Map neuron id -> row/column index in :meth:`adjacency`."""
        return {n.id: i for i, n in enumerate(self.neurons)}

    def adjacency(self) -> np.ndarray:
        """Connection matrix over all neurons: ``A[i, j] = 1`` when an enabled connection runs j -> i."""
        index = self.index_of()
        a = np.zeros((len(self.neurons), len(self.neurons)))
        for c in self.enabled_connections:
            a[index[c.target], index[c.source]] = 1.0
        return a

    def next_neuron_id(self) -> int:
        return max(self.neuron_ids) + 1

    def next_innovation(self) -> int:
        return max((c.innovation for c in self.connections), default=-1) + 1

    # ------------------------------------------------------------ parameters
    @property
    def parameter_names(self) -> list[str]:
        """Names of the trainable parameters in vector order: enabled weights, then biases."""
        weights = [f"w{c.source}->{c.target}" for c in self.enabled_connections]
        biases = [f"b{n.id}" for n in self.neurons if n.kind != "input"]
        return weights + biases

    def parameters(self) -> np.ndarray:
        """The trainable parameter vector: enabled connection weights in order, then non-input biases."""
        weights = [c.weight for c in self.enabled_connections]
        biases = [n.bias for n in self.neurons if n.kind != "input"]
        return np.asarray(weights + biases, dtype=float)

    def with_parameters(self, params: Sequence[float] | np.ndarray) -> Network:
        """A copy with weights and biases taken from ``params`` (the layout of :meth:`parameters`)."""
        params = np.asarray(params, dtype=float).ravel()
        n_weights = len(self.enabled_connections)
        n_biases = sum(1 for n in self.neurons if n.kind != "input")
        if params.shape[0] != n_weights + n_biases:
            raise NetworkError(
                f"parameter vector has {params.shape[0]} values; this network needs "
                f"{n_weights + n_biases} ({n_weights} weights + {n_biases} biases)"
            )
        values = iter(params[:n_weights].tolist())
        connections = [replace(c, weight=next(values)) if c.enabled else c for c in self.connections]
        biases = iter(params[n_weights:].tolist())
        neurons = [n if n.kind == "input" else replace(n, bias=next(biases)) for n in self.neurons]
        return Network(neurons, connections, feed_forward=self.feed_forward, metadata=self.metadata)

    # ------------------------------------------------------------ validation
    def validate(self) -> None:
        """Raise :class:`NetworkError` naming the offending ids if the network is malformed."""
        ids = [n.id for n in self.neurons]
        seen: set[int] = set()
        for n in self.neurons:
            if not isinstance(n.id, (int, np.integer)) or isinstance(n.id, bool):
                raise NetworkError(f"neuron id {n.id!r} is not an integer")
            if n.id in seen:
                raise NetworkError(f"duplicate neuron id {n.id}")
            seen.add(n.id)
            if n.kind not in NEURON_KINDS:
                raise NetworkError(f"neuron {n.id} has unknown kind {n.kind!r}; use one of {NEURON_KINDS}")
            if n.activation not in ACTIVATIONS:
                known = ", ".join(sorted(ACTIVATIONS))
                raise NetworkError(f"neuron {n.id} has unknown activation {n.activation!r}; known: {known}")
            if not math.isfinite(n.bias):
                raise NetworkError(f"neuron {n.id} has a non-finite bias {n.bias!r}")
        if not any(n.kind == "input" for n in self.neurons):
            raise NetworkError("network has no input neurons")
        if not any(n.kind == "output" for n in self.neurons):
            raise NetworkError("network has no output neurons")
        kinds = {n.id: n.kind for n in self.neurons}
        pairs: dict[tuple[int, int], int] = {}
        innovations: dict[int, tuple[int, int]] = {}
        for c in self.connections:
            unknown = [x for x in (c.source, c.target) if x not in seen]
            if unknown:
                raise NetworkError(
                    f"connection {c.source}->{c.target} refers to unknown neuron id(s) "
                    f"{', '.join(map(str, unknown))}; known ids: {sorted(ids)}"
                )
            if kinds[c.target] == "input":
                raise NetworkError(f"connection {c.source}->{c.target} runs into input neuron {c.target}")
            if (c.source, c.target) in pairs:
                raise NetworkError(f"duplicate connection {c.source}->{c.target}")
            pairs[(c.source, c.target)] = c.innovation
            if c.innovation in innovations:
                a, b = innovations[c.innovation]
                raise NetworkError(
                    f"connections {a}->{b} and {c.source}->{c.target} share innovation id {c.innovation}"
                )
            innovations[c.innovation] = (c.source, c.target)
            if not math.isfinite(c.weight):
                raise NetworkError(f"connection {c.source}->{c.target} has a non-finite weight {c.weight!r}")
        if self.feed_forward:
            cycle = find_cycle(ids, [(c.source, c.target) for c in self.enabled_connections])
            if cycle:
                path = " -> ".join(map(str, cycle + [cycle[0]]))
                raise NetworkError(f"feed-forward network has a cycle: {path}")

    def topological_order(self) -> list[int]:
        """Neuron ids such that every enabled connection runs from an earlier to a later id."""
        order = _kahn(self.neuron_ids, [(c.source, c.target) for c in self.enabled_connections])
        if len(order) != len(self.neurons):
            raise NetworkError("network is recurrent; it has no topological order")
        return order

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """The JSON document of ``docs/network-format.md`` (version 1)."""
        neurons = []
        for n in self.neurons:
            entry: dict[str, Any] = {"id": int(n.id), "kind": n.kind}
            if n.kind != "input":
                entry["bias"] = float(n.bias)
                entry["activation"] = n.activation
            if n.label is not None:
                entry["label"] = n.label
            neurons.append(entry)
        connections = [
            {
                "source": int(c.source),
                "target": int(c.target),
                "weight": float(c.weight),
                "enabled": bool(c.enabled),
                "innovation": int(c.innovation),
            }
            for c in self.connections
        ]
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "feed_forward": self.feed_forward,
            "neurons": neurons,
            "connections": connections,
            "metadata": dict(self.metadata),
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], *, source: str = "network document") -> Network:
        """Read a version-1 document; errors name ``source`` and the offending field."""
        if not isinstance(doc, Mapping):
            raise NetworkFormatError(f"{source}: expected a JSON object, got {type(doc).__name__}")
        if doc.get("format") != FORMAT_NAME:
            raise NetworkFormatError(f"{source}: 'format' must be {FORMAT_NAME!r}, got {doc.get('format')!r}")
        version = doc.get("version")
        if isinstance(version, bool) or not isinstance(version, int) or version != FORMAT_VERSION:  # not 1.0, true
            raise NetworkFormatError(
                f"{source}: unsupported version {doc.get('version')!r}; this ncframe reads version {FORMAT_VERSION}"
            )
        allowed = {"format", "version", "feed_forward", "neurons", "connections", "metadata"}
        extra = sorted(set(doc) - allowed)
        if extra:
            raise NetworkFormatError(f"{source}: unknown top-level key(s) {extra}; allowed: {sorted(allowed)}")
        neurons = [_neuron_from(entry, i, source) for i, entry in enumerate(_list(doc, "neurons", source))]
        connections = [
            _connection_from(entry, i, source) for i, entry in enumerate(_list(doc, "connections", source))
        ]
        feed_forward = doc.get("feed_forward", True)
        if not isinstance(feed_forward, bool):
            raise NetworkFormatError(f"{source}: 'feed_forward' must be true or false")
        metadata = doc.get("metadata", {})
        if not isinstance(metadata, Mapping):
            raise NetworkFormatError(f"{source}: 'metadata' must be an object")
        try:
            return cls(neurons, connections, feed_forward=feed_forward, metadata=metadata)
        except NetworkError as exc:
            raise NetworkError(f"{source}: {exc}") from None

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_json(cls, text: str, *, source: str = "network JSON") -> Network:
        try:
            doc = json.loads(text, object_pairs_hook=_refuse_duplicate_keys)
        except json.JSONDecodeError as exc:
            raise NetworkFormatError(f"{source}: not valid JSON ({exc})") from None
        except RecursionError:
            raise NetworkFormatError(f"{source}: not a network document (its JSON is nested too deeply to read)") \
                from None
        except _DuplicateKey as exc:
            raise NetworkFormatError(f"{source}: key {exc.args[0]!r} appears twice in one object; keep one") from None
        return cls.from_dict(doc, source=source)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write atomically (temporary file in the same folder, then rename)."""
        return atomic_write_text(Path(path), self.to_json() + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Network:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise NetworkFormatError(f"cannot read network file {path}: {exc.strerror or exc}") from None
        except UnicodeDecodeError as exc:
            raise NetworkFormatError(f"{path}: not a network JSON file (not UTF-8 text: {exc})") from None
        return cls.from_json(text, source=str(path))


def layered_network(
    n_inputs: int,
    hidden_layers: Sequence[int],
    n_outputs: int,
    *,
    activation: str = "tanh",
    input_labels: Sequence[str] | None = None,
    output_labels: Sequence[str] | None = None,
) -> Network:
    """A fully connected layered feed-forward network with all weights and biases zero.

    Ids: inputs ``0..n_inputs-1``, then outputs, then hidden neurons layer by layer.
    """
    neurons: list[Neuron] = []
    for i in range(n_inputs):
        neurons.append(Neuron(i, "input", activation="identity", label=_label(input_labels, i)))
    out_ids = list(range(n_inputs, n_inputs + n_outputs))
    for k, i in enumerate(out_ids):
        neurons.append(Neuron(i, "output", activation=activation, label=_label(output_labels, k)))
    layers = [list(range(n_inputs))]
    next_id = n_inputs + n_outputs
    for size in hidden_layers:
        layer = list(range(next_id, next_id + size))
        next_id += size
        neurons.extend(Neuron(i, "hidden", activation=activation) for i in layer)
        layers.append(layer)
    layers.append(out_ids)
    connections = []
    for src_layer, dst_layer in zip(layers, layers[1:]):
        for t in dst_layer:
            for s in src_layer:
                connections.append(Connection(s, t, 0.0, True, len(connections)))
    return Network(neurons, connections)


def find_cycle(ids: Iterable[int], edges: Iterable[tuple[int, int]]) -> list[int]:
    """Return one directed cycle as a list of ids, or ``[]`` if the graph is acyclic."""
    succ: dict[int, list[int]] = {i: [] for i in ids}
    for s, t in edges:
        succ[s].append(t)
    state: dict[int, int] = {}  # 1 = on stack, 2 = done
    for start in succ:
        if state.get(start):
            continue
        stack: list[tuple[int, Iterable[int]]] = [(start, iter(succ[start]))]
        path = [start]
        state[start] = 1
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                stack.pop()
                path.pop()
                state[node] = 2
            elif state.get(nxt) == 1:
                return path[path.index(nxt):]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append((nxt, iter(succ[nxt])))
    return []


def _kahn(ids: Sequence[int], edges: Sequence[tuple[int, int]]) -> list[int]:
    indegree = {i: 0 for i in ids}
    succ: dict[int, list[int]] = {i: [] for i in ids}
    for s, t in edges:
        succ[s].append(t)
        indegree[t] += 1
    ready = [i for i in ids if indegree[i] == 0]
    order = []
    while ready:
        node = ready.pop(0)
        order.append(node)
        for t in succ[node]:
            indegree[t] -= 1
            if indegree[t] == 0:
                ready.append(t)
    return order


def _label(labels: Sequence[str] | None, i: int) -> str | None:
    return None if labels is None else labels[i]


def _list(doc: Mapping[str, Any], key: str, source: str) -> list[Any]:
    if key not in doc:
        raise NetworkFormatError(f"{source}: missing {key!r} (a list)")
    value = doc[key]
    if not isinstance(value, list):
        raise NetworkFormatError(f"{source}: {key!r} must be a list")
    return value


def _field(entry: Mapping[str, Any], key: str, types: tuple[type, ...], where: str, default: Any = ...) -> Any:
    if key not in entry:
        if default is ...:
            raise NetworkFormatError(f"{where}: missing {key!r}")
        return default
    value = entry[key]
    if isinstance(value, bool) and bool not in types:
        raise NetworkFormatError(f"{where}: {key!r} must be {' or '.join(t.__name__ for t in types)}")
    if not isinstance(value, types):
        raise NetworkFormatError(f"{where}: {key!r} must be {' or '.join(t.__name__ for t in types)}")
    return value


class _DuplicateKey(Exception):
    pass


def _refuse_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """JSON objects with a key twice are refused: json would silently keep the last one."""
    doc: dict[str, Any] = {}
    for key, value in pairs:
        if key in doc:
            raise _DuplicateKey(key)
        doc[key] = value
    return doc


def _neuron_from(entry: Any, i: int, source: str) -> Neuron:
    where = f"{source}: neurons[{i}]"
    if not isinstance(entry, Mapping):
        raise NetworkFormatError(f"{where}: expected an object")
    extra = sorted(set(entry) - {"id", "kind", "bias", "activation", "label"})
    if extra:
        raise NetworkFormatError(f"{where}: unknown key(s) {extra}")
    kind = _field(entry, "kind", (str,), where)
    is_input = kind == "input"
    if is_input and (entry.get("bias", 0.0) != 0.0 or entry.get("activation", "identity") != "identity"):
        # inputs pass their value through; a bias or activation here would be dropped, so say so
        raise NetworkFormatError(
            f"{where}: an input neuron passes its value through and takes no 'bias' or 'activation' "
            f"(got bias={entry.get('bias', 0.0)!r}, activation={entry.get('activation', 'identity')!r}); "
            "remove them, or make the neuron hidden"
        )
    return Neuron(
        id=_field(entry, "id", (int,), where),
        kind=kind,
        bias=float(_field(entry, "bias", (int, float), where, 0.0)),
        activation=_field(entry, "activation", (str,), where, "identity" if is_input else "tanh"),
        label=_field(entry, "label", (str,), where, None),
    )


def _connection_from(entry: Any, i: int, source: str) -> Connection:
    where = f"{source}: connections[{i}]"
    if not isinstance(entry, Mapping):
        raise NetworkFormatError(f"{where}: expected an object")
    extra = sorted(set(entry) - {"source", "target", "weight", "enabled", "innovation"})
    if extra:
        raise NetworkFormatError(f"{where}: unknown key(s) {extra}")
    return Connection(
        source=_field(entry, "source", (int,), where),
        target=_field(entry, "target", (int,), where),
        weight=float(_field(entry, "weight", (int, float), where, 0.0)),
        enabled=_field(entry, "enabled", (bool,), where, True),
        innovation=_field(entry, "innovation", (int,), where, i),
    )
