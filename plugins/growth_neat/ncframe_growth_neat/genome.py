"""Genomes as rows of dense matrices, one column per innovation number, and NEAT's mutations.

Why dense: with historical markings every genome's connection genes are a subset of one
shared gene table, so a population is three ``(population, innovations)`` matrices
(present, enabled, weight). Crossover, weight mutation and the compatibility distance then
become a few passes over the whole population's matrices (compiled loops, ``compiled_ops``;
numpy draws the random numbers) instead of per-genome objects and per-gene Python code.

Node genes are implicit: a genome's hidden neurons are the endpoints of its connection
genes (add-node always creates both of a new neuron's connections, and genes are never
deleted). Node biases live in a ``(population, nodes)`` matrix and stay zero unless the
config evolves them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

import ncframe

from .compiled_ops import (
    choose_connections,
    choose_splits,
    count_genes,
    count_matching,
    cross_genes,
    disable_genes,
    metered,
    older_link,
    perturb_weights,
)
from .innovation import InnovationTracker


@dataclass
class Genomes:
    """A population of genomes: row ``i`` of every matrix is genome ``i``."""

    present: np.ndarray  # bool (P, capacity): genome has the connection gene of this innovation
    enabled: np.ndarray  # bool (P, capacity): ... and it is expressed
    weight: np.ndarray  # float (P, capacity)
    bias: np.ndarray  # float (P, node capacity), indexed by node id

    def __len__(self) -> int:
        return self.present.shape[0]

    @classmethod
    def initial(
        cls, size: int, tracker: InnovationTracker, rng: np.random.Generator, init_range: float, *,
        biases: bool = True,
    ) -> Genomes:
        """NEAT's uniform minimal start: every input connected to every output, random weights.

        ``biases = False`` (biases not evolved, e.g. a task with a bias input) keeps a zero-width
        bias matrix: every bias is 0 and no generation copies a ``(population, nodes)`` block.
        """
        capacity = max(64, tracker.count)
        present = np.zeros((size, capacity), dtype=bool)
        present[:, : tracker.n_initial] = True
        weight = np.zeros((size, capacity))
        weight[:, : tracker.n_initial] = rng.uniform(-init_range, init_range, size=(size, tracker.n_initial))
        bias = np.zeros((size, max(64, tracker.next_node) if biases else 0))
        return cls(present, present.copy(), weight, bias)

    def take(self, rows: np.ndarray | Sequence[int]) -> Genomes:
        """Copies of genomes ``rows`` (fancy indexing copies)."""
        rows = np.asarray(rows, dtype=np.intp)
        return Genomes(self.present[rows], self.enabled[rows], self.weight[rows], self.bias[rows])

    def ensure_capacity(self, n_genes: int, n_nodes: int) -> None:
        """Grow the matrices (doubling) so that ``n_genes`` innovations and ``n_nodes`` nodes fit."""
        if n_genes > self.present.shape[1]:
            extra = max(n_genes, 2 * self.present.shape[1]) - self.present.shape[1]
            pad = ((0, 0), (0, extra))
            self.present = np.pad(self.present, pad)
            self.enabled = np.pad(self.enabled, pad)
            self.weight = np.pad(self.weight, pad)
        if self.bias.shape[1] and n_nodes > self.bias.shape[1]:  # zero width: biases are off
            extra = max(n_nodes, 2 * self.bias.shape[1]) - self.bias.shape[1]
            self.bias = np.pad(self.bias, ((0, 0), (0, extra)))

    def compact(self, keep: np.ndarray) -> None:
        """Drop gene columns where ``keep`` is false (mirrors :meth:`InnovationTracker.compact`)."""
        n = keep.shape[0]
        cols = np.flatnonzero(keep)
        for name in ("present", "enabled", "weight"):
            matrix = getattr(self, name)
            kept = matrix[:, cols]
            matrix[:, : cols.size] = kept
            matrix[:, cols.size : n] = 0

    def gene_count(self) -> np.ndarray:
        return self.present.sum(axis=1)

    def hidden_nodes(self, i: int, tracker: InnovationTracker, *, enabled_only: bool = False) -> list[int]:
        """Sorted hidden node ids of genome ``i`` (endpoints of its genes beyond inputs and outputs)."""
        mask = (self.enabled if enabled_only else self.present)[i, : tracker.count]
        cols = np.flatnonzero(mask)
        ends = np.union1d(tracker.source[cols], tracker.target[cols])
        return ends[ends >= tracker.n_inputs + tracker.n_outputs].tolist()


# ------------------------------------------------------------------ networks
def to_network(
    genomes: Genomes,
    i: int,
    tracker: InnovationTracker,
    *,
    activation: str,
    output_activation: str,
    input_labels: Sequence[str] = (),
    output_labels: Sequence[str] = (),
    metadata: dict | None = None,
) -> ncframe.Network:
    """Genome ``i`` as an ncframe Network: every connection gene (disabled ones too) keeps its innovation."""
    cols = np.flatnonzero(genomes.present[i, : tracker.count])
    neurons = neuron_list(genomes, i, tracker, genomes.hidden_nodes(i, tracker), activation, output_activation,
                          input_labels, output_labels)
    connections = [
        ncframe.Connection(int(s), int(t), float(w), bool(e), int(k))
        for k, s, t, w, e in zip(
            tracker.innovation[cols], tracker.source[cols], tracker.target[cols], genomes.weight[i, cols],
            genomes.enabled[i, cols],
        )
    ]
    return ncframe.Network(neurons, connections, metadata=metadata or {})


def neuron_list(
    genomes: Genomes | None,
    i: int,
    tracker: InnovationTracker,
    hidden: Sequence[int],
    activation: str,
    output_activation: str,
    input_labels: Sequence[str] = (),
    output_labels: Sequence[str] = (),
) -> list[ncframe.Neuron]:
    """Inputs, outputs, then hidden neurons in id order (biases from ``genomes`` row ``i``, else 0)."""

    def bias(node: int) -> float:
        return 0.0 if genomes is None or node >= genomes.bias.shape[1] else float(genomes.bias[i, node])

    def label(labels: Sequence[str], k: int) -> str | None:
        return labels[k] if k < len(labels) else None

    neurons = [ncframe.Neuron(n, "input", label=label(input_labels, k)) for k, n in enumerate(tracker.input_ids)]
    neurons += [
        ncframe.Neuron(n, "output", bias(n), output_activation, label(output_labels, k))
        for k, n in enumerate(tracker.output_ids)
    ]
    neurons += [ncframe.Neuron(int(n), "hidden", bias(int(n)), activation) for n in hidden]
    return neurons


# ------------------------------------------------------------------ operators
def crossover(
    genomes: Genomes,
    fitter: np.ndarray,
    other: np.ndarray,
    rng: np.random.Generator,
    tracker: InnovationTracker,
    *,
    disabled_stays_disabled: float,
    evolve_bias: bool,
    average: np.ndarray | None = None,
    reference_disabling: bool = False,
    into: Genomes | None = None,
    start: int = 0,
) -> Genomes:
    """Children of pairs ``(fitter[k], other[k])`` aligned by innovation number, all at once.

    Matching genes take their weight from either parent at random; disjoint and excess genes
    come from the fitter parent only (so the child's structure is the fitter parent's, which
    keeps it acyclic); a gene disabled in either parent is disabled with probability
    ``disabled_stays_disabled``. Children flagged in ``average`` get the mean of the two
    parents' weights on matching genes instead (NEAT's "multipoint average" mating).
    With ``reference_disabling`` (NEAT 1.2.1's ``mate_multipoint``) a matching gene also takes its
    enabled flag from the parent its weight comes from, so a gene disabled there stays disabled;
    averaged genes follow the paper's rule.
    With ``into``, whose rows ``start : start + len(fitter)`` already hold copies of genomes
    ``fitter``, those rows become the children (no further copy) and ``into`` is returned.
    """
    if into is None:
        into, start = genomes.take(fitter), 0
    if average is None:
        average = np.zeros(len(fitter), dtype=bool)
    fitter, other = np.asarray(fitter, dtype=np.int64), np.asarray(other, dtype=np.int64)
    rows = slice(start, start + fitter.size)
    present, weight, enabled = into.present[rows], into.weight[rows], into.enabled[rows]
    from_other = rng.random(count_matching(present, genomes.present, other, tracker.count))
    child_rows, cols, mean = cross_genes(
        present, weight, enabled, genomes.present, genomes.weight, genomes.enabled,
        fitter, other, tracker.count, average, from_other, reference_disabling,
    )
    disable_genes(enabled, child_rows, cols, mean, rng.random(child_rows.size), disabled_stays_disabled,
                  reference_disabling)
    if evolve_bias:
        bias = into.bias[rows]
        pick = rng.random(bias.shape) < 0.5
        # a node the other parent lacks has bias 0 there; keep the fitter parent's value then
        has_other = node_presence(genomes, other, tracker)
        bias[...] = np.where(pick & has_other, genomes.bias[other], bias)
    return into


def node_presence(genomes: Genomes, rows: np.ndarray, tracker: InnovationTracker) -> np.ndarray:
    """Bool ``(len(rows), node capacity)``: which node ids each genome has (inputs, outputs, gene endpoints)."""
    out = np.zeros((len(rows), genomes.bias.shape[1]), dtype=bool)
    out[:, : tracker.n_inputs + tracker.n_outputs] = True
    r, c = np.nonzero(genomes.present[rows, : tracker.count])
    out[r, tracker.source[c]] = True
    out[r, tracker.target[c]] = True
    return out


def mutate_weights(
    genomes: Genomes,
    rows: np.ndarray,
    rng: np.random.Generator,
    *,
    n_genes: int,
    perturb: float,
    power: float,
    replace_range: float,
    bound: float,
) -> None:
    """In place, for genomes ``rows`` (distinct): each gene perturbed uniformly with p ``perturb``, else replaced."""
    if len(rows) == 0:
        return
    rows = np.asarray(rows, dtype=np.int64)
    n = count_genes(genomes.present, rows, n_genes)
    choice, u = rng.random(n), rng.uniform(-1.0, 1.0, n)
    perturb_weights(genomes.present, genomes.weight, rows, n_genes, choice, u, perturb, power, replace_range, bound)


def mutate_weights_reference(
    genomes: Genomes,
    rows: np.ndarray,
    rng: np.random.Generator,
    *,
    n_genes: int,
    power: float,
    replace_range: float,
    bound: float,
) -> None:
    """In place: NEAT 1.2.1's ``Genome::mutate_link_weights(power, rate=1.0, GAUSSIAN)`` for genomes ``rows``.

    Per genome, with probability 1/2 a "severe" mutation: every gene is perturbed with p 0.7, replaced
    with p 0.2, left alone with p 0.1. Otherwise, in a genome of at least 10 genes the newest fifth
    (position > 0.8 x genes, in innovation order, disabled genes counted) is perturbed with p 0.5 and
    replaced with p 0.2 (the rest untouched), and every other gene is perturbed. Perturbation and
    replacement are uniform in ``+-power`` / ``+-replace_range`` (the reference code uses the one
    value ``weight_mut_power`` = 2.5 for both); weights are capped at ``+-bound`` (8 there too).
    """
    if len(rows) == 0:
        return
    r, c = np.nonzero(genomes.present[rows, :n_genes])  # row-major: each genome's genes in innovation order
    totals = np.bincount(r, minlength=len(rows))
    starts = np.concatenate([[0], np.cumsum(totals)[:-1]])
    position = np.arange(r.size) - starts[r]
    severe = (rng.random(len(rows)) < 0.5)[r]
    tail = ((totals >= 10)[r]) & (position > 0.8 * totals[r])
    gauss_point = np.where(severe, 0.3, np.where(tail, 0.5, 0.0))
    cold_point = np.where(severe, 0.1, np.where(tail, 0.3, 0.0))
    choice = rng.random(r.size)
    u = rng.uniform(-1.0, 1.0, r.size)
    perturbed = choice > gauss_point
    replaced = ~perturbed & (choice > cold_point)
    g = rows[r]
    w = genomes.weight[g, c]
    new = np.where(perturbed, w + power * u, np.where(replaced, replace_range * u, w))
    genomes.weight[g, c] = np.clip(new, -bound, bound)


def mutate_biases(
    genomes: Genomes,
    rows: np.ndarray,
    rng: np.random.Generator,
    *,
    first_node: int,
    perturb: float,
    power: float,
    replace_range: float,
    bound: float,
) -> None:
    """Like :func:`mutate_weights` for node biases (inputs have none); absent nodes are harmless."""
    if len(rows) == 0:
        return
    b = genomes.bias[rows, first_node:]
    perturbed = rng.random(b.shape) < perturb
    noise = rng.uniform(-power, power, b.shape)
    fresh = rng.uniform(-replace_range, replace_range, b.shape)
    genomes.bias[rows, first_node:] = np.clip(np.where(perturbed, b + noise, fresh), -bound, bound)


def add_node(
    genomes: Genomes, i: int, tracker: InnovationTracker, rng: np.random.Generator, *, split_bias: bool = False,
    older_below: int = 0,
) -> bool:
    """Split a random enabled connection ``s -> t`` into ``s -> new`` (weight 1) and ``new -> t`` (old weight).

    Unless ``split_bias``, connections from a bias input are never split, as in NEAT's reference
    code: the new neuron would see only a constant, and on XOR a third of all splits would be wasted.
    A genome of fewer than ``older_below`` genes chooses as :func:`_older_link` does.
    """
    n = tracker.count
    from_bias = _from_bias(tracker, split_bias)
    if older_below and genomes.present[i, :n].sum() < older_below:  # the rare, per-genome path
        old = _older_link(genomes.present[i, :n], genomes.enabled[i, :n], from_bias, rng)
        if old < 0:
            return False
    else:
        cols = np.flatnonzero(genomes.enabled[i, :n] & ~from_bias)
        if cols.size == 0:
            return False
        old = int(cols[rng.integers(cols.size)])
    node, into, out = tracker.split(int(tracker.source[old]), int(tracker.target[old]))
    genomes.ensure_capacity(tracker.count, tracker.next_node)
    if genomes.present[i, into] or genomes.present[i, out]:
        return False  # this genome already made that split (it cannot twice in one generation)
    genomes.enabled[i, old] = False
    genomes.present[i, [into, out]] = True
    genomes.enabled[i, [into, out]] = True
    genomes.weight[i, into] = 1.0
    genomes.weight[i, out] = genomes.weight[i, old]
    if genomes.bias.shape[1]:
        genomes.bias[i, node] = 0.0
    return True


def add_nodes(
    genomes: Genomes, rows: np.ndarray, tracker: InnovationTracker, rng: np.random.Generator, *,
    split_bias: bool = False, older_below: int = 0,
) -> int:
    """:func:`add_node` for every genome in ``rows`` at once; returns how many were split.

    Each genome splits one uniformly chosen enabled connection (not from a bias input unless
    ``split_bias``); the innovation registry still gives the same split the same numbers. A genome
    of fewer than ``older_below`` genes (0: none) chooses as NEAT's original code did instead
    (:func:`_older_link`).
    """
    if rows.size == 0:
        return 0
    n = tracker.count
    from_bias = _from_bias(tracker, split_bias)
    rows = np.asarray(rows, dtype=np.int64)
    # the supply: one key per gene column and genome, then (small genomes) at most one draw per column each
    old, ok = metered(rng, rows.size * n * (2 if older_below else 1),
                      lambda draws: choose_splits(genomes.present, genomes.enabled, rows, n, from_bias, older_below, draws))
    rows, old = rows[ok], old[ok]
    if rows.size == 0:
        return 0
    splits = np.array(
        [tracker.split(s, t) for s, t in zip(tracker.source[old].tolist(), tracker.target[old].tolist())],
        dtype=np.intp,
    )
    genomes.ensure_capacity(tracker.count, tracker.next_node)
    node, into, out = splits[:, 0], splits[:, 1], splits[:, 2]
    genomes.enabled[rows, old] = False
    for column in (into, out):
        genomes.present[rows, column] = True
        genomes.enabled[rows, column] = True
    genomes.weight[rows, into] = 1.0
    genomes.weight[rows, out] = genomes.weight[rows, old]
    if genomes.bias.shape[1]:
        genomes.bias[rows, node] = 0.0
    return int(rows.size)


def _older_link(present: np.ndarray, enabled: np.ndarray, from_bias: np.ndarray, rng: np.random.Generator) -> int:
    """The column a small genome (gene rows ``present``/``enabled``) splits as NEAT's original code chose
    (:func:`.compiled_ops.older_link`), or -1."""
    # the walk draws at most once per gene
    return int(metered(rng, present.size, lambda draws: older_link(present, enabled, from_bias, draws, 0)))


def _from_bias(tracker: InnovationTracker, split_bias: bool) -> np.ndarray:
    """Columns whose gene starts at a bias input (never split unless ``split_bias``)."""
    from_bias = np.zeros(tracker.count, dtype=bool)
    if not split_bias:
        for node in tracker.bias_inputs.tolist():  # usually one (np.isin costs ten times more)
            from_bias |= tracker.source == node
    return from_bias


def add_connection(
    genomes: Genomes,
    i: int,
    tracker: InnovationTracker,
    rng: np.random.Generator,
    *,
    attempts: int,
    weight_range: float,
) -> bool:
    """Connect two unconnected neurons (no cycle, never into an input); up to ``attempts`` random tries."""
    return add_connections(genomes, np.array([i]), tracker, rng, attempts=attempts, weight_range=weight_range) == 1


def add_connections(
    genomes: Genomes,
    rows: np.ndarray,
    tracker: InnovationTracker,
    rng: np.random.Generator,
    *,
    attempts: int,
    weight_range: float,
) -> int:
    """:func:`add_connection` for the genomes ``rows`` (distinct) one after another; returns how many got one.

    The choices are compiled (:func:`.compiled_ops.choose_connections`); the innovation numbers are then
    handed out in the same order. The kernel takes a generous supply of random numbers, after which the
    generator is set back to have drawn only those used: the stream stays that of the genome-by-genome
    loop, whatever is drawn next.
    """
    if rows.size == 0:
        return 0
    rows = np.asarray(rows, dtype=np.int64)
    got, sources, targets, weights = metered(rng, rows.size * (2 * attempts + 1), lambda draws: choose_connections(
        genomes.present, rows, tracker.count, tracker.source, tracker.target, tracker.n_inputs,
        tracker.n_inputs + tracker.n_outputs, tracker.next_node, attempts, weight_range, draws))
    for i, s, t, w in zip(rows[got].tolist(), sources.tolist(), targets.tolist(), weights.tolist()):
        innovation = tracker.connection(s, t)
        genomes.ensure_capacity(tracker.count, tracker.next_node)
        genomes.present[i, innovation] = True
        genomes.enabled[i, innovation] = True
        genomes.weight[i, innovation] = w
    return int(got.size)
