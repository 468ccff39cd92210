"""The built-in genetic-algorithm trainer ``ga``: real-valued weights and biases of one fixed topology.

The paper trains every network with a GA (population 25, 500 generations, crossover 0.8,
mutation 0.05, which we read as per gene) and says little more, so the rest is ours and documented in
``docs/ga.md``: tournament selection, uniform crossover, Gaussian mutation clipped to
bounds, elitism with re-evaluation under fresh noise. The operators are module-level
functions so their rates can be tested statistically.

Every random draw comes from a SeedSequence derived from the trainer seed and a fixed
key (purpose, generation, individual), so results do not depend on who runs the job.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from .api import (
    Evaluation,
    GenerationRecord,
    ProgressCallback,
    SeedLike,
    Simulator,
    Trainer,
    TrainingResult,
    as_seed_sequence,
    check_fitness,
    derive_seed,
)
from .compiled import CompiledNetwork
from .errors import ConfigError
from .network import Network

# Purposes in the seed tree: (purpose, generation[, individual]) under the trainer seed.
_BREED = 0  # selection, crossover, mutation of one generation (generation 0 = initial population)
_EPISODE = 1  # one individual's episode in one generation
_FINAL = 2  # the final re-evaluation episodes
_SELECT = 3  # episodes that pick the final network among candidates (final_candidates > 1)

DEFAULTS: dict[str, Any] = {
    "population": 25,
    "generations": 500,
    "crossover": 0.8,
    "mutation": 0.05,
    "sigma": 0.5,
    "bound": 10.0,
    "elitism": 1,
    "tournament": 3,
    "init_scale": 1.0,
    "warm_sigma": 0.1,
    "final_episodes": 5,
    "final_candidates": 1,
}


# ------------------------------------------------------------------ operators
def tournament_select(fitness: np.ndarray, n: int, size: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` parents: each the fittest of ``size`` individuals drawn with replacement."""
    fitness = np.asarray(fitness, dtype=float)
    entrants = rng.integers(0, fitness.shape[0], size=(n, size))
    winners = np.argmax(fitness[entrants], axis=1)
    return entrants[np.arange(n), winners]


