"""Neural complexity: the mathematics (against plain enumeration and closed forms), the covariance
model, input checks and the ``ncframe complexity`` command."""

from __future__ import annotations

import itertools
import json
import math
import pickle

import numpy as np
import pytest
from click.testing import CliRunner

from ncframe import Connection, Network, Neuron, layered_network
from ncframe import complexity as cx
from ncframe.cli import main
from ncframe.complexity import (
    ComplexityEstimate,
    covariance_from_connections,
    entropy,
    integration,
    mean_subset_integrations,
    network_complexity,
    neural_complexity,
)
from ncframe.errors import ComplexityError


# ------------------------------------------------------------------ helpers written plainly
def naive_subset_integration(cov: np.ndarray, subset: tuple[int, ...]) -> float:
    """Equation 2 on one subset, straight from the entropies."""
    sub = cov[np.ix_(subset, subset)]
    k = len(subset)
    h_parts = sum(0.5 * math.log(2 * math.pi * math.e * sub[i, i]) for i in range(k))
    h_whole = 0.5 * math.log((2 * math.pi * math.e) ** k * np.linalg.det(sub))
    return h_parts - h_whole


def naive_complexity(cov: np.ndarray) -> tuple[float, list[float]]:
    """Equation 3 by visiting every subset; returns C_N and the mean integration per size."""
    n = cov.shape[0]
    whole = naive_subset_integration(cov, tuple(range(n)))
    means = []
    for k in range(1, n + 1):
        values = [naive_subset_integration(cov, s) for s in itertools.combinations(range(n), k)]
        means.append(sum(values) / len(values))
    c_n = sum(k / n * whole - means[k - 1] for k in range(1, n + 1))
    return c_n, means


def random_cov(rng: np.random.Generator, n: int, extra: int = 3) -> np.ndarray:
    x = rng.standard_normal((n, n + extra)) * rng.uniform(0.3, 3.0, size=(n, 1))
    return x @ x.T


def equicorrelated(n: int, rho: float, sigma: float = 1.0) -> np.ndarray:
    return sigma**2 * ((1.0 - rho) * np.eye(n) + rho * np.ones((n, n)))


# ------------------------------------------------------------------ exact against enumeration
@pytest.mark.parametrize("n", [1, 2, 3, 5, 7, 9])
def test_exact_equals_naive_enumeration_on_random_covariances(n):
    rng = np.random.default_rng(100 + n)
    for _ in range(3):
        cov = random_cov(rng, n)
        expected, means = naive_complexity(cov)
        got = neural_complexity(cov)
        assert got == pytest.approx(expected, abs=1e-10)
        assert mean_subset_integrations(cov) == pytest.approx(means, abs=1e-10)
        assert integration(cov) == pytest.approx(means[-1], abs=1e-10)


def test_split_enumeration_path_agrees(monkeypatch):
    # Large systems are split on their first neuron to bound memory; force that path on a small one.
    rng = np.random.default_rng(7)
    cov = random_cov(rng, 9)
    whole_pass = float(neural_complexity(cov))
    monkeypatch.setattr(cx, "_ENUM_BUDGET", 64)
    assert float(neural_complexity(cov)) == pytest.approx(whole_pass, abs=1e-11)
    assert float(neural_complexity(cov)) == pytest.approx(naive_complexity(cov)[0], abs=1e-10)


@pytest.mark.parametrize("n,rho", [(2, 0.3), (4, 0.5), (6, 0.9), (9, 0.2), (12, 0.7), (8, -0.1), (15, 0.95)])
def test_equicorrelated_closed_form(n, rho):
    # |R_S| = (1 - rho)^(k-1) (1 + (k-1) rho) for every k-subset, so every size-k average is that value.
    def subset_i(k):
        return -0.5 * ((k - 1) * math.log(1 - rho) + math.log(1 + (k - 1) * rho))

    expected_means = [subset_i(k) for k in range(1, n + 1)]
    expected_c = sum(k / n * subset_i(n) - subset_i(k) for k in range(1, n + 1))
    cov = equicorrelated(n, rho, sigma=1.7)
    assert integration(cov) == pytest.approx(subset_i(n), abs=1e-10)
    assert mean_subset_integrations(cov) == pytest.approx(expected_means, abs=1e-10)
    assert abs(neural_complexity(cov) - expected_c) < 1e-10
    h = 0.5 * (n * math.log(2 * math.pi * math.e * 1.7**2) - 2 * subset_i(n))
    assert entropy(cov) == pytest.approx(h, abs=1e-10)


