"""The public interfaces plugins implement: simulators, trainers, growth strategies, executors.

Each is a small abstract class with a tiny verb set. Plugins register *classes*; ncframe
constructs them with keyword settings (from a pipeline file or the CLI), so constructors
must validate their settings and raise :class:`ncframe.errors.ConfigError` naming the key.
Randomness comes only from the ``seed``/``rng`` arguments: no global RNG anywhere.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from .errors import ConfigError, SimulationError
from .network import Network

SeedLike = int | np.random.SeedSequence


def as_seed_sequence(seed: SeedLike) -> np.random.SeedSequence:
    """Accept an int or a SeedSequence; everything random in ncframe starts here."""
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
        return np.random.SeedSequence(int(seed))
    raise TypeError(f"seed must be a non-negative int or numpy.random.SeedSequence, got {seed!r}")


def derive_seed(root: np.random.SeedSequence, *key: int) -> np.random.SeedSequence:
    """The child of ``root`` at ``key``: a pure function of (root, key). ``root.spawn`` counts its calls on the
    object, so a trainer that spawns from the seed it was given would draw other numbers if called twice with it."""
    return np.random.SeedSequence(root.entropy, spawn_key=tuple(root.spawn_key) + tuple(key))


# --------------------------------------------------------------------- simulators
@runtime_checkable
class Policy(Protocol):
    """A batch of controllers. ``act`` maps observations of individuals ``rows`` to outputs.

    Observations are ``(k, n_inputs)`` (one per individual) or ``(k, batch, n_inputs)`` when a
    task shows each individual several independent inputs at once (XOR's four patterns);
    outputs have the same leading shape with ``n_outputs`` last. ``rows=None`` means all
    individuals in order. Simulators may pass views of buffers they reuse for the next call
    (the racecar evaluator does): copy ``observations`` or ``rows`` to keep them, and return an
    array of your own.
    """

    size: int
    n_inputs: int
    n_outputs: int

    def act(self, observations: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray: ...


@dataclass
class Evaluation:
    """What a simulator returns for a batch: one fitness per individual plus per-episode details.

    ``details`` maps a column name to an array of length ``len(fitness)`` (e.g. racecar's
    sections, laps, time, reason). ``trajectories`` holds, when recording was asked for, one
    mapping of column -> array per individual.
    """

    fitness: np.ndarray
    details: dict[str, np.ndarray] = field(default_factory=dict)
    trajectories: list[dict[str, np.ndarray]] | None = None

    def row(self, i: int) -> dict[str, Any]:
        """Individual ``i``'s fitness and details as plain Python values."""
        out: dict[str, Any] = {"fitness": float(self.fitness[i])}
        for key, values in self.details.items():
            value = values[i]
            if isinstance(value, np.ndarray):
                out[key] = value.tolist()
            else:
                out[key] = value.item() if isinstance(value, np.generic) else value
        return out


def _result_error(message: str) -> SimulationError:
    """An error about what a simulator returned: its caller (a trainer or evolver plugin that called
    check_fitness) is not the culprit, so no "raised by a call from plugin code" frame is shown for it."""
    exc = SimulationError(message)
    exc.about_result = True  # read by ncframe.errors.plugin_frame
    return exc


def _some(indices: list[int], limit: int = 10) -> str:
    return str(indices) if len(indices) <= limit else f"{indices[:limit]} and {len(indices) - limit} more"


def check_fitness(simulator: "Simulator", evaluation: Evaluation, size: int) -> np.ndarray:
    """Refuse an evaluation whose fitness would silently corrupt selection; returns it as floats.

    Trainers and evolvers call this on every batch: wrong length or non-finite values name
    the simulator and the individuals, and a detail that is not one value per individual names
    its key (found here, not after a whole training when the results are written).
    """
    if not isinstance(evaluation, Evaluation):
        raise _result_error(
            f"simulator {simulator.name!r}: evaluate returned a {type(evaluation).__name__}; it must return "
            "ncframe.api.Evaluation(fitness=array of one value per individual, details={...})"
        )
    fitness = np.asarray(evaluation.fitness, dtype=float)
    if fitness.shape != (size,):
        raise _result_error(
            f"simulator {simulator.name!r} returned fitness of shape {fitness.shape} for a batch of {size}; "
            f"expected shape ({size},), one value per individual"
        )
    if not np.isfinite(fitness).all():
        raise _result_error(
            f"simulator {simulator.name!r} returned non-finite fitness for individuals "
            f"{_some(np.flatnonzero(~np.isfinite(fitness)).tolist())}; fitness must be a finite number (a "
            "penalty for an episode that failed, never NaN or inf)"
        )
    if not isinstance(evaluation.details, Mapping):
        raise _result_error(
            f"simulator {simulator.name!r}: Evaluation.details is a {type(evaluation.details).__name__}; it must be "
            "a dict of column name -> array of one value per individual"
        )
    for key, values in evaluation.details.items():
        if not isinstance(key, str):
            raise _result_error(f"simulator {simulator.name!r}: Evaluation.details has the key {key!r}; keys are "
                                  "column names, strings")
        n = _length(values)
        if n != size:
            got = "a single value" if n is None else f"{n} values"
            raise _result_error(
                f"simulator {simulator.name!r}: detail {key!r} holds {got} for a batch of {size}; each detail "
                "must be an array of one value per individual"
            )
    return fitness


def _length(values: Any) -> int | None:
    """How many values a detail holds; None for a single value (a number, a string, a 0-d array)."""
    if isinstance(values, (str, bytes)):
        return None
    try:
        return len(values)
    except TypeError:
        return None


class Simulator(ABC):
    """A task: evaluates a batch of controllers, one episode each.

    ``seeds[i]`` drives every random draw of individual ``i``'s episode, so an individual's
    result does not depend on what else is in the batch.
    """

    name: ClassVar[str]
    description: ClassVar[str] = ""
    n_inputs: ClassVar[int]
    n_outputs: ClassVar[int]
    input_labels: ClassVar[tuple[str, ...]] = ()
    output_labels: ClassVar[tuple[str, ...]] = ()
    #: Settings that change how fast the simulator runs, never a result (a thread count). They are left out of a
    #: run's identity (a pipeline's config hash, ``ncframe run --resume``'s plan), so a resumed run may change them.
    speed_settings: ClassVar[tuple[str, ...]] = ()

    @abstractmethod
    def evaluate(
        self, policy: Policy, *, seeds: Sequence[np.random.SeedSequence], record: bool = False
    ) -> Evaluation:
        """Run one episode per individual of ``policy`` and return their :class:`Evaluation`."""

    def settings(self) -> dict[str, Any]:
        """The resolved settings (recorded in manifests); override to expose them."""
        return {}

    def check_counts(self) -> None:
        """Refuse a simulator without usable ``n_inputs`` / ``n_outputs`` (class attributes, or set in
        ``__init__``), naming them: every network, topology and policy check relies on them."""
        for attr in ("n_inputs", "n_outputs"):
            value = getattr(self, attr, None)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ConfigError(
                    f"simulator {getattr(self, 'name', type(self).__name__)!r} has {attr} = {value!r}; set it (a class "
                    f"attribute, or in __init__) to the task's number of network {attr[2:]}, a positive int"
                )

    def check_network(self, network: Network) -> None:
        """Refuse a network whose inputs/outputs do not fit this task, naming the expected numbers.

        Inputs and outputs are wired by position (document order), so a neuron labelled with the
        task's name for another position is refused: swapped labels would otherwise run silently
        swapped. Labels the task does not use (another tool's names) are left alone.
        """
        if network.n_inputs != self.n_inputs or network.n_outputs != self.n_outputs:
            raise SimulationError(
                f"simulator {self.name!r} needs a network with {self.n_inputs} inputs and "
                f"{self.n_outputs} outputs; this one has {network.n_inputs} inputs and "
                f"{network.n_outputs} outputs"
            )
        for kind, expected in (("input", self.input_labels), ("output", self.output_labels)):
            labels = [n.label for n in network.neurons if n.kind == kind]
            wired = [expected[k] if k < len(expected) else None for k in range(len(labels))]
            wrong = [(k, label) for k, label in enumerate(labels) if label in expected and label != wired[k]]
            if wrong:
                k, label = wrong[0]
                there = repr(wired[k]) if wired[k] else "a value it gives no label"
                raise SimulationError(
                    f"the network's {kind} {k} (in document order) is labelled {label!r}, but simulator "
                    f"{self.name!r} wires its {kind} {k} to {there}; {kind}s are wired by position: order the "
                    f"{kind} neurons as {', '.join(expected)}, or remove their labels"
                )


# ----------------------------------------------------------------------- trainers
@dataclass
class GenerationRecord:
    """One generation of training: fitness statistics and the evaluations spent so far.

    A history numbers its generations with increasing integers (0, 1, 2, ...), each once: every record is one
    row of the stage's ``generations`` table, keyed by it."""

    generation: int
    best: float
    mean: float
    sd: float
    evaluations: int


@dataclass
class TrainingResult:
    """A trained network, its history and its final (re-evaluated) fitness.

    ``network``: the trained :class:`Network` (a trainer keeps the topology; an evolver returns its own).
    ``history``: one :class:`GenerationRecord` per generation, at least one (Fig. 7 and the ``generations``
    table are drawn from it), ``evaluations`` cumulative. ``training_best_fitness``: the best fitness seen
    while training; ``final_fitness``: the trained network's fitness on fresh episodes (the number Table 1
    reports), ``final_evaluation`` those episodes (their details, e.g. the racecar's laps, are stored).
    ``evaluations``: episodes spent, a positive int. ``extra``: anything else, as JSON-compatible values
    (numpy scalars and arrays are converted); it becomes the stage row's ``extra_json``.
    Checked by :func:`check_training_result` wherever ncframe receives one.
    """

    network: Network
    history: list[GenerationRecord]
    training_best_fitness: float
    final_fitness: float
    final_evaluation: Evaluation
    evaluations: int
    extra: dict[str, Any] = field(default_factory=dict)


ProgressCallback = Callable[[GenerationRecord], None]


def check_training_result(result: Any, who: str, *, trained: Network | None = None) -> TrainingResult:
    """Refuse a training result that would fail later, far from its cause; ``who`` names the plugin
    (e.g. "trainer 'es'"). Raises :class:`ncframe.errors.PluginResultError` naming the field.

    ``trained``: the network a trainer was given. Only its weights and biases may change: a trainer that returned
    another topology would be stored, tabled and grown on as the given one."""
    import json

    from .errors import PluginResultError

    def refuse(what: str) -> PluginResultError:
        return PluginResultError(f"{who} returned {what}; see ncframe.api.TrainingResult for each field")

    if not isinstance(result, TrainingResult):
        raise refuse(f"a {type(result).__name__}, not an ncframe.api.TrainingResult")
    if not isinstance(result.network, Network):
        raise refuse(f"a network of type {type(result.network).__name__}, not an ncframe.Network")
    if trained is not None and not same_topology(result.network, trained):
        raise refuse(f"a network of another topology than the one it was given ({len(result.network.neurons)} "
                     f"neurons and {len(result.network.connections)} connections for {len(trained.neurons)} and "
                     f"{len(trained.connections)}, or other ids or wiring): a trainer changes weights and biases only")
    history = result.history
    if not isinstance(history, (list, tuple)) or not history:
        raise refuse("an empty history: give one ncframe.api.GenerationRecord per generation, at least one")
    wrong = [type(h).__name__ for h in history if not isinstance(h, GenerationRecord)]
    if wrong:
        raise refuse(f"a history holding {wrong[0]} items, not ncframe.api.GenerationRecord")
    numbers = [h.generation for h in history]
    if not all(_is_int(g) for g in numbers) or any(
            b <= a for a, b in zip(numbers, numbers[1:])):
        # each is one row of the stage's generations table, keyed by its number
        raise refuse(f"a history whose generation numbers are not increasing integers ({numbers[:6]}"
                     f"{', ...' if len(numbers) > 6 else ''}): number the generations 0, 1, 2, ... once each")
    for h in history:  # every field is a column of the stage's generations table (and Fig. 7)
        for name in ("best", "mean", "sd"):
            value = getattr(h, name)
            if not _is_real(value) or not math.isfinite(value):
                raise refuse(f"generation {h.generation}'s {name}={value!r}: a finite number")
    counts = [h.evaluations for h in history]
    if not all(_is_int(c) and c >= 0 for c in counts) or counts != sorted(counts):
        raise refuse(f"history evaluations {counts[:6]}{', ...' if len(counts) > 6 else ''}: the episodes spent "
                     "so far, cumulative (non-decreasing whole numbers)")
    evaluations = result.evaluations
    whole = (_is_real(evaluations) and math.isfinite(evaluations) and float(evaluations).is_integer() and evaluations > 0)
    if not whole:
        raise refuse(f"evaluations={evaluations!r}: the episodes spent, a positive whole number")
    for name, finite_only in (("final_fitness", True), ("training_best_fitness", False)):
        value = getattr(result, name)
        ok = _is_real(value) and (math.isfinite(value) or (not finite_only and not value > 0))  # NaN/-inf: stored as null; a str is no number
        if not ok:
            raise refuse(f"{name}={value!r}: {'a finite number' if finite_only else 'a number, not +inf'}")
    if not isinstance(result.final_evaluation, Evaluation):
        raise refuse(f"a final_evaluation of type {type(result.final_evaluation).__name__}, not an "
                     "ncframe.api.Evaluation")
    if not isinstance(result.extra, dict):
        raise refuse(f"extra of type {type(result.extra).__name__}, not a dict")
    # both are stored with the stage (extra_json; the details as final_details)
    for label, mapping in (("final_evaluation.details", result.final_evaluation.details), ("extra", result.extra)):
        for key, value in mapping.items():
            try:
                json.dumps(json_compatible(value), allow_nan=True)
            except (TypeError, ValueError) as exc:
                raise refuse(f"{label}[{key!r}] that is not JSON-compatible ({exc})") from None
    return result


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    """A number, not a bool and not a string that reads as one ("4.0")."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def result_settings(settings: Mapping[str, Any], speed_settings: Iterable[str]) -> dict[str, Any]:
    """A simulator's settings less its speed settings (:attr:`Simulator.speed_settings`): what its results depend
    on, and so what identifies a run (config hash, resume plan, same experiment)."""
    speed = set(speed_settings)
    return {key: value for key, value in settings.items() if key not in speed}


def check_settings_reported(component: Any, given: Mapping[str, Any], who: str) -> None:
    """Refuse a component built with settings its ``settings()`` does not report: it may have swallowed a
    misspelt name (``**kwargs``), and a manifest built from ``settings()`` would not say what ran."""
    from .errors import ConfigError

    try:
        reported = component.settings()
    except Exception as exc:
        raise ConfigError(f"{who}: settings() raised {type(exc).__name__}: {exc}") from exc
    if not isinstance(reported, Mapping):
        raise ConfigError(f"{who}: settings() returned a {type(reported).__name__}, not a dict of its settings")
    missing = [key for key in given if key not in reported]
    if missing:
        raise ConfigError(f"{who} was given {', '.join(map(repr, missing))} but its settings() does not report "
                          f"{'it' if len(missing) == 1 else 'them'}: it may have ignored {'it' if len(missing) == 1 else 'them'} "
                          "(a misspelt name it accepted?). Check the name; a plugin's settings() must return every "
                          "setting it was given, resolved")


def same_topology(a: Network, b: Network) -> bool:
    """The same neurons (ids, in order) and connections (source, target, enabled, in order): what a trainer
    must keep."""
    return a.neuron_ids == b.neuron_ids and [(c.source, c.target, c.enabled) for c in a.connections] == \
        [(c.source, c.target, c.enabled) for c in b.connections]


def json_compatible(value: Any, *, non_finite_as_none: bool = False) -> Any:
    """numpy scalars and arrays as Python values, dict keys as strings (how ncframe stores ``extra`` and growth
    records); ``non_finite_as_none``: NaN and infinities become None (JSON has no such numbers)."""
    if isinstance(value, dict):
        return {str(k): json_compatible(v, non_finite_as_none=non_finite_as_none) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_compatible(v, non_finite_as_none=non_finite_as_none) for v in value]
    if isinstance(value, np.ndarray):
        return json_compatible(value.tolist(), non_finite_as_none=non_finite_as_none)
    if isinstance(value, np.generic):
        value = value.item()
    if non_finite_as_none and isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class Trainer(ABC):
    """Trains the weights and biases of one fixed topology on a simulator.

    How the built-in GA does it (``ncframe/ga.py``), and what any trainer needs:

    - parameters: ``network.parameters()`` is the flat vector of weights and biases (docs/network-format.md
      gives the order), ``network.with_parameters(vector)`` the network with new ones;
    - a population of P parameter vectors is evaluated at once:
      ``policy = ncframe.CompiledNetwork(network).bind(params)`` (params of shape (P, n)), then
      ``evaluation = simulator.evaluate(policy, seeds=[...P SeedSequences...])`` and
      ``fitness = ncframe.api.check_fitness(simulator, evaluation, P)`` (refuses NaN or a wrong length,
      naming the simulator); higher fitness is better;
    - every random draw from ``root = as_seed_sequence(seed)`` through ``ncframe.api.derive_seed(root, *key)``:
      e.g. ``numpy.random.default_rng(derive_seed(root, 0))`` for breeding and ``derive_seed(root, 1, generation,
      i)`` for individual i's episode, so the same seed gives the same result on any executor (not
      ``root.spawn``, which counts its calls on the object);
    - ``warm_start=True``: start from ``network``'s own parameters (a growth step's retraining) instead of
      random ones;
    - ``progress(record)`` after each generation, if given;
    - return a :class:`TrainingResult` (see there for each field).

    Constructor keyword arguments are the settings (``[trainer]`` in a pipeline file,
    ``--generations``/``--population``/``--trainer-setting`` on ``ncframe run``); refuse unknown or bad ones
    with :class:`ncframe.errors.ConfigError` naming the key. ``ncframe.testing.check_trainer`` checks a
    trainer class.
    """

    name: ClassVar[str]
    description: ClassVar[str] = ""

    @abstractmethod
    def train(
        self,
        network: Network,
        simulator: Simulator,
        *,
        seed: SeedLike,
        warm_start: bool = False,
        progress: ProgressCallback | None = None,
    ) -> TrainingResult:
        """Train ``network``'s parameters; ``warm_start`` keeps its weights as the starting point."""

    def check_network(self, network: Network, simulator: Simulator) -> None:
        """Refuse a network this trainer cannot train on ``simulator``, before anything runs.

        ``ncframe run`` and pipelines call it on every topology they are given, so that a bad network stops the
        command at once instead of failing its stage, maybe hours into a run. The default is the simulator's
        check plus the compiled form's (feed-forward networks only): what a trainer following the recipe above
        needs. A trainer that trains recurrent networks its own way overrides it.
        """
        from .compiled import CompiledNetwork  # numba-backed: imported when first needed

        simulator.check_network(network)
        CompiledNetwork(network)

    def settings(self) -> dict[str, Any]:
        return {}


