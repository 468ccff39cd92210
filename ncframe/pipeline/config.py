"""Pipeline definitions: TOML files with presets, validated before anything runs.

A pipeline file has a ``[pipeline]`` table (task, trainer, repeats, seed), ``[simulator]``
and ``[trainer]`` settings tables, an ``[[arms]]`` list and ``[presets.NAME]`` tables that
are deep-merged over the base (arms are addressed by name: ``[presets.quick.arms.neat]``).
Every error names the file, the key and the reason.
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..api import GrowthStrategy, TopologyEvolver, result_settings
from ..errors import ConfigError, NcframeError, NetworkFormatError
from ..network import Network
from ..plugins import construct, get_growth_strategy, get_simulator, get_trainer
from ..shipped import shipped_path

PIPELINE_DIR = shipped_path("pipelines")  # the checkout's pipelines/, or the copy a wheel carries

PIPELINE_KEYS = {"name", "description", "task", "trainer", "repeats", "seed", "default_preset"}
ARM_KEYS = {"name", "label", "topology", "strategy", "steps", "strategy_settings", "evaluations", "paper_label",
            "start_from"}
TOP_KEYS = {"pipeline", "simulator", "trainer", "arms", "presets", "report"}
REPORT_KEYS = {"compare"}
PRESET_KEYS = {"description", "pipeline", "simulator", "trainer", "arms"}
ARM_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")  # arm names are part of the part files' names
PIPELINE_NAME = re.compile(r"[^./\\\s\x00][^/\\\x00]{0,99}")  # one folder name: the default run folder's


@dataclass(frozen=True)
class Arm:
    """One arm of the experiment: a fixed topology, a growth lineage, or a topology evolver."""

    name: str
    label: str
    kind: str  # "fixed" | "growth" | "evolver"
    topology: str | None
    strategy: str | None
    steps: int
    strategy_settings: dict[str, Any]
    evaluations: int | None  # evolver budget
    paper_label: str | None
    topology_sha256: str | None = None  # of a JSON file's bytes: editing the file makes another config
    topology_json: str | None = None  # that file's text as read then: every stage starts from it, never re-reads
    start_from: str | None = None  # a fixed arm whose trained network of the same repeat is this lineage's step 0

    @property
    def step_numbers(self) -> range:
        """The steps this arm runs itself: 0..steps for a growth lineage (1..steps when its step 0 is another
        arm's stage, ``start_from``), 0 for a fixed arm or an evolver."""
        if self.kind != "growth":
            return range(1)
        return range(1 if self.start_from else 0, self.steps + 1)

    @property
    def stages(self) -> int:
        return len(self.step_numbers)


@dataclass(frozen=True)
class PipelineConfig:
    """A fully resolved pipeline: what ran is exactly this, and its hash identifies the run."""

    source: str
    name: str
    preset: str
    description: str
    task: str
    trainer: str
    repeats: int
    seed: int
    simulator_settings: dict[str, Any]
    trainer_settings: dict[str, Any]
    arms: tuple[Arm, ...]
    compare: tuple[str, str] | None = None  # [report] compare: (treatment, baseline) growth arms, step by step
    speed_settings: tuple[str, ...] = ()  # the simulator's settings that change no result (api.Simulator)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "preset": self.preset,
            "description": self.description,
            "task": self.task,
            "trainer": self.trainer,
            "repeats": self.repeats,
            "seed": self.seed,
            "simulator": self.simulator_settings,
            "trainer_settings": self.trainer_settings,
            "arms": [
                {
                    "name": a.name,
                    "label": a.label,
                    "kind": a.kind,
                    "topology": a.topology,
                    "strategy": a.strategy,
                    "steps": a.steps,
                    "strategy_settings": a.strategy_settings,
                    "evaluations": a.evaluations,
                    "paper_label": a.paper_label,
                    **({"topology_sha256": a.topology_sha256} if a.topology_sha256 else {}),
                    **({"start_from": a.start_from} if a.start_from else {}),  # absent: earlier hashes stay valid
                }
                for a in self.arms
            ],
            **({"report": {"compare": list(self.compare)}} if self.compare else {}),
        }

    @property
    def config_hash(self) -> str:
        """SHA-256 of the canonical JSON of the resolved config.

        Paths are not part of it: not the pipeline file's, and a topology file counts by its content
        (``topology_sha256``), so a project folder that moves keeps its runs resumable. Nor is ``[report]``:
        it changes what the report compares, not a single result. Nor are the simulator's speed settings (a
        thread count), for the same reason.
        """
        return self._hash(with_speed_settings=False)

    @property
    def hash_with_speed_settings(self) -> str:
        """The hash as ncframe computed it before speed settings left it (up to session 11): runs made then with
        one set in ``[simulator]`` are recognised, not called another config."""
        return self._hash(with_speed_settings=True)

    def _hash(self, *, with_speed_settings: bool) -> str:
        doc = self.to_dict()
        doc.pop("report", None)
        if not with_speed_settings:
            doc["simulator"] = result_settings(doc["simulator"], self.speed_settings)
        for arm in doc["arms"]:
            if arm.get("topology_sha256"):
                arm["topology"] = None
        text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def arm(self, name: str) -> Arm:
        for a in self.arms:
            if a.name == name:
                return a
        raise KeyError(name)


