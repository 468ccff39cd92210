"""NEAT plugin (ncframe-growth-neat): innovations, crossover, distance, speciation, XOR, config, seeds."""

from __future__ import annotations

import json

import numpy as np
import pytest

import ncframe
from ncframe.errors import ConfigError
from ncframe.xor import XorSimulator

from ncframe_growth_neat import NeatConfig, NeatEvolver
from ncframe_growth_neat.genome import Genomes, add_connection, add_node, crossover
from ncframe_growth_neat.innovation import InnovationTracker
from ncframe_growth_neat.speciation import Species, compatibility, distance, speciate

# The two parents of the paper's Figure 4 (3 inputs 1-3 and output 4 there; here inputs 0-2 and output 3,
# hidden 5 -> 4 and 6 -> 5). Innovation k of the figure is column k - 1.
FIG4_GENES = {  # innovation: (source, target)
    1: (0, 3), 2: (1, 3), 3: (2, 3), 4: (1, 4), 5: (4, 3), 6: (4, 5), 7: (5, 3), 8: (0, 4), 9: (2, 4), 10: (0, 5),
}
PARENT1 = {1: True, 2: False, 3: True, 4: True, 5: True, 8: True}  # innovation: enabled
PARENT2 = {1: True, 2: False, 3: True, 4: True, 5: False, 6: True, 7: True, 9: True, 10: True}


def fig4_population(weights1: float = 1.0, weights2: float = 2.0) -> tuple[Genomes, InnovationTracker]:
    tracker = InnovationTracker(3, 1)  # already holds innovations 1-3 (columns 0-2): inputs -> output
    tracker.next_node = 6
    for k in range(4, 11):
        assert tracker.connection(*FIG4_GENES[k]) == k - 1
    genomes = Genomes.initial(2, tracker, np.random.default_rng(0), 1.0)
    genomes.ensure_capacity(tracker.count, tracker.next_node)
    genomes.present[:] = False
    genomes.enabled[:] = False
    for row, (parent, w) in enumerate(((PARENT1, weights1), (PARENT2, weights2))):
        for k, on in parent.items():
            genomes.present[row, k - 1] = True
            genomes.enabled[row, k - 1] = on
            genomes.weight[row, k - 1] = w
    return genomes, tracker


# ------------------------------------------------------------------ innovations
def test_same_mutation_in_one_generation_gets_the_same_innovation_and_node():
    tracker = InnovationTracker(3, 1)
    genomes = Genomes.initial(4, tracker, np.random.default_rng(1), 1.0)
    genomes.enabled[:, :3] = [True, False, False]  # only 0 -> 3 is enabled: add-node must split it
    assert add_node(genomes, 0, tracker, np.random.default_rng(2))
    assert add_node(genomes, 1, tracker, np.random.default_rng(3))
    first = set(np.flatnonzero(genomes.present[0, : tracker.count]))
    assert first == set(np.flatnonzero(genomes.present[1, : tracker.count])) == {0, 1, 2, 3, 4}
    assert genomes.hidden_nodes(0, tracker) == genomes.hidden_nodes(1, tracker) == [4]
    assert (tracker.source[3], tracker.target[3], tracker.source[4], tracker.target[4]) == (0, 4, 4, 3)
    assert not genomes.enabled[0, 0] and genomes.weight[0, 3] == 1.0 and genomes.weight[0, 4] == genomes.weight[0, 0]
    tracker.new_generation()  # the next generation: the same split is a new innovation with a new node
    assert add_node(genomes, 2, tracker, np.random.default_rng(4))
    assert set(np.flatnonzero(genomes.present[2, : tracker.count])) == {0, 1, 2, 5, 6}
    assert genomes.hidden_nodes(2, tracker) == [5]


def test_add_connection_shares_innovation_within_generation_and_never_makes_a_cycle():
    tracker = InnovationTracker(1, 1)
    genomes = Genomes.initial(3, tracker, np.random.default_rng(0), 1.0)
    for i in range(3):  # in one generation: all three split 0 -> 1 into 0 -> 2 -> 1
        assert add_node(genomes, i, tracker, np.random.default_rng(i))
    tracker.new_generation()
    # only 1 -> 2 (a cycle) and 2 -> 2 (a loop) are absent; neither may be added
    assert not add_connection(genomes, 0, tracker, np.random.default_rng(0), attempts=50, weight_range=1.0)
    genomes.present[:, 0] = genomes.enabled[:, 0] = False  # forget 0 -> 1 so it is the one pair left to add
    made = [add_connection(genomes, i, tracker, np.random.default_rng(10 + i), attempts=200, weight_range=1.0)
            for i in range(3)]
    assert made == [True, True, True]
    new = [set(np.flatnonzero(genomes.present[i, : tracker.count])) - {1, 2} for i in range(3)]
    assert new[0] == new[1] == new[2] == {3}
    assert (tracker.source[3], tracker.target[3]) == (0, 1)


# ------------------------------------------------------------------ crossover
def test_crossover_of_figure_4_genomes():
    genomes, tracker = fig4_population(weights1=1.0, weights2=2.0)
    n = 400
    child = crossover(
        genomes, np.ones(n, dtype=np.intp), np.zeros(n, dtype=np.intp), np.random.default_rng(5), tracker,
        disabled_stays_disabled=0.75, evolve_bias=False,
    )
    # parent 2 is the fitter: its disjoint (6, 7) and excess (9, 10) genes, not parent 1's disjoint gene 8
    expected = sorted(k - 1 for k in PARENT2)
    for i in range(n):
        assert np.flatnonzero(child.present[i, : tracker.count]).tolist() == expected
    matching = [k - 1 for k in (1, 2, 3, 4, 5)]
    only_fitter = [k - 1 for k in (6, 7, 9, 10)]
    assert np.all(child.weight[:, only_fitter] == 2.0)
    from_one = (child.weight[:, matching] == 1.0).mean()
    assert np.isin(child.weight[:, matching], [1.0, 2.0]).all() and 0.4 < from_one < 0.6
    assert child.enabled[:, [0, 2, 3, 5, 6, 8, 9]].all()  # enabled in both parents (or only in the fitter)
    # a gene disabled in either parent (2: both, 5: parent 2 only) is disabled with p 0.75
    for column in (1, 4):
        assert 0.65 < 1.0 - child.enabled[:, column].mean() < 0.85