# -------------------------------------------------------------- growth strategies
@dataclass
class GrowthResult:
    """One growth step: the new network (the old one when ``accepted`` is false) and its record.

    ``record`` is JSON-serialisable: e.g. C_N before/after, attempts, operators applied.
    """

    network: Network
    accepted: bool
    record: dict[str, Any] = field(default_factory=dict)


def check_growth_result(strategy: str, before: Network, result: Any) -> GrowthResult:
    """Refuse a growth step that breaks the contract, naming the strategy; returns the result.

    The contract: a GrowthResult whose network is a Network with the same inputs and outputs (ids, kinds,
    labels, order) and the same ``feed_forward`` flag; ``accepted`` a bool, True with a changed topology or
    weights (neurons or connections), False with them unchanged (metadata aside). The lineage checks every step
    with it, before the stage trains (its growth record would otherwise describe another network than the one
    trained), and ``ncframe.testing.check_growth_strategy`` checks a strategy with it.
    """
    from .errors import PluginResultError

    def refuse(problem: str) -> PluginResultError:
        return PluginResultError(f"growth strategy {strategy!r} {problem}")

    if not isinstance(result, GrowthResult):
        raise refuse(f"returned a {type(result).__name__}; grow() must return ncframe.api.GrowthResult")
    after = result.network
    if not isinstance(after, Network):
        raise refuse(f"returned a {type(after).__name__} as its network; GrowthResult.network must be an "
                     "ncframe.network.Network")
    if not isinstance(result.accepted, (bool, np.bool_)):
        raise refuse(f"returned GrowthResult.accepted = {result.accepted!r}; GrowthResult.accepted must be a bool")
    if _io_signature(after) != _io_signature(before):
        raise refuse(f"changed the inputs or outputs ({_io_signature(before)} -> {_io_signature(after)}, as "
                     "(id, kind, label)); it must keep them")
    if after.feed_forward != before.feed_forward:
        raise refuse(f"changed feed_forward from {before.feed_forward} to {after.feed_forward}; it must keep it")
    changed = (after.neurons, after.connections) != (before.neurons, before.connections)
    if result.accepted and not changed:
        raise refuse("reported accepted=True but returned the network unchanged (the network did not change); "
                     "return accepted=False for a refused step")
    if not result.accepted and changed:
        raise refuse("refused the step (accepted=False) but returned a changed network; return the old network "
                     "with accepted=False, or accepted=True with the new one")
    return result