# ------------------------------------------------------------------ properties of the measure
def test_independent_components_have_no_integration_or_complexity():
    cov = np.diag([0.5, 1.0, 2.0, 7.0, 0.1, 3.0])
    assert integration(cov) == 0.0
    assert neural_complexity(cov) == 0.0
    assert neural_complexity(cov, "sampled", samples=5, seed=1) == pytest.approx(0.0, abs=1e-14)
    assert entropy(cov) == pytest.approx(sum(0.5 * math.log(2 * math.pi * math.e * v) for v in np.diag(cov)))
    # A network without connections is a set of independent neurons.
    empty = Network(layered_network(3, [], 2).neurons, ())
    assert network_complexity(empty) == 0.0


def test_complexity_is_non_negative_and_subset_integration_non_decreasing():
    rng = np.random.default_rng(3)
    covs = [random_cov(rng, n, extra) for n in (3, 6, 10, 14) for extra in (0, 2, 20)]
    covs += [covariance_from_connections(layered_network(5, [h], 2).adjacency(), w) for h in (1, 3, 6) for w in (0.3, 2)]
    for cov in covs:
        assert neural_complexity(cov) >= 0.0
        means = mean_subset_integrations(cov)
        assert means[0] == 0.0
        assert np.all(np.diff(means) >= -1e-12)


def test_relabelling_neurons_changes_nothing():
    rng = np.random.default_rng(11)
    cov = random_cov(rng, 11)
    perm = rng.permutation(11)
    shuffled = cov[np.ix_(perm, perm)]
    assert neural_complexity(shuffled) == pytest.approx(neural_complexity(cov), abs=1e-10)
    assert integration(shuffled) == pytest.approx(integration(cov), abs=1e-10)
    assert entropy(shuffled) == pytest.approx(entropy(cov), abs=1e-10)
    # The same network with its neurons listed in another order (and other ids).
    net = layered_network(5, [3], 2)
    order = [7, 2, 9, 0, 5, 1, 8, 3, 6, 4]
    renamed = {old: 100 + 3 * new for new, old in enumerate(order)}
    neurons = [Neuron(renamed[net.neurons[i].id], net.neurons[i].kind) for i in order]
    conns = [Connection(renamed[c.source], renamed[c.target], 0.0, True, c.innovation) for c in net.connections]
    other = Network(neurons, conns)
    assert network_complexity(other) == pytest.approx(network_complexity(net), abs=1e-10)


def test_sampled_estimate_lies_within_its_standard_error_of_exact():
    rng = np.random.default_rng(5)
    cov = random_cov(rng, 14, extra=2)
    exact = float(neural_complexity(cov))
    misses_2se = 0
    for seed in range(8):
        est = neural_complexity(cov, "sampled", samples=200, seed=seed)
        assert est.method == "sampled" and est.samples == 200 and est.stderr > 0
        assert abs(est - exact) < 4 * est.stderr
        misses_2se += abs(est - exact) > 2 * est.stderr
    assert misses_2se <= 2  # about 5 % expected outside two standard errors
    # More samples shrink the error roughly as 1/sqrt(samples).
    few = neural_complexity(cov, "sampled", samples=100, seed=0).stderr
    many = neural_complexity(cov, "sampled", samples=1600, seed=0).stderr
    assert 2.5 < few / many < 6.0


def test_sampled_is_reproducible_from_its_seed():
    cov = random_cov(np.random.default_rng(9), 13)
    a = neural_complexity(cov, "sampled", samples=50, seed=4)
    b = neural_complexity(cov, "sampled", samples=50, seed=np.random.SeedSequence(4))
    c = neural_complexity(cov, "sampled", samples=50, seed=5)
    assert float(a) == float(b) and a.stderr == b.stderr
    assert float(a) != float(c)


def test_sampled_is_exact_where_a_size_has_few_subsets():
    cov = random_cov(np.random.default_rng(2), 8)
    est = neural_complexity(cov, "sampled", samples=100)  # C(8, k) <= 70 for every k
    assert est.stderr == 0.0
    assert est == pytest.approx(neural_complexity(cov), abs=1e-12)


def test_auto_switches_to_sampled_above_the_documented_size(monkeypatch):
    cov = random_cov(np.random.default_rng(4), 12)
    assert neural_complexity(cov, "auto").method == "exact"
    monkeypatch.setattr(cx, "AUTO_EXACT_MAX_N", 11)
    assert neural_complexity(cov, "auto", samples=100).method == "sampled"


