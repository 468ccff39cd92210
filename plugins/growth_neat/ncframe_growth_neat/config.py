"""NEAT's settings: defaults from Stanley and Miikkulainen (2002), each checked on construction.

The settings are a flat mapping (a TOML table in a pipeline file, keyword arguments in
Python). Unknown keys and malformed values raise :class:`ncframe.errors.ConfigError`
naming the key, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import ncframe
from ncframe.errors import ConfigError, NetworkError

from .dense import supports


@dataclass(frozen=True)
class NeatConfig:
    """Every NEAT parameter; see docs/neat.md for what each one does."""

    # population and speciation
    population: int = 150
    excess_coefficient: float = 1.0  # c1
    disjoint_coefficient: float = 1.0  # c2
    weight_coefficient: float = 0.4  # c3
    compatibility_threshold: float = 3.0  # delta_t
    small_genome_size: int = 20  # N = 1 when both genomes have fewer genes than this
    representative: str = "random"  # or "champion": which member represents a species next generation
    # selection
    survival_threshold: float = 0.2
    elitism_min_species_size: int = 6  # champion copied when a species has at least this many (> 5)
    stagnation: int = 15
    # 0: a stagnant species gets no offspring (the paper); > 0: its members' fitness is multiplied by
    # this before sharing, as NEAT's reference code does (0.01, Species::adjust_fitness)
    stagnation_penalty: float = 0.01
    population_stagnation: int = 20  # generations without a population record before the refocus below (0: never)
    # what the top two species breed after population stagnation: "top_two" (ordinary reproduction)
    # or "super_champions" (NEAT's reference code, Population::epoch: all offspring from each one's champion)
    refocus: str = "super_champions"
    interspecies_mating: float = 0.001
    mutation_only: float = 0.25
    disabled_stays_disabled: float = 0.75
    mate_average: float = 0.4  # crossovers averaging matching weights (NEAT's code: mate_multipoint_avg_prob)
    mate_only: float = 0.2  # crossovers that are not mutated afterwards (NEAT's code: mate_only_prob)
    # NEAT's reference code (Species::reproduce): a species with one parent breeds by mutation only,
    # and a crossover of a genome with itself (or an identical one) is always mutated
    reference_mating: bool = True
    # NEAT 1.2.1's mate_multipoint: a gene disabled in the parent it is copied from stays disabled
    # (the paper: disabled with p disabled_stays_disabled if disabled in either parent)
    reference_disabling: bool = False
    # mutation
    weight_mutation: float = 0.9  # NEAT's code (mutate_link_weights_prob), with structural_excludes_weights
    weight_perturb: float = 0.9
    weight_perturb_power: float = 2.5
    weight_replace_range: float = 2.5
    weight_init_range: float = 1.0
    new_connection_range: float = 1.0  # add-connection weight uniform in +- this (NEAT's code: 1.0)
    weight_bound: float = 8.0
    # "paper": every gene perturbed (p weight_perturb) or replaced; "reference": NEAT 1.2.1's
    # Genome::mutate_link_weights (severe half the time, the newest fifth of the genes mutated harder)
    weight_mutation_scheme: str = "paper"
    add_node: float = 0.03
    add_connection: float = 0.05
    add_connection_attempts: int = 20
    add_node_splits_bias: bool = False  # NEAT's code never splits a connection from a bias input
    # NEAT's original code (Genome::mutate_add_node before its 7/2/01 change): a genome of fewer genes than
    # this splits its oldest links most, "to avoid a chaining effect"; 0: always a uniform choice (NEAT 1.2.1)
    add_node_older_below: int = 15
    structural_excludes_weights: bool = True  # NEAT's code: a structural mutation gets no weight mutation
    # node biases: NEAT uses a bias input instead; "auto": evolve them only when the task has no
    # input labelled "bias" (racecar), keep them 0 when it has one (xor)
    evolve_bias: bool | str = "auto"
    bias_mutation: float = 0.8
    # activations; "auto": neat_sigmoid when the task has a bias input (NEAT's setting, xor),
    # else tanh (what ncframe's racecar networks use)
    activation: str = "auto"
    output_activation: str = ""  # empty: same as ``activation``
    # stopping
    stop_when_solved: bool = True
    fitness_threshold: float = math.inf
    max_generations: int = 0  # 0: no limit besides max_evaluations
    final_episodes: int = 1
    # evaluation
    batch_mode: str = "dense"  # or "union", "composite", "per_topology" (see evaluation.py)
    # complexity-guided structural mutation
    complexity_guided: bool = False
    complexity_attempts: int = 5
    complexity_weight: float = 0.0  # 0: the complexity module's default constant weight

    @classmethod
    def from_mapping(cls, settings: Mapping[str, Any]) -> NeatConfig:
        """Check ``settings`` key by key and return the config; errors name the offending key."""
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(settings) - set(known))
        if unknown:
            raise ConfigError(
                f"unknown NEAT setting(s) {', '.join(map(repr, unknown))}; known settings: {', '.join(sorted(known))}"
            )
        values: dict[str, Any] = {}
        for name, value in settings.items():
            default = known[name].default
            if name == "evolve_bias" and value == "auto":
                values[name] = value
                continue
            values[name] = _coerce(name, value, bool if name == "evolve_bias" else type(default))
            _CHECKS.get(name, lambda _n, _v: None)(name, values[name])
        config = cls(**values)
        config._check_activations()
        if config.complexity_guided:
            try:
                import ncframe.complexity  # noqa: F401
            except ImportError:
                raise ConfigError(
                    "complexity_guided = true needs ncframe.complexity, which this ncframe does not have; "
                    "upgrade ncframe or set complexity_guided = false"
                ) from None
        return config

    def settings(self) -> dict[str, Any]:
        """The resolved settings (JSON-friendly: an infinite threshold becomes null)."""
        out = asdict(self)
        if math.isinf(out["fitness_threshold"]):
            out["fitness_threshold"] = None
        return out

    @property
    def output_activation_name(self) -> str:
        return self.output_activation or self.activation

    def resolve(self, input_labels: tuple[str, ...] | list[str]) -> NeatConfig:
        """The config with every ``"auto"`` decided for a task with these input labels."""
        has_bias_input = "bias" in tuple(input_labels)
        activation = self.activation
        if activation == "auto":
            activation = "neat_sigmoid" if has_bias_input else "tanh"
        evolve_bias = self.evolve_bias
        if evolve_bias == "auto":
            evolve_bias = not has_bias_input
        batch_mode = self.batch_mode
        if batch_mode == "dense" and not supports(activation, self.output_activation or activation):
            batch_mode = "union"  # an activation only ncframe knows: go through compiled networks
        return replace(self, activation=activation, evolve_bias=bool(evolve_bias), batch_mode=batch_mode)

    def _check_activations(self) -> None:
        for key in ("activation", "output_activation"):
            name = getattr(self, key)
            if (key == "output_activation" and not name) or (key == "activation" and name == "auto"):
                continue
            try:  # the public way to ask whether ncframe knows an activation
                ncframe.Network(
                    (ncframe.Neuron(0, "input"), ncframe.Neuron(1, "output", activation=name)), ()
                )
            except NetworkError as exc:
                raise ConfigError(f"NEAT setting {key!r}: {exc}") from None


def _coerce(name: str, value: Any, kind: type) -> Any:
    if kind is bool:
        if not isinstance(value, bool):
            choices = "true, false or \"auto\"" if name == "evolve_bias" else "true or false"
            raise ConfigError(f"NEAT setting {name!r} must be {choices}, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"NEAT setting {name!r} must be an integer, got {value!r}")
        return int(value)
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
            raise ConfigError(f"NEAT setting {name!r} must be a number, got {value!r}")
        if math.isinf(value) and name != "fitness_threshold":  # inf there means "never stop early"
            raise ConfigError(f"NEAT setting {name!r} must be a finite number, got {value!r}")
        return float(value)
    if not isinstance(value, str):
        raise ConfigError(f"NEAT setting {name!r} must be a string, got {value!r}")
    return value


def _probability(name: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise ConfigError(f"NEAT setting {name!r} is a probability and must lie in [0, 1], got {value!r}")


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ConfigError(f"NEAT setting {name!r} must be positive, got {value!r}")


def _non_negative(name: str, value: float) -> None:
    if not value >= 0:
        raise ConfigError(f"NEAT setting {name!r} must not be negative, got {value!r}")


def _at_least(minimum: int) -> Callable[[str, int], None]:
    def check(name: str, value: int) -> None:
        if value < minimum:
            raise ConfigError(f"NEAT setting {name!r} must be at least {minimum}, got {value!r}")

    return check


def _at_most(maximum: int) -> Callable[[str, int], None]:
    def check(name: str, value: int) -> None:
        if value > maximum:
            raise ConfigError(f"NEAT setting {name!r} must be at most {maximum}, got {value!r}")

    return check


def _one_of(*choices: str) -> Callable[[str, str], None]:
    def check(name: str, value: str) -> None:
        if value not in choices:
            raise ConfigError(f"NEAT setting {name!r} must be one of {', '.join(map(repr, choices))}, got {value!r}")

    return check


def _threshold(name: str, value: float) -> None:
    if math.isnan(value):
        raise ConfigError(f"NEAT setting {name!r} must be a number")


_CHECKS: dict[str, Callable[[str, Any], None]] = {
    "population": _at_least(2),
    "excess_coefficient": _non_negative,
    "disjoint_coefficient": _non_negative,
    "weight_coefficient": _non_negative,
    "compatibility_threshold": _positive,
    "small_genome_size": _at_least(0),
    "survival_threshold": lambda n, v: (_probability(n, v), _positive(n, v)),
    "elitism_min_species_size": _at_least(1),
    "stagnation": _at_least(1),
    "stagnation_penalty": lambda n, v: (_probability(n, v)),
    "refocus": _one_of("top_two", "super_champions"),
    "weight_mutation_scheme": _one_of("paper", "reference"),
    "population_stagnation": _at_least(0),
    "add_node_older_below": _at_least(0),
    "interspecies_mating": _probability,
    "mutation_only": _probability,
    "disabled_stays_disabled": _probability,
    "mate_average": _probability,
    "mate_only": _probability,
    "weight_mutation": _probability,
    "weight_perturb": _probability,
    "weight_perturb_power": _non_negative,
    "weight_replace_range": _non_negative,
    "weight_init_range": _non_negative,
    "new_connection_range": _non_negative,
    "weight_bound": _positive,
    "add_node": _probability,
    "add_connection": _probability,
    "add_connection_attempts": lambda n, v: (_at_least(1)(n, v), _at_most(10_000)(n, v)),
    "bias_mutation": _probability,
    "fitness_threshold": _threshold,
    "max_generations": _at_least(0),
    "final_episodes": _at_least(0),
    "batch_mode": _one_of("dense", "union", "composite", "per_topology"),
    "representative": _one_of("random", "champion"),
    "complexity_attempts": _at_least(1),
    "complexity_weight": _non_negative,
}
