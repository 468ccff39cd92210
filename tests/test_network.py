"""The network model: validation messages, the JSON format, parameters and the compiled form."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from ncframe import CompiledNetwork, Connection, Network, Neuron, PopulationPolicy, layered_network
from ncframe.errors import NetworkError, NetworkFormatError


def small() -> Network:
    neurons = [Neuron(0, "input"), Neuron(1, "input"), Neuron(2, "output"), Neuron(3, "hidden", bias=0.5)]
    connections = [
        Connection(0, 3, 0.5, True, 0),
        Connection(1, 3, -1.0, True, 1),
        Connection(3, 2, 2.0, True, 2),
        Connection(0, 2, 0.25, False, 3),
    ]
    return Network(neurons, connections)


def test_json_round_trips_exactly(tmp_path):
    net = layered_network(5, [3], 2, input_labels=list("abcde"), output_labels=["speed", "steering"])
    rng = np.random.default_rng(1)
    net = net.with_parameters(rng.normal(size=len(net.parameters())))
    path = net.save(tmp_path / "net.json")
    again = Network.load(path)
    assert again == net
    assert again.to_dict() == net.to_dict()
    assert json.loads(path.read_text())["format"] == "ncframe.network"
    assert [n.label for n in again.neurons[:5]] == list("abcde")


def test_round_trip_keeps_disabled_connections_and_metadata():
    net = Network(small().neurons, small().connections, metadata={"origin": "test", "step": 2})
    again = Network.from_json(net.to_json())
    assert again == net and again.connections[3].enabled is False


@pytest.mark.parametrize(
    ("connections", "message"),
    [
        ([Connection(0, 9, 1.0, True, 0)], "unknown neuron id(s) 9"),
        ([Connection(0, 2, 1.0, True, 0), Connection(0, 2, 1.0, True, 1)], "duplicate connection 0->2"),
        ([Connection(2, 1, 1.0, True, 0)], "runs into input neuron 1"),
        ([Connection(0, 3, 1.0, True, 0), Connection(3, 3, 1.0, True, 1)], "cycle: 3 -> 3"),
        (
            [Connection(0, 3, 1.0, True, 0), Connection(3, 2, 1.0, True, 1), Connection(2, 3, 1.0, True, 2)],
            "cycle: 3 -> 2 -> 3",
        ),
        ([Connection(0, 2, 1.0, True, 0), Connection(1, 2, 1.0, True, 0)], "share innovation id 0"),
        ([Connection(0, 2, float("nan"), True, 0)], "non-finite weight"),
    ],
)
def test_validation_names_the_offending_ids(connections, message):
    neurons = [Neuron(0, "input"), Neuron(1, "input"), Neuron(2, "output"), Neuron(3, "hidden")]
    with pytest.raises(NetworkError, match=message.replace("(", r"\(").replace(")", r"\)")):
        Network(neurons, connections)


def test_recurrent_network_allowed_when_declared():
    neurons = [Neuron(0, "input"), Neuron(1, "output"), Neuron(2, "hidden")]
    conns = [Connection(0, 2, 1.0, True, 0), Connection(2, 1, 1.0, True, 1), Connection(1, 2, 1.0, True, 2)]
    net = Network(neurons, conns, feed_forward=False)
    with pytest.raises(NetworkError, match="recurrent"):
        CompiledNetwork(net)


def test_duplicate_neuron_and_unknown_activation():
    with pytest.raises(NetworkError, match="duplicate neuron id 0"):
        Network([Neuron(0, "input"), Neuron(0, "output")], [])
    with pytest.raises(NetworkError, match="unknown activation 'softsign'"):
        Network([Neuron(0, "input"), Neuron(1, "output", activation="softsign")], [])


@pytest.mark.parametrize(
    ("doc_change", "message"),
    [
        ({"format": "other"}, "'format' must be"),
        ({"version": 99}, "unsupported version 99"),
        ({"version": 1.0}, "unsupported version 1.0"),
        ({"version": True}, "unsupported version True"),
        ({"extra": 1}, "unknown top-level key"),
        ({"neurons": "x"}, "'neurons' must be a list"),
    ],
)
def test_bad_documents_are_refused_with_the_field(doc_change, message):
    doc = small().to_dict()
    doc.update(doc_change)
    with pytest.raises(NetworkFormatError, match=message):
        Network.from_dict(doc, source="net.json")


def test_a_missing_list_is_called_missing_not_a_wrong_type():
    for key in ("neurons", "connections"):
        doc = small().to_dict()
        del doc[key]
        with pytest.raises(NetworkFormatError, match=f"net.json: missing '{key}' \\(a list\\)"):
            Network.from_dict(doc, source="net.json")


def test_bad_neuron_field_names_its_position():
    doc = small().to_dict()
    doc["neurons"][2]["bias"] = "high"
    with pytest.raises(NetworkFormatError, match=r"neurons\[2\]: 'bias' must be"):
        Network.from_dict(doc)


@pytest.mark.parametrize("field", [{"bias": 0.3}, {"activation": "tanh"}])
def test_an_input_with_a_bias_or_activation_is_refused_not_dropped(field):
    doc = small().to_dict()
    assert doc["neurons"][0]["kind"] == "input"
    doc["neurons"][0].update(field)
    with pytest.raises(NetworkFormatError, match=r"neurons\[0\]: an input neuron .* no 'bias' or 'activation'"):
        Network.from_dict(doc)
    doc["neurons"][0].update({"bias": 0.0, "activation": "identity"})  # the values an input has: accepted
    assert Network.from_dict(doc) == small()


def test_a_key_given_twice_and_a_non_utf8_file_are_refused(tmp_path):
    text = small().to_json()
    twice = text.replace('"format":', '"neurons": [], "format":', 1)
    with pytest.raises(NetworkFormatError, match="key 'neurons' appears twice in one object"):
        Network.from_json(twice)
    path = tmp_path / "latin1.json"
    path.write_bytes(text.replace('"connections"', '"connexions\xe9"').encode("latin-1"))
    with pytest.raises(NetworkFormatError, match="latin1.json: not a network JSON file \\(not UTF-8"):
        Network.load(path)


def test_load_reports_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(NetworkFormatError, match="cannot read network file"):
        Network.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(NetworkFormatError, match="not valid JSON"):
        Network.load(bad)
    bad.write_text("[" * 100_000 + "]" * 100_000)  # valid JSON that Python's parser cannot nest that deep
    with pytest.raises(NetworkFormatError, match="nested too deeply"):
        Network.load(bad)


def test_parameters_round_trip_and_length_check():
    net = small()
    params = np.arange(len(net.parameters()), dtype=float)
    assert np.array_equal(net.with_parameters(params).parameters(), params)
    assert net.parameter_names == ["w0->3", "w1->3", "w3->2", "b2", "b3"]
    with pytest.raises(NetworkError, match="needs 5"):
        net.with_parameters([1.0])


def _logistic(gain):
    return lambda x: (math.tanh(gain * x) + 1.0) * 0.5  # 1 / (1 + exp(-2 gain x)), as documented


REFERENCE_ACTIVATIONS = {"tanh": math.tanh, "identity": lambda x: x, "relu": lambda x: 0.0 if x < 0.0 else x,
                         "sigmoid": _logistic(0.5), "neat_sigmoid": _logistic(2.45)}


def reference_forward(net: Network, inputs: np.ndarray) -> np.ndarray:
    """A plain per-neuron evaluation, written independently of the compiled form: each neuron sums its
    incoming connections in connection order, then adds its bias (the documented order)."""
    values = {i: float(x) for i, x in zip(net.inputs, inputs)}
    for node in net.topological_order():
        neuron = net.neuron(node)
        if neuron.kind == "input":
            continue
        total = sum(values[c.source] * c.weight for c in net.enabled_connections if c.target == node)
        values[node] = REFERENCE_ACTIVATIONS[neuron.activation](total + neuron.bias)
    return np.array([values[o] for o in net.outputs])


def mixed_activations(net: Network) -> Network:
    names = list(REFERENCE_ACTIVATIONS)
    neurons = [n if n.kind == "input" else replace(n, activation=names[k % len(names)])
               for k, n in enumerate(net.neurons)]
    return replace(net, neurons=tuple(neurons))


def test_compiled_equals_per_neuron_evaluation_exactly_for_every_individual():
    for net in (layered_network(5, [3, 2], 2), mixed_activations(layered_network(5, [4, 3], 2))):
        compiled = CompiledNetwork(net)
        rng = np.random.default_rng(7)
        params = rng.normal(size=(6, compiled.n_params))
        obs = rng.uniform(-1, 1, size=(6, 5))
        out = compiled.bind(params).act(obs)
        for i in range(6):  # bit for bit: the order of the sums and the C library's tanh are the format's
            np.testing.assert_array_equal(out[i], reference_forward(net.with_parameters(params[i]), obs[i]))


def test_compiled_evaluates_networks_in_any_document_order_exactly():
    """As NEAT builds them: outputs listed before hidden neurons, a source after its target in document
    order, an output feeding a hidden neuron, a hidden neuron without inputs, a disabled connection."""
    net = Network(
        neurons=(
            Neuron(0, "input"), Neuron(1, "input"),
            Neuron(2, "output", bias=0.3, activation="tanh"), Neuron(3, "output", bias=-0.2, activation="sigmoid"),
            Neuron(9, "hidden", bias=0.5, activation="relu"), Neuron(5, "hidden", bias=-0.7, activation="tanh"),
            Neuron(7, "hidden", bias=1.1, activation="neat_sigmoid"),
        ),
        connections=tuple(
            Connection(a, b, w, enabled=on, innovation=k) for k, (a, b, w, on) in enumerate((
                (5, 2, 0.9, True), (0, 5, 1.3, True), (2, 9, -0.6, True), (1, 9, 0.4, True),
                (9, 3, 1.7, True), (7, 3, -0.8, True), (1, 3, 0.25, True), (0, 3, 2.0, False),
            ))
        ),
    )
    compiled = CompiledNetwork(net)
    rng = np.random.default_rng(11)
    params = rng.normal(size=(4, compiled.n_params))
    obs = rng.uniform(-2, 2, size=(4, 2))
    out = compiled.bind(params).act(obs)
    for i in range(4):
        np.testing.assert_array_equal(out[i], reference_forward(net.with_parameters(params[i]), obs[i]))


def test_a_bound_policy_keeps_its_own_copy_of_the_parameters():
    compiled = CompiledNetwork(layered_network(3, [2], 1))
    params = np.random.default_rng(2).normal(size=(3, compiled.n_params))
    policy = compiled.bind(params)
    before = policy.act(np.ones((3, 3)))
    params[:] = 0.0  # the caller reuses its array
    np.testing.assert_array_equal(policy.act(np.ones((3, 3))), before)
    with pytest.raises(NetworkError, match="this topology needs \\(population, 11\\)"):
        PopulationPolicy(compiled, np.zeros((3, 4)))


def test_compiled_outputs_propagate_nan_and_refuse_rows_outside_the_population():
    net = mixed_activations(layered_network(2, [5], 5))
    policy = CompiledNetwork(net).bind(np.ones((3, CompiledNetwork(net).n_params)))
    out = policy.act(np.array([[np.nan, 0.0]] * 3))
    assert np.isnan(out).all()  # relu too: a NaN is an invalid output, never clipped to 0
    for rows, message in ((np.array([0, 3]), "rows\\[1\\] = 3 is not"), (np.array([-1, 0]), "rows\\[0\\] = -1 is not")):
        with pytest.raises(NetworkError, match=message + " an individual of this population \\(0..2\\)"):
            policy.act(np.zeros((2, 2)), rows=rows)
    with pytest.raises(NetworkError, match="rows has shape \\(3,\\); expected \\(2,\\)"):
        policy.act(np.zeros((2, 2)), rows=np.array([0, 1, 2]))


def test_compiled_rows_select_individuals_and_batches_broadcast():
    net = small()
    compiled = CompiledNetwork(net)
    rng = np.random.default_rng(3)
    policy = compiled.bind(rng.normal(size=(5, compiled.n_params)))
    obs = rng.normal(size=(5, 2))
    full = policy.act(obs)
    np.testing.assert_allclose(policy.act(obs[[4, 1]], rows=np.array([4, 1])), full[[4, 1]])
    # rows given as a view of an array that changes between calls: each call reads them afresh
    ids = np.array([0, 2, 3])
    for select in (ids[:3], ids[:2], np.array([3, 2]), ids[:2]):
        np.testing.assert_array_equal(policy.act(obs[select], rows=select), full[select])
        ids[1] = 3 if ids[1] == 2 else 2
    batch = rng.normal(size=(4, 2))
    all_out = policy.evaluate_all(batch)
    assert all_out.shape == (5, 4, 1)
    np.testing.assert_allclose(all_out[2, 3], policy.act(np.tile(batch[3], (5, 1)))[2])


def test_compiled_refuses_wrong_shapes():
    compiled = CompiledNetwork(small())
    with pytest.raises(NetworkError, match="needs \\(population, 5\\)"):
        compiled.bind(np.zeros((3, 4)))
    with pytest.raises(NetworkError, match="expected \\(k, 2\\)"):
        compiled.bind(np.zeros((3, 5))).act(np.zeros((3, 3)))


def test_in_place_activations_match_the_copying_forms_exactly():
    from ncframe.activations import ACTIVATIONS, get_activation

    x = np.random.default_rng(8).normal(0.0, 3.0, (7, 5))
    for name in ACTIVATIONS:
        kept = x.copy()
        copied = get_activation(name)(x)
        np.testing.assert_array_equal(x, kept)  # the copying form leaves its argument alone
        z = x.copy()
        assert get_activation(name, in_place=True)(z) is z
        np.testing.assert_array_equal(z, copied)
    assert np.allclose(get_activation("sigmoid")(x), 1.0 / (1.0 + np.exp(-x)))
    assert np.allclose(get_activation("neat_sigmoid")(x), 1.0 / (1.0 + np.exp(-4.9 * x)))
    with pytest.raises(NetworkError, match="unknown activation 'swish'"):
        get_activation("swish", in_place=True)


def test_observations_of_the_wrong_width_say_what_the_network_takes() -> None:
    from ncframe.compiled import CompiledNetwork

    net = layered_network(2, [], 1)
    policy = CompiledNetwork(net).bind(np.zeros((4, len(net.parameters()))))
    with pytest.raises(NetworkError, match=r"shape \(4, 16, 3\); the network takes 2 inputs: expected \(k, 2\), "
                                           r"or \(k, batch, 2\)"):
        policy.act(np.zeros((4, 16, 3)))