def test_estimate_is_a_float_that_keeps_its_error():
    est = ComplexityEstimate(1.25, 0.5, "sampled", 10)
    assert isinstance(est, float) and est + 1 == 2.25 and est > 1
    assert json.loads(json.dumps({"c": est}))["c"] == 1.25
    again = pickle.loads(pickle.dumps(est))
    assert (float(again), again.stderr, again.method, again.samples) == (1.25, 0.5, "sampled", 10)
    assert str(est) == "1.25" and "stderr=0.5" in repr(est)
    with pytest.raises(AttributeError):
        est.stderr = 0.0  # type: ignore[misc]
    exact = neural_complexity(np.eye(3) + 0.1)
    assert exact.stderr == 0.0 and exact.method == "exact" and exact.samples is None


# ------------------------------------------------------------------ covariance model
def test_covariance_solves_the_linear_model():
    # x = W x + xi  =>  (I - W) COV (I - W)^T = I; with radius < 1, Q is the Neumann series of W,
    # i.e. the noise propagated through the network over and over until it settles.
    a = np.zeros((4, 4))
    a[1, 0] = a[2, 1] = a[0, 2] = a[3, 2] = a[3, 3] = 1.0  # a 3-cycle and a self-loop
    w = 0.4
    cov = covariance_from_connections(a, w)
    m = np.eye(4) - w * a
    assert m @ cov @ m.T == pytest.approx(np.eye(4), abs=1e-12)
    q = sum(np.linalg.matrix_power(w * a, t) for t in range(200))
    assert cov == pytest.approx(q @ q.T, abs=1e-10)


def test_feed_forward_graphs_accept_any_weight_and_have_unit_determinant():
    # Q = (I - W)^-1 is unit triangular in topological order, so |COV| = 1 at every weight.
    net = layered_network(5, [4, 3], 2)
    for w in (0.1, 1.0, 3.0, -2.0):
        cov = covariance_from_connections(net.adjacency(), w)
        assert np.linalg.slogdet(cov)[1] == pytest.approx(0.0, abs=1e-8)
        assert entropy(cov) == pytest.approx(0.5 * cov.shape[0] * math.log(2 * math.pi * math.e), abs=1e-8)
    chain = np.diag(np.ones(14), k=-1)  # 0 -> 1 -> ... -> 14: nilpotent, radius 0
    assert np.all(np.isfinite(covariance_from_connections(chain, 1.5)))


def test_unstable_recurrent_graph_is_refused_with_a_reason():
    a = np.array([[0.0, 1.0], [1.0, 0.0]])  # two neurons exciting each other: radius 1
    with pytest.raises(ComplexityError, match=r"spectral radius 1.*no stationary covariance.*\|weight\| < 1"):
        covariance_from_connections(a, 1.0)
    with pytest.raises(ComplexityError, match="spectral radius"):
        covariance_from_connections(a, -1.2)
    assert np.all(np.isfinite(covariance_from_connections(a, 0.9)))
    loop = np.array([[1.0]])
    with pytest.raises(ComplexityError, match="stationary"):
        covariance_from_connections(loop, 1.0)


def test_network_complexity_is_the_whole_chain():
    net = layered_network(5, [3], 2)
    for w in (0.5, cx.DEFAULT_WEIGHT):
        cov = covariance_from_connections(net.adjacency(), w)
        assert network_complexity(net, weight=w) == neural_complexity(cov)
    disabled = Network(net.neurons, [c if i else Connection(c.source, c.target, 0, False, c.innovation)
                                     for i, c in enumerate(net.connections)])
    assert network_complexity(disabled) != network_complexity(net)
    # Trained weights do not matter: only the topology does.
    trained = net.with_parameters(np.random.default_rng(0).normal(size=len(net.parameters())))
    assert network_complexity(trained) == network_complexity(net)


def test_paper_matching_weight_gives_the_papers_starting_value():
    start = layered_network(5, [], 2)
    assert network_complexity(start, weight=cx.PAPER_MATCHING_WEIGHT) == pytest.approx(6.89, abs=1e-6)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    "cov,match",
    [
        (np.ones((2, 3)), "square"),
        (np.ones(4), "square"),
        (np.zeros((0, 0)), "at least one neuron"),
        (np.array([[1.0, 0.5], [0.2, 1.0]]), "not symmetric"),
        (np.array([[1.0, 1.0], [1.0, 1.0]]), "not positive definite"),
        (np.array([[1.0, 2.0], [2.0, 1.0]]), "not positive definite"),
        (np.array([[1.0, np.nan], [np.nan, 1.0]]), "NaN"),
    ],
)
def test_bad_covariances_are_refused(cov, match):
    for fn in (entropy, integration, neural_complexity, mean_subset_integrations):
        with pytest.raises(ComplexityError, match=match):
            fn(cov)


