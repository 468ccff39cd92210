"""One generation of NEAT reproduction: stagnation, explicit fitness sharing, offspring, mutation.

Offspring per species are proportional to the sum of its members' adjusted fitness
f_i / |S| (i.e. to the species' mean fitness), rounded by largest remainder so the
population size never drifts. Within a species the best ``floor(survival_threshold * size) + 1``
members may parent (NEAT's reference code); a species with at least ``elitism_min_species_size`` members keeps its
champion unchanged. The rest are mutation-only copies (``mutation_only``) or crossovers,
with a parent from another species at rate ``interspecies_mating``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .compiled_ops import identical_pairs
from .config import NeatConfig
from .genome import (
    Genomes,
    add_connection,
    add_connections,
    add_node,
    add_nodes,
    crossover,
    mutate_biases,
    mutate_weights,
    mutate_weights_reference,
)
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
    if not species:
        return
    members = np.concatenate([s.members for s in species])
    starts = np.cumsum([0] + [s.members.size for s in species[:-1]])
    bests = np.maximum.reduceat(fitness[members], starts).tolist()
    for s, best in zip(species, bests):
        if best > s.best_fitness:
            s.best_fitness = best
            s.last_improved = generation


def parent_pool_sizes(sizes: np.ndarray, survival_threshold: float) -> np.ndarray:
    """How many of each species' best members may parent: ``floor(threshold * size) + 1``.

    NEAT's reference code (``Species::adjust_fitness``); the paper leaves the rounding open. With
    0.2 that is one of four, two of five, three of ten: never a lone parent in a species of five,
    the common size on XOR (a lone parent cannot cross over and, without elitism below six
    members, keeps nothing of its species but its mutants).
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    return np.minimum(sizes, np.floor(survival_threshold * sizes).astype(np.int64) + 1)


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
    """The next generation's genomes (same population size) and the species to speciate them into."""
    stats = ReproductionStats()
    # per-species figures in a few vectorised calls over the concatenated member lists
    all_sizes = np.array([s.members.size for s in species])
    all_members = np.concatenate([s.members for s in species])
    all_starts = np.concatenate([[0], np.cumsum(all_sizes)[:-1]])
    champion_species = int(np.searchsorted(all_starts, int(np.flatnonzero(all_members == champion)[0]), "right")) - 1
    stagnant = generation - np.array([s.last_improved for s in species]) >= config.stagnation
    if config.stagnation_penalty > 0:  # NEAT's code: stagnant species stay, their fitness x penalty
        keep = np.arange(len(species))
        penalised = stagnant
    else:  # the paper: stagnant species get no offspring; the population champion's never stagnates away
        stagnant[champion_species] = False
        keep = np.flatnonzero(~stagnant)
        penalised = np.zeros(len(species), dtype=bool)
    stats.stagnant_species = int(stagnant.sum())
    if restrict_to_top_two:
        best = np.maximum.reduceat(fitness[all_members], all_starts)
        keep = keep[np.argsort(-best[keep], kind="stable")[:2]]
        for k in keep.tolist():  # their stagnation clocks restart (NEAT's code), or the second one
            species[k].last_improved = generation  # would usually be dropped as stagnant right away
        penalised = np.zeros(len(species), dtype=bool)
        if config.refocus == "super_champions":
            return _super_champions(genomes, fitness, species, keep, config, tracker, rng, stats, score)
    eligible = [species[k] for k in keep.tolist()]
    shifted = fitness - min(0.0, float(fitness.min()))
    sizes = all_sizes[keep]
    members = np.concatenate([s.members for s in eligible])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    shares = np.add.reduceat(shifted[members], starts) / sizes
    if penalised.any():
        shares = shares * np.where(penalised[keep], config.stagnation_penalty, 1.0)
    counts = allocate(shares, len(genomes))
    stats.offspring = dict(zip([s.id for s in eligible], counts.tolist()))

    # every eligible species' members, fittest first (ties: lower index), as one flat array
    species_of = np.repeat(np.arange(len(eligible)), sizes)
    ranked = members[np.lexsort((-fitness[members], species_of))]
    pool_sizes = parent_pool_sizes(sizes, config.survival_threshold)
    has_elite = (sizes >= config.elitism_min_species_size) & (counts > 0)
    elites = ranked[starts[has_elite]]
    slots = counts - has_elite  # offspring bred (not copied) per species
    parent_species = np.repeat(np.arange(len(eligible)), slots)
    n = parent_species.size

    def pick(from_species: np.ndarray) -> np.ndarray:
        """A uniformly chosen survivor (parent pool member) of each given species."""
        offset = np.floor(rng.random(from_species.size) * pool_sizes[from_species]).astype(np.intp)
        return ranked[starts[from_species] + offset]

    mutation_only = rng.random(n) < config.mutation_only
    if config.reference_mating:  # NEAT's code: a lone parent (pool of one) always breeds by mutation
        mutation_only |= pool_sizes[parent_species] == 1
    first = pick(parent_species)
    second_species = parent_species.copy()
    if len(eligible) > 1:
        foreign = (rng.random(n) < config.interspecies_mating) & ~mutation_only
        other_species = rng.integers(len(eligible) - 1, size=int(foreign.sum()))
        other_species += other_species >= parent_species[foreign]  # any species but its own
        second_species[foreign] = other_species
    second = pick(second_species)
    clones = first[mutation_only]
    mothers = first[~mutation_only]
    fathers = second[~mutation_only]

    mothers_a, fathers_a = mothers, fathers
    # the fitter parent gives the structure; equal fitness: a coin decides which one that is
    swap = (fitness[fathers_a] > fitness[mothers_a]) | (
        (fitness[fathers_a] == fitness[mothers_a]) & (rng.random(mothers_a.size) < 0.5)
    )
    fitter = np.where(swap, fathers_a, mothers_a)
    other = np.where(swap, mothers_a, fathers_a)
    children = genomes.take(np.concatenate([elites, clones, fitter]))
    average = rng.random(fitter.size) < config.mate_average
    crossover(
        genomes, fitter, other, rng, tracker,
        disabled_stays_disabled=config.disabled_stays_disabled, evolve_bias=config.evolve_bias, average=average,
        reference_disabling=config.reference_disabling, into=children, start=len(elites) + len(clones),
    )
    stats.elites = len(elites)
    # every child but the champions is mutated, except crossovers picked by ``mate_only``
    unmutated = np.zeros(len(children), dtype=bool)
    unmutated[: len(elites)] = True
    mate_only = rng.random(fitter.size) < config.mate_only
    if config.reference_mating and mate_only.any():  # NEAT's code: mating with itself is always mutated
        mate_only &= ~_identical(genomes, fitter, other, tracker.count)
    unmutated[len(elites) + len(clones) :] = mate_only
    mutate(children, np.flatnonzero(~unmutated), config, tracker, rng, stats, score)
    # Every species of this generation stays a candidate for the next speciation, also those that
    # got no offspring or stagnate: the paper places a genome into the first *existing* species it
    # fits (NEAT's code compares with every species still in its list); one that nobody joins ends.
    return children, list(species), stats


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
    weight_draw = rng.random(rows.size) < config.weight_mutation
    weighted = weight_draw
    if config.structural_excludes_weights:
        weighted = weight_draw & ~(new_node | new_connection)
    mutate_weight_rows(genomes, rows[weighted], config, tracker, rng)
    if config.evolve_bias:
        biased = rows[rng.random(rows.size) < config.bias_mutation]
        _mutate_biases(genomes, biased, config, tracker, rng)
    if score is None:  # plain NEAT: every add-node at once, then the add-connections one by one
        stats.added_nodes += add_nodes(genomes, rows[new_node], tracker, rng, split_bias=config.add_node_splits_bias,
                                       older_below=config.add_node_older_below)
        stats.added_connections += add_connections(
            genomes, rows[new_connection], tracker, rng,
            attempts=config.add_connection_attempts, weight_range=config.new_connection_range,
        )
        return
    undone = []  # offspring whose every structural mutation was undone for not raising C_N
    for k in np.flatnonzero(new_node | new_connection):
        i = int(rows[k])
        rejected, kept = stats.structural_rejections, False
        if new_node[k] and _structural(
            genomes, i, lambda: add_node(genomes, i, tracker, rng, split_bias=config.add_node_splits_bias,
                                         older_below=config.add_node_older_below),
            config, stats, score,
        ):
            stats.added_nodes += 1
            kept = True
        if new_connection[k]:
            kept |= _add_connection(genomes, i, config, tracker, rng, stats, score)
        if not kept and stats.structural_rejections > rejected and weight_draw[k] and not weighted[k]:
            undone.append(i)
    # docs/neat.md: when no structural mutation raises C_N the offspring keeps its structure and weight
    # mutation still applies (structural_excludes_weights had skipped it when the mutation was drawn)
    mutate_weight_rows(genomes, np.asarray(undone, dtype=np.int64), config, tracker, rng)