def test_crossover_with_certain_disabling_keeps_disabled_genes_disabled():
    genomes, tracker = fig4_population()
    child = crossover(
        genomes, np.array([1]), np.array([0]), np.random.default_rng(0), tracker,
        disabled_stays_disabled=1.0, evolve_bias=False,
    )
    assert np.flatnonzero(child.enabled[0, : tracker.count]).tolist() == [0, 2, 3, 5, 6, 8, 9]


# ------------------------------------------------------------------ distance and speciation
def test_compatibility_distance_of_figure_4_genomes():
    genomes, tracker = fig4_population(weights1=1.0, weights2=2.0)
    genomes.weight[0, 0] = 3.0  # matching genes 1-5: |dw| = 1, 1, 1, 1 and |3 - 2| = 1 -> W = 1
    genomes.weight[1, 4] = 1.5  # gene 5: |1 - 1.5| = 0.5 -> W = (1+1+1+1+0.5)/5 = 0.9
    config = NeatConfig()
    n = tracker.count
    d = distance(genomes.present[0, :n], genomes.weight[0, :n], genomes.present[1, :n], genomes.weight[1, :n], config)
    # excess: 9, 10 (beyond parent 1's highest, 8); disjoint: 8, 6, 7; N = 1 (both under 20 genes)
    assert d == pytest.approx(1.0 * 2 + 1.0 * 3 + 0.4 * 0.9)
    swapped = distance(genomes.present[1, :n], genomes.weight[1, :n], genomes.present[0, :n], genomes.weight[0, :n],
                       config)
    assert swapped == pytest.approx(d)
    big = NeatConfig.from_mapping({"small_genome_size": 5, "excess_coefficient": 2.0})
    d_big = distance(genomes.present[0, :n], genomes.weight[0, :n], genomes.present[1, :n], genomes.weight[1, :n], big)
    assert d_big == pytest.approx((2.0 * 2 + 1.0 * 3) / 9 + 0.4 * 0.9)  # N = 9 genes of the larger genome


def test_speciation_assigns_by_threshold_oldest_species_first():
    genomes, tracker = fig4_population(weights1=1.0, weights2=2.0)
    # population: parent1, parent2, parent1 with slightly different weights, parent2 copy
    pop = genomes.take([0, 1, 0, 1])
    pop.weight[2, : tracker.count] += 0.5 * pop.present[2, : tracker.count]
    config = NeatConfig()
    rng = np.random.default_rng(0)
    species, next_id = speciate(pop, [], config, n_genes=tracker.count, generation=0, next_id=0, rng=rng)
    assert [s.members.tolist() for s in species] == [[0, 2], [1, 3]] and next_id == 2
    # an existing species whose representative is parent 2 claims parent-2 genomes first, keeping its id
    old = Species(7, pop.present[1].copy(), pop.weight[1].copy(), created=0)
    species, next_id = speciate(pop, [old], config, n_genes=tracker.count, generation=1, next_id=8, rng=rng)
    assert [(s.id, s.members.tolist()) for s in species] == [(7, [1, 3]), (8, [0, 2])] and next_id == 9
    # a threshold below the weight gap splits parent 1 and its perturbed copy
    tight = NeatConfig.from_mapping({"compatibility_threshold": 0.1})
    species, _ = speciate(pop, [], tight, n_genes=tracker.count, generation=0, next_id=0, rng=rng)
    assert [s.members.tolist() for s in species] == [[0], [1, 3], [2]]


def test_vectorised_distance_matches_pairwise():
    genomes, tracker = fig4_population()
    n = tracker.count
    config = NeatConfig()
    row = compatibility(genomes.present[:, :n], genomes.weight[:, :n], genomes.present[1, :n], genomes.weight[1, :n],
                        config)
    assert row[1] == 0.0
    assert row[0] == pytest.approx(
        distance(genomes.present[0, :n], genomes.weight[0, :n], genomes.present[1, :n], genomes.weight[1, :n], config)
    )


# ------------------------------------------------------------------ runs
def test_seeded_xor_run_solves_with_few_hidden_neurons():
    result = NeatEvolver(max_generations=100).evolve(XorSimulator(), seed=1, max_evaluations=20_000)
    assert isinstance(result, ncframe.TrainingResult)
    extra = result.extra
    assert extra["solved"] is True and extra["stop_reason"] == "solved"
    assert extra["evaluations_to_solve"] == result.history[-1].evaluations == 150 * extra["generations"]
    assert result.evaluations == extra["evaluations_to_solve"] + 1  # plus the champion's final episode
    assert extra["evaluations_to_solve"] - 150 < extra["evaluations_to_first_solved"] <= extra["evaluations_to_solve"]
    assert bool(result.final_evaluation.details["solved"][0]) and extra["champion_solved"]
    assert 1 <= len(result.network.hidden) == extra["hidden_neurons"] <= 10
    assert all(n.activation == "neat_sigmoid" for n in result.network.neurons if n.kind != "input")
    assert len(extra["species"]) == extra["generations"] == len(result.history)
    json.dumps(extra)
    # the champion is a plain ncframe network: it round-trips and solves XOR when compiled again
    again = ncframe.Network.from_json(result.network.to_json())
    outputs = ncframe.CompiledNetwork(again).bind(again.parameters()).evaluate_all(
        np.array([[0, 0, 1], [0, 1, 1], [1, 0, 1], [1, 1, 1]], dtype=float)
    )[0, :, 0]
    assert ((outputs > 0.5) == np.array([False, True, True, False])).all()