def list_pipelines(folder: Path = PIPELINE_DIR) -> list[tuple[str, Path, list[str], str]]:
    """(name, path, preset names, description) of every pipeline file in ``folder``."""
    out = []
    for path in sorted(folder.glob("*.toml")):
        try:
            doc = _read(path)
        except ConfigError as exc:
            out.append((path.stem, path, [], f"unreadable: {exc}"))
            continue
        presets = sorted(doc.get("presets", {}))
        out.append((path.stem, path, presets, str(doc.get("pipeline", {}).get("description", ""))))
    return out


def resolve_path(name_or_path: str) -> Path:
    """A pipeline by name (a file in ``pipelines/``) or by path."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ConfigError(f"pipeline file {path} {'is a folder' if path.is_dir() else 'does not exist'}; "
                              "give a .toml file (or a name from `ncframe pipeline --list`)")
        return path
    candidate = PIPELINE_DIR / f"{name_or_path}.toml"
    if candidate.is_file():
        return candidate
    known = ", ".join(p.stem for p in sorted(PIPELINE_DIR.glob("*.toml"))) or "(none)"
    raise ConfigError(f"unknown pipeline {name_or_path!r}; known pipelines: {known} (or give a .toml path)")


def load_pipeline(
    name_or_path: str,
    *,
    preset: str | None = None,
    overrides: Mapping[str, Any] | None = None,
    arms: Sequence[str] | None = None,
) -> PipelineConfig:
    """Read, merge the preset and the command-line overrides, validate (plugins included).

    ``arms`` keeps only the arms of those names (in the file's order). Seeds derive from arm
    names, not positions, so a subset gives exactly the results of the same arms in the full run.
    """
    path = resolve_path(name_or_path)
    doc = _read(path)
    where = str(path)
    _check_keys(doc, TOP_KEYS, where, "top level")
    presets = doc.get("presets", {})
    _check_table(presets, where, "presets")
    base_pipeline = doc.get("pipeline", {})
    _check_table(base_pipeline, where, "pipeline")
    _check_shapes(doc, where)  # before a preset or an override is merged into them
    preset = preset or base_pipeline.get("default_preset")
    if preset is not None and not isinstance(preset, str):
        raise ConfigError(f"{where}: pipeline.default_preset must be a preset name (a string), got {preset!r}")
    base = {k: v for k, v in doc.items() if k != "presets"}
    merged = copy.deepcopy(base)
    if preset is not None:
        if preset not in presets:
            known = ", ".join(sorted(presets)) or "(none)"
            raise ConfigError(f"{where}: unknown preset {preset!r}; presets in this file: {known}")
        merged = _apply_preset(merged, presets[preset], where, f"presets.{preset}")
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        section, _, field = key.partition(".")
        merged.setdefault(section, {})[field] = value
    file_arms = [a.get("name") for a in merged.get("arms") or [] if isinstance(a, dict)]
    if arms:
        merged["arms"] = _select_arms(merged.get("arms"), arms, where)
    config = _validate(merged, where, preset or "default", file_arms)  # first: a fault is named where it bites
    for other in sorted(set(presets) - {preset}):  # the whole file is checked, not only the preset in use
        try:
            unused = _apply_preset(copy.deepcopy(base), presets[other], where, f"presets.{other}")
            _validate(unused, where, other, [a.get("name") for a in unused.get("arms") or [] if isinstance(a, dict)])
        except ConfigError as exc:
            raise ConfigError(f"preset {other!r} (checked with the rest of the file, although not used now): "
                              f"{exc}") from None
    return config


def _check_shapes(doc: Mapping[str, Any], where: str) -> None:
    """The tables a preset or an override merges into are tables, ``arms`` is a list and every arm's name a
    string: what the merge and ``--arms`` rely on, checked before them."""
    for section in ("simulator", "trainer", "report"):
        if section in doc:
            _check_table(doc[section], where, section)
    if "arms" in doc and not isinstance(doc["arms"], list):
        raise ConfigError(f"{where}: 'arms' must be a non-empty list of [[arms]] tables, got "
                          f"{type(doc['arms']).__name__}")
    for i, raw in enumerate(doc.get("arms") or []):
        if isinstance(raw, dict) and "name" in raw and not isinstance(raw["name"], str):
            raise ConfigError(f"{where}: arms[{i}].name must be a non-empty string, got {raw['name']!r}")


def _select_arms(raw_arms: Any, wanted: Sequence[str], where: str) -> list[Any]:
    available = [a.get("name") for a in raw_arms or [] if isinstance(a, dict)]
    twice = sorted({name for name in wanted if list(wanted).count(name) > 1})
    if twice:
        raise ConfigError(f"{where}: arm {', '.join(map(repr, twice))} selected twice; name each arm once")
    unknown = [name for name in wanted if name not in available]
    if unknown:
        raise ConfigError(f"{where}: no arm named {', '.join(map(repr, unknown))}; "
                          f"arms in this pipeline: {', '.join(map(str, available)) or '(none)'}")
    keep = set(wanted)
    for arm in raw_arms:
        source = arm.get("start_from") if isinstance(arm, dict) and arm.get("name") in keep else None
        if isinstance(source, str) and source in available and source not in keep:
            raise ConfigError(f"{where}: arm {arm['name']!r} continues from arm {source!r}'s trained networks "
                              f"(start_from): select both, e.g. --arms {source},{arm['name']}")
    return [a for a in raw_arms if isinstance(a, dict) and a.get("name") in keep]


def _read(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise ConfigError(f"cannot read pipeline file {path}: {exc.strerror or exc}") from None


def _apply_preset(merged: dict[str, Any], preset: Any, where: str, key: str) -> dict[str, Any]:
    _check_table(preset, where, key)
    _check_keys(preset, PRESET_KEYS, where, key)
    if not isinstance(preset.get("description", ""), str):
        raise ConfigError(f"{where}: {key}.description must be a string, got {preset['description']!r}")
    for section in ("pipeline", "simulator", "trainer"):
        if section in preset:
            _check_table(preset[section], where, f"{key}.{section}")
            merged.setdefault(section, {}).update(copy.deepcopy(preset[section]))
    arm_overrides = preset.get("arms", {})
    _check_table(arm_overrides, where, f"{key}.arms")
    if arm_overrides and (not isinstance(merged.get("arms"), list) or not merged["arms"]):
        raise ConfigError(f"{where}: 'arms' must be a non-empty list of [[arms]] tables (before {key}.arms can "
                          "change one)")
    arms_by_name = {a.get("name"): a for a in merged.get("arms", []) if isinstance(a, dict)}
    for arm_name, values in arm_overrides.items():
        if arm_name not in arms_by_name:
            raise ConfigError(
                f"{where}: {key}.arms.{arm_name}: no arm named {arm_name!r}; arms: {', '.join(map(str, arms_by_name))}"
            )
        _check_table(values, where, f"{key}.arms.{arm_name}")
        if "name" in values and not isinstance(values["name"], str):
            raise ConfigError(f"{where}: {key}.arms.{arm_name}.name must be a non-empty string, got {values['name']!r}")
        for field, value in values.items():
            if field == "strategy_settings" and isinstance(value, dict):
                base = arms_by_name[arm_name].setdefault("strategy_settings", {})
                _check_table(base, where, f"arms ({arm_name}).strategy_settings")
                base.update(copy.deepcopy(value))
            else:
                arms_by_name[arm_name][field] = copy.deepcopy(value)
    return merged


def _validate(doc: dict[str, Any], where: str, preset: str, file_arms: Sequence[Any] = ()) -> PipelineConfig:
    pipeline = doc.get("pipeline", {})
    _check_keys(pipeline, PIPELINE_KEYS, where, "pipeline")
    name = _str(pipeline, "name", where, "pipeline", default=Path(where).stem)
    if not PIPELINE_NAME.fullmatch(name):
        raise ConfigError(
            f"{where}: pipeline.name {name!r}: the name becomes the default run folder's name (data/runs/NAME-PRESET), "
            "so it may not hold '/' or '\\', nor start with '.' or a space, and has at most 100 characters"
        )
    task = _str(pipeline, "task", where, "pipeline")
    trainer = _str(pipeline, "trainer", where, "pipeline", default="ga")
    repeats = _int(pipeline, "repeats", where, "pipeline", minimum=1, maximum=MAX_REPEATS,
                   why=" (every repeat's stages are planned before the first runs)")
    seed = _int(pipeline, "seed", where, "pipeline", minimum=0, maximum=MAX_SEED, why=" (seeds are stored as int64)")
    simulator_settings = doc.get("simulator", {})
    trainer_settings = doc.get("trainer", {})
    _check_table(simulator_settings, where, "simulator")
    _check_table(trainer_settings, where, "trainer")
    simulator_obj = _construct(lambda: get_simulator(task), simulator_settings, where, "pipeline.task / [simulator]")
    try:
        simulator_obj.check_counts()
    except ConfigError as exc:
        raise ConfigError(f"{where}: pipeline.task: {exc}") from None
    trainer_obj = _construct(lambda: get_trainer(trainer), trainer_settings, where, "pipeline.trainer / [trainer]")

    raw_arms = doc.get("arms")
    if not isinstance(raw_arms, list) or not raw_arms:
        raise ConfigError(f"{where}: 'arms' must be a non-empty list of [[arms]] tables")
    arms: list[Arm] = []
    seen: set[str] = set()
    # errors name an arm by its index in the file, also when --arms chose some: the reader looks for it there
    chosen = [a.get("name") if isinstance(a, dict) else None for a in raw_arms] != list(file_arms)
    for i, raw in enumerate(raw_arms):
        key = f"arms[{i}]"
        _check_table(raw, where, key)
        _check_keys(raw, ARM_KEYS, where, key)
        arm_name = _str(raw, "name", where, key)
        if not ARM_NAME.fullmatch(arm_name):
            raise ConfigError(
                f"{where}: {key}.name {arm_name!r}: an arm name becomes part of file names, so it may hold only "
                "letters, digits, '_' and '-' (at most 64), and must start with a letter or digit"
            )
        key = f"arms[{list(file_arms).index(arm_name) if chosen and arm_name in file_arms else i}] ({arm_name})"
        if arm_name in seen:
            raise ConfigError(f"{where}: {key}: duplicate arm name {arm_name!r}")
        seen.add(arm_name)
        arms.append(_arm(raw, arm_name, where, key, trainer_obj, simulator_obj))
    _check_start_from(arms, where)
    return PipelineConfig(
        compare=_compare(doc.get("report", {}), arms, where, file_arms),
        source=where,
        name=name,
        preset=preset,
        description=_description(pipeline, where),
        task=task,
        trainer=trainer,
        repeats=repeats,
        seed=seed,
        simulator_settings=dict(simulator_settings),
        trainer_settings=dict(trainer_settings),
        arms=tuple(arms),
        speed_settings=tuple(getattr(simulator_obj, "speed_settings", ())),
    )


def _compare(report: Any, arms: list[Arm], where: str, file_arms: Sequence[Any]) -> tuple[str, str] | None:
    """``[report] compare = ["TREATMENT", "BASELINE"]``: two growth arms the report tests step by step (None
    when a run of selected arms (``--arms``) leaves one of them out)."""
    _check_table(report, where, "report")
    _check_keys(report, REPORT_KEYS, where, "report")
    if "compare" not in report:
        return None
    value = report["compare"]
    growth = [a.name for a in arms if a.kind == "growth"]
    if (not isinstance(value, list) or len(value) != 2 or not all(isinstance(v, str) for v in value)
            or value[0] == value[1]):
        raise ConfigError(f"{where}: report.compare must be two different arm names, [\"TREATMENT\", \"BASELINE\"], "
                          f"got {value!r}")
    if any(name in file_arms and name not in {a.name for a in arms} for name in value):
        return None  # --arms left one out: nothing to compare in this run
    for name in value:
        if name not in growth:
            raise ConfigError(f"{where}: report.compare: {name!r} is not a growth arm of this pipeline; growth arms: "
                              f"{', '.join(growth) or '(none)'}")
    return (value[0], value[1])


def _check_start_from(arms: list[Arm], where: str) -> None:
    """``start_from`` names a fixed arm of the same topology: its stage of repeat r is step 0 of this lineage."""
    by_name = {a.name: a for a in arms}
    for i, arm in enumerate(arms):
        if arm.start_from is None:
            continue
        key = f"{where}: arms[{i}] ({arm.name}).start_from"
        source = by_name.get(arm.start_from)
        if source is arm:
            raise ConfigError(f"{key}: names this arm itself; start_from names the fixed arm (a topology, no "
                              "strategy) whose trained network of each repeat becomes this lineage's step 0")
        if source is None:
            raise ConfigError(f"{key}: no arm named {arm.start_from!r}; arms: {', '.join(by_name)}")
        if source.kind != "fixed":
            article = "an" if source.kind[:1] in "aeiou" else "a"
            raise ConfigError(f"{key}: arm {source.name!r} is {article} {source.kind} arm; start_from needs an arm that only "
                              "trains a topology (no 'strategy'), whose trained network becomes this lineage's step 0")
        if (source.topology, source.topology_sha256) != (arm.topology, arm.topology_sha256):
            raise ConfigError(f"{key}: arm {source.name!r} trains topology {source.topology!r}, this arm starts from "
                              f"{arm.topology!r}; give both arms the same 'topology' value")


def _arm(raw: dict[str, Any], name: str, where: str, key: str, trainer_obj: Any, simulator_obj: Any) -> Arm:
    if raw.get("start_from") is False:  # a preset switching off the file's start_from: as if it were not there
        raw = {k: v for k, v in raw.items() if k != "start_from"}
    label = _str(raw, "label", where, key, default=name)
    strategy = raw.get("strategy")
    settings = raw.get("strategy_settings", {})
    _check_table(settings, where, f"{key}.strategy_settings")
    topology = raw.get("topology")
    steps = 0
    evaluations = None
    digest = text = None
    if strategy is None:
        kind = "fixed"
        if topology is None:
            raise ConfigError(f"{where}: {key}: an arm without 'strategy' needs a 'topology'")
        for field in ("steps", "evaluations", "strategy_settings", "start_from"):
            if field in raw:
                raise ConfigError(f"{where}: {key}.{field}: only arms with a 'strategy' take {field!r}")
    else:
        if not isinstance(strategy, str):
            raise ConfigError(f"{where}: {key}.strategy must be a string")
        cls = _lookup(lambda: get_growth_strategy(strategy), where, f"{key}.strategy")
        instance = _construct(lambda: cls, settings, where, f"{key}.strategy_settings")
        if issubclass(cls, TopologyEvolver):
            kind = "evolver"
            for field, instead in (("steps", "use 'evaluations'"), ("topology", "remove it"),
                                   ("start_from", "remove it")):
                if field in raw:
                    raise ConfigError(f"{where}: {key}.{field}: strategy {strategy!r} evolves the topology itself; "
                                      f"{instead}")
            evaluations, matched, per_generation = _evaluations(raw, where, key, trainer_obj)
            try:
                instance.check_budget(evaluations)
            except NcframeError as exc:
                if not matched:
                    raise ConfigError(f"{where}: {key}.evaluations ({evaluations}): {exc}") from None
                needed = _generations_needed(instance, per_generation)
                raise ConfigError(
                    f"{where}: {key}.evaluations = {matched} = {evaluations} episodes, too few for strategy "
                    f"{strategy!r}: {exc}; here, raise trainer.generations (--generations)"
                    + (f" to at least {needed}" if needed else "") + " or leave this arm out (--arms)") from None
        elif issubclass(cls, GrowthStrategy):
            kind = "growth"
            if "evaluations" in raw:
                raise ConfigError(f"{where}: {key}.evaluations: strategy {strategy!r} grows a network that the "
                                  "trainer trains (its budget is the trainer's); 'evaluations' is for topology "
                                  "evolvers such as neat")
            if raw.get("start_from") and raw.get("steps") == 0:
                raise ConfigError(f"{where}: {key}.steps must be >= 1 with start_from (step 0 is the other arm's "
                                  "stage, so a lineage of 0 steps would run nothing)")
            steps = _int(raw, "steps", where, key, minimum=0, maximum=MAX_STEPS,
                         why=" (every step is a stage planned before the first runs)")
            if topology is None:
                raise ConfigError(f"{where}: {key}: a growth arm needs the 'topology' it starts from")
        else:  # pragma: no cover - the registry only holds these two kinds
            raise ConfigError(f"{where}: {key}.strategy: {strategy!r} is not a usable strategy")
    if topology is not None:
        if not isinstance(topology, str):
            raise ConfigError(f"{where}: {key}.topology must be a string (a shipped name or a JSON path)")
        from ..topologies import load_topology, topology_names

        shipped = topology in topology_names()
        topology = topology if shipped else _topology_path(topology, where)
        try:
            if shipped or not Path(topology).is_file():
                network = load_topology(topology)  # a shipped one, or the error naming the missing file
            else:  # read once: the hash and every stage see the same bytes
                data = Path(topology).read_bytes()
                try:
                    text = data.decode("utf-8")
                except UnicodeDecodeError as exc:
                    raise NetworkFormatError(f"{topology}: not a network JSON file (not UTF-8 text: {exc})") from None
                network = Network.from_json(text, source=topology)
                digest = hashlib.sha256(data).hexdigest()
        except NcframeError as exc:  # names the file
            raise ConfigError(f"{where}: {key}.topology: {exc}") from None
        try:
            trainer_obj.check_network(network, simulator_obj)
        except NcframeError as exc:
            raise ConfigError(f"{where}: {key}.topology ({topology}): {exc}") from None
    paper_label = raw.get("paper_label")
    if paper_label is not None and not isinstance(paper_label, str):
        raise ConfigError(f"{where}: {key}.paper_label must be a string")
    if paper_label is not None:
        from ..report.paper import paper_row_names

        known = paper_row_names()
        if paper_label not in known:  # a typo would leave the paper's column empty without a word
            raise ConfigError(f"{where}: {key}.paper_label {paper_label!r} names no row of the paper's Table 1; "
                              f"its rows: {', '.join(known)} (growth arms: the name without ' Step k')")
    start_from = raw.get("start_from")
    if start_from is not None and not isinstance(start_from, str):
        raise ConfigError(f"{where}: {key}.start_from must be an arm name (a string), or false for none")
    return Arm(name, label, kind, topology, strategy, steps, dict(settings), evaluations, paper_label, digest, text,
               start_from)


def _generations_needed(evolver: Any, per_generation: int) -> int | None:
    """The fewest trainer generations whose matched budget (``per_generation`` episodes each) ``evolver``
    accepts; None when none up to 2**20 does."""
    def fits(generations: int) -> bool:
        try:
            evolver.check_budget(generations * per_generation)
            return True
        except NcframeError:
            return False

    low, high = 0, 1
    while not fits(high):
        low, high = high, high * 2
        if high > 2**20:
            return None
    while high - low > 1:  # fits(high), not fits(low)
        middle = (low + high) // 2
        low, high = (low, middle) if fits(middle) else (middle, high)
    return high


def _evaluations(raw: dict[str, Any], where: str, key: str, trainer_obj: Any) -> tuple[int, str, int]:
    """An evolver's budget: an integer, or "match_lineage" = the episodes of one growth lineage; with how a
    matched budget was counted and its episodes per trainer generation ('' and 0 for an integer), for the
    refusal of a budget too small for the evolver."""
    value = raw.get("evaluations", "match_lineage")
    if isinstance(value, str):
        match = re.fullmatch(r"match_lineage(?::(\d+))?", value)
        if match is None:
            raise ConfigError(f"{where}: {key}.evaluations: {value!r} is neither a positive integer nor "
                              "'match_lineage' / 'match_lineage:N' (N stages of one growth lineage)")
        stages = int(match.group(1) or 4)
        population = getattr(trainer_obj, "population", None)
        generations = getattr(trainer_obj, "generations", None)
        if not isinstance(population, int) or not isinstance(generations, int):
            raise ConfigError(
                f"{where}: {key}.evaluations: 'match_lineage' counts a GA stage's episodes (population x "
                "generations), and this trainer has no such settings; give the budget as an integer number of "
                "episodes instead (e.g. evaluations = 50000)"
            )
        if stages * generations * population < 1:
            raise ConfigError(f"{where}: {key}.evaluations: '{value}' is {stages} x generations ({generations}) x "
                              f"population ({population}) = 0 episodes; raise trainer.generations "
                              "(--generations) or give an integer budget")
        how = (f"'{value}' = {stages} lineage stage(s) x trainer.generations {generations} x trainer.population "
               f"{population}")
        return stages * generations * population, how, stages * population
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{where}: {key}.evaluations must be a positive integer or 'match_lineage', got {value!r}")
    return value, "", 0


def _topology_path(topology: str, where: str) -> str:
    """A relative network file path is relative to the pipeline file (any name that is not a shipped topology)."""
    if Path(topology).is_absolute():
        return topology
    beside = (Path(where).parent / topology).resolve()
    return str(beside) if topology.endswith(".json") or beside.exists() else topology


def _lookup(get: Any, where: str, key: str) -> Any:
    try:
        return get()
    except NcframeError as exc:
        raise ConfigError(f"{where}: {key}: {exc}") from None


def _construct(get: Any, settings: dict[str, Any], where: str, key: str) -> Any:
    cls = _lookup(get, where, key)
    try:
        return construct(cls, settings, repr(cls.name))
    except NcframeError as exc:
        raise ConfigError(f"{where}: {key}: {exc}") from None


def _check_table(value: Any, where: str, key: str) -> None:
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: {key} must be a table, got {type(value).__name__}")


def _check_keys(table: Mapping[str, Any], allowed: set[str], where: str, key: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: {key}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")


def _description(pipeline: Mapping[str, Any], where: str) -> str:
    value = pipeline.get("description", "")
    if not isinstance(value, str):
        raise ConfigError(f"{where}: pipeline.description must be a string (text that says what the pipeline is "
                          f"for), got {value!r}")
    return value


def _str(table: Mapping[str, Any], field: str, where: str, key: str, default: Any = ...) -> str:
    if field not in table:
        if default is ...:
            raise ConfigError(f"{where}: {key}.{field} is missing")
        return default
    value = table[field]
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{where}: {key}.{field} must be a non-empty string, got {value!r}")
    return value


def _int(table: Mapping[str, Any], field: str, where: str, key: str, *, minimum: int,
         maximum: int | None = None, why: str = "") -> int:
    if field not in table:
        raise ConfigError(f"{where}: {key}.{field} is missing")
    value = table[field]
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{where}: {key}.{field} must be an integer, got {value!r}")
    if value < minimum:
        raise ConfigError(f"{where}: {key}.{field} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ConfigError(f"{where}: {key}.{field} must be <= {maximum:,}{why}, got {value:,}")
    return value


#: At most this many repeats: every repeat is a set of stages planned up front, and far more than any study runs.
MAX_REPEATS = 100_000
#: At most this many growth steps per lineage (the paper grows 3).
MAX_STEPS = 1_000
#: Seeds are stored as int64 (as ``ncframe run --seed``).
MAX_SEED = 2**63 - 1
