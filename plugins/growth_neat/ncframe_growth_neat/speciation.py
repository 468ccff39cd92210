"""Speciation by compatibility distance delta = c1 E / N + c2 D / N + c3 W.

E and D count excess and disjoint genes, W is the mean weight difference of matching genes
(disabled ones included) and N the gene count of the larger genome (1 when both are
smaller than ``small_genome_size``). Distances from one representative to the whole
population are one vectorised pass over the dense gene matrices.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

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
) -> np.ndarray:
    """delta between every row of ``present``/``weight`` (P, n) and one representative (n,).

    Several representatives at once: ``rep_present``/``rep_weight`` of shape (S, n) give (S, P).
    Matching genes are among the representative's few genes, so the weight term only looks at
    those columns; excess counts come from cumulative gene counts.
    """
    n = present.shape[1]
    rep_present, rep_weight = _fit(rep_present, n, bool), _fit(rep_weight, n, float)
    single = rep_present.ndim == 1
    reps, rep_weights = np.atleast_2d(rep_present), np.atleast_2d(rep_weight)
    n_row = present.sum(axis=1)  # (P,)
    row_max = max_innovation(present)  # (P,)
    # the representatives' genes as padded column lists: (S, K) with a validity mask
    counts = reps.sum(axis=1)  # (S,)
    k_max = max(int(counts.max()), 1)
    order = np.argsort(~reps, axis=1, kind="stable")[:, :k_max]  # each rep's gene columns first, in order
    valid = np.arange(k_max)[None, :] < counts[:, None]
    cols = np.where(valid, order, 0)
    sub = present[:, cols] & valid[None]  # (P, S, K): the genome has the rep's k-th gene
    n_matching = sub.sum(axis=2)  # (P, S)
    diff = np.abs(weight[:, cols] - np.take_along_axis(rep_weights, cols, axis=1)[None])
    w = np.where(sub, diff, 0.0).sum(axis=2) / np.maximum(n_matching, 1)
    rep_max = np.where(counts > 0, cols[np.arange(cols.shape[0]), np.maximum(counts - 1, 0)], -1)  # (S,)
    cumulative = np.zeros((present.shape[0], n + 1), dtype=np.int64)
    np.cumsum(present, axis=1, out=cumulative[:, 1:])
    # genes beyond the other genome's highest innovation are excess (they cannot match anything there)
    excess_row = n_row[:, None] - cumulative[:, rep_max + 1]  # (P, S)
    excess_rep = ((cols[None] > row_max[:, None, None]) & valid[None]).sum(axis=2)  # (P, S)
    excess = excess_row + excess_rep
    disjoint = (n_row[:, None] - n_matching) + (counts[None] - n_matching) - excess
    size = np.maximum(n_row[:, None], counts[None])
    size = np.where(size < config.small_genome_size, 1, size)
    delta = (config.excess_coefficient * excess + config.disjoint_coefficient * disjoint) / size + (
        config.weight_coefficient * w
    )
    return delta[:, 0] if single else delta.T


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
        reps = np.stack([_fit(s.rep_present, n_genes, bool) for s in species])
        rep_weights = np.stack([_fit(s.rep_weight, n_genes, float) for s in species])
        close = compatibility(present, weight, reps, rep_weights, config) < threshold  # (S, P)
        anywhere = close.any(axis=0)
        assigned[anywhere] = np.argmax(close, axis=0)[anywhere]  # the oldest species that fits
    species = list(species)
    while (assigned < 0).any():
        first = int(np.flatnonzero(assigned < 0)[0])
        founder = Species(next_id, present[first].copy(), weight[first].copy(), created=generation,
                          last_improved=generation)
        next_id += 1
        free = np.flatnonzero(assigned < 0)  # only the still unassigned genomes can join it
        close = compatibility(present[free], weight[free], founder.rep_present, founder.rep_weight, config) < threshold
        assigned[free[close]] = len(species)
        assigned[first] = len(species)
        species.append(founder)
    kept = []
    for k, s in enumerate(species):
        members = np.flatnonzero(assigned == k)
        if members.size == 0:
            continue
        s.members = members
        if config.representative == "champion" and fitness is not None:
            pick = int(members[np.argmax(fitness[members])])
        else:
            pick = int(members[rng.integers(members.size)])
        s.rep_present = present[pick].copy()
        s.rep_weight = weight[pick].copy()
        kept.append(s)
    return kept, next_id