def test_same_seed_same_run_other_seed_other_run():
    evolver = NeatEvolver(population=60, max_generations=15, stop_when_solved=False)
    a = evolver.evolve(XorSimulator(), seed=11, max_evaluations=10_000)
    b = NeatEvolver(population=60, max_generations=15, stop_when_solved=False).evolve(
        XorSimulator(), seed=11, max_evaluations=10_000
    )
    c = evolver.evolve(XorSimulator(), seed=12, max_evaluations=10_000)
    assert a.network.to_json() == b.network.to_json() and a.history == b.history and a.extra == b.extra
    assert a.history != c.history


def test_batch_modes_give_identical_runs():
    settings = {"population": 50, "max_generations": 12, "stop_when_solved": False}
    a = NeatEvolver(**settings, batch_mode="composite").evolve(XorSimulator(), seed=3, max_evaluations=10_000)
    b = NeatEvolver(**settings, batch_mode="per_topology").evolve(XorSimulator(), seed=3, max_evaluations=10_000)
    c = NeatEvolver(**settings, batch_mode="union").evolve(XorSimulator(), seed=3, max_evaluations=10_000)
    d = NeatEvolver(**settings, batch_mode="dense").evolve(XorSimulator(), seed=3, max_evaluations=10_000)
    assert a.history == b.history and a.network.to_json() == b.network.to_json()
    # union carriers add zero-weight connections only, and dense sums in another order: the same fitness
    # up to rounding
    assert [r.best for r in c.history] == pytest.approx([r.best for r in a.history], abs=1e-9)
    assert [r.best for r in d.history] == pytest.approx([r.best for r in a.history], abs=1e-9)


def test_max_evaluations_is_never_exceeded():
    result = NeatEvolver(population=20, stop_when_solved=False).evolve(XorSimulator(), seed=0, max_evaluations=75)
    assert result.evaluations <= 75 and len(result.history) == 3 and result.extra["stop_reason"] == "max_evaluations"
    with pytest.raises(ConfigError, match="max_evaluations"):
        NeatEvolver(population=20).evolve(XorSimulator(), seed=0, max_evaluations=20)
    with pytest.raises(ConfigError, match="population"):
        NeatEvolver(population=20).check_budget(20)  # pipelines ask before running anything
    NeatEvolver(population=20).check_budget(21)


class ShiftedLine(ncframe.Simulator):
    """y = 0.6 a - 0.8 from a single input without a bias input: needs node biases; fitness <= 0."""

    name = "shifted_line"
    description = "a task without a bias input"
    n_inputs = 1
    n_outputs = 1
    input_labels = ("a",)

    def evaluate(self, policy, *, seeds, record=False):
        xs = np.linspace(-1.0, 1.0, 5)
        out = np.stack([policy.act(np.full((policy.size, 1), x))[:, 0] for x in xs], axis=1)
        return ncframe.Evaluation(fitness=-np.abs(out - (0.6 * xs - 0.8)).sum(axis=1))


def test_auto_settings_follow_the_task():
    xor = NeatEvolver(population=20, max_generations=2).evolve(XorSimulator(), seed=0, max_evaluations=1000)
    assert (xor.extra["activation"], xor.extra["evolve_bias"]) == ("neat_sigmoid", False)
    assert all(n.bias == 0.0 for n in xor.network.neurons)
    line = NeatEvolver(population=40, max_generations=15).evolve(ShiftedLine(), seed=0, max_evaluations=10_000)
    assert (line.extra["activation"], line.extra["evolve_bias"]) == ("tanh", True)
    assert line.extra["solved"] is False and line.extra["stop_reason"] == "max_generations"
    assert any(n.bias != 0.0 for n in line.network.neurons if n.kind != "input")
    assert line.history[-1].best > line.history[0].best  # negative fitness is shifted for sharing, still improves
    assert line.network.neuron(1).activation == "tanh"


# ------------------------------------------------------------------ config and plugin
@pytest.mark.parametrize(
    ("settings", "key"),
    [
        ({"add_nod": 0.1}, "add_nod"),
        ({"add_node": 1.5}, "add_node"),
        ({"population": "150"}, "population"),
        ({"population": 1}, "population"),
        ({"complexity_guided": "yes"}, "complexity_guided"),
        ({"activation": "no_such_fn"}, "activation"),
        ({"batch_mode": "fast"}, "batch_mode"),
        ({"compatibility_threshold": 0}, "compatibility_threshold"),
        ({"evolve_bias": "yes"}, "evolve_bias"),
        ({"weight_init_range": float("inf")}, "weight_init_range' must be a finite number"),
        ({"complexity_weight": float("inf")}, "complexity_weight' must be a finite number"),
        ({"add_connection_attempts": 10**9}, "add_connection_attempts' must be at most 10000"),
    ],
)
def test_malformed_config_is_refused_naming_the_key(settings, key):
    with pytest.raises(ConfigError, match=key):
        NeatEvolver(**settings)


