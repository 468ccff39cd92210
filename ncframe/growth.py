"""Shared growth operators: the structural additions every growth strategy is built from.

Public API (third-party strategies use it exactly like the bundled ones):

* :func:`split_connection` replaces a connection ``s -> t`` by a new hidden neuron ``h``
  with connections ``s -> h`` and ``h -> t`` (the paper: "some of the connections of the
  original starting network should be replaced by new connections to and from new neurons").
* :func:`add_connection` adds a connection between two existing neurons.
* :func:`add_neuron` adds a hidden neuron with given inputs and outputs.
* ``random_*`` variants pick the place (and draw the new weights) from a caller's
  ``numpy.random.Generator``; :class:`GrowthSettings` / :func:`random_step` draw and apply
  a whole growth step of random size, which is what the ``random`` and ``complexity``
  strategies share.

Conventions (documented in ``docs/growth.md``):

* Networks are immutable; every operator returns a new, validated :class:`Network` whose
  inputs and outputs are unchanged and whose existing weights and biases are kept.
* A split *disables* the original connection (NEAT style, so its innovation id stays in
  the history) and carries its weight: ``s -> h`` gets weight ``1.0`` and ``h -> t`` gets
  the old weight, with the new neuron's bias ``0``. Near the origin ``tanh`` is the
  identity, so the grown network computes almost what the old one did and the GA's warm
  start does not begin from scratch.
* Every other new weight is drawn from ``Normal(0, weight_sd)`` (``weight_sd`` = 0.1 by
  default: small, so new structure barely disturbs a trained controller); new biases are 0.
* New neurons get ``network.next_neuron_id()``, new connections fresh innovation ids from
  ``network.next_innovation()`` upwards.
* Where connections may go: sources are inputs and hidden neurons, targets are hidden
  neurons and outputs; in a feed-forward network a connection that would close a cycle is
  never a candidate. In a recurrent network (``feed_forward=False``) outputs may also be
  sources and cycles (self-loops included) are allowed. Pairs that already exist, enabled
  or disabled, are never added again.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from .activations import ACTIVATIONS
from .errors import ConfigError, NetworkError
from .network import Connection, Network, Neuron

DEFAULT_WEIGHT_SD = 0.1
"""Standard deviation of the normal distribution new weights are drawn from."""

Operation = dict[str, Any]
"""A JSON-serialisable description of one applied operator (``{"op": "split_connection", ...}``)."""


# ------------------------------------------------------------------ graph helpers
def _reachable(edges: dict[int, list[int]], start: Iterable[int]) -> set[int]:
    seen = set(start)
    stack = list(seen)
    while stack:
        for nxt in edges[stack.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                stack.append(nxt)
    return seen


def _edges(network: Network, *, forward: bool) -> dict[int, list[int]]:
    edges: dict[int, list[int]] = {i: [] for i in network.neuron_ids}
    for c in network.enabled_connections:
        a, b = (c.source, c.target) if forward else (c.target, c.source)
        edges[a].append(b)
    return edges


def descendants(network: Network, sources: Iterable[int]) -> set[int]:
    """Neurons reachable from ``sources`` along enabled connections (``sources`` included)."""
    return _reachable(_edges(network, forward=True), sources)


def ancestors(network: Network, targets: Iterable[int]) -> set[int]:
    """Neurons from which some of ``targets`` can be reached (``targets`` included)."""
    return _reachable(_edges(network, forward=False), targets)


def source_candidates(network: Network) -> list[int]:
    """Neurons a new connection may start from (inputs and hidden; outputs too if recurrent)."""
    kinds = ("input", "hidden") if network.feed_forward else ("input", "hidden", "output")
    return [n.id for n in network.neurons if n.kind in kinds]


def target_candidates(network: Network) -> list[int]:
    """Neurons a new connection may end at (hidden and outputs)."""
    return [n.id for n in network.neurons if n.kind in ("hidden", "output")]


def split_candidates(network: Network) -> list[Connection]:
    """Connections :func:`split_connection` may replace: every enabled one, in network order."""
    return network.enabled_connections


def connection_candidates(network: Network) -> list[tuple[int, int]]:
    """Every ``(source, target)`` pair :func:`add_connection` would accept, in a fixed order."""
    existing = {(c.source, c.target) for c in network.connections}
    targets = target_candidates(network)
    out: list[tuple[int, int]] = []
    for s in source_candidates(network):
        # In a feed-forward network s -> t closes a cycle iff t already reaches s.
        blocked = ancestors(network, [s]) if network.feed_forward else set()
        for t in targets:
            if (s, t) in existing or t in blocked:
                continue
            if s == t and network.feed_forward:
                continue
            out.append((s, t))
    return out


def neuron_target_candidates(network: Network, sources: Sequence[int]) -> list[int]:
    """Targets a new neuron fed by ``sources`` may project to without closing a cycle."""
    targets = target_candidates(network)
    if not network.feed_forward:
        return targets
    blocked = ancestors(network, sources)
    return [t for t in targets if t not in blocked]


# --------------------------------------------------------------------- operators
def _rebuild(network: Network, neurons: Sequence[Neuron], connections: Sequence[Connection]) -> Network:
    return Network(tuple(neurons), tuple(connections), feed_forward=network.feed_forward, metadata=network.metadata)


def _find_connection(network: Network, connection: Connection | tuple[int, int]) -> int:
    pair = (connection.source, connection.target) if isinstance(connection, Connection) else tuple(connection)
    for i, c in enumerate(network.connections):
        if (c.source, c.target) == pair:
            return i
    raise NetworkError(f"no connection {pair[0]}->{pair[1]} in this network")


def split_connection(
    network: Network,
    connection: Connection | tuple[int, int],
    *,
    activation: str = "tanh",
    in_weight: float = 1.0,
) -> tuple[Network, Operation]:
    """Replace enabled ``s -> t`` by a new neuron ``h``: disable it, add ``s -> h`` and ``h -> t``.

    ``s -> h`` gets ``in_weight`` (1.0), ``h -> t`` the old weight, ``h`` bias 0: the old
    signal path is carried through the new neuron instead of being thrown away.
    """
    i = _find_connection(network, connection)
    old = network.connections[i]
    if not old.enabled:
        raise NetworkError(f"connection {old.source}->{old.target} is disabled; only enabled ones can be split")
    h = network.next_neuron_id()
    inn = network.next_innovation()
    connections = list(network.connections)
    connections[i] = replace(old, enabled=False)
    connections.append(Connection(old.source, h, float(in_weight), True, inn))
    connections.append(Connection(h, old.target, float(old.weight), True, inn + 1))
    neurons = list(network.neurons) + [Neuron(h, "hidden", 0.0, activation)]
    grown = _rebuild(network, neurons, connections)
    return grown, {
        "op": "split_connection",
        "source": int(old.source),
        "target": int(old.target),
        "neuron": int(h),
        "innovations": [int(inn), int(inn + 1)],
    }


def add_connection(network: Network, source: int, target: int, *, weight: float) -> tuple[Network, Operation]:
    """Add ``source -> target`` with ``weight``; refuses pairs :func:`connection_candidates` excludes."""
    if (source, target) not in set(connection_candidates(network)):
        raise NetworkError(
            f"cannot add connection {source}->{target}: it exists already, runs from an output or into an "
            f"input, or would close a cycle in a feed-forward network"
        )
    inn = network.next_innovation()
    grown = _rebuild(
        network, network.neurons, list(network.connections) + [Connection(source, target, float(weight), True, inn)]
    )
    return grown, {
        "op": "add_connection",
        "source": int(source),
        "target": int(target),
        "weight": float(weight),
        "innovation": int(inn),
    }


def add_neuron(
    network: Network,
    sources: Sequence[int],
    targets: Sequence[int],
    *,
    weights_in: Sequence[float],
    weights_out: Sequence[float],
    bias: float = 0.0,
    activation: str = "tanh",
) -> tuple[Network, Operation]:
    """Add a hidden neuron fed by ``sources`` and feeding ``targets`` with the given weights."""
    sources, targets = [int(s) for s in sources], [int(t) for t in targets]
    if not sources or not targets:
        raise NetworkError("a new neuron needs at least one source and one target")
    if len(weights_in) != len(sources) or len(weights_out) != len(targets):
        raise NetworkError("add_neuron: give one weight per source and one per target")
    bad_sources = sorted(set(sources) - set(source_candidates(network)))
    bad_targets = sorted(set(targets) - set(neuron_target_candidates(network, sources)))
    if bad_sources or bad_targets or len(set(sources)) != len(sources) or len(set(targets)) != len(targets):
        raise NetworkError(
            f"add_neuron: invalid sources {bad_sources} or targets {bad_targets} (duplicates, outputs as sources, "
            f"inputs as targets, or a cycle in a feed-forward network)"
        )
    h = network.next_neuron_id()
    inn = network.next_innovation()
    new = [Connection(s, h, float(w), True, inn + k) for k, (s, w) in enumerate(zip(sources, weights_in))]
    inn2 = inn + len(new)
    new += [Connection(h, t, float(w), True, inn2 + k) for k, (t, w) in enumerate(zip(targets, weights_out))]
    neurons = list(network.neurons) + [Neuron(h, "hidden", float(bias), activation)]
    grown = _rebuild(network, neurons, list(network.connections) + new)
    return grown, {
        "op": "add_neuron",
        "neuron": int(h),
        "sources": sources,
        "targets": targets,
        "innovations": [int(c.innovation) for c in new],
    }


# ------------------------------------------------------------- random operators
def random_split(
    network: Network, rng: np.random.Generator, *, activation: str = "tanh"
) -> tuple[Network, Operation] | None:
    """Split one enabled connection chosen uniformly; ``None`` when there is none."""
    candidates = split_candidates(network)
    if not candidates:
        return None
    return split_connection(network, candidates[int(rng.integers(len(candidates)))], activation=activation)


def random_connection(
    network: Network, rng: np.random.Generator, *, weight_sd: float = DEFAULT_WEIGHT_SD
) -> tuple[Network, Operation] | None:
    """Add one connection at a uniformly chosen valid place; ``None`` when none is left."""
    candidates = connection_candidates(network)
    if not candidates:
        return None
    s, t = candidates[int(rng.integers(len(candidates)))]
    return add_connection(network, s, t, weight=float(rng.normal(0.0, weight_sd)))


def random_neuron(
    network: Network,
    rng: np.random.Generator,
    *,
    fan_in: int = 1,
    fan_out: int = 1,
    weight_sd: float = DEFAULT_WEIGHT_SD,
    activation: str = "tanh",
) -> tuple[Network, Operation] | None:
    """Add a neuron with ``fan_in`` random sources and ``fan_out`` random targets (capped at what exists)."""
    pool = source_candidates(network)
    if not pool:
        return None
    k = min(fan_in, len(pool))
    sources = sorted(int(pool[i]) for i in rng.choice(len(pool), size=k, replace=False))
    targets_pool = neuron_target_candidates(network, sources)
    if not targets_pool:
        return None
    m = min(fan_out, len(targets_pool))
    targets = sorted(int(targets_pool[i]) for i in rng.choice(len(targets_pool), size=m, replace=False))
    return add_neuron(
        network,
        sources,
        targets,
        weights_in=rng.normal(0.0, weight_sd, size=k).tolist(),
        weights_out=rng.normal(0.0, weight_sd, size=m).tolist(),
        activation=activation,
    )


# ------------------------------------------------------------ a whole growth step
def setting_error(strategy: str, key: str, problem: str) -> ConfigError:
    """A :class:`ConfigError` that names the strategy and the offending setting."""
    return ConfigError(f"growth strategy {strategy!r}: setting {key!r} {problem}")


def check_int(strategy: str, key: str, value: Any, minimum: int) -> int:
    """``value`` as an int >= ``minimum``, or a ConfigError naming ``key``."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < minimum:
        raise setting_error(strategy, key, f"must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_float(strategy: str, key: str, value: Any, minimum: float = 0.0) -> float:
    """``value`` as a finite float >= ``minimum``, or a ConfigError naming ``key``."""
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, bool):
        raise setting_error(strategy, key, f"must be a number, got {value!r}")
    if not math.isfinite(float(value)) or float(value) < minimum:
        raise setting_error(strategy, key, f"must be a finite number >= {minimum}, got {value!r}")
    return float(value)