def uniform_crossover(
    a: np.ndarray, b: np.ndarray, rate: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs ``(a[i], b[i])`` cross with probability ``rate``; a crossed pair swaps each gene with p = 1/2.

    Returns both children and the boolean mask of the pairs that crossed (the rest are copies).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    crossed = rng.random(a.shape[0]) < rate
    swap = (rng.random(a.shape) < 0.5) & crossed[:, None]
    return np.where(swap, b, a), np.where(swap, a, b), crossed


def gaussian_mutation(
    genes: np.ndarray, rate: float, sigma: float, bound: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Each gene, with probability ``rate``, gets N(0, sigma^2) added; results are clipped to ``[-bound, bound]``.

    Returns the mutated genes and the boolean mask of the genes that were mutated.
    """
    genes = np.asarray(genes, dtype=float)
    mask = rng.random(genes.shape) < rate
    noise = rng.normal(0.0, sigma, size=genes.shape)
    return np.clip(np.where(mask, genes + noise, genes), -bound, bound), mask


def next_generation(
    population: np.ndarray,
    fitness: np.ndarray,
    *,
    crossover: float,
    mutation: float,
    sigma: float,
    bound: float,
    elitism: int,
    tournament: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Elites copied unchanged (fittest first), the rest bred by tournament, crossover and mutation."""
    size = population.shape[0]
    order = np.argsort(-fitness, kind="stable")
    elites = population[order[:elitism]]
    n_children = size - elitism
    n_pairs = (n_children + 1) // 2
    parents = tournament_select(fitness, 2 * n_pairs, tournament, rng)
    child_a, child_b, _ = uniform_crossover(population[parents[0::2]], population[parents[1::2]], crossover, rng)
    children = np.concatenate([child_a, child_b])[:n_children]
    children, _ = gaussian_mutation(children, mutation, sigma, bound, rng)
    return np.concatenate([elites, children])


# ------------------------------------------------------------------ seeding
def episode_seeds(root: np.random.SeedSequence, generation: int, size: int) -> list[np.random.SeedSequence]:
    """Seeds of the ``size`` episodes of ``generation``: individual i's noise is the same whatever the batch."""
    return [derive_seed(root, _EPISODE, generation, i) for i in range(size)]


def final_seeds(root: np.random.SeedSequence, n: int) -> list[np.random.SeedSequence]:
    """Fresh noise seeds for the final re-evaluation, never used during training."""
    return [derive_seed(root, _FINAL, i) for i in range(n)]


# ------------------------------------------------------------------ trainer
class GATrainer(Trainer):
    """The paper's GA: population 25, 500 generations, crossover 0.8, mutation 0.05 (per gene: our reading)."""

    name: ClassVar[str] = "ga"
    description: ClassVar[str] = (
        "genetic algorithm over real-valued weights and biases (tournament, uniform crossover, "
        "Gaussian mutation, elitism)"
    )

    def __init__(self, **settings: Any):
        unknown = sorted(set(settings) - set(DEFAULTS))
        if unknown:
            raise ConfigError(f"trainer 'ga': unknown setting(s) {unknown}; known settings: {sorted(DEFAULTS)}")
        merged = {**DEFAULTS, **settings}
        # a bound far above any use (the paper: 25), so that a typo fails here and not as a 90 TiB allocation
        self.population = _int(merged, "population", minimum=2, maximum=1_000_000)
        self.generations = _int(merged, "generations", minimum=0, maximum=10_000_000)  # far beyond any study
        self.crossover = _probability(merged, "crossover")
        self.mutation = _probability(merged, "mutation")
        self.sigma = _number(merged, "sigma", minimum=0.0)
        self.bound = _number(merged, "bound", minimum=0.0, strict=True)
        self.elitism = _int(merged, "elitism", minimum=0)
        if self.elitism >= self.population:
            raise ConfigError(
                f"trainer 'ga': elitism must be smaller than population ({self.population}), got {self.elitism}"
            )
        self.tournament = _int(merged, "tournament", minimum=1, maximum=1_000_000)  # drawn with replacement: may exceed population
        self.init_scale = _number(merged, "init_scale", minimum=0.0)
        self.warm_sigma = _number(merged, "warm_sigma", minimum=0.0)
        self.final_episodes = _int(merged, "final_episodes", minimum=1, maximum=1_000_000)
        self.final_candidates = _int(merged, "final_candidates", minimum=1)
        if self.final_candidates > self.population:
            raise ConfigError(
                f"trainer 'ga': final_candidates must be at most population ({self.population}), "
                f"got {self.final_candidates}"
            )

    def settings(self) -> dict[str, Any]:
        return {key: getattr(self, key) for key in DEFAULTS}

    # -------------------------------------------------------------- training
    def initial_population(self, network: Network, *, warm_start: bool, rng: np.random.Generator) -> np.ndarray:
        """Row 0 is the network's own parameters when warm-starting; others are seeded around it.

        Cold start: every gene uniform in ``[-init_scale, init_scale]``. Warm start: individual 0
        is exactly the network's parameters, the others add N(0, warm_sigma^2) to every gene.
        """
        n_params = len(network.parameter_names)
        if warm_start:
            base = np.clip(network.parameters(), -self.bound, self.bound)
            noise = rng.normal(0.0, self.warm_sigma, size=(self.population - 1, n_params))
            others = np.clip(base + noise, -self.bound, self.bound)
            return np.concatenate([network.parameters()[None, :], others])
        return rng.uniform(-self.init_scale, self.init_scale, size=(self.population, n_params))

    def train(
        self,
        network: Network,
        simulator: Simulator,
        *,
        seed: SeedLike,
        warm_start: bool = False,
        progress: ProgressCallback | None = None,
    ) -> TrainingResult:
        simulator.check_network(network)
        root = as_seed_sequence(seed)
        compiled = CompiledNetwork(network)
        population = self.initial_population(
            network, warm_start=warm_start, rng=np.random.default_rng(derive_seed(root, _BREED, 0))
        )
        history: list[GenerationRecord] = []
        evaluations = 0
        training_best = -math.inf
        fitness = np.empty(0)
        for generation in range(self.generations + 1):
            if generation > 0:
                population = next_generation(
                    population,
                    fitness,
                    crossover=self.crossover,
                    mutation=self.mutation,
                    sigma=self.sigma,
                    bound=self.bound,
                    elitism=self.elitism,
                    tournament=self.tournament,
                    rng=np.random.default_rng(derive_seed(root, _BREED, generation)),
                )
            evaluation = _evaluate(simulator, compiled, population, episode_seeds(root, generation, self.population))
            fitness = evaluation.fitness
            evaluations += self.population
            record = GenerationRecord(
                generation=generation,
                best=float(fitness.max()),
                mean=float(fitness.mean()),
                sd=float(fitness.std()),
                evaluations=evaluations,
            )
            training_best = max(training_best, record.best)
            history.append(record)
            if progress is not None:
                progress(record)

        best, selection = self._pick_final(simulator, compiled, population, fitness, root)
        evaluations += selection
        trained = network.with_parameters(best)
        final = _evaluate(
            simulator,
            compiled,
            np.tile(best, (self.final_episodes, 1)),
            final_seeds(root, self.final_episodes),
        )
        evaluations += self.final_episodes
        return TrainingResult(
            network=trained,
            history=history,
            training_best_fitness=float(training_best),
            final_fitness=float(final.fitness.mean()),
            final_evaluation=final,
            evaluations=evaluations,
            extra={
                "final_episodes": self.final_episodes,
                "final_fitness_sd": float(final.fitness.std()),
                "final_details": [final.row(i) for i in range(len(final.fitness))],
                "selection_evaluations": selection,
                "warm_start": bool(warm_start),
            },
        )

    def _pick_final(
        self,
        simulator: Simulator,
        compiled: CompiledNetwork,
        population: np.ndarray,
        fitness: np.ndarray,
        root: np.random.SeedSequence,
    ) -> tuple[np.ndarray, int]:
        """The trained parameter vector and the episodes spent choosing it.

        ``final_candidates == 1``: the best of the final generation by its one episode. Otherwise
        the ``final_candidates`` fittest each run ``final_episodes`` selection episodes (seeds
        never used elsewhere) and the best mean wins, so one lucky episode cannot pick it.
        """
        if self.final_candidates == 1:
            return population[int(np.argmax(fitness))], 0
        k, m = self.final_candidates, self.final_episodes
        candidates = population[np.argsort(-fitness, kind="stable")[:k]]
        seeds = [derive_seed(root, _SELECT, j) for j in range(m)] * k  # same noise for every candidate
        evaluation = _evaluate(simulator, compiled, np.repeat(candidates, m, axis=0), seeds)
        means = evaluation.fitness.reshape(k, m).mean(axis=1)
        return candidates[int(np.argmax(means))], k * m


def _evaluate(
    simulator: Simulator, compiled: CompiledNetwork, params: np.ndarray, seeds: Sequence[np.random.SeedSequence]
) -> Evaluation:
    """One batched simulator call; refuse results that would silently corrupt selection."""
    evaluation = simulator.evaluate(compiled.bind(params), seeds=seeds)
    fitness = check_fitness(simulator, evaluation, params.shape[0])
    evaluation.fitness = fitness
    return evaluation


# ------------------------------------------------------------------ validation
def _int(settings: Mapping[str, Any], key: str, *, minimum: int, maximum: int | None = None) -> int:
    value = settings[key]
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(f"trainer 'ga': {key} must be an integer, got {value!r}")
    if value < minimum:
        raise ConfigError(f"trainer 'ga': {key} must be at least {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ConfigError(f"trainer 'ga': {key} must be at most {maximum:,}, got {value:,}")
    return int(value)


def _number(settings: Mapping[str, Any], key: str, *, minimum: float, strict: bool = False) -> float:
    value = settings[key]
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"trainer 'ga': {key} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < minimum or (strict and value == minimum):
        relation = "greater than" if strict else "at least"
        raise ConfigError(f"trainer 'ga': {key} must be a finite number {relation} {minimum}, got {value}")
    return value


def _probability(settings: Mapping[str, Any], key: str) -> float:
    value = settings[key]
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"trainer 'ga': {key} must be a probability in [0, 1], got {value!r}")
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise ConfigError(f"trainer 'ga': {key} must be a probability in [0, 1], got {value}")
    return value
