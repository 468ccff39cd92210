"""The GA trainer: learning, operator rates, elitism, warm start, determinism, validation."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np
import pytest

from ncframe import plugins
from ncframe.api import Evaluation, Policy, Simulator
from ncframe.compiled import CompiledNetwork
from ncframe.errors import ConfigError, SimulationError
from ncframe.executors import LocalExecutor
from ncframe.ga import (
    DEFAULTS,
    GATrainer,
    gaussian_mutation,
    next_generation,
    tournament_select,
    uniform_crossover,
)
from ncframe.network import layered_network
from ncframe.topologies import load_topology
from ncframe.xor import XorSimulator

TARGET = np.array([[1.5, -1.0, 0.5, 0.0, 0.8], [-0.5, 0.7, -1.2, 1.0, 0.0]])


class LinearTarget(Simulator):
    """Regression onto tanh(TARGET x): fitness = -mean squared error, 5 inputs, 2 outputs.

    ``noisy``: each episode draws its own observations from its seed (noisy fitness);
    otherwise every episode uses the same fixed observations (a deterministic objective).
    """

    name: ClassVar[str] = "linear-target"
    n_inputs: ClassVar[int] = 5
    n_outputs: ClassVar[int] = 2

    def __init__(self, noisy: bool = True):
        self.noisy = noisy
        self.fixed = np.random.default_rng(0).uniform(-1, 1, size=(32, 5))

    def evaluate(self, policy: Policy, *, seeds: Sequence[np.random.SeedSequence], record: bool = False) -> Evaluation:
        if self.noisy:
            obs = np.stack([np.random.default_rng(s).uniform(-1, 1, size=(32, 5)) for s in seeds])
        else:
            obs = np.broadcast_to(self.fixed, (policy.size, 32, 5))
        out = policy.act(obs)
        err = ((out - np.tanh(obs @ TARGET.T)) ** 2).mean(axis=(1, 2))
        return Evaluation(fitness=-err, details={"mse": err})


def test_defaults_are_the_papers() -> None:
    ga = GATrainer()
    assert (ga.population, ga.generations, ga.crossover, ga.mutation) == (25, 500, 0.8, 0.05)
    assert ga.elitism >= 1
    assert ga.settings() == {k: getattr(ga, k) for k in DEFAULTS}


def test_ga_is_registered_as_built_in_trainer() -> None:
    assert plugins.get_trainer("ga") is GATrainer


def test_ga_learns_a_linear_controller() -> None:
    net = load_topology("start")
    result = GATrainer(generations=60, population=20).train(net, LinearTarget(), seed=3)
    start = result.history[0].mean
    assert result.history[-1].best > result.history[0].best
    # Error falls to a small fraction of the random population's mean error.
    assert -result.final_fitness < 0.15 * -start
    assert len(result.history) == 61
    assert result.evaluations == 20 * 61 + result.extra["final_episodes"]
    assert len(result.final_evaluation.fitness) == 5


def test_ga_solves_xor_with_a_hidden_layer() -> None:
    net = layered_network(3, [3], 1, activation="sigmoid")
    result = GATrainer(generations=200, population=50, mutation=0.1).train(net, XorSimulator(), seed=0)
    assert result.final_evaluation.details["solved"].all()
    assert result.final_fitness > 15.0


def test_crossover_rate_is_honoured() -> None:
    rng = np.random.default_rng(1)
    a, b = np.zeros((20000, 8)), np.ones((20000, 8))
    c1, c2, crossed = uniform_crossover(a, b, 0.8, rng)
    assert abs(crossed.mean() - 0.8) < 0.01
    # Copies are untouched; crossed pairs swap about half their genes, children complementary.
    assert (c1[~crossed] == 0).all() and (c2[~crossed] == 1).all()
    assert abs(c1[crossed].mean() - 0.5) < 0.01
    assert np.array_equal(c1 + c2, np.ones_like(c1))
    for rate in (0.0, 1.0):
        _, _, crossed = uniform_crossover(a, b, rate, rng)
        assert crossed.mean() == rate


def test_mutation_rate_is_honoured_and_clipped() -> None:
    rng = np.random.default_rng(2)
    genes = np.zeros((4000, 50))
    mutated, mask = gaussian_mutation(genes, 0.05, 0.5, 10.0, rng)
    assert abs(mask.mean() - 0.05) < 0.003
    assert (mutated[~mask] == 0).all()
    assert abs(mutated[mask].std() - 0.5) < 0.02
    clipped, _ = gaussian_mutation(genes, 1.0, 100.0, 2.0, rng)
    assert clipped.min() >= -2.0 and clipped.max() <= 2.0 and (np.abs(clipped) == 2.0).mean() > 0.9


def test_tournament_prefers_fitter() -> None:
    rng = np.random.default_rng(3)
    fitness = np.arange(10.0)
    picks = tournament_select(fitness, 50000, 3, rng)
    # P(winner = best of 10 with 3 draws with replacement) = 1 - 0.9^3
    assert abs((picks == 9).mean() - (1 - 0.9**3)) < 0.01
    assert (tournament_select(fitness, 1000, 1, rng) == 0).any()  # size 1 = uniform random


def test_elitism_never_loses_the_best() -> None:
    result = GATrainer(generations=40, population=8, mutation=0.5, sigma=2.0, elitism=1).train(
        load_topology("start"), LinearTarget(noisy=False), seed=5
    )
    best = [r.best for r in result.history]
    assert all(b2 >= b1 for b1, b2 in zip(best, best[1:]))
    assert result.final_fitness == pytest.approx(best[-1])


def test_next_generation_keeps_elites_first() -> None:
    rng = np.random.default_rng(4)
    pop = rng.normal(size=(10, 6))
    fit = rng.normal(size=10)
    new = next_generation(pop, fit, crossover=1.0, mutation=1.0, sigma=1.0, bound=10.0, elitism=3,
                          tournament=2, rng=rng)
    assert new.shape == pop.shape
    assert np.array_equal(new[:3], pop[np.argsort(-fit)[:3]])


def test_warm_start_keeps_the_networks_weights() -> None:
    net = load_topology("benchmark1")
    params = np.random.default_rng(7).normal(size=len(net.parameter_names))
    net = net.with_parameters(params)
    ga = GATrainer(population=10, warm_sigma=0.1)
    pop = ga.initial_population(net, warm_start=True, rng=np.random.default_rng(0))
    assert np.array_equal(pop[0], params)
    assert not np.array_equal(pop[1], params)
    assert np.abs(pop[1:] - params).max() < 1.0  # seeded around it (sd 0.1)
    cold = ga.initial_population(net, warm_start=False, rng=np.random.default_rng(0))
    assert not any(np.array_equal(row, params) for row in cold)
    # Through train(): with zero generations, the warm network itself is in the evaluated population.
    result = GATrainer(population=10, generations=0).train(net, LinearTarget(noisy=False), seed=0,
                                                           warm_start=True)
    direct = LinearTarget(noisy=False).evaluate(
        CompiledNetwork(net).bind(params), seeds=[np.random.SeedSequence(0)]
    ).fitness[0]
    assert result.history[0].best >= direct


def test_same_seed_same_result_different_seed_different() -> None:
    ga = GATrainer(generations=10, population=6)
    a = ga.train(load_topology("start"), LinearTarget(), seed=11)
    b = ga.train(load_topology("start"), LinearTarget(), seed=11)
    c = ga.train(load_topology("start"), LinearTarget(), seed=12)
    assert a.network == b.network and a.history == b.history and a.final_fitness == b.final_fitness
    assert a.history != c.history


def _train_xor(seed: int) -> tuple[int, list[float], list[float]]:
    """Module-level so spawned worker processes can import it."""
    result = GATrainer(generations=5, population=6).train(layered_network(3, [2], 1), XorSimulator(), seed=seed)
    return seed, result.network.parameters().tolist(), [r.best for r in result.history]


def test_determinism_across_worker_counts() -> None:
    seeds = [1, 2, 3]
    results = {}
    for workers in (1, 2):
        executor = LocalExecutor(workers=workers)
        try:
            results[workers] = {out[0]: out[1:] for out in executor.run(_train_xor, seeds)}
        finally:
            executor.close()
    assert results[1] == results[2]
    assert results[1][1] != results[1][2]


def test_progress_called_each_generation() -> None:
    seen = []
    GATrainer(generations=4, population=4).train(load_topology("start"), LinearTarget(), seed=0,
                                                 progress=seen.append)
    assert [r.generation for r in seen] == [0, 1, 2, 3, 4]
    assert [r.evaluations for r in seen] == [4, 8, 12, 16, 20]


@pytest.mark.parametrize(
    "settings, key",
    [
        ({"population": 1}, "population"),
        ({"population": 2.5}, "population"),
        ({"population": 10**12}, "population must be at most 1,000,000"),
        ({"generations": -1}, "generations"),
        ({"crossover": 1.2}, "crossover"),
        ({"mutation": -0.01}, "mutation"),
        ({"mutation": "lots"}, "mutation"),
        ({"sigma": -1.0}, "sigma"),
        ({"bound": 0.0}, "bound"),
        ({"elitism": 25}, "elitism"),
        ({"tournament": 0}, "tournament"),
        ({"final_episodes": 0}, "final_episodes"),
        ({"popsize": 10}, "popsize"),
    ],
)
def test_bad_settings_refused_naming_the_key(settings: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        GATrainer(**settings)


def test_tournament_larger_than_population_is_allowed() -> None:
    assert GATrainer(population=2, tournament=3).tournament == 3


def test_wrong_network_shape_refused() -> None:
    with pytest.raises(SimulationError, match="3 inputs"):
        GATrainer(generations=1, population=2).train(load_topology("start"), XorSimulator(), seed=0)


def test_passes_the_trainer_conformance_checker() -> None:
    from ncframe.testing import check_trainer

    check_trainer(GATrainer, generations=2, population=4, final_episodes=2)
    check_trainer(GATrainer, simulator=LinearTarget(), generations=2, population=3)


class _Breakable(GATrainer):
    """The GA with one contract break, chosen by ``fault`` (a plugin author's plausible mistakes)."""

    name: ClassVar[str] = "breakable"
    fault: ClassVar[str] = ""

    def train(self, network, simulator, *, seed, warm_start=False, progress=None):
        if self.fault == "cold":  # ignores warm_start
            warm_start = False
        if self.fault == "exit":
            raise SystemExit(3)
        if self.fault == "dict_progress" and progress is not None:
            progress({"generation": 0})
        result = super().train(network, simulator, seed=seed, warm_start=warm_start, progress=progress)
        if self.fault == "grown":  # returns another topology than it was given
            from ncframe.growth import split_connection

            result.network, _ = split_connection(result.network, result.network.enabled_connections[0])
        if self.fault == "empty_history":
            result.history = []
        elif self.fault == "dict_history":
            result.history = [vars(r) for r in result.history]
        elif self.fault == "no_evaluations":
            result.evaluations = 0
        elif self.fault == "object_extra":
            result.extra = {"model": object()}
        return result


@pytest.mark.parametrize(("fault", "message"), [
    ("empty_history", "an empty history"), ("dict_history", "a history holding dict items"),
    ("no_evaluations", "evaluations=0"), ("object_extra", "extra\\['model'\\] that is not JSON-compatible"),
    ("cold", "warm_start=True.*same network from two different starting weights"),
    ("exit", "raised SystemExit: 3"), ("dict_progress", "train called progress with a dict"),
    ("grown", "a network of another topology than the one it was given"),
])
def test_the_trainer_checker_refuses_broken_results_naming_the_field(fault: str, message: str, monkeypatch) -> None:
    from ncframe.testing import check_trainer

    monkeypatch.setattr(_Breakable, "fault", fault)
    with pytest.raises(AssertionError, match=message):
        check_trainer(_Breakable, generations=2, population=4, final_episodes=1)


def test_a_broken_training_result_is_refused_where_it_arrives(monkeypatch) -> None:
    """A lineage (the pipeline's growth arms, ncframe run --strategy) refuses it at once, naming the trainer and
    the field, instead of failing later (a JSON TypeError while writing, an empty Fig. 7)."""
    from ncframe.errors import PluginResultError
    from ncframe.lineage import run_lineage

    monkeypatch.setattr(_Breakable, "fault", "object_extra")
    trainer = _Breakable(generations=1, population=3, final_episodes=1)
    with pytest.raises(PluginResultError, match="trainer 'breakable' returned extra\\['model'\\]"):
        run_lineage(layered_network(3, [2], 1), XorSimulator(), trainer, plugins.get_growth_strategy("random")(),
                    steps=1, seed=0)


class NoisyBias(Simulator):
    """Fitness = -(first parameter - 0.3)^2 hidden under noise of sd 1: one episode says little."""

    name: ClassVar[str] = "noisy-bias"
    n_inputs: ClassVar[int] = 5
    n_outputs: ClassVar[int] = 2

    def evaluate(self, policy: Policy, *, seeds: Sequence[np.random.SeedSequence], record: bool = False) -> Evaluation:
        true = -((policy.params[:, 0] - 0.3) ** 2)
        noise = np.array([np.random.default_rng(s).normal() for s in seeds])
        return Evaluation(fitness=true + noise)


def test_final_candidates_pick_by_mean_over_episodes() -> None:
    from ncframe.ga import derive_seed

    net = load_topology("start")
    ga = GATrainer(population=6, generations=0, final_candidates=6, final_episodes=400)
    result = ga.train(net, NoisyBias(), seed=21)
    # With no breeding the final population is the initial one, which we can rebuild from the seed tree.
    population = ga.initial_population(net, warm_start=False,
                                       rng=np.random.default_rng(derive_seed(np.random.SeedSequence(21), 0, 0)))
    true = -((population[:, 0] - 0.3) ** 2)
    assert np.array_equal(result.network.parameters(), population[int(np.argmax(true))])
    assert result.extra["selection_evaluations"] == 6 * 400
    assert result.evaluations == 6 + 6 * 400 + 400
    # The default (one noisy episode decides) picks another individual here: the setting matters.
    single = GATrainer(population=6, generations=0, final_episodes=400).train(net, NoisyBias(), seed=21)
    assert not np.array_equal(single.network.parameters(), result.network.parameters())


def test_final_candidates_on_a_deterministic_task_change_nothing_but_the_cost() -> None:
    one = GATrainer(population=6, generations=5).train(load_topology("start"), LinearTarget(noisy=False), seed=2)
    many = GATrainer(population=6, generations=5, final_candidates=3).train(
        load_topology("start"), LinearTarget(noisy=False), seed=2)
    assert one.network == many.network and one.final_fitness == many.final_fitness
    assert many.evaluations == one.evaluations + 3 * 5
    with pytest.raises(ConfigError, match="final_candidates"):
        GATrainer(population=4, final_candidates=5)


def test_xor_fitness_is_bounded_whatever_the_output_activation() -> None:
    from ncframe import CompiledNetwork

    net = layered_network(3, [], 1, activation="identity")  # unbounded outputs
    far = CompiledNetwork(net).bind(np.array([[8.0, 8.0, 8.0, 0.0]]))  # outputs 8, 16, 16, 24: all far wrong
    zero = CompiledNetwork(net).bind(np.zeros((1, 4)))
    sim = XorSimulator()
    seeds = [np.random.SeedSequence(0)]
    assert sim.evaluate(far, seeds=seeds).fitness[0] == 4.0  # two patterns right (clipped to 1), two wrong
    assert sim.evaluate(zero, seeds=seeds).fitness[0] == 4.0  # outputs 0: the two false patterns right
    for weights in np.random.default_rng(0).normal(0, 30, (50, 4)):
        fitness = sim.evaluate(CompiledNetwork(net).bind(weights[None]), seeds=seeds).fitness[0]
        assert 0.0 <= fitness <= 16.0


def test_stage_rows_keep_the_final_details_whatever_the_trainer() -> None:
    """A task's own per-episode details (beyond the racecar's stage columns) reach extra_json even when the
    trainer does not store them itself, as the GA does."""
    from ncframe.pipeline.stage import _with_final_details

    result = GATrainer(generations=1, population=3, final_episodes=2).train(
        layered_network(3, [2], 1), XorSimulator(), seed=0)
    assert _with_final_details(result) is result.extra  # the GA's own final_details are kept as they are
    result.extra = {k: v for k, v in result.extra.items() if k != "final_details"}
    details = _with_final_details(result)["final_details"]
    assert len(details) == 2 and set(result.final_evaluation.details) <= set(details[0])


def test_an_evaluate_returning_the_wrong_type_is_named() -> None:
    from ncframe.api import check_fitness

    with pytest.raises(SimulationError, match="simulator 'xor': evaluate returned a ndarray; it must return "
                                              "ncframe.api.Evaluation"):
        check_fitness(XorSimulator(), np.zeros(3), 3)


def test_bad_fitness_blames_the_simulator_not_the_plugin_that_checked_it() -> None:
    """A trainer or evolver plugin (NEAT) calls check_fitness: its frame is not "the call from plugin code" that
    failed, the simulator's result is; a long list of individuals is cut short."""
    from ncframe.api import Evaluation, check_fitness
    from ncframe.errors import failure_text, plugin_frame

    sim = XorSimulator()
    with pytest.raises(SimulationError) as caught:
        check_fitness(sim, Evaluation(np.full(150, np.nan), details={}), 150)
    assert plugin_frame(caught.value) is None and "raised by a call" not in failure_text(caught.value)
    assert "individuals [0, 1, 2, 3, 4, 5, 6, 7, 8, 9] and 140 more" in str(caught.value)
    with pytest.raises(SimulationError, match=r"returned fitness of shape \(4, 1\) for a batch of 4; expected "
                                              r"shape \(4,\)"):
        check_fitness(sim, Evaluation(np.zeros((4, 1)), details={}), 4)


def test_a_detail_that_is_not_one_value_per_individual_is_named_on_the_batch() -> None:
    """Found on the first batch, naming the key, not after a whole training when the results are written."""
    from ncframe.api import Evaluation, check_fitness

    sim = XorSimulator()
    check_fitness(sim, Evaluation(np.zeros(3), details={"a": np.zeros(3), "r": ["x", "y", "z"]}), 3)
    for details, got in (({"mse": np.zeros(2)}, "2 values"), ({"mse": 0.5}, "a single value"),
                         ({"mse": "abc"}, "a single value"), ({"mse": np.float64(1.0)}, "a single value")):
        with pytest.raises(SimulationError, match=f"simulator 'xor': detail 'mse' holds {got} for a batch of 3"):
            check_fitness(sim, Evaluation(np.zeros(3), details=details), 3)
    with pytest.raises(SimulationError, match="Evaluation.details is a list"):
        check_fitness(sim, Evaluation(np.zeros(3), details=[1, 2, 3]), 3)
    with pytest.raises(SimulationError, match="Evaluation.details has the key 1; keys are column names, strings"):
        check_fitness(sim, Evaluation(np.zeros(3), details={1: np.zeros(3)}), 3)


def test_the_training_result_check_accepts_what_is_storable_and_names_what_is_not() -> None:
    from dataclasses import replace

    from ncframe.api import Evaluation, check_training_result
    from ncframe.errors import PluginResultError

    result = GATrainer(generations=1, population=3, final_episodes=1).train(
        layered_network(3, [2], 1), XorSimulator(), seed=0)
    check_training_result(replace(result, evaluations=float(result.evaluations)), "trainer 'x'")  # a whole float
    check_training_result(replace(result, training_best_fitness=float("nan")), "trainer 'x'")  # stored as null
    check_training_result(replace(result, extra={np.int64(1): np.arange(2), "a": {"b": np.float32(0.5)}}), "t")
    with pytest.raises(PluginResultError, match=r"evaluations=10.5: the episodes spent, a positive whole number"):
        check_training_result(replace(result, evaluations=10.5), "trainer 'x'")
    restarted = list(result.history) + [replace(result.history[0])]  # a trainer that restarted its numbering
    with pytest.raises(PluginResultError, match=r"generation numbers are not increasing integers \(\[0, 1, 0\]\)"):
        check_training_result(replace(result, history=restarted), "trainer 'x'")
    odd = Evaluation(np.zeros(1), details={"thing": np.array([object()], dtype=object)})
    with pytest.raises(PluginResultError, match=r"final_evaluation.details\['thing'\] that is not JSON-compatible"):
        check_training_result(replace(result, final_evaluation=odd), "trainer 'x'")
    history = list(result.history)
    for broken, message in (
            (replace(result, final_fitness="4.0"), "final_fitness='4.0': a finite number"),  # a str is no number
            (replace(result, training_best_fitness=float("inf")), "training_best_fitness=inf: a number, not \\+inf"),
            (replace(result, history=[replace(history[0], best=float("nan"))] + history[1:]),
             "generation 0's best=nan: a finite number"),
            (replace(result, history=[replace(history[0], mean=None)] + history[1:]), "generation 0's mean=None"),
            (replace(result, history=[history[0], replace(history[1], evaluations=history[0].evaluations - 1)]),
             "history evaluations .*: the episodes spent so far, cumulative")):
        with pytest.raises(PluginResultError, match=message):
            check_training_result(broken, "trainer 'x'")
    given = layered_network(3, [2], 1)
    check_training_result(result, "trainer 'x'", trained=given)  # weights changed, topology kept
    with pytest.raises(PluginResultError, match="trainer 'x' returned a network of another topology than the one it "
                                                "was given .*: a trainer changes weights and biases only"):
        check_training_result(result, "trainer 'x'", trained=layered_network(3, [3], 1))


class _Lax(GATrainer):
    """A trainer that swallows settings it does not know (``**kwargs``): a misspelt name would be lost silently."""

    name: ClassVar[str] = "lax"

    def __init__(self, **settings):
        known = {k: v for k, v in settings.items() if k in GATrainer().settings()}
        super().__init__(**known)


def test_a_setting_a_component_does_not_report_is_refused_by_the_checker_and_by_run(tmp_path) -> None:
    from click.testing import CliRunner

    from ncframe import hookimpl, plugins
    from ncframe.cli import main
    from ncframe.testing import check_trainer

    with pytest.raises(AssertionError, match="was given 'sigmaa' but its settings\\(\\) does not report it"):
        check_trainer(_Lax, generations=2, population=4, sigmaa=0.3)

    class LaxPlugin:
        @hookimpl
        def register_trainers(self, register):
            register(_Lax)

    plugins.reset(extra_plugins=((LaxPlugin(), "lax-test"),))
    try:
        layered_network(3, [2], 1).save(tmp_path / "xor.json")
        result = CliRunner().invoke(main, ["run", "--task", "xor", "--topology", str(tmp_path / "xor.json"), "--trainer", "lax",
                                           "--trainer-setting", "sigmaa=0.3", "--out", str(tmp_path / "o")])
        assert result.exit_code != 0 and "trainer 'lax' was given 'sigmaa' but its settings() does not report it" \
            in result.output, result.output
        assert not (tmp_path / "o").exists()
    finally:
        plugins.reset()