def refuse_unknown(strategy: str, rest: Mapping[str, Any], known: Iterable[str]) -> None:
    """Raise a ConfigError listing ``rest``'s keys (settings nobody consumed) and the known ones."""
    if rest:
        raise ConfigError(
            f"growth strategy {strategy!r}: unknown setting(s) {sorted(rest)}; known: {', '.join(known)}"
        )


@dataclass(frozen=True)
class ComplexityMeasure:
    """The C_N convention a strategy measures with: the constant weight and the method.

    Checked once on construction, so a bad weight or method is refused when the strategy is
    configured, not in the middle of a lineage.
    """

    weight: float
    method: str

    KEYS = ("weight", "method")

    @classmethod
    def pop_from(cls, rest: dict[str, Any], *, strategy: str) -> ComplexityMeasure:
        """Take ``weight`` and ``method`` out of ``rest`` (defaults: ncframe.complexity's) and check them."""
        from .complexity import DEFAULT_WEIGHT, network_complexity
        from .errors import NcframeError
        from .network import layered_network

        weight = check_float(strategy, "weight", rest.pop("weight", DEFAULT_WEIGHT))
        if weight == 0:
            raise setting_error(strategy, "weight", "must be positive: with weight 0 every network has C_N = 0")
        method = rest.pop("method", "auto")
        try:
            network_complexity(layered_network(2, [], 1), weight=weight, method=method)
        except (NcframeError, ValueError, TypeError) as exc:
            key = "method" if "method" in str(exc) else "weight"
            raise setting_error(strategy, key, f"was refused by ncframe.complexity: {exc}") from None
        return cls(weight, method)

    def __call__(self, network: Network) -> float:
        """C_N of ``network`` in nats under this convention."""
        from .complexity import network_complexity

        return float(network_complexity(network, weight=self.weight, method=self.method))

    def as_dict(self) -> dict[str, Any]:
        return {"weight": self.weight, "method": self.method}


