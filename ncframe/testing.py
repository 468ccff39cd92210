"""Conformance checks a plugin author runs in their own CI (``from ncframe.testing import ...``).

Each ``check_*`` function exercises a registered class the way ncframe will and raises
``AssertionError`` with a message naming the class and the broken rule; it returns
nothing when the class conforms. Keep the settings you pass *tiny* (a few generations,
a short episode): the checks construct and run the class several times.

    from ncframe.testing import check_growth_strategy
    from my_plugin import MyGrowth

    def test_conforms():
        check_growth_strategy(MyGrowth, max_new_neurons=2)
"""

from __future__ import annotations

import json
import math
import random
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from .api import (
    Executor,
    GenerationRecord,
    GrowthStrategy,
    Simulator,
    TopologyEvolver,
    Trainer,
    TrainingResult,
    check_fitness,
    check_growth_result,
    check_settings_reported,
    check_training_result,
    json_compatible,
)
from .compiled import CompiledNetwork
from .errors import ConfigError, NcframeError, PluginError, PluginResultError, SimulationError, failure_text
from .network import Connection, Network, Neuron, layered_network

BOGUS_KEY = "ncframe_conformance_bogus_setting"


# ---------------------------------------------------------------- shared helpers
def _fail(cls: type, message: str) -> AssertionError:
    return AssertionError(f"{getattr(cls, '__name__', cls)!r}: {message}")


def _check_class(cls: Any, base: type) -> None:
    if not isinstance(cls, type) or not issubclass(cls, base):
        raise AssertionError(f"{cls!r} is not a subclass of ncframe.api.{base.__name__}")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name.strip() or name != name.strip() or any(c.isspace() for c in name):
        raise _fail(cls, f"class attribute 'name' must be a non-empty string without spaces, got {name!r}")
    description = getattr(cls, "description", None)
    if not isinstance(description, str) or not description.strip():
        raise _fail(cls, "class attribute 'description' must be a non-empty string (shown by `ncframe plugins`)")


def _construct(cls: type, settings: dict[str, Any]) -> Any:
    try:
        return cls(**settings)
    except Exception as exc:
        raise _fail(cls, f"construction with settings {settings!r} failed: {type(exc).__name__}: {exc}") from exc


def _construct_checked(cls: type, settings: dict[str, Any]) -> Any:
    """The checks every plugin kind shares once its class passed: construct it, JSON settings, unknown key refused."""
    instance = _construct(cls, settings)
    _check_settings_json(cls, instance)
    try:
        check_settings_reported(instance, settings, cls.__name__)
    except NcframeError as exc:
        raise _fail(cls, str(exc)) from None
    _check_refuses_unknown_setting(cls, settings)
    return instance


def _check_refuses_unknown_setting(cls: type, settings: dict[str, Any]) -> None:
    try:
        cls(**settings, **{BOGUS_KEY: 1})
    except ConfigError as exc:
        if BOGUS_KEY not in str(exc):
            raise _fail(cls, f"the ConfigError for an unknown setting must name the key {BOGUS_KEY!r}; got: {exc}")
        return
    except Exception as exc:
        raise _fail(
            cls, f"an unknown setting must raise ncframe.errors.ConfigError, got {type(exc).__name__}: {exc}"
        ) from exc
    raise _fail(cls, f"an unknown setting {BOGUS_KEY!r} was accepted silently; raise ncframe.errors.ConfigError")


def _check_settings_json(cls: type, instance: Any) -> dict[str, Any]:
    resolved = instance.settings()
    if not isinstance(resolved, dict):
        raise _fail(cls, f"settings() must return a dict, got {type(resolved).__name__}")
    _json(cls, resolved, "settings()")
    return resolved