def test_settings_are_json_and_reconstruct_the_evolver():
    evolver = NeatEvolver(add_node=0.05, max_generations=10)
    settings = json.loads(json.dumps(evolver.settings()))
    assert settings["add_node"] == 0.05 and settings["population"] == 150 and settings["fitness_threshold"] is None
    settings.pop("fitness_threshold")
    assert NeatEvolver(**settings).settings() == evolver.settings()


def test_plugin_is_registered_through_its_entry_point():
    from ncframe.plugins import get_entry

    entry = get_entry("growth_strategy", "neat")
    assert entry.cls is NeatEvolver and entry.distribution == "ncframe-growth-neat"


def test_passes_core_conformance_checker():
    testing = pytest.importorskip("ncframe.testing")
    check = getattr(testing, "check_topology_evolver", None)
    if check is None:
        pytest.skip("ncframe.testing has no check_topology_evolver yet (only growth strategies are checked)")
    check(NeatEvolver, population=20, max_generations=3)


# ------------------------------------------------------------------ complexity-guided
def test_structural_mutation_is_undone_when_the_score_does_not_rise():
    from ncframe_growth_neat.reproduction import ReproductionStats, mutate

    tracker = InnovationTracker(3, 1)
    genomes = Genomes.initial(30, tracker, np.random.default_rng(0), 1.0)
    # a uniform split choice: the older-link rule may fall off a small genome's last gene and split nothing
    config = NeatConfig.from_mapping({"add_node": 1.0, "add_connection": 1.0, "weight_mutation": 0.0,
                                      "add_node_older_below": 0})
    before = genomes.take(np.arange(30))
    stats = ReproductionStats()
    mutate(genomes, np.arange(30), config, tracker, np.random.default_rng(1), stats, score=lambda g, i: 0.0)
    n = before.present.shape[1]
    assert stats.added_nodes == 0 and stats.structural_rejections == 30 * config.complexity_attempts
    assert (genomes.present[:, :n] == before.present).all() and (genomes.enabled[:, :n] == before.enabled).all()
    assert (genomes.weight[:, :n] == before.weight).all() and not genomes.present[:, n:].any()
    rising = iter(range(10**6))
    mutate(genomes, np.arange(30), config, tracker, np.random.default_rng(1), stats, score=lambda g, i: next(rising))
    assert stats.added_nodes == 30  # a score that always rises keeps every split


def test_an_offspring_whose_structural_mutations_were_all_undone_still_gets_its_weights_mutated():
    """docs/neat.md: it keeps its structure, and is not an exact copy of its parent (structural_excludes_weights
    had skipped its weight mutation when the structural one was drawn)."""
    from ncframe_growth_neat.reproduction import ReproductionStats, mutate

    tracker = InnovationTracker(3, 1)
    genomes = Genomes.initial(30, tracker, np.random.default_rng(0), 1.0)
    config = NeatConfig.from_mapping({"add_node": 1.0, "add_connection": 0.0, "weight_mutation": 1.0,
                                      "add_node_older_below": 0})
    assert config.structural_excludes_weights
    before = genomes.take(np.arange(30))
    stats = ReproductionStats()
    mutate(genomes, np.arange(30), config, tracker, np.random.default_rng(1), stats, score=lambda g, i: 0.0)
    n = before.present.shape[1]
    assert stats.structural_rejections == 30 * config.complexity_attempts and not genomes.present[:, n:].any()
    assert (genomes.present[:, :n] == before.present).all()
    assert (genomes.weight[:, :n] != before.weight).any(axis=1).all()  # every one of them weight-mutated


def test_refocused_offspring_whose_new_link_was_undone_are_not_exact_copies_of_the_champion():
    """The same rule in the "super champions" refocus: there a bred offspring gets a new link instead of a weight
    mutation; when the link is undone for not raising C_N, its weights are mutated (one copy is the elite)."""
    from ncframe_growth_neat.reproduction import ReproductionStats, _super_champions, mutate

    tracker = InnovationTracker(3, 1)
    genomes = Genomes.initial(20, tracker, np.random.default_rng(0), 1.0)
    grow = NeatConfig.from_mapping({"add_node": 1.0, "add_connection": 0.0, "add_node_older_below": 0})
    mutate(genomes, np.arange(20), grow, tracker, np.random.default_rng(3), ReproductionStats(), score=None)
    config = NeatConfig.from_mapping({"add_connection": 1.0, "add_node": 0.0})
    species = Species(id=0, rep_present=genomes.present[0].copy(), rep_weight=genomes.weight[0].copy(), created=0,
                      members=np.arange(20))
    stats = ReproductionStats()
    children, _, stats = _super_champions(genomes, np.arange(20.0), [species], np.array([0]), config, tracker,
                                          np.random.default_rng(5), stats, score=lambda g, i: 0.0)
    n, champion = genomes.present.shape[1], 19
    copies = [bool((children.present[i, :n] == genomes.present[champion]).all()
                   and (children.weight[i, :n] == genomes.weight[champion]).all() and not children.present[i, n:].any())
              for i in range(20)]
    assert stats.structural_rejections > 0 and sum(copies) == 1


def test_a_c_n_float64_cannot_resolve_does_not_end_a_guided_run():
    """At a large constant weight some genomes' C_N is refused as untrustworthy (docs/complexity.md): such a
    mutation counts as not raising C_N, and the run goes on to its budget."""
    result = NeatEvolver(population=40, max_generations=12, complexity_guided=True, stop_when_solved=False,
                         add_node=0.3, add_connection=0.3, complexity_weight=50.0).evolve(
        XorSimulator(), seed=2, max_evaluations=10_000)
    assert result.extra["complexity_unresolved"] > 0 and len(result.history) == 12
    assert result.extra["structural_rejections"] > 0