@dataclass(frozen=True)
class GrowthPlan:
    """How many of each addition one step makes (drawn by :meth:`GrowthSettings.draw`)."""

    replacements: int
    new_neurons: int
    new_connections: int

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass(frozen=True)
class GrowthSettings:
    """The bounds of one random growth step, shared by the ``random`` and ``complexity`` strategies.

    Each count is drawn uniformly from ``[min_*, max_*]`` (both ends included): connections
    replaced by a neuron (split), extra neurons with ``min_fan..max_fan`` random inputs and
    as many random outputs, extra connections between existing neurons.
    """

    min_replacements: int = 1
    max_replacements: int = 2
    min_new_neurons: int = 0
    max_new_neurons: int = 1
    min_new_connections: int = 0
    max_new_connections: int = 2
    min_fan: int = 1
    max_fan: int = 2
    weight_sd: float = DEFAULT_WEIGHT_SD
    activation: str = "tanh"

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(cls.__dataclass_fields__)

    @classmethod
    def from_settings(cls, settings: Mapping[str, Any], *, strategy: str) -> tuple[GrowthSettings, dict[str, Any]]:
        """Validate the keys this class owns; return it and the settings left for the strategy."""
        mine = {k: v for k, v in settings.items() if k in cls.__dataclass_fields__}
        rest = {k: v for k, v in settings.items() if k not in cls.__dataclass_fields__}
        merged = {**asdict(cls()), **mine}
        for key in cls.keys():
            if key in ("weight_sd", "activation"):
                continue
            check_int(strategy, key, merged[key], 1 if key in ("min_fan", "max_fan") else 0)
        for what in ("replacements", "new_neurons", "new_connections", "fan"):
            lo, hi = merged[f"min_{what}"], merged[f"max_{what}"]
            if lo > hi:
                raise setting_error(strategy, f"min_{what}", f"({lo}) must not exceed 'max_{what}' ({hi})")
        if merged["max_replacements"] + merged["max_new_neurons"] + merged["max_new_connections"] < 1:
            raise setting_error(
                strategy, "max_replacements", "and 'max_new_neurons', 'max_new_connections' are all 0: "
                "a step could never add anything; raise one of them"
            )
        merged["weight_sd"] = check_float(strategy, "weight_sd", merged["weight_sd"])
        if merged["activation"] not in ACTIVATIONS or merged["activation"] == "identity":
            known = ", ".join(sorted(a for a in ACTIVATIONS if a != "identity"))
            raise setting_error(strategy, "activation", f"must be one of {known}, got {merged['activation']!r}")
        return cls(**merged), rest

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def draw(self, rng: np.random.Generator) -> GrowthPlan:
        """Draw the numbers of each addition for one step."""
        return GrowthPlan(
            int(rng.integers(self.min_replacements, self.max_replacements + 1)),
            int(rng.integers(self.min_new_neurons, self.max_new_neurons + 1)),
            int(rng.integers(self.min_new_connections, self.max_new_connections + 1)),
        )


