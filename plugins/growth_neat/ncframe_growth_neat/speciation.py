"""Speciation by compatibility distance delta = c1 E / N + c2 D / N + c3 W.

E and D count excess and disjoint genes, W is the mean weight difference of matching genes
(disabled ones included) and N the gene count of the larger genome (1 when both are
smaller than ``small_genome_size``). Distances from one representative to the whole
population are one vectorised pass over the dense gene matrices.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from ncframe.jit import kernel

from .config import NeatConfig
from .genome import Genomes


@dataclass
class Species:
    """A species: its representative genes (from the previous generation) and its history."""

    id: int
    rep_present: np.ndarray
    rep_weight: np.ndarray
    created: int
    members: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    best_fitness: float = -np.inf
    last_improved: int = 0


def max_innovation(present: np.ndarray) -> np.ndarray:
    """Highest innovation number per row (-1 for an empty genome)."""
    n = present.shape[-1]
    last = n - 1 - np.argmax(present[..., ::-1], axis=-1)
    return np.where(present.any(axis=-1), last, -1)


def compatibility(
    present: np.ndarray,
    weight: np.ndarray,
    rep_present: np.ndarray,
    rep_weight: np.ndarray,
    config: NeatConfig,
    threshold: float | None = None,
) -> np.ndarray:
    """delta between every row of ``present``/``weight`` (P, n) and one representative (n,).

    Several representatives at once: ``rep_present``/``rep_weight`` of shape (S, n) give (S, P).
    Gene counts come from the representatives' few gene columns (matching genes are among
    them) and cumulative gene counts (excess genes lie beyond the other genome's highest
    innovation, columns being in innovation order). With ``threshold``, the weight term is only
    worked out for pairs whose gene term is still below it (the others are returned with their
    gene term alone, which already reaches the threshold): speciation only asks ``delta < delta_t``.
    """
    n = present.shape[1]
    rep_present, rep_weight = _fit(rep_present, n, bool), _fit(rep_weight, n, float)
    single = rep_present.ndim == 1
    reps, rep_weights = np.atleast_2d(rep_present), np.atleast_2d(rep_weight)
    delta = np.empty((reps.shape[0], present.shape[0]))
    _compatibility(np.ascontiguousarray(present), np.ascontiguousarray(weight, dtype=float),
                   np.ascontiguousarray(reps), np.ascontiguousarray(rep_weights, dtype=float),
                   float(config.excess_coefficient), float(config.disjoint_coefficient),
                   float(config.weight_coefficient), int(config.small_genome_size),
                   np.inf if threshold is None else float(threshold), delta)
    return delta[0] if single else delta


@kernel
def _compatibility(present, weight, reps, rep_weights, c1, c2, c3, small, threshold, delta):
    """The loops of :func:`compatibility`, compiled: per genome one pass over its columns, then per
    representative one pass over the representative's genes.

    In numpy the same took some forty array operations per generation on (S, K, P) temporaries;
    the species test sits in every generation of every NEAT run.
    """
    n_pop, n = present.shape
    n_reps = reps.shape[0]
    genes = np.zeros((n_reps, n), dtype=np.int64)  # each representative's gene columns, in order
    counts = np.zeros(n_reps, dtype=np.int64)
    rep_max = np.full(n_reps, -1, dtype=np.int64)  # highest gene column (-1: empty)
    for s in range(n_reps):
        for j in range(n):
            if reps[s, j]:
                genes[s, counts[s]] = j
                counts[s] += 1
                rep_max[s] = j
    upto = np.zeros(n + 1, dtype=np.int64)  # upto[j + 1]: the genome's genes in columns 0..j
    for p in range(n_pop):
        row_max = -1
        for j in range(n):
            upto[j + 1] = upto[j] + (1 if present[p, j] else 0)
            if present[p, j]:
                row_max = j
        n_row = upto[n]
        for s in range(n_reps):
            matching = 0
            excess_rep = 0  # the representative's genes beyond the genome's last
            for q in range(counts[s]):
                j = genes[s, q]
                if present[p, j]:
                    matching += 1
                elif j > row_max:
                    excess_rep += 1
            excess = (n_row - upto[rep_max[s] + 1]) + excess_rep
            disjoint = (n_row - matching) + (counts[s] - matching) - excess
            size = max(n_row, counts[s])
            if size < small or size == 0:  # N = 1 for small genomes (and for two empty ones)
                size = 1
            d = (c1 * excess + c2 * disjoint) / size
            if d < threshold and c3 != 0.0:  # the weight term cannot bring the others under delta_t
                total = 0.0
                for q in range(counts[s]):
                    j = genes[s, q]
                    if present[p, j]:
                        total += abs(weight[p, j] - rep_weights[s, j])
                d += c3 * total / max(matching, 1)
            delta[s, p] = d


def pairwise_close(present: np.ndarray, weight: np.ndarray, config: NeatConfig, threshold: float) -> np.ndarray:
    """``delta(i, j) < threshold`` for every pair of a few genomes (F, n): each one as a
    representative of the others (delta is symmetric)."""
    return compatibility(present, weight, present, weight, config, threshold) < threshold


def _fit(rows: np.ndarray, n: int, dtype: type) -> np.ndarray:
    """Pad (with absent genes) or cut the last axis to ``n`` columns."""
    if rows.shape[-1] >= n:
        return rows[..., :n]
    out = np.zeros((*rows.shape[:-1], n), dtype=dtype)
    out[..., : rows.shape[-1]] = rows
    return out


def distance(a_present, a_weight, b_present, b_weight, config: NeatConfig) -> float:
    """delta between two single genomes (for tests and diagnostics)."""
    n = max(a_present.shape[0], b_present.shape[0])
    pa, wa = np.zeros(n, dtype=bool), np.zeros(n)
    pa[: a_present.shape[0]], wa[: a_weight.shape[0]] = a_present, a_weight
    pb, wb = np.zeros(n, dtype=bool), np.zeros(n)
    pb[: b_present.shape[0]], wb[: b_weight.shape[0]] = b_present, b_weight
    return float(compatibility(pa[None], wa[None], pb, wb, config)[0])


def speciate(
    genomes: Genomes,
    species: list[Species],
    config: NeatConfig,
    *,
    n_genes: int,
    generation: int,
    next_id: int,
    rng: np.random.Generator,
    fitness: np.ndarray | None = None,
) -> tuple[list[Species], int]:
    """Assign every genome to the first species (oldest first) whose representative is within delta_t.

    Genomes that fit none found new species in population order, exactly as the sequential
    algorithm of the paper would. Empty species disappear; every surviving species then picks
    a random member (the paper) or, with ``representative = "champion"`` and ``fitness``, its
    fittest member (NEAT's reference code) as the representative the next generation is
    compared with.
    Returns the species and the next unused species id.
    """
    present = genomes.present[:, :n_genes]
    weight = genomes.weight[:, :n_genes]
    assigned = np.full(len(genomes), -1, dtype=np.intp)
    threshold = config.compatibility_threshold
    if species:
        reps = np.zeros((len(species), n_genes), dtype=bool)
        rep_weights = np.zeros((len(species), n_genes))
        for k, s in enumerate(species):
            width = min(n_genes, s.rep_present.shape[0])
            reps[k, :width] = s.rep_present[:width]
            rep_weights[k, :width] = s.rep_weight[:width]
        close = compatibility(present, weight, reps, rep_weights, config, threshold) < threshold  # (S, P)
        anywhere = close.any(axis=0)
        assigned[anywhere] = np.argmax(close, axis=0)[anywhere]  # the oldest species that fits
    species = list(species)
    free = np.flatnonzero(assigned < 0)
    if free.size:
        # The paper's sequential rule on the leftovers: the first unassigned genome founds a
        # species that every still unassigned genome within delta_t of it joins, and so on.
        # One distance matrix among the leftovers replaces a distance pass per founder.
        close = pairwise_close(present[free], weight[free], config, threshold)
        owner = np.full(free.size, -1, dtype=np.intp)
        for j in range(free.size):
            if owner[j] >= 0:
                continue
            joins = (owner < 0) & close[j]
            joins[j] = True
            owner[joins] = len(species)
            founder = free[j]
            species.append(Species(next_id, present[founder].copy(), weight[founder].copy(), created=generation,
                                   last_improved=generation))
            next_id += 1
        assigned[free] = owner
    # members of every species at once: population indices grouped by species, in order
    order = np.argsort(assigned, kind="stable")
    sizes = np.bincount(assigned, minlength=len(species))
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    alive = np.flatnonzero(sizes)
    if config.representative == "champion" and fitness is not None:
        picks = np.array([order[starts[k] + np.argmax(fitness[order[starts[k] : starts[k] + sizes[k]]])]
                          for k in alive.tolist()], dtype=np.intp)
    else:
        picks = order[starts[alive] + np.floor(rng.random(alive.size) * sizes[alive]).astype(np.intp)]
    rep_present, rep_weight = present[picks], weight[picks]
    kept = []
    for j, k in enumerate(alive.tolist()):
        s = species[k]
        s.members = order[starts[k] : starts[k] + sizes[k]]
        s.rep_present, s.rep_weight = rep_present[j], rep_weight[j]
        kept.append(s)
    return kept, next_id
