"""Batched evaluation: genomes that share a topology go through one compiled network together.

A topology is the set of enabled connection genes (hidden neurons follow from it), keyed
by its packed bit row; compiled networks are cached across generations.

Four modes (``batch_mode``), all giving the same outputs:

- ``dense`` (default): no compiled networks at all; the population is one
  :class:`~.dense.DensePolicy` over padded weight matrices (see dense.py).

- ``union``: genomes are packed into as few *carrier* topologies as possible,
  each the union of its genomes' enabled genes, kept acyclic. A genome runs through its
  carrier with weight 0 on every carrier connection it lacks, which changes nothing: a
  missing hidden neuron only feeds others through zero weights. Usually the whole
  population shares one carrier, so a generation is one compiled network and one bind.
- ``composite``: one group per exact topology, handed to the simulator as a single
  :class:`CompositePolicy` that dispatches rows to the per-topology policies.
- ``per_topology``: one simulator call per exact topology group.

Both group modes keep the simulator to a single call per generation except
``per_topology``, which matters for simulators with per-call overhead (a physics batch).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

import ncframe
from ncframe.api import check_fitness
from ncframe.errors import SimulationError

from .dense import DensePolicy
from .genome import Genomes, neuron_list
from .innovation import InnovationTracker


@dataclass(frozen=True)
class Topology:
    """One compiled topology and where its parameters come from in the gene matrices."""

    compiled: ncframe.CompiledNetwork
    weight_columns: np.ndarray  # gene columns feeding the network's connections
    bias_nodes: np.ndarray  # node ids of the non-input neurons, in neuron order
    # When several columns (the same source -> target created in different generations, carried by
    # different genomes) feed one carrier connection: (first column per connection, the other
    # columns, their connection); a genome carries at most one of them. None when columns map 1:1.
    merge: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


class TopologyCache:
    """Compiled topologies by enabled-gene key; least recently used ones are dropped past ``size``."""

    def __init__(self, tracker: InnovationTracker, activation: str, output_activation: str, size: int = 4096):
        self.tracker = tracker
        self.activation = activation
        self.output_activation = output_activation
        self.size = size
        self._cache: OrderedDict[bytes, Topology] = OrderedDict()
        self.misses = 0

    def clear(self) -> None:
        """Forget every topology (their keys are gene columns, which compaction renumbers)."""
        self._cache.clear()

    def get(self, key: bytes, enabled_row: np.ndarray) -> Topology:
        found = self._cache.get(key)
        if found is not None:
            self._cache.move_to_end(key)
            return found
        self.misses += 1
        tracker = self.tracker
        cols = np.flatnonzero(enabled_row[: tracker.count])
        sources, targets = tracker.source[cols], tracker.target[cols]
        ends = np.union1d(sources, targets)
        hidden = ends[ends >= tracker.n_inputs + tracker.n_outputs].tolist()
        neurons = neuron_list(None, 0, tracker, hidden, self.activation, self.output_activation)
        slot: dict[tuple[int, int], int] = {}
        connections = []
        for k, s, t in zip(tracker.innovation[cols].tolist(), sources.tolist(), targets.tolist()):
            if (s, t) not in slot:
                slot[(s, t)] = len(connections)
                connections.append(ncframe.Connection(s, t, 0.0, True, k))
        merge = None
        if len(connections) < cols.size:
            slots = np.array([slot[(s, t)] for s, t in zip(sources.tolist(), targets.tolist())], dtype=np.intp)
            first = np.full(len(connections), -1, dtype=np.intp)
            for position in range(cols.size - 1, -1, -1):
                first[slots[position]] = position
            others = np.setdiff1d(np.arange(cols.size), first)
            merge = (first, others, slots[others])
        network = ncframe.Network(neurons, connections)
        topology = Topology(
            ncframe.CompiledNetwork(network),
            cols,
            np.array([n.id for n in neurons if n.kind != "input"], dtype=np.intp),
            merge,
        )
        self._cache[key] = topology
        if len(self._cache) > self.size:
            self._cache.popitem(last=False)
        return topology


def group_by_topology(genomes: Genomes, cache: TopologyCache) -> list[tuple[Topology, np.ndarray]]:
    """``(topology, rows)`` for every distinct topology, in order of first appearance."""
    enabled = genomes.enabled[:, : cache.tracker.count]
    packed = np.packbits(enabled, axis=1)
    groups: dict[bytes, list[int]] = {}
    for i, row in enumerate(packed):
        groups.setdefault(row.tobytes().rstrip(b"\0"), []).append(i)
    return [(cache.get(key, enabled[rows[0]]), np.asarray(rows, dtype=np.intp)) for key, rows in groups.items()]


def union_groups(genomes: Genomes, cache: TopologyCache) -> list[tuple[Topology, np.ndarray]]:
    """``(carrier topology, rows)``: one carrier for everyone when the union of enabled genes is acyclic.

    Otherwise a depth-first order of the union's neurons splits the population: genomes whose
    every enabled connection runs forward in that order share one (acyclic) carrier, and the
    rest are packed again the same way; what is still left goes greedily, topology by topology.
    """
    tracker = cache.tracker
    enabled = genomes.enabled[:, : tracker.count]
    remaining = np.arange(len(genomes))
    carriers: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(8):
        union = enabled[remaining].any(axis=0)
        if _acyclic(union, tracker):
            carriers.append((union, remaining))
            remaining = remaining[:0]
            break
        rank = _depth_first_rank(union, tracker)
        forward = rank[tracker.source] < rank[tracker.target]
        fits = ~(enabled[remaining] & ~forward).any(axis=1)
        if not fits.any():
            break
        members = remaining[fits]
        carriers.append((enabled[members].any(axis=0), members))
        remaining = remaining[~fits]
    if remaining.size:
        carriers.extend(_greedy_carriers(enabled, remaining, tracker))
    return [(cache.get(np.packbits(mask).tobytes().rstrip(b"\0"), mask), rows) for mask, rows in carriers]


def _greedy_carriers(
    enabled: np.ndarray, rows: np.ndarray, tracker: InnovationTracker
) -> list[tuple[np.ndarray, np.ndarray]]:
    carriers: list[tuple[np.ndarray, list[int]]] = []  # (enabled-gene mask, rows)
    packed = np.packbits(enabled[rows], axis=1)
    groups: dict[bytes, list[int]] = {}
    for i, row in zip(rows.tolist(), packed):
        groups.setdefault(row.tobytes(), []).append(i)
    # largest topologies first, so that most others are subsets of a carrier (no cycle check needed)
    for members in sorted(groups.values(), key=lambda r: -int(enabled[r[0]].sum())):
        mask = enabled[members[0]]
        for k, (carrier, held) in enumerate(carriers):
            merged = carrier | mask
            if np.array_equal(merged, carrier) or _acyclic(merged, tracker):
                carriers[k] = (merged, held + members)
                break
        else:
            carriers.append((mask.copy(), list(members)))
    return [(mask, np.asarray(sorted(held), dtype=np.intp)) for mask, held in carriers]


def _depth_first_rank(mask: np.ndarray, tracker: InnovationTracker) -> np.ndarray:
    """Rank of every node id in a reverse post-order of the graph of ``mask``: only back edges run backwards."""
    cols = np.flatnonzero(mask)
    successors: dict[int, list[int]] = {}
    for s, t in zip(tracker.source[cols].tolist(), tracker.target[cols].tolist()):
        successors.setdefault(s, []).append(t)
    rank = np.zeros(tracker.next_node, dtype=np.int64)
    visited: set[int] = set()
    post: list[int] = []
    for start in list(tracker.input_ids) + sorted(successors):
        if start in visited:
            continue
        visited.add(start)
        stack = [(start, iter(successors.get(start, ())))]
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                stack.pop()
                post.append(node)
            elif child not in visited:
                visited.add(child)
                stack.append((child, iter(successors.get(child, ()))))
    for position, node in enumerate(reversed(post)):
        rank[node] = position
    return rank


def _acyclic(mask: np.ndarray, tracker: InnovationTracker) -> bool:
    """Whether the connections of gene columns ``mask`` form a directed acyclic graph (Kahn)."""
    cols = np.flatnonzero(mask)
    sources, targets = tracker.source[cols].tolist(), tracker.target[cols].tolist()
    indegree: dict[int, int] = {}
    successors: dict[int, list[int]] = {}
    for s, t in zip(sources, targets):
        indegree[t] = indegree.get(t, 0) + 1
        successors.setdefault(s, []).append(t)
    ready = [n for n in successors if n not in indegree]
    seen = 0
    while ready:
        node = ready.pop()
        for t in successors.get(node, ()):
            seen += 1
            indegree[t] -= 1
            if indegree[t] == 0:
                ready.append(t)
    return seen == len(sources)


def parameters(genomes: Genomes, topology: Topology, rows: np.ndarray) -> np.ndarray:
    """The ``(len(rows), n_params)`` matrix in :meth:`ncframe.Network.parameters` layout.

    A connection a genome lacks or has disabled gets weight 0 (only union carriers have such).
    """
    cols = topology.weight_columns
    if not genomes.bias.shape[1]:  # biases off: all 0
        weights = genomes.weight[np.ix_(rows, cols)] * genomes.enabled[np.ix_(rows, cols)]
        return _with_biases(weights, np.zeros((rows.size, topology.bias_nodes.size)), topology)
    if rows.size == len(genomes):  # one carrier for everyone: rows are 0..P-1
        weights = genomes.weight[:, cols] * genomes.enabled[:, cols]
        return _with_biases(weights, genomes.bias[:, topology.bias_nodes], topology)
    weights = genomes.weight[np.ix_(rows, cols)] * genomes.enabled[np.ix_(rows, cols)]
    return _with_biases(weights, genomes.bias[np.ix_(rows, topology.bias_nodes)], topology)


def _with_biases(weights: np.ndarray, biases: np.ndarray, topology: Topology) -> np.ndarray:
    if topology.merge is not None:  # a genome carries at most one of the merged columns
        first, others, slots = topology.merge
        merged = weights[:, first]
        np.add.at(merged, (slice(None), slots), weights[:, others])
        weights = merged
    return np.concatenate([weights, biases], axis=1)


class CompositePolicy:
    """A whole population as one :class:`ncframe.api.Policy`: rows are dispatched to per-topology policies."""

    def __init__(self, parts: Sequence[tuple[object, np.ndarray]], size: int, n_inputs: int, n_outputs: int):
        self.parts = list(parts)  # (PopulationPolicy, global rows)
        self.size = size
        self.n_inputs = n_inputs
        self.n_outputs = n_outputs
        self._group = np.empty(size, dtype=np.intp)
        self._local = np.empty(size, dtype=np.intp)
        for g, (_, rows) in enumerate(self.parts):
            self._group[rows] = g
            self._local[rows] = np.arange(rows.size)

    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        obs = np.asarray(observations, dtype=float)
        out = np.empty((*obs.shape[:-1], self.n_outputs))
        if rows is None:
            if obs.shape[0] != self.size:
                raise SimulationError(f"got {obs.shape[0]} observation rows for a population of {self.size}")
            for policy, members in self.parts:
                out[members] = policy.act(obs[members])
            return out
        rows = np.asarray(rows, dtype=np.intp)
        groups = self._group[rows]
        for g in np.unique(groups):
            mask = groups == g
            out[mask] = self.parts[g][0].act(obs[mask], self._local[rows[mask]])
        return out


class EpisodeSeeds(Sequence):
    """Per-individual SeedSequences, made only when a simulator asks for one (XOR never does)."""

    def __init__(
        self, root: np.random.SeedSequence, key: tuple[int, ...], size: int, indices: np.ndarray | None = None
    ):
        self._root = root
        self._key = key
        self._indices = indices
        self._size = size if indices is None else len(indices)

    def select(self, rows: np.ndarray) -> EpisodeSeeds:
        """The seeds of individuals ``rows`` (still lazy)."""
        base = np.arange(self._size) if self._indices is None else self._indices
        return EpisodeSeeds(self._root, self._key, 0, base[np.asarray(rows, dtype=np.intp)])

    def __len__(self) -> int:
        return self._size

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(self._size))]
        if index < 0:
            index += self._size
        if not 0 <= index < self._size:
            raise IndexError(index)
        if self._indices is not None:
            index = int(self._indices[index])
        return np.random.SeedSequence(self._root.entropy, spawn_key=(*self._root.spawn_key, *self._key, index))


def evaluate_population(
    simulator: ncframe.Simulator,
    genomes: Genomes,
    cache: TopologyCache,
    seeds: Sequence[np.random.SeedSequence],
    *,
    mode: str,
) -> tuple[ncframe.Evaluation, int]:
    """Evaluate every genome once; returns the evaluation (population order) and the number of compiled groups."""
    size = len(genomes)
    if mode == "dense":
        policy = DensePolicy(genomes, cache.tracker, cache.activation, cache.output_activation)
        evaluation = simulator.evaluate(policy, seeds=seeds)
        _check(simulator, evaluation, size)
        return evaluation, 1
    groups = union_groups(genomes, cache) if mode == "union" else group_by_topology(genomes, cache)
    if mode == "union" and len(groups) == 1:
        topology, rows = groups[0]
        evaluation = simulator.evaluate(topology.compiled.bind(parameters(genomes, topology, rows)), seeds=seeds)
        _check(simulator, evaluation, size)
        return evaluation, 1
    if mode in ("union", "composite"):
        parts = [(t.compiled.bind(parameters(genomes, t, rows)), rows) for t, rows in groups]
        policy = CompositePolicy(parts, size, simulator.n_inputs, simulator.n_outputs)
        evaluation = simulator.evaluate(policy, seeds=seeds)
        _check(simulator, evaluation, size)
        return evaluation, len(groups)
    fitness = np.empty(size)
    details: dict[str, np.ndarray] = {}
    for topology, rows in groups:
        part = simulator.evaluate(
            topology.compiled.bind(parameters(genomes, topology, rows)), seeds=_select(seeds, rows)
        )
        _check(simulator, part, rows.size)
        fitness[rows] = part.fitness
        for name, values in part.details.items():
            values = np.asarray(values)
            if name not in details:
                details[name] = np.empty(size, dtype=values.dtype)
            details[name][rows] = values
    return ncframe.Evaluation(fitness=fitness, details=details), len(groups)


def _select(seeds: Sequence[np.random.SeedSequence], rows: np.ndarray) -> Sequence[np.random.SeedSequence]:
    if isinstance(seeds, EpisodeSeeds):
        return seeds.select(rows)
    return [seeds[int(i)] for i in rows]


def _check(simulator: ncframe.Simulator, evaluation: ncframe.Evaluation, size: int) -> None:
    check_fitness(simulator, evaluation, size)