def apply_plan(
    network: Network, plan: GrowthPlan, settings: GrowthSettings, rng: np.random.Generator
) -> tuple[Network, list[Operation]]:
    """Apply ``plan`` at random places: splits first (distinct original connections), then neurons, then connections.

    Additions that have no valid place left are skipped and recorded as
    ``{"op": ..., "skipped": true}``, so the record always says what was asked for.
    """
    ops: list[Operation] = []
    originals = split_candidates(network)
    picks = rng.choice(len(originals), size=min(plan.replacements, len(originals)), replace=False)
    for i in sorted(int(p) for p in picks):
        network, op = split_connection(network, originals[i], activation=settings.activation)
        ops.append(op)
    ops += [{"op": "split_connection", "skipped": True}] * (plan.replacements - len(picks))
    for _ in range(plan.new_neurons):
        fan_in = int(rng.integers(settings.min_fan, settings.max_fan + 1))
        fan_out = int(rng.integers(settings.min_fan, settings.max_fan + 1))
        done = random_neuron(
            network, rng, fan_in=fan_in, fan_out=fan_out, weight_sd=settings.weight_sd, activation=settings.activation
        )
        if done is None:
            ops.append({"op": "add_neuron", "skipped": True})
        else:
            network, op = done
            ops.append(op)
    for _ in range(plan.new_connections):
        done = random_connection(network, rng, weight_sd=settings.weight_sd)
        if done is None:
            ops.append({"op": "add_connection", "skipped": True})
        else:
            network, op = done
            ops.append(op)
    return network, ops