def mutate_weight_rows(
    genomes: Genomes, rows: np.ndarray, config: NeatConfig, tracker: InnovationTracker, rng: np.random.Generator
) -> None:
    """Weight mutation of genomes ``rows`` with the configured scheme (``weight_mutation_scheme``)."""
    if config.weight_mutation_scheme == "reference":
        mutate_weights_reference(
            genomes, rows, rng, n_genes=tracker.count, power=config.weight_perturb_power,
            replace_range=config.weight_replace_range, bound=config.weight_bound,
        )
        return
    mutate_weights(
        genomes, rows, rng, n_genes=tracker.count, perturb=config.weight_perturb,
        power=config.weight_perturb_power, replace_range=config.weight_replace_range, bound=config.weight_bound,
    )


def _identical(genomes: Genomes, a: np.ndarray, b: np.ndarray, n_genes: int) -> np.ndarray:
    """Pairs ``(a[k], b[k])`` of identical genomes: the same genes with the same weights (distance 0 under any coefficients)."""
    return identical_pairs(genomes.present, genomes.weight, np.asarray(a, dtype=np.int64),
                           np.asarray(b, dtype=np.int64), n_genes)


def _super_champions(
    genomes: Genomes,
    fitness: np.ndarray,
    species: list[Species],
    top: np.ndarray,
    config: NeatConfig,
    tracker: InnovationTracker,
    rng: np.random.Generator,
    stats: ReproductionStats,
    score: StructuralScore | None,
) -> tuple[Genomes, list[Species], ReproductionStats]:
    """Refocusing as NEAT's reference code does it (``Population::epoch``, "delta coding").

    The best species' champion gets half the population as offspring, the second species' champion
    the other half (one species: all of it). Each champion's last offspring is an exact copy; the
    others have their weights mutated (probability 0.8) or get a new connection (0.2), as
    ``Species::reproduce`` breeds "super champion" offspring.
    """
    n = len(genomes)
    counts = [n // 2, n - n // 2] if top.size == 2 else [n]
    champions = [int(species[k].members[np.argmax(fitness[species[k].members])]) for k in top.tolist()]
    children = genomes.take(np.repeat(champions, counts))
    copies = np.cumsum(counts) - 1
    bred = np.setdiff1d(np.arange(n), copies)
    link = rng.random(bred.size) >= 0.8
    if config.add_connection == 0:
        link[:] = False  # the reference code adds no link when link adding is off
    mutate_weight_rows(children, bred[~link], config, tracker, rng)
    if config.evolve_bias:
        biased = bred[~link][rng.random(int((~link).sum())) < config.bias_mutation]
        _mutate_biases(children, biased, config, tracker, rng)
    undone = []  # as in mutate: a link undone for not raising C_N leaves an exact copy otherwise
    for i in bred[link].tolist():
        rejected = stats.structural_rejections
        if not _add_connection(children, i, config, tracker, rng, stats, score) and stats.structural_rejections > rejected:
            undone.append(i)
    mutate_weight_rows(children, np.asarray(undone, dtype=np.int64), config, tracker, rng)
    stats.offspring = {species[k].id: c for k, c in zip(top.tolist(), counts)}
    stats.elites = len(copies)
    return children, list(species), stats


def _mutate_biases(genomes: Genomes, rows: np.ndarray, config: NeatConfig, tracker: InnovationTracker,
                   rng: np.random.Generator) -> None:
    """Bias mutation of genomes ``rows`` with the weight mutation's settings."""
    mutate_biases(
        genomes, rows, rng, first_node=tracker.n_inputs, perturb=config.weight_perturb,
        power=config.weight_perturb_power, replace_range=config.weight_replace_range, bound=config.weight_bound,
    )


def _add_connection(genomes: Genomes, i: int, config: NeatConfig, tracker: InnovationTracker,
                    rng: np.random.Generator, stats: ReproductionStats, score: StructuralScore | None) -> bool:
    """One add-connection mutation of genome ``i`` (kept only if it raises the score, when guided), counted."""
    if _structural(
        genomes, i,
        lambda: add_connection(genomes, i, tracker, rng, attempts=config.add_connection_attempts,
                               weight_range=config.new_connection_range),
        config, stats, score,
    ):
        stats.added_connections += 1
        return True
    return False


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