def test_complexity_guided_run_reports_the_champions_complexity():
    from ncframe.complexity import PAPER_MATCHING_WEIGHT, network_complexity

    evolver = NeatEvolver(population=40, max_generations=8, complexity_guided=True, stop_when_solved=False,
                          add_node=0.2, add_connection=0.3, complexity_weight=PAPER_MATCHING_WEIGHT)
    result = evolver.evolve(XorSimulator(), seed=2, max_evaluations=10_000)
    extra = result.extra
    assert extra["complexity_guided"] is True and extra["added_nodes"] > 0
    assert extra["champion_complexity"] == pytest.approx(float(network_complexity(result.network, PAPER_MATCHING_WEIGHT)))
    assert extra["complexity_unresolved"] == 0


def _reference_distance(a: dict[int, float], b: dict[int, float], config: NeatConfig) -> float:
    """delta straight from the paper's definition, on {innovation: weight} dicts."""
    matching = sorted(set(a) & set(b))
    a_max, b_max = max(a, default=-1), max(b, default=-1)
    excess = sum(1 for k in a if k not in b and k > b_max) + sum(1 for k in b if k not in a and k > a_max)
    disjoint = len(set(a) ^ set(b)) - excess
    w = sum(abs(a[k] - b[k]) for k in matching) / len(matching) if matching else 0.0
    n = max(len(a), len(b))
    n = 1 if n < config.small_genome_size else n
    return (config.excess_coefficient * excess + config.disjoint_coefficient * disjoint) / n + (
        config.weight_coefficient * w
    )


@pytest.mark.parametrize("small", [20, 3])
def test_vectorised_distance_matches_the_definition_on_random_genomes(small):
    rng = np.random.default_rng(small)
    config = NeatConfig.from_mapping({"small_genome_size": small})
    n = 40
    present = rng.random((25, n)) < rng.uniform(0.05, 0.6, size=(25, 1))
    present[3] = False  # an empty genome
    weight = np.where(present, rng.normal(0, 2, (25, n)), 0.0)
    reps = present[:6].copy()
    reps[1, 30:] = False  # a representative that ends early
    rep_weights = weight[:6] + present[:6] * 0.3
    got = compatibility(present, weight, reps, rep_weights, config)  # (6, 25)
    for s in range(6):
        b = {k: rep_weights[s, k] for k in np.flatnonzero(reps[s])}
        for i in range(25):
            a = {k: weight[i, k] for k in np.flatnonzero(present[i])}
            assert got[s, i] == pytest.approx(_reference_distance(a, b, config)), (s, i)
    assert compatibility(present, weight, reps[2], rep_weights[2], config) == pytest.approx(got[2])


# ------------------------------------------------------------------ fixes from the NEAT reference code
def test_parent_pool_is_the_best_fifth_plus_one():
    from ncframe_growth_neat.reproduction import parent_pool_sizes

    assert parent_pool_sizes(np.array([1, 2, 4, 5, 9, 10, 11, 150]), 0.2).tolist() == [1, 1, 1, 2, 2, 3, 3, 31]
    assert parent_pool_sizes(np.array([3, 5]), 1.0).tolist() == [3, 5]  # never more than the species


def test_add_node_never_splits_a_connection_from_the_bias_input():
    from ncframe_growth_neat.genome import add_nodes

    tracker = InnovationTracker(3, 1, bias_inputs=[2])  # inputs 0, 1 and the bias 2 -> output 3
    genomes = Genomes.initial(40, tracker, np.random.default_rng(0), 1.0)
    genomes.enabled[:5, :2] = False  # genomes 0-4: only bias -> output is enabled
    assert not add_node(genomes, 0, tracker, np.random.default_rng(1))
    assert add_nodes(genomes, np.arange(5), tracker, np.random.default_rng(1)) == 0
    assert add_node(genomes, 1, tracker, np.random.default_rng(1), split_bias=True)  # unless asked to
    tracker.new_generation()
    assert add_nodes(genomes, np.arange(5, 40), tracker, np.random.default_rng(2)) == 35
    split = ~genomes.enabled[5:40, :3]
    assert split.sum(axis=1).tolist() == [1] * 35 and not split[:, 2].any() and split[:, :2].any(axis=0).all()
    new_nodes = {n for i in range(5, 40) for n in genomes.hidden_nodes(i, tracker)}
    assert len(new_nodes) == 2  # the same split in one generation: the same node (a -> out, b -> out)


def test_new_connections_get_small_weights():
    tracker = InnovationTracker(2, 1)
    genomes = Genomes.initial(200, tracker, np.random.default_rng(0), 1.0)
    for i in range(200):
        add_node(genomes, i, tracker, np.random.default_rng(i))
    added = [add_connection(genomes, i, tracker, np.random.default_rng(1000 + i), attempts=50,
                            weight_range=NeatConfig().new_connection_range) for i in range(200)]
    assert sum(added) > 150
    new = genomes.present[:, 4 : tracker.count]  # columns beyond the initial genes and the splits
    assert new.any() and np.abs(genomes.weight[:, 4 : tracker.count][new]).max() <= 1.0


# ------------------------------------------------------------------ dense evaluation
def _random_population(n_in: int, seed: int, size: int = 40) -> tuple[Genomes, InnovationTracker]:
    """Genomes grown by real add-node / add-connection mutations, with random weights and biases."""
    from ncframe_growth_neat.genome import add_nodes

    rng = np.random.default_rng(seed)
    tracker = InnovationTracker(n_in, 2)
    genomes = Genomes.initial(size, tracker, rng, 2.0)
    for _ in range(6):
        add_nodes(genomes, np.flatnonzero(rng.random(size) < 0.6), tracker, rng, split_bias=True)
        for i in np.flatnonzero(rng.random(size) < 0.6).tolist():
            add_connection(genomes, i, tracker, rng, attempts=20, weight_range=2.0)
        tracker.new_generation()
    count = tracker.count
    genomes.weight[:, :count] = np.where(genomes.present[:, :count], rng.normal(0, 1.5, (size, count)), 0.0)
    genomes.enabled[:, :count] &= rng.random((size, count)) < 0.9  # some disabled genes (and orphan neurons)
    genomes.bias[:] = rng.normal(0, 1, genomes.bias.shape)
    return genomes, tracker