def _io_signature(network: Network) -> list[tuple[int, str, str | None]]:
    return [(n.id, n.kind, n.label) for n in network.neurons if n.kind in ("input", "output")]


class GrowthStrategy(ABC):
    """Changes a topology between training stages (the paper's randomised and complexity growth)."""

    name: ClassVar[str]
    description: ClassVar[str] = ""

    @abstractmethod
    def grow(self, network: Network, *, rng: np.random.Generator) -> GrowthResult:
        """Return a grown copy of ``network``; keep inputs and outputs unchanged."""

    def settings(self) -> dict[str, Any]:
        return {}


class TopologyEvolver(ABC):
    """A strategy that searches topology and weights together (NEAT), registered like growth strategies."""

    name: ClassVar[str]
    description: ClassVar[str] = ""

    @abstractmethod
    def evolve(
        self,
        simulator: Simulator,
        *,
        seed: SeedLike,
        max_evaluations: int,
        progress: ProgressCallback | None = None,
    ) -> TrainingResult:
        """Evolve networks for ``simulator`` within ``max_evaluations`` episodes."""

    def check_budget(self, max_evaluations: int) -> None:
        """Raise :class:`ncframe.errors.ConfigError` if ``max_evaluations`` cannot work with these settings.

        Pipelines call this before anything runs; override it when the budget has a lower bound
        (e.g. one generation of the population).
        """
        if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, int) or max_evaluations < 1:
            raise ConfigError(f"{self.name}: max_evaluations must be a positive integer, got {max_evaluations!r}")

    def settings(self) -> dict[str, Any]:
        return {}


