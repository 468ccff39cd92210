"""One generation of NEAT reproduction: stagnation, explicit fitness sharing, offspring, mutation.

Offspring per species are proportional to the sum of its members' adjusted fitness
f_i / |S| (i.e. to the species' mean fitness), rounded by largest remainder so the
population size never drifts. Within a species the best ``survival_threshold`` fraction
may parent; a species with at least ``elitism_min_species_size`` members keeps its
champion unchanged. The rest are mutation-only copies (``mutation_only``) or crossovers,
with a parent from another species at rate ``interspecies_mating``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .config import NeatConfig
from .genome import Genomes, add_connection, add_node, crossover, mutate_biases, mutate_weights
from .innovation import InnovationTracker
from .speciation import Species

# genome matrices, row -> a score that a kept structural mutation must raise (C_N)
StructuralScore = Callable[[Genomes, int], float]


@dataclass
class ReproductionStats:
    """What one reproduction did (kept in the run's extra, summed over generations)."""

    offspring: dict[int, int] = field(default_factory=dict)  # species id -> children
    elites: int = 0
    added_nodes: int = 0
    added_connections: int = 0
    structural_rejections: int = 0
    stagnant_species: int = 0


def update_species_fitness(species: list[Species], fitness: np.ndarray, generation: int) -> None:
    """Record each species' best fitness; improving resets its stagnation clock."""
    for s in species:
        best = float(fitness[s.members].max())
        if best > s.best_fitness:
            s.best_fitness = best
            s.last_improved = generation


def allocate(shares: np.ndarray, total: int) -> np.ndarray:
    """Integer offspring counts proportional to ``shares`` summing to ``total`` (largest remainder)."""
    shares = np.asarray(shares, dtype=float)
    if shares.size == 0:
        return np.zeros(0, dtype=int)
    if not shares.sum() > 0:
        shares = np.ones_like(shares)
    raw = shares / shares.sum() * total
    counts = np.floor(raw).astype(int)
    order = np.argsort(-(raw - counts), kind="stable")
    counts[order[: total - counts.sum()]] += 1
    return counts


def reproduce(
    genomes: Genomes,
    fitness: np.ndarray,
    species: list[Species],
    config: NeatConfig,
    tracker: InnovationTracker,
    rng: np.random.Generator,
    *,
    generation: int,
    champion: int,
    restrict_to_top_two: bool,
    score: StructuralScore | None = None,
) -> tuple[Genomes, list[Species], ReproductionStats]:
    """The next generation's genomes (same population size) and the species that may continue."""
    stats = ReproductionStats()
    eligible = [
        s for s in species
        if generation - s.last_improved < config.stagnation or champion in s.members
    ]
    stats.stagnant_species = len(species) - len(eligible)
    if restrict_to_top_two:
        eligible = sorted(eligible, key=lambda s: -float(fitness[s.members].max()))[:2]
    shifted = fitness - min(0.0, float(fitness.min()))
    shares = np.array([shifted[s.members].sum() / s.members.size for s in eligible])
    counts = allocate(shares, len(genomes))

    order = {id(s): s.members[np.argsort(-fitness[s.members], kind="stable")] for s in eligible}
    survivors = {
        id(s): order[id(s)][: max(1, math.ceil(config.survival_threshold * s.members.size))] for s in eligible
    }
    elites: list[int] = []
    clones: list[int] = []
    mothers: list[int] = []
    fathers: list[int] = []
    for s, n in zip(eligible, counts):
        n = int(n)
        stats.offspring[s.id] = n
        if n == 0:
            continue
        if s.members.size >= config.elitism_min_species_size:
            elites.append(int(order[id(s)][0]))
            n -= 1
        pool = survivors[id(s)]
        mutation_only = rng.random(n) < config.mutation_only
        first = pool[rng.integers(pool.size, size=n)]
        second = pool[rng.integers(pool.size, size=n)]
        foreign = (rng.random(n) < config.interspecies_mating) & (len(eligible) > 1)
        for k in np.flatnonzero(foreign & ~mutation_only):
            others = [o for o in eligible if o is not s]
            other_pool = survivors[id(others[int(rng.integers(len(others)))])]
            second[k] = other_pool[rng.integers(other_pool.size)]
        clones.extend(first[mutation_only].tolist())
        mothers.extend(first[~mutation_only].tolist())
        fathers.extend(second[~mutation_only].tolist())

    mothers_a, fathers_a = np.asarray(mothers, dtype=np.intp), np.asarray(fathers, dtype=np.intp)
    # the fitter parent gives the structure; equal fitness: a coin decides which one that is
    swap = (fitness[fathers_a] > fitness[mothers_a]) | (
        (fitness[fathers_a] == fitness[mothers_a]) & (rng.random(mothers_a.size) < 0.5)
    )
    fitter = np.where(swap, fathers_a, mothers_a)
    other = np.where(swap, mothers_a, fathers_a)
    parts = [genomes.take(elites), genomes.take(clones)]
    parts.append(
        crossover(
            genomes, fitter, other, rng, tracker,
            disabled_stays_disabled=config.disabled_stays_disabled, evolve_bias=config.evolve_bias,
        )
    )
    children = Genomes(
        np.concatenate([p.present for p in parts]),
        np.concatenate([p.enabled for p in parts]),
        np.concatenate([p.weight for p in parts]),
        np.concatenate([p.bias for p in parts]),
    )
    stats.elites = len(elites)
    mutate(children, np.arange(len(elites), len(children)), config, tracker, rng, stats, score)
    kept = [s for s in eligible if stats.offspring[s.id] > 0]
    return children, kept, stats


def mutate(
    genomes: Genomes,
    rows: np.ndarray,
    config: NeatConfig,
    tracker: InnovationTracker,
    rng: np.random.Generator,
    stats: ReproductionStats,
    score: StructuralScore | None = None,
) -> None:
    """Structural mutations (rare, one genome at a time) and weight mutation (vectorised).

    With ``structural_excludes_weights`` (as in NEAT's reference implementation) a genome that
    receives a structural mutation keeps its weights unperturbed, so the new structure is
    tried with the weights that made its parent good.
    """
    new_node = rng.random(rows.size) < config.add_node
    new_connection = rng.random(rows.size) < config.add_connection
    weighted = rng.random(rows.size) < config.weight_mutation
    if config.structural_excludes_weights:
        weighted &= ~(new_node | new_connection)
    weights = rows[weighted]
    mutate_weights(
        genomes, weights, rng, n_genes=tracker.count, perturb=config.weight_perturb,
        power=config.weight_perturb_power, replace_range=config.weight_replace_range, bound=config.weight_bound,
    )
    if config.evolve_bias:
        biased = rows[rng.random(rows.size) < config.bias_mutation]
        mutate_biases(
            genomes, biased, rng, first_node=tracker.n_inputs, perturb=config.weight_perturb,
            power=config.weight_perturb_power, replace_range=config.weight_replace_range, bound=config.weight_bound,
        )
    for k in np.flatnonzero(new_node | new_connection):
        i = int(rows[k])
        if new_node[k] and _structural(genomes, i, lambda: add_node(genomes, i, tracker, rng), config, stats, score):
            stats.added_nodes += 1
        if new_connection[k] and _structural(
            genomes, i,
            lambda: add_connection(
                genomes, i, tracker, rng,
                attempts=config.add_connection_attempts, weight_range=config.weight_replace_range,
            ),
            config, stats, score,
        ):
            stats.added_connections += 1


def _structural(
    genomes: Genomes,
    i: int,
    operator: Callable[[], bool],
    config: NeatConfig,
    stats: ReproductionStats,
    score: StructuralScore | None,
) -> bool:
    """Apply one structural mutation; in complexity-guided mode keep it only if the score rises."""
    if score is None:
        return operator()
    before = score(genomes, i)
    saved = (genomes.present[i].copy(), genomes.enabled[i].copy(), genomes.weight[i].copy(), genomes.bias[i].copy())
    for _ in range(config.complexity_attempts):
        if not operator():
            return False
        if score(genomes, i) > before:
            return True
        stats.structural_rejections += 1
        for matrix, row in zip((genomes.present, genomes.enabled, genomes.weight, genomes.bias), saved):
            matrix[i, : row.size] = row
            matrix[i, row.size :] = 0
    return False