@pytest.mark.parametrize("activation,output_activation", [("neat_sigmoid", "neat_sigmoid"), ("tanh", "sigmoid"),
                                                          ("relu", "identity")])
def test_dense_policy_gives_each_genomes_own_network_outputs(activation, output_activation):
    from ncframe_growth_neat.dense import DensePolicy
    from ncframe_growth_neat.genome import to_network

    genomes, tracker = _random_population(3, seed=len(activation))
    policy = DensePolicy(genomes, tracker, activation, output_activation)
    assert policy.passes >= 3  # the grown genomes are several neurons deep
    rng = np.random.default_rng(7)
    obs = rng.normal(0, 1, (len(genomes), 5, 3))  # (individual, batch, input)
    rows = np.array([3, 3, 17, 0, 39])
    dense_all, dense_rows = policy.act(obs), policy.act(obs[:5, 0], rows)
    for i in range(len(genomes)):
        network = to_network(genomes, i, tracker, activation=activation, output_activation=output_activation)
        own = ncframe.CompiledNetwork(network).bind(network.parameters())
        assert dense_all[i] == pytest.approx(own.act(obs[i][None])[0], abs=1e-12)
    for k, i in enumerate(rows):
        network = to_network(genomes, int(i), tracker, activation=activation, output_activation=output_activation)
        own = ncframe.CompiledNetwork(network).bind(network.parameters())
        assert dense_rows[k] == pytest.approx(own.act(obs[k : k + 1, 0])[0], abs=1e-12)


def test_dense_mode_needs_an_activation_it_knows():
    from ncframe_growth_neat.dense import supports

    assert supports("neat_sigmoid", "tanh") and not supports("swish", "tanh")
    assert NeatConfig().resolve(XorSimulator.input_labels).batch_mode == "dense"


def test_threshold_pruned_distance_decides_like_the_full_one():
    rng = np.random.default_rng(3)
    config = NeatConfig()
    present = rng.random((60, 30)) < 0.3
    weight = np.where(present, rng.normal(0, 3, (60, 30)), 0.0)
    full = compatibility(present, weight, present[:12], weight[:12], config)
    pruned = compatibility(present, weight, present[:12], weight[:12], config, 3.0)
    assert ((pruned < 3.0) == (full < 3.0)).all() and (full < 3.0).any() and (full >= 3.0).any()
    assert pruned[full < 3.0] == pytest.approx(full[full < 3.0])


def test_pairwise_leftover_distances_decide_like_the_general_function():
    from ncframe_growth_neat.speciation import pairwise_close

    for small in (20, 3):
        config = NeatConfig.from_mapping({"small_genome_size": small})
        rng = np.random.default_rng(small)
        present = rng.random((12, 50)) < 0.25
        present[4] = False  # an empty genome
        weight = np.where(present, rng.normal(0, 2, present.shape), 0.0)
        full = compatibility(present, weight, present, weight, config)
        for threshold in (1.0, 3.0, 5.0):
            assert (pairwise_close(present, weight, config, threshold) == (full < threshold)).all()


# ------------------------------------------------------------------ reproduction as in NEAT's reference code
def _config(**settings) -> NeatConfig:
    return NeatConfig(evolve_bias=False, activation="neat_sigmoid", **settings)  # as resolved for XOR


def _one_species_population(size: int, genes: int = 3, seed: int = 0):
    tracker = InnovationTracker(3, 1)
    genomes = Genomes.initial(size, tracker, np.random.default_rng(seed), 1.0, biases=False)
    members = np.arange(size)
    species = [Species(0, genomes.present[0, : tracker.count].copy(), genomes.weight[0, : tracker.count].copy(),
                       created=0, members=members, best_fitness=1.0, last_improved=0)]
    return genomes, tracker, species


def test_reference_weight_mutation_leaves_the_old_genes_alone_less_often_than_the_newest_fifth():
    from ncframe_growth_neat.genome import mutate_weights_reference

    tracker = InnovationTracker(20, 1)  # 20 genes: the newest fifth is genes 17-19 (position > 16)
    genomes = Genomes.initial(4000, tracker, np.random.default_rng(0), 1.0, biases=False)
    before = genomes.weight[:, :20].copy()
    mutate_weights_reference(genomes, np.arange(4000), np.random.default_rng(1), n_genes=20, power=2.5,
                             replace_range=2.5, bound=8.0)
    unchanged = (genomes.weight[:, :20] == before).mean(axis=0)
    assert np.allclose(unchanged[:17], 0.05, atol=0.015)  # severe half: 10 % left alone, else always perturbed
    assert np.allclose(unchanged[17:], 0.20, atol=0.025)  # severe 10 %, else 30 %: (0.1 + 0.3) / 2
    assert np.abs(genomes.weight[:, :20]).max() <= 8.0


