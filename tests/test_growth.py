"""Growth operators (ncframe.growth), the 'random' and 'complexity' strategy plugins, and ncframe.testing."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest

from ncframe import plugins
from ncframe.api import GrowthResult, GrowthStrategy
from ncframe.complexity import network_complexity
from ncframe.errors import ConfigError, NetworkError
from ncframe.growth import (
    GrowthPlan,
    GrowthSettings,
    add_connection,
    add_neuron,
    apply_plan,
    connection_candidates,
    neuron_target_candidates,
    random_step,
    same_topology,
    source_candidates,
    split_connection,
)
from ncframe.network import Connection, Network, Neuron, layered_network
from ncframe.testing import check_growth_strategy

ROOT = Path(__file__).resolve().parents[1]
INSTALL_HINT = "install the plugins: pip install -e plugins/growth_random -e plugins/growth_complexity"


def strategy(name: str, **settings) -> GrowthStrategy:
    """Construct a strategy through the registry, exactly as `ncframe run` does."""
    try:
        cls = plugins.get_growth_strategy(name)
    except Exception as exc:  # pragma: no cover - message only
        raise AssertionError(f"{exc}; {INSTALL_HINT}") from exc
    return cls(**settings)


def io(network: Network):
    return [(n.id, n.kind, n.label) for n in network.neurons if n.kind != "hidden"]


def roundtrip(network: Network) -> Network:
    return Network.from_json(network.to_json())


def trained(network: Network, seed: int = 0) -> Network:
    rng = np.random.default_rng(seed)
    return network.with_parameters(rng.normal(0, 1, size=len(network.parameter_names)))


# ------------------------------------------------------------------ operators
def test_split_connection_carries_the_weight_and_disables_the_original():
    net = trained(layered_network(5, [], 2))
    old = net.connections[3]
    grown, op = split_connection(net, old)
    h = net.next_neuron_id()
    assert op == {"op": "split_connection", "source": old.source, "target": old.target, "neuron": h,
                  "innovations": [net.next_innovation(), net.next_innovation() + 1]}
    by_pair = {(c.source, c.target): c for c in grown.connections}
    assert not by_pair[(old.source, old.target)].enabled
    assert by_pair[(old.source, h)].weight == 1.0
    assert by_pair[(h, old.target)].weight == old.weight
    assert grown.neuron(h).kind == "hidden" and grown.neuron(h).bias == 0.0
    # every other weight and every bias kept
    for c in net.connections:
        if c is not old:
            assert by_pair[(c.source, c.target)] == c
    assert [n for n in grown.neurons if n.id != h] == list(net.neurons)
    assert io(grown) == io(net)
    roundtrip(grown)
    with pytest.raises(NetworkError, match="disabled"):
        split_connection(grown, (old.source, old.target))


def test_add_connection_refuses_cycles_duplicates_and_inputs():
    net = layered_network(2, [1], 1)  # 0,1 inputs; 2 output; 3 hidden
    grown, op = add_connection(net, 0, 2, weight=0.05)
    assert op["innovation"] == net.next_innovation() and grown.connections[-1].weight == 0.05
    with pytest.raises(NetworkError):
        add_connection(grown, 0, 2, weight=0.1)  # duplicate
    with pytest.raises(NetworkError):
        add_connection(net, 3, 0, weight=0.1)  # into an input
    chain, _ = split_connection(net, (3, 2))  # 0,1 -> 3 -> 4 -> 2
    assert (4, 3) not in connection_candidates(chain)  # would close 3 -> 4 -> 3
    with pytest.raises(NetworkError):
        add_connection(chain, 4, 3, weight=0.1)


def test_add_neuron_targets_never_close_a_cycle():
    net, _ = split_connection(layered_network(2, [1], 1), (3, 2))
    assert 3 not in neuron_target_candidates(net, [4])  # 3 reaches 4
    grown, op = add_neuron(net, [0, 4], [2], weights_in=[0.1, -0.1], weights_out=[0.2])
    assert op["neuron"] == net.next_neuron_id() and len(op["innovations"]) == 3
    with pytest.raises(NetworkError):
        add_neuron(net, [4], [3], weights_in=[0.1], weights_out=[0.1])


def test_every_connection_candidate_gives_a_valid_feed_forward_network():
    net = layered_network(3, [2], 2)
    rng = np.random.default_rng(3)
    for _ in range(3):
        net, _, _ = random_step(net, GrowthSettings(), rng)
    candidates = connection_candidates(net)
    assert candidates
    for s, t in candidates:
        grown, _ = add_connection(net, s, t, weight=0.0)
        assert grown.feed_forward and roundtrip(grown).topological_order()
    assert all(net.neuron(s).kind != "output" for s in source_candidates(net))


def test_recurrent_networks_may_grow_cycles():
    base = layered_network(2, [1], 1)
    rec = Network(base.neurons, base.connections, feed_forward=False)
    assert (2, 3) in connection_candidates(rec)  # output -> hidden feedback
    assert (3, 3) in connection_candidates(rec)  # self-loop
    grown, _ = add_connection(rec, 2, 3, weight=0.1)
    assert not grown.feed_forward


def test_apply_plan_records_additions_without_room_as_skipped():
    net = layered_network(1, [], 1)  # one connection, nothing else to add
    grown, ops = apply_plan(net, GrowthPlan(2, 0, 1), GrowthSettings(), np.random.default_rng(0))
    assert [op["op"] for op in ops] == ["split_connection", "split_connection", "add_connection"]
    assert "skipped" not in ops[0] and ops[1]["skipped"]
    assert len(grown.hidden) == 1


# ------------------------------------------------------------------ strategies
@pytest.mark.parametrize("name", ["random", "complexity"])
def test_strategies_are_registered_by_their_own_distributions(name):
    entry = plugins.registry().entries["growth_strategy"].get(name)
    assert entry is not None, INSTALL_HINT
    assert entry.distribution == f"ncframe-growth-{name}"


@pytest.mark.parametrize("settings", [{}, {"mode": "greedy"}])
def test_complexity_plugin_passes_the_conformance_checker(settings):
    check_growth_strategy(type(strategy("complexity")), **settings)


def test_random_plugin_passes_the_conformance_checker():
    check_growth_strategy(type(strategy("random")))
    check_growth_strategy(type(strategy("random")), record_complexity=False, max_new_connections=5)


def test_random_steps_change_the_topology_and_validate():
    grow = strategy("random")
    for seed in range(20):
        net = trained(layered_network(5, [], 2), seed)
        for _ in range(3):
            result = grow.grow(net, rng=np.random.default_rng(seed))
            assert result.accepted
            assert not same_topology(result.network, net)
            assert len(result.network.hidden) > len(net.hidden)  # at least one connection replaced
            assert io(result.network) == io(net)
            assert roundtrip(result.network).to_dict() == result.network.to_dict()
            json.dumps(result.record, allow_nan=False)
            net = result.network


@pytest.mark.parametrize("name,settings", [("random", {}), ("complexity", {}), ("complexity", {"mode": "greedy"})])
def test_growth_is_deterministic_by_seed(name, settings):
    def lineage(seed):
        grow, net, out = strategy(name, **settings), layered_network(5, [], 2), []
        rng = np.random.default_rng(seed)
        for _ in range(3):
            result = grow.grow(net, rng=rng)
            net = result.network
            out.append((net.to_json(), json.dumps(result.record)))
        return out

    assert lineage(4) == lineage(4)
    assert lineage(4) != lineage(5)


def test_every_accepted_complexity_step_raises_cn():
    grow = strategy("complexity", max_attempts=5)
    accepted = 0
    for seed in range(15):
        net = layered_network(5, [], 2)
        rng = np.random.default_rng(seed)
        for _ in range(3):
            result = grow.grow(net, rng=rng)
            rec = result.record
            assert rec["cn_before"] == pytest.approx(float(network_complexity(net)), abs=0)
            if result.accepted:
                accepted += 1
                after = float(network_complexity(result.network))
                assert after == rec["cn_after"] and after > rec["cn_before"]
                assert rec["percent_increase"] == pytest.approx(100 * (after / rec["cn_before"] - 1))
                assert 1 <= rec["attempts"] <= 5 and len(rec["rejected"]) == rec["attempts"] - 1
                assert any(not op.get("skipped") for op in rec["operators"])
            else:
                assert result.network is net and rec["attempts"] == 5
            net = result.network
    assert accepted >= 30


def test_complexity_step_fails_after_max_attempts_and_keeps_the_network():
    grow = strategy("complexity", max_attempts=3, min_increase=1e6)  # no step can raise C_N that much
    net = layered_network(5, [], 2)
    result = grow.grow(net, rng=np.random.default_rng(0))
    assert not result.accepted and result.network is net
    assert result.record["attempts"] == 3 and len(result.record["rejected"]) == 3
    assert result.record["cn_after"] == result.record["cn_before"]
    assert result.record["percent_increase"] == 0.0


def test_complexity_retries_when_a_step_lowers_cn():
    # From the 5x2 start every random step raises C_N (docs/growth.md), so demand a rise of 3 nats
    # (about the median) to make some attempts fail and be retried.
    grow = strategy("complexity", max_attempts=50, min_increase=3.0)
    rejected = 0
    for seed in range(6):
        result = grow.grow(layered_network(5, [], 2), rng=np.random.default_rng(seed))
        rejected += len(result.record["rejected"])
        if result.accepted:
            assert result.record["cn_after"] > result.record["cn_before"] + 3.0
            assert all(r["cn"] <= result.record["cn_before"] + 3.0 for r in result.record["rejected"])
    assert rejected > 0


@pytest.mark.parametrize(
    "kind,plan",
    [
        ("add_connection", dict(min_replacements=0, max_replacements=0, min_new_connections=1, max_new_connections=1, max_new_neurons=0)),
        ("split_connection", dict(min_replacements=1, max_replacements=1, max_new_connections=0, max_new_neurons=0)),
        ("add_neuron", dict(min_replacements=0, max_replacements=0, max_new_connections=0, min_new_neurons=1, max_new_neurons=1)),
    ],
)
def test_greedy_picks_the_maximum_by_brute_force(kind, plan):
    grow = strategy("complexity", mode="greedy", **plan)
    start = layered_network(3, [], 2)
    net, _, _ = random_step(start, GrowthSettings(), np.random.default_rng(1))  # something irregular
    # brute force, independently of the plugin: every single addition of this kind
    if kind == "add_connection":
        options = [add_connection(net, s, t, weight=0.0)[0] for s, t in connection_candidates(net)]
    elif kind == "split_connection":
        options = [split_connection(net, c)[0] for c in net.enabled_connections]
    else:
        options = [add_neuron(net, [s], [t], weights_in=[0.0], weights_out=[0.0])[0]
                   for s in source_candidates(net) for t in neuron_target_candidates(net, [s])]
    values = [float(network_complexity(o)) for o in options]
    result = grow.grow(net, rng=np.random.default_rng(0))
    assert len(options) > 3
    assert result.accepted, result.record
    assert result.record["cn_after"] == pytest.approx(max(values), rel=1e-12)
    assert result.record["candidates_evaluated"] == len(options)
    assert max(values) > sorted(values)[0]  # the choice matters on this network


@pytest.mark.parametrize(
    "name,settings,key",
    [
        ("random", {"min_replacements": -1}, "min_replacements"),
        ("random", {"max_new_neurons": -2}, "max_new_neurons"),
        ("random", {"min_new_connections": 3, "max_new_connections": 1}, "min_new_connections"),
        ("random", {"max_replacements": 0, "max_new_neurons": 0, "max_new_connections": 0}, "max_replacements"),
        ("random", {"min_fan": 0}, "min_fan"),
        ("random", {"weight_sd": -0.1}, "weight_sd"),
        ("random", {"activation": "nope"}, "activation"),
        ("random", {"max_replacemnets": 2}, "max_replacemnets"),
        ("random", {"max_new_neurons": 1.5}, "max_new_neurons"),
        ("complexity", {"max_attempts": 0}, "max_attempts"),
        ("complexity", {"max_attempts": -3}, "max_attempts"),
        ("complexity", {"mode": "exhaustive"}, "mode"),
        ("complexity", {"min_increase": -1.0}, "min_increase"),
        ("complexity", {"weight": "heavy"}, "weight"),
        ("random", {"weight": 0}, "weight"),
        ("complexity", {"method": "guess"}, "method"),
        ("complexity", {"attempts": 5}, "attempts"),
    ],
)
def test_bad_settings_are_refused_naming_the_key(name, settings, key):
    with pytest.raises(ConfigError, match=f"'{key}'"):
        strategy(name, **settings)


def test_settings_are_resolved_and_json():
    s = strategy("complexity", max_attempts=7, mode="greedy", weight=2.0)
    resolved = s.settings()
    assert resolved["max_attempts"] == 7 and resolved["mode"] == "greedy" and resolved["weight"] == 2.0
    json.dumps(resolved)
    assert strategy("complexity", **resolved).settings() == resolved


def test_plugins_import_only_the_public_api():
    public = {"ncframe", "ncframe.api", "ncframe.network", "ncframe.growth", "ncframe.complexity",
              "ncframe.activations", "ncframe.jit", "ncframe.errors", "ncframe.testing"}
    for path in (ROOT / "plugins").glob("growth_*/ncframe_growth_*/*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                assert node.level == 0 or not node.module or not node.module.startswith("ncframe"), path
                names = [node.module or ""]
            for mod in names:
                if mod.split(".")[0] == "ncframe":
                    assert mod in public, f"{path} imports {mod}, which is not ncframe's public API"


# ------------------------------------------------------------ the checker itself
class _Base(GrowthStrategy):
    name = "broken"
    description = "a deliberately broken strategy"

    def __init__(self, **settings):
        if settings:
            raise ConfigError(f"unknown setting(s) {sorted(settings)}")

    def grow(self, network, *, rng):
        grown, op = split_connection(network, network.enabled_connections[0])
        return GrowthResult(grown, True, {"operators": [op]})


class _GlobalRng(_Base):
    def grow(self, network, *, rng):
        c = network.enabled_connections[np.random.randint(len(network.enabled_connections))]  # noqa: NPY002
        return GrowthResult(split_connection(network, c)[0], True, {})


class _ChangesOutputs(_Base):
    def grow(self, network, *, rng):
        neurons = [Neuron(n.id, "hidden") if n.id == network.outputs[-1] and network.n_outputs > 1 else n
                   for n in network.neurons]
        if network.n_outputs == 1:
            neurons.append(Neuron(network.next_neuron_id(), "output"))
        return GrowthResult(Network(neurons, network.connections), True, {})


class _BadRecord(_Base):
    def grow(self, network, *, rng):
        result = super().grow(network, rng=rng)
        return GrowthResult(result.network, True, {"when": np.random.default_rng(0)})


class _AcceptsAnything(_Base):
    def __init__(self, **settings):
        pass


class _LiesAboutAcceptance(_Base):
    def grow(self, network, *, rng):
        return GrowthResult(network, True, {})


class _NoDescription(_Base):
    description = ""


class _Raises(_Base):
    def grow(self, network, *, rng):
        raise RuntimeError("boom")


class _NotAResult(_Base):
    def grow(self, network, *, rng):
        return network


@pytest.mark.parametrize(
    "cls,message",
    [
        (_GlobalRng, "not deterministic"),
        (_ChangesOutputs, "changed the inputs or outputs"),
        (_BadRecord, "JSON-serialisable"),
        (_AcceptsAnything, "accepted silently"),
        (_LiesAboutAcceptance, "did not change"),
        (_NoDescription, "description"),
        (_Raises, "boom"),
        (_NotAResult, "must return ncframe.api.GrowthResult"),
        (object, "not a subclass"),
    ],
)
def test_conformance_checker_catches_broken_strategies(cls, message):
    with pytest.raises(AssertionError, match=message):
        check_growth_strategy(cls)


def test_the_checker_and_every_lineage_step_judge_a_growth_result_alike():
    """One contract (ncframe.api.check_growth_result): a change of metadata alone is no growth step either way."""
    from ncframe.api import check_growth_result
    from ncframe.errors import PluginResultError

    start = layered_network(5, [], 2)
    tagged = Network(start.neurons, start.connections, metadata={"looked_at": True})
    check_growth_result("x", start, GrowthResult(tagged, False, {}))  # refused, network as it was: fine
    with pytest.raises(PluginResultError, match="reported accepted=True but returned the network unchanged"):
        check_growth_result("x", start, GrowthResult(tagged, True, {}))

    class TagsOnly(_Base):
        def grow(self, network, *, rng):
            return GrowthResult(Network(network.neurons, network.connections, metadata={"t": 1}), True, {})

    with pytest.raises(AssertionError, match="reported accepted=True but returned the network unchanged"):
        check_growth_strategy(TagsOnly)


def test_conformance_checker_passes_a_correct_minimal_strategy():
    check_growth_strategy(_Base)


def test_split_keeps_connection_ids_unique_after_disabled_history():
    net = Network(
        [Neuron(0, "input"), Neuron(5, "output"), Neuron(9, "hidden")],
        [Connection(0, 9, 0.3, True, 7), Connection(9, 5, 0.4, True, 2), Connection(0, 5, 0.1, False, 11)],
    )
    grown, op = split_connection(net, (0, 9))
    assert op["neuron"] == 10 and op["innovations"] == [12, 13]
    assert (0, 5) not in connection_candidates(grown)  # a disabled pair is never added again


# ------------------------------------------------ checkers for the other plugin kinds
def test_simulator_and_trainer_checkers_pass_the_builtins():
    from ncframe.testing import check_simulator, check_trainer

    check_simulator(plugins.get_simulator("xor"))
    check_trainer(plugins.get_trainer("ga"), generations=2, population=4, final_episodes=1)


def test_simulator_checker_catches_batch_dependent_noise():
    from ncframe.api import Evaluation
    from ncframe.testing import check_simulator

    xor = plugins.get_simulator("xor")

    class Noisy(xor):
        name = "noisy_xor"

        def evaluate(self, policy, *, seeds, record=False):
            base = super().evaluate(policy, seeds=seeds, record=record)
            noise = np.random.default_rng(seeds[0]).normal(size=len(seeds))  # one stream for the whole batch
            return Evaluation(base.fitness + noise, base.details)

    with pytest.raises(AssertionError, match="depend only on its own seed"):
        check_simulator(Noisy)


def test_simulator_checker_names_the_class_for_what_evaluate_raises_or_gets_wrong():
    """Every failure is an AssertionError naming the class: a scalar detail, and an error inside evaluate."""
    from ncframe.api import Evaluation
    from ncframe.testing import check_simulator

    xor = plugins.get_simulator("xor")

    class ScalarDetail(xor):
        name = "scalar_detail"

        def evaluate(self, policy, *, seeds, record=False):
            return Evaluation(super().evaluate(policy, seeds=seeds).fitness, {"score": 1.0})

    class WrongWidth(xor):
        name = "wrong_width"

        def evaluate(self, policy, *, seeds, record=False):
            policy.act(np.zeros((len(seeds), self.n_inputs - 1)))  # observations one input short
            return super().evaluate(policy, seeds=seeds)

    with pytest.raises(AssertionError, match=r"'ScalarDetail': simulator 'scalar_detail': detail 'score' holds a "
                                             r"single value for a batch of 3"):
        check_simulator(ScalarDetail)
    with pytest.raises(AssertionError, match=r"'WrongWidth': evaluate on a population of 3 raised NetworkError: "
                                             r"observations have shape"):
        check_simulator(WrongWidth)


def test_executor_checker():
    from collections.abc import Iterator

    from ncframe.api import Executor
    from ncframe.testing import check_executor

    class Serial(Executor):
        name = "serial"
        description = "one item after the other"

        def __init__(self, **settings):
            if settings:
                raise ConfigError(f"executor 'serial': unknown setting(s) {sorted(settings)}")

        def run(self, fn, items) -> Iterator:
            return (fn(item) for item in items)

    class DropsOne(Serial):
        def run(self, fn, items):
            return (fn(item) for item in list(items)[1:])

    class LosesFollowUps(Serial):
        def run_chained(self, fn, items, follow):
            return self.run(fn, items)

    class Raises(Serial):
        def run(self, fn, items):
            raise RuntimeError("no pool")

    class Nones(Serial):
        def run(self, fn, items):
            return (None for _ in items)

    check_executor(Serial)  # run_chained: the default, in waves
    with pytest.raises(AssertionError, match="exactly once"):
        check_executor(DropsOne)
    with pytest.raises(AssertionError, match=r"Raises.*raised RuntimeError: no pool"):
        check_executor(Raises)
    with pytest.raises(AssertionError, match=r"yielded \[None, None, None, None, None\]; expected each item's result"):
        check_executor(Nones)
    with pytest.raises(AssertionError, match="each item and each follow-up item once"):
        check_executor(LosesFollowUps)


def test_topology_evolver_checker():
    from ncframe.api import GenerationRecord, TopologyEvolver, TrainingResult, as_seed_sequence
    from ncframe.compiled import CompiledNetwork
    from ncframe.testing import check_topology_evolver

    class OneShot(TopologyEvolver):
        name = "one_shot"
        description = "a random 3-1 network, evaluated once"

        def __init__(self, **settings):
            if settings:
                raise ConfigError(f"evolver 'one_shot': unknown setting(s) {sorted(settings)}")

        def _params(self, seed, size):
            return np.random.default_rng(as_seed_sequence(seed)).normal(size=size)

        def evolve(self, simulator, *, seed, max_evaluations, progress=None):
            net = layered_network(simulator.n_inputs, [], simulator.n_outputs)
            net = net.with_parameters(self._params(seed, len(net.parameter_names)))
            ev = simulator.evaluate(CompiledNetwork(net).bind(net.parameters()), seeds=[as_seed_sequence(seed)])
            f = float(ev.fitness[0])
            return TrainingResult(net, [GenerationRecord(0, f, f, 0.0, 1)], f, f, ev, 1, {"solved": False})

    class GlobalNoise(OneShot):
        def _params(self, seed, size):
            return np.random.normal(size=size)  # noqa: NPY002

    check_topology_evolver(OneShot)
    with pytest.raises(AssertionError, match="not deterministic"):
        check_topology_evolver(GlobalNoise)