# ---------------------------------------------------------------------- executors
class Executor(ABC):
    """Runs independent tasks (pipeline lineages) somewhere: local processes, a Dask cluster."""

    name: ClassVar[str]
    description: ClassVar[str] = ""

    @abstractmethod
    def run(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        """Apply picklable ``fn`` to every item and yield the results as they finish (any order)."""

    def run_chained(
        self, fn: Callable[[Any], Any], items: Iterable[Any], follow: Callable[[Any], Iterable[Any]]
    ) -> Iterator[Any]:
        """As :meth:`run`, but every result may bring new items, ``follow(result)``, called once the
        caller has taken the result (the pipeline: a lineage's next stage once this one is written).

        This default runs in waves through :meth:`run` (a wave's new items wait for the whole wave);
        an executor that can submit work while other work runs overrides it, so no worker waits.
        """
        pending = list(items)
        while pending:
            later: list[Any] = []
            for result in self.run(fn, pending):
                yield result
                later.extend(follow(result))
            pending = later

    def start(self) -> None:
        """Connect to or start the workers; the pipeline calls it before it changes anything on disk.

        An executor that cannot start (a scheduler out of reach, a bad address) raises an
        :class:`ncframe.errors.NcframeError` naming what failed, so a refused run loses nothing.
        The default does nothing: :meth:`run` may also start the workers on first use.
        """

    def close(self) -> None:
        """Release workers; called once when the pipeline is done."""

    def settings(self) -> dict[str, Any]:
        return {}

    def capacity(self) -> int:
        """How many items it runs at once now: the progress line's count and estimate, and the manifest's
        ``workers``. The default reads ``settings()["workers"]`` (1 without one); a cluster counts its workers."""
        workers = self.settings().get("workers")
        return workers if isinstance(workers, int) and not isinstance(workers, bool) and workers > 0 else 1