def random_step(
    network: Network, settings: GrowthSettings, rng: np.random.Generator
) -> tuple[Network, list[Operation], GrowthPlan]:
    """Draw a plan and apply it: one step of the paper's randomised growth."""
    plan = settings.draw(rng)
    grown, ops = apply_plan(network, plan, settings, rng)
    return grown, ops, plan


def topology_summary(network: Network) -> dict[str, int]:
    """Counts recorded per step: hidden neurons, enabled connections, all connections."""
    return {
        "hidden_neurons": len(network.hidden),
        "connections": len(network.enabled_connections),
        "connections_total": len(network.connections),
    }


def same_topology(a: Network, b: Network) -> bool:
    """True when ``a`` and ``b`` have the same neurons and the same enabled connection pairs."""
    pairs = lambda n: sorted((c.source, c.target) for c in n.enabled_connections)  # noqa: E731
    return a.neuron_ids == b.neuron_ids and pairs(a) == pairs(b)


__all__ = [
    "DEFAULT_WEIGHT_SD",
    "GrowthPlan",
    "GrowthSettings",
    "ComplexityMeasure",
    "Operation",
    "add_connection",
    "add_neuron",
    "ancestors",
    "apply_plan",
    "check_float",
    "check_int",
    "connection_candidates",
    "descendants",
    "neuron_target_candidates",
    "random_connection",
    "random_neuron",
    "random_split",
    "random_step",
    "refuse_unknown",
    "same_topology",
    "setting_error",
    "source_candidates",
    "split_candidates",
    "split_connection",
    "target_candidates",
    "topology_summary",
]