def _json(cls: type, value: Any, what: str) -> str:
    try:
        return json.dumps(value, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise _fail(cls, f"{what} must be JSON-serialisable (plain dicts, lists, str, finite numbers, None): {exc}")


def _disturb_global_rngs(k: int) -> None:
    """Reseed the global RNGs differently before each of two same-seed runs: results must not change."""
    np.random.seed(1000 + k)  # noqa: NPY002 - deliberately: a plugin must not depend on this
    random.seed(1000 + k)


def _probe_batch(n_in: int, n_out: int) -> tuple[CompiledNetwork, np.ndarray, list[np.random.SeedSequence]]:
    """Three random n_in-2-n_out networks and three seeds: what a simulator is checked on."""
    compiled = CompiledNetwork(layered_network(n_in, [2], n_out))
    params = np.random.default_rng(7).normal(0.0, 1.0, size=(3, compiled.n_params))
    return compiled, params, [np.random.SeedSequence(99, spawn_key=(i,)) for i in range(3)]


def probe_reproducible(simulator: Simulator, *, where: str) -> None:
    """Evaluate three random networks twice on the same seeds, the global RNGs reseeded in between (and put back
    after): a simulator that draws from numpy's or Python's global random state gives other results the second
    time, which would make a run irreproducible without a word. Called before a run starts (``ncframe pipeline``,
    ``ncframe run``); cheap, and only a probe: :func:`check_simulator` checks more."""
    n_in, n_out = int(simulator.n_inputs), int(simulator.n_outputs)
    compiled, params, seeds = _probe_batch(n_in, n_out)
    saved = np.random.get_state(), random.getstate()  # noqa: NPY002 - restored below
    try:
        runs = []
        for k in range(2):
            _disturb_global_rngs(k)
            try:
                evaluation = simulator.evaluate(compiled.bind(params), seeds=seeds)
            except NcframeError:
                raise
            except Exception as exc:
                raise PluginError(
                    f"{where}: simulator {simulator.name!r} failed in ncframe's reproducibility probe (before the run, "
                    f"3 random {n_in}-2-{n_out} networks on 3 seeds, twice):\n{failure_text(exc)}") from None
            runs.append((check_fitness(simulator, evaluation, 3),
                         {key: np.asarray(v) for key, v in evaluation.details.items()}))
    finally:
        np.random.set_state(saved[0])  # noqa: NPY002
        random.setstate(saved[1])
    (f0, d0), (f1, d1) = runs
    same = np.array_equal(f0, f1) and d0.keys() == d1.keys() and all(
        d0[k].shape == d1[k].shape and (np.array_equal(d0[k], d1[k], equal_nan=True) if d0[k].dtype.kind in "fc"
                                        else np.array_equal(d0[k], d1[k])) for k in d0)
    if not same:
        raise SimulationError(
            f"{where}: simulator {simulator.name!r} gave other results for the same seeds when numpy's and Python's "
            f"global random states differed (fitness {f0.tolist()} then {f1.tolist()}): its episodes must draw "
            "only from the seeds evaluate is given (np.random.default_rng(seed)), never np.random.* or random.*, "
            "or the run could not be reproduced; ncframe.testing.check_simulator checks this and more")


# -------------------------------------------------------------- growth strategies
def sample_networks() -> list[Network]:
    """The networks growth strategies are checked on: the paper's 5x2 start, a layered net, a trained-looking one."""
    start = layered_network(5, [], 2)
    layered = layered_network(3, [2], 1)
    rng = np.random.default_rng(12345)
    weighted = layered.with_parameters(rng.normal(0.0, 1.0, size=len(layered.parameter_names)))
    labelled = Network(
        [
            Neuron(0, "input", label="a"),
            Neuron(1, "input", label="b"),
            Neuron(7, "output", bias=0.5, label="y"),
            Neuron(3, "hidden", bias=-0.2),
        ],
        [Connection(0, 3, 0.7, True, 4), Connection(1, 3, -0.3, True, 9), Connection(3, 7, 1.1, True, 2),
         Connection(0, 7, 0.2, False, 5)],
        metadata={"origin": "conformance"},
    )
    return [start, weighted, labelled]


def check_growth_strategy(cls: type, **settings: Any) -> None:
    """Check a :class:`ncframe.api.GrowthStrategy` class constructed with ``settings``.

    Checks: ``name``/``description``; construction; an unknown setting raises ConfigError
    naming it; ``settings()`` is JSON; ``grow(network, rng=...)`` returns a GrowthResult
    whose network is a valid :class:`Network` with the inputs and outputs (ids, kinds,
    labels, order) unchanged and the same ``feed_forward`` flag; a refused step returns the
    old network, an accepted one a changed one; the record is JSON; the input network is
    not modified; the same seed gives the same result even when the global RNGs differ.
    """
    _check_class(cls, GrowthStrategy)
    strategy = _construct_checked(cls, settings)
    accepted_any = False
    for n_index, network in enumerate(sample_networks()):
        before = network.to_dict()
        for seed in (0, 1, 2):
            where = f"grow(sample network {n_index}, rng=default_rng({seed}))"
            outcomes = []
            for k in range(2):
                _disturb_global_rngs(k)
                fresh = _construct(cls, settings) if k else strategy
                try:
                    result = fresh.grow(network, rng=np.random.default_rng(seed))
                except Exception as exc:
                    raise _fail(cls, f"{where} raised {type(exc).__name__}: {exc}") from exc
                outcomes.append(_check_growth_result(cls, where, network, result))
            if outcomes[0] != outcomes[1]:
                raise _fail(
                    cls,
                    f"{where} is not deterministic: two runs with the same seed gave different networks or "
                    f"records. Draw every random number from the rng argument, never from numpy's or Python's "
                    f"global RNG.",
                )
            accepted_any = accepted_any or outcomes[0][2]
            if network.to_dict() != before:
                raise _fail(cls, f"{where} modified its input network")
    if not accepted_any:
        raise _fail(cls, "no growth step on any sample network was accepted; a strategy must be able to grow")


def _check_growth_result(cls: type, where: str, network: Network, result: Any) -> tuple[str, str, bool]:
    """The contract every lineage step checks (:func:`ncframe.api.check_growth_result`), then what only a test
    can afford: the network survives a JSON round trip, the record is JSON."""
    try:
        check_growth_result(getattr(cls, "name", cls.__name__), network, result)
    except PluginResultError as exc:
        raise _fail(cls, f"{where}: {exc}") from None
    grown = result.network
    try:
        doc = grown.to_dict()
        Network.from_dict(json.loads(json.dumps(doc)), source=where)
    except NcframeError as exc:
        raise _fail(cls, f"{where} returned an invalid network: {exc}") from exc
    if not isinstance(result.record, dict):
        raise _fail(cls, f"{where}: GrowthResult.record must be a dict, got {type(result.record).__name__}")
    record = _json(cls, result.record, f"{where}: GrowthResult.record")
    return json.dumps(doc, sort_keys=True), record, bool(result.accepted)


# -------------------------------------------------------------------- simulators
def check_simulator(cls: type, **settings: Any) -> None:
    """Check a :class:`ncframe.api.Simulator` class constructed with ``settings`` (keep episodes short).

    Checks: name/description, positive ``n_inputs``/``n_outputs`` with matching labels;
    construction; unknown setting -> ConfigError; ``evaluate`` on a small random population
    returns an Evaluation with one finite fitness per individual and details of that length;
    same seeds -> same results; an individual's result does not depend on the rest of the
    batch; ``check_network`` refuses a network of the wrong shape with SimulationError.
    """
    _check_class(cls, Simulator)
    simulator = _construct_checked(cls, settings)
    try:
        simulator.check_counts()  # class attributes, or set in __init__
    except ConfigError as exc:
        raise _fail(cls, str(exc)) from None
    n_in, n_out = int(simulator.n_inputs), int(simulator.n_outputs)
    for attr, size in (("input_labels", n_in), ("output_labels", n_out)):
        labels = getattr(simulator, attr, ())
        if labels and len(labels) != size:
            raise _fail(cls, f"{attr} has {len(labels)} entries; expected {size} (or none)")
    compiled, params, seeds = _probe_batch(n_in, n_out)
    results = []
    for k in range(2):
        _disturb_global_rngs(k)
        results.append(_evaluate(cls, simulator, params, compiled, seeds))
    if not np.array_equal(results[0], results[1]):
        raise _fail(cls, "evaluate is not deterministic for the same seeds; use only the seeds you are given")
    single_fitness = _evaluate(cls, simulator, params[1:2], compiled, seeds[1:2])
    if single_fitness[0] != results[0][1]:
        raise _fail(
            cls,
            f"individual 1 scored {results[0][1]} in a batch of 3 but {single_fitness[0]} alone with the same "
            f"seed; an individual's episode must depend only on its own seed",
        )
    wrong = layered_network(n_in + 1, [], n_out)
    try:
        simulator.check_network(wrong)
    except SimulationError:
        pass
    else:
        raise _fail(cls, "check_network accepted a network with the wrong number of inputs")


def _evaluate(cls: type, simulator: Simulator, params: np.ndarray, compiled: CompiledNetwork,
              seeds: list[np.random.SeedSequence]) -> np.ndarray:
    """One checked ``evaluate`` call: what it raises, or an Evaluation that trainers would refuse (the same
    check, :func:`ncframe.api.check_fitness`), fails as an AssertionError naming the class."""
    try:
        evaluation = simulator.evaluate(compiled.bind(params), seeds=seeds)
    except Exception as exc:  # e.g. observations of the wrong width, refused by the network's act
        raise _fail(cls, f"evaluate on a population of {len(params)} raised {type(exc).__name__}: {exc}") from exc
    try:
        return check_fitness(simulator, evaluation, len(params))
    except SimulationError as exc:
        raise _fail(cls, str(exc)) from None


# ---------------------------------------------------------------------- trainers
def check_trainer(cls: type, *, simulator: Simulator | None = None, **settings: Any) -> None:
    """Check a :class:`ncframe.api.Trainer` class with ``settings`` (pass a tiny budget, e.g. generations=2).

    Trains a network on ``simulator`` (default: the built-in XOR task) twice with the same
    seed: results must be identical; the result must pass :func:`ncframe.api.check_training_result`
    (a non-empty history of GenerationRecords, positive evaluations, finite fitness, a JSON-compatible
    ``extra``); the trained network keeps the topology; ``warm_start=True`` must start from the
    network's own weights (two different starting weights, same seed: different results); unknown
    setting -> ConfigError; settings() is JSON.
    """
    _check_class(cls, Trainer)
    trainer = _construct_checked(cls, settings)
    if simulator is None:
        from .xor import XorSimulator

        simulator = XorSimulator()
    network = layered_network(simulator.n_inputs, [2], simulator.n_outputs)
    outcomes = []
    for k in range(2):
        _disturb_global_rngs(k)
        result = _checked_training(cls, (_construct(cls, settings) if k else trainer), network, simulator)
        outcomes.append((result.network.to_json(), float(result.final_fitness), len(result.history)))
    if outcomes[0] != outcomes[1]:
        raise _fail(cls, "train is not deterministic: the same seed gave different networks or fitness")
    starts = [network.with_parameters(np.full(len(network.parameters()), value)) for value in (0.5, -0.5)]
    warm = [_checked_training(cls, _construct(cls, settings), start, simulator, warm_start=True).network.to_json()
            for start in starts]
    if warm[0] == warm[1]:
        raise _fail(cls, "train(warm_start=True) gave the same network from two different starting weights: it must "
                         "start from the network's own weights (a growth step's retraining relies on it)")


def _checked_training(cls: type, trainer: Trainer, network: Network, simulator: Simulator, *,
                      warm_start: bool = False) -> TrainingResult:
    reported: list[Any] = []
    try:
        result = trainer.train(network, simulator, seed=11, warm_start=warm_start, progress=reported.append)
    except (Exception, SystemExit) as exc:  # SystemExit: a trainer must not end the program it runs in
        raise _fail(cls, f"train(seed=11, warm_start={warm_start}) raised {type(exc).__name__}: {exc}") from exc
    try:
        check_training_result(result, "train", trained=network)
    except NcframeError as exc:
        raise _fail(cls, str(exc)) from None
    wrong = [type(r).__name__ for r in reported if not isinstance(r, GenerationRecord)]
    if wrong:  # `ncframe run` shows each one as it comes
        raise _fail(cls, f"train called progress with a {wrong[0]}; pass it each generation's GenerationRecord")
    return result


# ------------------------------------------------------------- topology evolvers
def check_topology_evolver(
    cls: type, *, simulator: Simulator | None = None, max_evaluations: int = 400, **settings: Any
) -> None:
    """Check a :class:`ncframe.api.TopologyEvolver` class (e.g. NEAT) with ``settings`` (keep them tiny).

    Evolves on ``simulator`` (default: XOR) twice with the same seed within ``max_evaluations``
    episodes: the results must be identical even with the global RNGs reseeded in between; the
    network must be valid with the simulator's numbers of inputs and outputs; ``evaluations``
    must be positive and within the budget (an evolver may finish its last generation, so up to
    twice the budget is tolerated); ``history`` must hold GenerationRecords with non-decreasing
    cumulative ``evaluations``; ``extra`` must be JSON; unknown setting -> ConfigError.
    """
    _check_class(cls, TopologyEvolver)
    evolver = _construct_checked(cls, settings)
    if simulator is None:
        from .xor import XorSimulator

        simulator = XorSimulator()
    outcomes = []
    for k in range(2):
        _disturb_global_rngs(k)
        try:
            result = (_construct(cls, settings) if k else evolver).evolve(
                simulator, seed=11, max_evaluations=max_evaluations
            )
        except Exception as exc:
            raise _fail(cls, f"evolve(seed=11, max_evaluations={max_evaluations}) raised {type(exc).__name__}: {exc}") from exc
        if not isinstance(result, TrainingResult):
            raise _fail(cls, f"evolve must return ncframe.api.TrainingResult, got {type(result).__name__}")
        network = result.network
        if not isinstance(network, Network):
            raise _fail(cls, f"TrainingResult.network must be a Network, got {type(network).__name__}")
        try:
            Network.from_dict(json.loads(json.dumps(network.to_dict())))
        except NcframeError as exc:
            raise _fail(cls, f"evolve returned an invalid network: {exc}") from exc
        if network.n_inputs != simulator.n_inputs or network.n_outputs != simulator.n_outputs:
            raise _fail(
                cls,
                f"the evolved network has {network.n_inputs} inputs / {network.n_outputs} outputs; the simulator "
                f"needs {simulator.n_inputs} / {simulator.n_outputs}",
            )
        if not isinstance(result.evaluations, (int, np.integer)) or not 0 < result.evaluations <= 2 * max_evaluations:
            raise _fail(cls, f"evaluations must be a positive int within the budget {max_evaluations}, got {result.evaluations!r}")
        if not math.isfinite(float(result.final_fitness)):
            raise _fail(cls, f"final_fitness must be finite, got {result.final_fitness!r}")
        history = result.history
        if not all(isinstance(h, GenerationRecord) for h in history):
            raise _fail(cls, "history must be a list of ncframe.api.GenerationRecord")
        counts = [h.evaluations for h in history]
        if counts != sorted(counts):
            raise _fail(cls, f"history evaluations must be cumulative (non-decreasing), got {counts}")
        extra = _json(cls, json_compatible(result.extra), "TrainingResult.extra")
        outcomes.append((network.to_json(), float(result.final_fitness), int(result.evaluations), extra))
    if outcomes[0] != outcomes[1]:
        raise _fail(cls, "evolve is not deterministic: the same seed gave different results")


# --------------------------------------------------------------------- executors
def check_executor(cls: type, **settings: Any) -> None:
    """Check a :class:`ncframe.api.Executor` class: it applies a picklable function to every item exactly once."""
    _check_class(cls, Executor)
    executor = _construct_checked(cls, settings)
    items = [3, -1, 4, -1, 5]

    def attempt(call: str, run: Callable[[], Iterable[Any]]) -> list[Any]:
        try:
            return list(run())
        except Exception as exc:
            raise _fail(cls, f"{call} raised {type(exc).__name__}: {exc}") from exc

    try:
        results = attempt(f"run(abs, {items})", lambda: executor.run(abs, items))
        if Counter(results) != Counter(abs(i) for i in items):
            raise _fail(cls, f"run(abs, {items}) yielded {results}; expected each item's result exactly once")
        chained: list[Any] = []  # what the caller has taken so far
        followed: Counter = Counter()
        early: list[Any] = []  # results followed before they were yielded (the pipeline writes a result when taken)

        def follow(result: Any) -> list[int]:
            if Counter(chained)[result] <= followed[result]:
                early.append(result)
            followed[result] += 1
            return _count_down(result)

        def take_each() -> list[Any]:
            for result in executor.run_chained(abs, [3, -2], follow):
                chained.append(result)
            return chained

        attempt("run_chained(abs, [3, -2], follow)", take_each)
    finally:
        executor.close()
    if early:
        raise _fail(cls, f"run_chained called follow({early[0]!r}) before yielding that result: yield each result "
                         "first (the pipeline writes it then), and follow it once the caller has taken it")
    if Counter(chained) != Counter([1, 1, 2, 2, 3]):
        raise _fail(cls, f"run_chained(abs, [3, -2], follow) yielded {chained}; expected 3, 2, 2, 1, 1 in any "
                         "order: each item and each follow-up item once")


def _count_down(result: int) -> list[int]:
    """check_executor's follow-up rule: after result r > 1 comes the item -(r - 1)."""
    return [-(result - 1)] if result > 1 else []


__all__: Sequence[str] = [
    "check_executor",
    "check_growth_strategy",
    "check_simulator",
    "check_topology_evolver",
    "check_trainer",
    "sample_networks",
]