def test_a_self_mated_child_is_always_mutated_with_reference_mating():
    from ncframe_growth_neat.reproduction import reproduce

    genomes, tracker, species = _one_species_population(4)  # size 4: a pool of one, no champion copied
    fitness = np.array([3.0, 2.0, 1.0, 0.5])
    for reference, expect_copies in ((False, True), (True, False)):
        config = _config(mate_only=1.0, mutation_only=0.0, weight_mutation=1.0, add_node=0.0,
                            add_connection=0.0, reference_mating=reference)
        children, _, _ = reproduce(genomes, fitness, species, config, tracker, np.random.default_rng(0),
                                   generation=1, champion=0, restrict_to_top_two=False)
        copies = (children.weight[:, :3] == genomes.weight[0, :3]).all(axis=1)
        assert copies.all() if expect_copies else not copies.any()


def test_stagnant_species_are_penalised_or_dropped():
    from ncframe_growth_neat.reproduction import reproduce

    genomes, tracker, species = _one_species_population(20)
    old = Species(1, species[0].rep_present, species[0].rep_weight, created=0, members=np.arange(10, 20),
                  best_fitness=1.0, last_improved=0)
    species[0].members, species[0].last_improved = np.arange(10), 20
    fitness = np.ones(20)
    for penalty, expected in ((0.01, {0: 20, 1: 0}), (0.5, {0: 13, 1: 7})):
        config = _config(stagnation_penalty=penalty)
        _, _, stats = reproduce(genomes, fitness, [species[0], old], config, tracker, np.random.default_rng(0),
                                generation=20, champion=0, restrict_to_top_two=False)
        assert stats.offspring == expected and stats.stagnant_species == 1
    _, _, stats = reproduce(genomes, fitness, [species[0], old], _config(stagnation_penalty=0.0), tracker,
                            np.random.default_rng(0), generation=20, champion=0, restrict_to_top_two=False)
    assert stats.offspring == {0: 20}  # the paper's rule: no offspring at all


def test_refocusing_breeds_the_two_best_champions_as_super_champions():
    from ncframe_growth_neat.reproduction import reproduce

    genomes, tracker, species = _one_species_population(30, seed=3)
    second = Species(1, species[0].rep_present, species[0].rep_weight, created=0, members=np.arange(10, 20))
    third = Species(2, species[0].rep_present, species[0].rep_weight, created=0, members=np.arange(20, 30))
    species[0].members = np.arange(10)
    fitness = np.linspace(0.0, 1.0, 30)[[*range(10, 20), *range(20, 30), *range(10)]]  # species 1 best, then 0
    config = _config(add_connection=0.0)  # a full minimal network has no pair left to connect: weights only
    children, _, stats = reproduce(genomes, fitness, [species[0], second, third], config, tracker,
                                   np.random.default_rng(0), generation=30, champion=int(np.argmax(fitness)),
                                   restrict_to_top_two=True)
    assert stats.offspring == {1: 15, 0: 15} and stats.elites == 2
    best, runner_up = int(np.argmax(fitness)), int(np.argmax(fitness[:10]))
    for block, parent in ((slice(0, 15), best), (slice(15, 30), runner_up)):
        kids = children.weight[block, :3]
        exact = (kids == genomes.weight[parent, :3]).all(axis=1)
        assert exact.sum() == 1 and exact[-1]  # the last one is an exact copy, the others mutants
        assert (children.present[block, :3] == genomes.present[parent, :3]).all()


def test_a_small_genome_splits_its_oldest_links_most_as_neats_original_code():
    """Genome::mutate_add_node of NEAT's original code: start at the oldest enabled non-bias gene, move on with
    probability 0.3 (and past bias genes); landing on a disabled gene (or past the last) splits nothing."""
    from ncframe_growth_neat.genome import _older_link

    present = np.ones(5, dtype=bool)
    enabled = np.array([False, True, True, False, True])
    from_bias = np.array([False, False, True, False, False])
    rng = np.random.default_rng(0)
    picks = np.array([_older_link(present, enabled, from_bias, rng) for _ in range(20_000)])
    freq = {c: float(np.mean(picks == c)) for c in (-1, 0, 1, 2, 3, 4)}
    # gene 0 is disabled (never the start), gene 2 comes from the bias (always passed over), gene 3 is disabled
    assert freq[0] == freq[2] == freq[3] == 0.0
    assert freq[1] == pytest.approx(0.7, abs=0.01)
    assert freq[4] == pytest.approx(0.3 * 0.3 * 0.7, abs=0.01)  # past 2 (bias, a draw spent) and 3 (moved on)
    assert freq[-1] == pytest.approx(1 - 0.7 - 0.3 * 0.3 * 0.7, abs=0.01)  # landed on 3, or ran off the end


def test_dense_policy_refuses_a_genome_with_a_cycle():
    from ncframe.errors import SimulationError
    from ncframe_growth_neat.dense import DensePolicy

    tracker = InnovationTracker(2, 1)
    genomes = Genomes.initial(3, tracker, np.random.default_rng(0), 1.0)
    add_node(genomes, 1, tracker, np.random.default_rng(1), split_bias=True)  # 0 or 1 -> 3 -> 2
    hidden = tracker.next_node - 1
    back = tracker.connection(2, hidden)  # output -> the new neuron: a cycle 3 -> 2 -> 3
    genomes.ensure_capacity(tracker.count, tracker.next_node)
    genomes.present[1, back] = genomes.enabled[1, back] = True
    with pytest.raises(SimulationError, match="cycle"):
        DensePolicy(genomes, tracker, "neat_sigmoid", "neat_sigmoid")
    genomes.enabled[1, back] = False  # a disabled gene is not part of the network
    assert DensePolicy(genomes, tracker, "neat_sigmoid", "neat_sigmoid").passes == 2