def test_bad_arguments_are_refused():
    cov = np.eye(3) + 0.2
    with pytest.raises(ComplexityError, match="unknown method"):
        neural_complexity(cov, "fast")  # type: ignore[arg-type]
    with pytest.raises(ComplexityError, match="samples"):
        neural_complexity(cov, "sampled", samples=1)
    with pytest.raises(ComplexityError, match="seed"):
        neural_complexity(cov, "sampled", seed=-3)
    with pytest.raises(ComplexityError, match="square"):
        covariance_from_connections(np.ones((2, 3)), 0.5)
    with pytest.raises(ComplexityError, match="finite"):
        covariance_from_connections(np.zeros((2, 2)), float("nan"))
    big = np.eye(cx.EXACT_MAX_N + 1)
    with pytest.raises(ComplexityError, match="sampled"):
        neural_complexity(big, "exact")
    assert isinstance(ComplexityError("x"), ValueError)


# ------------------------------------------------------------------ command line
def test_cli_prints_n_integration_and_complexity(tmp_path):
    net = layered_network(5, [3], 2)
    path = net.save(tmp_path / "net.json")
    result = CliRunner().invoke(main, ["complexity", str(path), "--json", "--weight", "0.5"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    cov = covariance_from_connections(net.adjacency(), 0.5)
    assert doc["n"] == 10 and doc["method"] == "exact" and doc["units"] == "nats"
    assert doc["integration"] == pytest.approx(integration(cov))
    assert doc["complexity"] == pytest.approx(float(neural_complexity(cov)))
    text = CliRunner().invoke(main, ["complexity", str(path)])
    assert text.exit_code == 0
    assert "n     10" in text.output and "I(X)" in text.output and "C_N" in text.output
    from ncframe.network import Connection, Network, Neuron

    loop = Network([Neuron(0, "input"), Neuron(1, "output"), Neuron(2, "hidden")],
                   [Connection(0, 2, 1.0, True, 0), Connection(2, 1, 1.0, True, 1), Connection(1, 2, 1.0, True, 2)],
                   feed_forward=False).save(tmp_path / "loop.json")
    refused = CliRunner().invoke(main, ["complexity", str(loop)])  # radius 1 at weight 1: no stationary covariance
    assert refused.exit_code != 0 and f"{loop}: " in refused.output and "spectral radius" in refused.output


def test_an_estimate_beyond_a_day_is_said_once_in_words_with_what_to_change(monkeypatch, capsys):
    """A 3,007-neuron network's ETA read "eta 3025497498366s": now also "... about 95,872 years; stop it"."""
    from ncframe.cli import progress

    clock = iter([0.0, 2.0, 4.0])
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    with progress.Progress(10**9, "C_N of 3007 neurons", hint="--samples 100 takes about a tenth") as bar:
        bar.advance(1, "size 2")
        bar.advance(1, "size 3")
    err = capsys.readouterr().err
    assert err.count("at this pace the rest takes about 63.4 years; stop it with Ctrl-C; --samples 100") == 1, err
    assert [progress.duration(s) for s in (45, 720, 12600, 4 * 86400, 3e12)] == [
        "45 s", "12.0 min", "3.5 h", "4.0 days", "95,064 years"]


def test_a_large_network_shows_progress_on_stderr_only(tmp_path):
    path = layered_network(5, [30, 30], 2).save(tmp_path / "big.json")  # 67 neurons: sampled
    result = CliRunner().invoke(main, ["complexity", str(path), "--json", "--samples", "4"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["n"] == 67 and "C_N of 67 neurons, subset sizes: " in result.stderr
    assert " eta " in result.stderr  # a line every ~10 % outside a terminal (a bar on one)
    seen = []
    cov = covariance_from_connections(layered_network(5, [30, 30], 2).adjacency(), 1.0)
    neural_complexity(cov, "sampled", samples=4, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(k, 65) for k in range(1, 66)]


def test_cli_reports_bad_files_and_unstable_graphs_cleanly(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    result = CliRunner().invoke(main, ["complexity", str(bad)])
    assert result.exit_code != 0 and "not valid JSON" in result.output and "Traceback" not in result.output
    missing = CliRunner().invoke(main, ["complexity", str(tmp_path / "none.json")])
    assert missing.exit_code != 0 and "cannot read" in missing.output
    neurons = [Neuron(0, "input"), Neuron(1, "output"), Neuron(2, "hidden")]
    conns = [Connection(0, 2, 0, True, 0), Connection(2, 1, 0, True, 1), Connection(1, 2, 0, True, 2)]
    rec = Network(neurons, conns, feed_forward=False).save(tmp_path / "rec.json")
    unstable = CliRunner().invoke(main, ["complexity", str(rec)])
    assert unstable.exit_code != 0 and "no stationary covariance" in unstable.output
    stable = CliRunner().invoke(main, ["complexity", str(rec), "--weight", "0.5", "--json"])
    assert stable.exit_code == 0 and json.loads(stable.output)["n"] == 3


@pytest.mark.parametrize("weight", [1e200, 1e50])
def test_a_weight_too_large_for_float64_is_a_named_error(weight):
    from ncframe import layered_network
    from ncframe.complexity import network_complexity

    with pytest.raises(ComplexityError, match="overflows or cannot be solved in float64; use a smaller weight"):
        network_complexity(layered_network(5, [10, 10, 3], 2), weight=weight)


def _chain(n: int) -> Network:
    neurons = [Neuron(0, "input")] + [Neuron(i, "hidden") for i in range(1, n - 1)] + [Neuron(n - 1, "output")]
    return Network(neurons, [Connection(i, i + 1, 1.0, True, i) for i in range(n - 1)])


def test_a_c_n_that_float64_cannot_resolve_is_refused_not_returned():
    """A feed-forward covariance has |COV| = 1 exactly; large weights on a deep graph make float64 lose that (a
    10-neuron chain: 1.4 % off at weight 7, against an exact reference) and the C_N with it: refused, naming
    the weight. Where float64 holds (weight 2.5, well below the first refusal at 3.3), the value stands."""
    chain = _chain(10)
    assert math.isfinite(cx.network_complexity(chain, weight=2.5))
    with pytest.raises(cx.ComplexityError, match="at weight 7 this network's covariance is too ill-conditioned"):
        cx.network_complexity(chain, weight=7.0)


def test_a_network_too_large_for_memory_is_a_clean_error(tmp_path, monkeypatch):
    path = tmp_path / "big.json"
    layered_network(5, [40, 30], 2).save(path)

    def too_big(self):
        raise MemoryError

    monkeypatch.setattr(Network, "adjacency", too_big)
    out = CliRunner().invoke(main, ["complexity", str(path)])
    assert out.exit_code == 1 and "77 neurons: the 77 x 77 covariance" in out.output and "Traceback" not in out.output


def test_a_sampled_c_n_that_sampled_nothing_says_it_is_exact(tmp_path):
    path = tmp_path / "chain6.json"
    _chain(6).save(path)  # at most 20 subsets of a size, fewer than the samples asked for
    out = CliRunner().invoke(main, ["complexity", str(path), "--method", "sampled", "--samples", "50"])
    assert out.exit_code == 0 and "so every one was computed: exact" in out.output and "+/-" not in out.output
    out = CliRunner().invoke(main, ["complexity", str(path), "--method", "sampled", "--samples", "10"])
    assert out.exit_code == 0 and "+/-" in out.output


def test_the_complexity_command_refuses_what_the_library_refuses(tmp_path):
    """`ncframe complexity` printed an inaccurate C_N labelled "(exact)" where network_complexity refuses."""
    path = tmp_path / "chain12.json"
    _chain(12).save(path)
    refused = CliRunner().invoke(main, ["complexity", str(path), "--weight", "5"])
    assert refused.exit_code == 1 and "too ill-conditioned for float64" in refused.output, refused.output
    assert str(path) in refused.output and "C_N" not in refused.output.split("ill-conditioned")[0]
    fine = CliRunner().invoke(main, ["complexity", str(path), "--weight", "2.5", "--json"])
    assert fine.exit_code == 0
    assert json.loads(fine.output)["complexity"] == pytest.approx(cx.network_complexity(_chain(12), weight=2.5))


def test_a_neuron_without_connections_multiplies_c_n_by_n_plus_2_over_n_plus_1():
    """Why every default growth step raises C_N (docs/growth.md): each neuron brings its own noise source, and C_N
    grows with the number of neurons even for one connected to nothing."""
    from ncframe.topologies import load_topology

    start = load_topology("start")
    n = len(start.neurons)
    lonely = Network(list(start.neurons) + [Neuron(start.next_neuron_id(), "hidden")], list(start.connections))
    before, after = cx.network_complexity(start), cx.network_complexity(lonely)
    assert before == pytest.approx(2.7817590690, abs=1e-9)
    assert after == pytest.approx(before * (n + 2) / (n + 1), rel=1e-12)
