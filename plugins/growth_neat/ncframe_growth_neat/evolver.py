"""``NeatEvolver``: NEAT as an ncframe :class:`~ncframe.api.TopologyEvolver` named ``neat``.

One generation: evaluate every genome (batched by topology), speciate against last
generation's representatives, record, check the stopping rules, reproduce. The run stops
at the first of: a genome the simulator reports as ``solved`` (``stop_when_solved``), the
best fitness reaching ``fitness_threshold``, ``max_generations`` generations, or the next
generation no longer fitting into ``max_evaluations`` (which also reserves the champion's
``final_episodes`` re-evaluation). Every random draw comes from a Generator derived from the
seed and a fixed key (purpose, generation), so a seed always gives the same run.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

import ncframe
from ncframe.api import ProgressCallback, SeedLike
from ncframe.errors import ComplexityError, ConfigError

from .config import NeatConfig
from .evaluation import EpisodeSeeds, TopologyCache, evaluate_population
from .genome import Genomes, to_network
from .innovation import InnovationTracker
from .reproduction import ReproductionStats, reproduce, update_species_fitness
from .speciation import Species, speciate

# Purposes in the seed tree under the run seed: (purpose, generation[, individual]).
_INIT = 0
_BREED = 1
_EPISODE = 2
_FINAL = 3


def _rng(root: np.random.SeedSequence, purpose: int, generation: int) -> np.random.Generator:
    return np.random.default_rng(
        np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, purpose, generation))
    )


class NeatEvolver(ncframe.TopologyEvolver):
    """NEAT (Stanley and Miikkulainen 2002): topology and weights evolved together, with speciation."""

    name: ClassVar[str] = "neat"
    description: ClassVar[str] = "NEAT (Stanley & Miikkulainen 2002); optional complexity-guided structural mutation"

    def __init__(self, **settings: Any):
        self.config = NeatConfig.from_mapping(settings)

    def settings(self) -> dict[str, Any]:
        return self.config.settings()

    def check_budget(self, max_evaluations: int) -> None:
        """Refuse a budget below one generation plus the final episodes (pipelines call this first)."""
        if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, (int, np.integer)):
            raise ConfigError(f"max_evaluations must be an integer, got {max_evaluations!r}")
        needed = self.config.population + self.config.final_episodes
        if max_evaluations < needed:
            raise ConfigError(
                f"an evaluation budget (max_evaluations) of {max_evaluations} does not fit one NEAT generation of "
                f"{self.config.population} plus {self.config.final_episodes} final episode(s); raise the budget "
                "(`ncframe run --evaluations`, a pipeline arm's 'evaluations') or lower the NEAT setting 'population'"
            )

    def evolve(
        self,
        simulator: ncframe.Simulator,
        *,
        seed: SeedLike,
        max_evaluations: int,
        progress: ProgressCallback | None = None,
    ) -> ncframe.TrainingResult:
        self.check_budget(max_evaluations)
        config = self.config.resolve(simulator.input_labels)
        root = ncframe.as_seed_sequence(seed)
        size = config.population
        labels = tuple(simulator.input_labels)
        tracker = InnovationTracker(
            simulator.n_inputs, simulator.n_outputs, [k for k, label in enumerate(labels) if label == "bias"]
        )
        genomes = Genomes.initial(size, tracker, _rng(root, _INIT, 0), config.weight_init_range,
                                  biases=bool(config.evolve_bias))
        cache = TopologyCache(tracker, config.activation, config.output_activation_name)
        score = None
        if config.complexity_guided:
            from .complexity_guard import ComplexityScore

            score = ComplexityScore(tracker, config)

        species: list[Species] = []
        next_species = 0
        history: list[ncframe.GenerationRecord] = []
        evaluations = 0
        totals = ReproductionStats()
        species_counts: list[int] = []
        topology_counts: list[int] = []
        best: dict[str, Any] = {"fitness": -math.inf}
        solved_at: int | None = None
        evaluations_to_solve: int | None = None
        evaluations_to_first_solved: int | None = None
        last_population_improvement, population_best = 0, -math.inf
        generation = 0
        while True:
            evaluation, n_topologies = evaluate_population(
                simulator, genomes, cache, EpisodeSeeds(root, (_EPISODE, generation), size), mode=config.batch_mode
            )
            evaluations += size
            fitness = np.asarray(evaluation.fitness, dtype=float)
            reports_solved = "solved" in evaluation.details
            solved = (
                np.asarray(evaluation.details["solved"], dtype=bool)
                if reports_solved
                else fitness >= config.fitness_threshold
            )
            rng = _rng(root, _BREED, generation)
            species, next_species = speciate(
                genomes, species, config, n_genes=tracker.count, generation=generation, next_id=next_species, rng=rng,
                fitness=fitness,
            )
            update_species_fitness(species, fitness, generation)
            species_counts.append(len(species))
            topology_counts.append(n_topologies)
            record = ncframe.GenerationRecord(
                generation=generation,
                best=float(fitness.max()),
                mean=float(fitness.mean()),
                sd=float(fitness.std()),
                evaluations=evaluations,
            )
            history.append(record)
            if progress is not None:
                progress(record)

            champion = _champion(fitness, solved)
            if record.best > population_best:
                population_best, last_population_improvement = record.best, generation
            newly_solved = solved_at is None and bool(solved.any())
            improved = fitness[champion] > best["fitness"] and (solved_at is None or bool(solved[champion]))
            if newly_solved or improved:
                best = self._snapshot(
                    genomes, champion, fitness, evaluation, species, generation, tracker, simulator, config
                )
            if newly_solved:
                solved_at, evaluations_to_solve = generation, evaluations
                # evaluating one genome after another, the first solver would be found this early
                evaluations_to_first_solved = evaluations - size + int(np.flatnonzero(solved)[0]) + 1

            stop = None
            if solved_at is not None and config.stop_when_solved:
                stop = "solved"
            elif record.best >= config.fitness_threshold:
                stop = "fitness_threshold"
            elif config.max_generations and generation + 1 >= config.max_generations:
                stop = "max_generations"
            elif evaluations + size + config.final_episodes > max_evaluations:
                stop = "max_evaluations"
            if stop is not None:
                break

            tracker.new_generation()
            self._compact(genomes, species, tracker, cache, score)
            restrict = bool(config.population_stagnation) and (
                generation - last_population_improvement >= config.population_stagnation
            )
            if restrict:
                last_population_improvement = generation
            genomes, species, stats = reproduce(
                genomes, fitness, species, config, tracker, rng,
                generation=generation, champion=champion, restrict_to_top_two=restrict, score=score,
            )
            _add_stats(totals, stats)
            generation += 1

        network: ncframe.Network = best["build"]()
        final = self._final(simulator, network, root, best)
        evaluations += config.final_episodes
        extra = {
            "solved": solved_at is not None,
            "evaluations_to_solve": evaluations_to_solve,
            "evaluations_to_first_solved": evaluations_to_first_solved,
            "generation_solved": solved_at,
            "generations": generation + 1,
            "stop_reason": stop,
            "solved_reported_by_task": reports_solved,
            "champion_generation": best["generation"],
            "champion_species": best["species"],
            "champion_fitness": best["fitness"],
            "champion_solved": best["solved"],
            "hidden_neurons": len(network.hidden),
            "enabled_connections": len(network.enabled_connections),
            "genes": len(network.connections),
            "species": species_counts,
            "species_sizes": {int(s.id): int(s.members.size) for s in species},
            "topologies_per_generation": topology_counts,
            "compiled_topologies": cache.misses,
            "innovations": tracker.count,
            "nodes_created": tracker.next_node - tracker.n_inputs - tracker.n_outputs,
            "added_nodes": totals.added_nodes,
            "added_connections": totals.added_connections,
            "elites": totals.elites,
            "activation": config.activation,
            "output_activation": config.output_activation_name,
            "evolve_bias": config.evolve_bias,
            "batch_mode": config.batch_mode,
            "complexity_guided": config.complexity_guided,
            "structural_rejections": totals.structural_rejections,
            "final_episodes": config.final_episodes,
            "final_details": [final.row(i) for i in range(len(final.fitness))],
        }
        if score is not None:
            try:
                extra["champion_complexity"] = score.of_network(network)
            except ComplexityError:  # float64 cannot resolve the champion's C_N at this weight
                extra["champion_complexity"] = None
            extra["complexity_unresolved"] = score.unresolved
        return ncframe.TrainingResult(
            network=network,
            history=history,
            training_best_fitness=float(max(r.best for r in history)),
            final_fitness=float(np.mean(final.fitness)),
            final_evaluation=final,
            evaluations=evaluations,
            extra=extra,
        )

    @staticmethod
    def _compact(genomes: Genomes, species: list[Species], tracker: InnovationTracker, cache: TopologyCache,
                 score: Any) -> None:
        """Drop gene columns no genome carries once they outnumber half the living ones (and 32)."""
        live = genomes.present[:, : tracker.count].any(axis=0)
        n_live = int(live.sum())
        if tracker.count - n_live <= max(32, n_live // 2):
            return
        genomes.compact(live)
        for s in species:  # representatives are members of this population, so their genes are live
            rep_present = np.zeros(tracker.count, dtype=bool)
            rep_weight = np.zeros(tracker.count)
            n = min(tracker.count, s.rep_present.shape[0])
            rep_present[:n], rep_weight[:n] = s.rep_present[:n], s.rep_weight[:n]
            s.rep_present, s.rep_weight = rep_present[live], rep_weight[live]
        tracker.compact(live)
        cache.clear()
        if score is not None:
            score.clear()

    def _snapshot(
        self,
        genomes: Genomes,
        i: int,
        fitness: np.ndarray,
        evaluation: ncframe.Evaluation,
        species: list[Species],
        generation: int,
        tracker: InnovationTracker,
        simulator: ncframe.Simulator,
        config: NeatConfig,
    ) -> dict[str, Any]:
        """The champion so far: a copy of its genes (the Network is built once, at the end), its fitness and origin.

        On XOR the champion improves in a third of all generations; building a validated Network
        each time cost more than a generation's speciation.
        """
        species_id = next(int(s.id) for s in species if i in s.members)
        metadata = {"strategy": "neat", "generation": generation, "species": species_id,
                    "fitness": float(fitness[i])}
        genes, genes_tracker = genomes.take([i]), tracker.snapshot()

        def build() -> ncframe.Network:
            return to_network(
                genes, 0, genes_tracker,
                activation=config.activation, output_activation=config.output_activation_name,
                input_labels=simulator.input_labels, output_labels=simulator.output_labels, metadata=metadata,
            )

        row = evaluation.row(i)
        return {
            "build": build,
            "fitness": float(fitness[i]),
            "generation": generation,
            "species": species_id,
            "solved": bool(row.get("solved", False)),
            "evaluation": ncframe.Evaluation(
                fitness=np.asarray([fitness[i]]),
                details={k: np.asarray(v)[[i]] for k, v in evaluation.details.items()},
            ),
        }

    def _final(
        self, simulator: ncframe.Simulator, network: ncframe.Network, root: np.random.SeedSequence,
        best: dict[str, Any],
    ) -> ncframe.Evaluation:
        """Re-evaluate the champion on fresh episode seeds (its training evaluation when 0 are asked)."""
        episodes = self.config.final_episodes
        if episodes == 0:
            return best["evaluation"]
        compiled = ncframe.CompiledNetwork(network)
        params = np.tile(network.parameters(), (episodes, 1))
        return simulator.evaluate(compiled.bind(params), seeds=EpisodeSeeds(root, (_FINAL, 0), episodes))


def _champion(fitness: np.ndarray, solved: np.ndarray) -> int:
    """Index of the fittest genome, preferring genomes that solve the task."""
    if solved.any():
        candidates = np.flatnonzero(solved)
        return int(candidates[np.argmax(fitness[candidates])])
    return int(np.argmax(fitness))


def _add_stats(totals: ReproductionStats, stats: ReproductionStats) -> None:
    totals.elites += stats.elites
    totals.added_nodes += stats.added_nodes
    totals.added_connections += stats.added_connections
    totals.structural_rejections += stats.structural_rejections
    totals.stagnant_species += stats.stagnant_species