def test_metered_draws_leave_the_generator_as_one_by_one_draws_would():
    from ncframe_growth_neat.compiled_ops import metered

    rng, reference = np.random.default_rng(5), np.random.default_rng(5)
    rng.integers(7, size=3)  # a bounded draw first: its buffered 32 bits must survive the rewind
    reference.integers(7, size=3)
    taken = metered(rng, 10, lambda draws: (draws[:4].copy(), 4))
    assert np.array_equal(taken, [reference.random() for _ in range(4)])
    assert rng.integers(7, size=5).tolist() == reference.integers(7, size=5).tolist()
    assert rng.random() == reference.random()


def test_xor_runs_are_pinned_to_their_published_random_streams():
    """Seeds 0-9 of the XOR benchmark, unchanged since the older-link rule (the figures in docs/neat.md), also by
    the compiled dense forward pass of session 14 (which changed 5 of seeds 0-99, 24 among them). The compiled
    operators draw the same numbers in the same order as the numpy code did; a change here changes every NEAT
    figure in the docs and must be deliberate."""
    runs = [NeatEvolver().evolve(XorSimulator(), seed=s, max_evaluations=15001).extra for s in range(10)]
    assert [(r["evaluations_to_solve"], r["hidden_neurons"]) for r in runs] == [
        (4800, 4), (6750, 4), (3000, 3), (2250, 4), (4200, 3), (3900, 2), (3450, 4), (7650, 3), (2400, 1), (1950, 2),
    ]


def test_ncframe_run_default_budget_is_the_benchmarks_hundred_generations(tmp_path):
    """Seed 402 is the first failure after the benchmark's seeds 0-99: all 100 generations of 150 run, as there."""
    from click.testing import CliRunner

    from ncframe.cli import main

    result = CliRunner().invoke(main, ["run", "--task", "xor", "--strategy", "neat", "--seed", "402", "--json", "--quiet",
                                       "--out", str(tmp_path / "xor")])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert (summary["generations"], summary["evaluations"], summary["solved"]) == (100, 100 * 150 + 1, False)


def test_ncframe_run_takes_neat_settings_as_strategy_settings(tmp_path):
    """--strategy-setting KEY=VALUE reaches the strategy (the same run as NeatEvolver with those settings), is
    recorded in the summary, and a misspelt key is refused naming it, before anything is written."""
    from click.testing import CliRunner

    from ncframe.cli import main

    args = ["run", "--task", "xor", "--strategy", "neat", "--seed", "3", "--json", "--quiet"]
    result = CliRunner().invoke(main, [*args, "--strategy-setting", "complexity_guided=true",
                                       "--strategy-setting", "population=60", "--out", str(tmp_path / "a")])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["strategy_settings"]["complexity_guided"] is True and summary["strategy_settings"]["population"] == 60
    same = NeatEvolver(complexity_guided=True, population=60).evolve(XorSimulator(), seed=3, max_evaluations=15001)
    assert summary["evaluations"] == same.evaluations and summary["final_fitness"] == same.final_fitness
    bad = CliRunner().invoke(main, [*args, "--strategy-setting", "complexty_guided=true", "--out", str(tmp_path / "b")])
    assert bad.exit_code == 1 and "unknown NEAT setting(s) 'complexty_guided'" in bad.output
    assert not (tmp_path / "b").exists()
    lone = CliRunner().invoke(main, ["run", "--task", "xor", "--strategy-setting", "population=6", "--out",
                                     str(tmp_path / "c")])
    assert lone.exit_code == 1 and "--strategy-setting needs --strategy NAME" in lone.output


@pytest.mark.parametrize("settings,seed,expected", [
    ({"reference_disabling": True}, 1, (35, 5250, 4, 13, 14.528835789)),
    ({"evolve_bias": True, "weight_mutation_scheme": "reference"}, 2, (37, 5550, 1, 7, 14.855370569)),
    ({"complexity_guided": True, "population": 60}, 3, (32, 1920, 3, 12, 13.033626707)),
    ({"refocus": "top_two"}, 402, (80, 12000, 4, 15, 11.229335588)),
    ({}, 402, (100, None, 6, 22, 9.115652974)),  # refocused by super champions, never solved
], ids=["reference-disabling", "biases-reference-weights", "complexity-guided", "top-two", "super-champions"])
def test_other_settings_are_pinned_to_their_streams_too(settings, seed, expected):
    """The paths the default XOR runs do not take (the same numbers before and after the operators were compiled)."""
    result = NeatEvolver(max_generations=100, **settings).evolve(XorSimulator(), seed=seed, max_evaluations=15001)
    extra = result.extra
    got = (extra["generations"], extra["evaluations_to_solve"], extra["hidden_neurons"], extra["genes"],
           round(result.final_fitness, 9))
    assert got == expected


NEAT_XOR_RUNS = """
import json, sys
from ncframe.xor import XorSimulator
from ncframe_growth_neat import NeatEvolver
runs = [NeatEvolver(max_generations=100).evolve(XorSimulator(), seed=s, max_evaluations=15001) for s in (24, 29, 43)]
print(json.dumps([[r.extra["evaluations_to_solve"], r.network.to_json(), r.final_fitness] for r in runs]))
"""


def test_neat_runs_do_not_depend_on_what_numpy_picks_for_this_cpu(tmp_path):
    """The dense forward pass is a compiled kernel with a fixed order: OpenBLAS's and numpy's per-CPU kernels
    (as another machine would pick them) leave every run identical. With the batched numpy product they did not:
    with numpy's AVX-512 and AVX2 loops off, each of these three (seeds whose runs the kernel changed) came out as
    another network, the one the kernel now gives everywhere."""
    from test_racecar import output_on_other_cpu_paths

    script = tmp_path / "neat_xor.py"
    script.write_text(NEAT_XOR_RUNS)
    here, tried = output_on_other_cpu_paths(script)
    assert tried == {name: here for name in tried}
