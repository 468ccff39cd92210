"""The plugin manager: lazy, once-only loading and typed getters.

Built-ins (``DEFAULT_PLUGINS``) are registered exactly like third-party plugins, which
load from the entry-point group ``ncframe``. Every ``pm.hook.*`` call goes through this
module. A plugin that fails to import or whose hook raises is recorded as broken (and
shown by ``ncframe plugins``) while the healthy ones keep working.
"""

from __future__ import annotations

import importlib
import traceback
import types
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any

import pluggy

from . import hookspecs
from .api import Executor, GrowthStrategy, Simulator, TopologyEvolver, Trainer, check_settings_reported
from .errors import ConfigError, DuplicatePluginError, NcframeError, PluginError, UnknownPluginError, failure_text
from .fingerprint import package_digest

ENTRY_POINT_GROUP = "ncframe"

DEFAULT_PLUGINS: tuple[str, ...] = (
    "ncframe.default_simulators",
    "ncframe.default_trainers",
    "ncframe.default_executors",
)

# kind -> (hook name, accepted base classes, human name)
PLURALS = {"growth strategy": "growth strategies"}
KINDS: dict[str, tuple[str, tuple[type, ...], str]] = {
    "growth_strategy": ("register_growth_strategies", (GrowthStrategy, TopologyEvolver), "growth strategy"),
    "simulator": ("register_simulators", (Simulator,), "simulator"),
    "trainer": ("register_trainers", (Trainer,), "trainer"),
    "executor": ("register_executors", (Executor,), "executor"),
}


@dataclass(frozen=True)
class PluginEntry:
    """One registered class and where it came from."""

    kind: str
    name: str
    cls: type
    description: str
    distribution: str
    version: str
    plugin: str


@dataclass(frozen=True)
class BrokenPlugin:
    """A plugin that could not be used, and why."""

    plugin: str
    distribution: str
    version: str
    error: str


@dataclass
class Registry:
    entries: dict[str, dict[str, PluginEntry]] = field(default_factory=lambda: {k: {} for k in KINDS})
    broken: list[BrokenPlugin] = field(default_factory=list)
    clashes: dict[tuple[str, str], list[str]] = field(default_factory=dict)  # (kind, name) -> the plugins claiming it
    digests: dict[str, str] = field(default_factory=dict)  # plugin -> its package's files when it was loaded

    def clash_message(self, kind: str, name: str) -> str:
        human = KINDS[kind][2]
        return (f"{len(self.clashes[(kind, name)])} plugins register the {human} {name!r}: "
                f"{' and '.join(self.clashes[(kind, name)])}; uninstall or rename all but one of them")

    def all_entries(self) -> list[PluginEntry]:
        return [e for kind in KINDS for e in sorted(self.entries[kind].values(), key=lambda e: e.name)]


@dataclass(frozen=True)
class _Source:
    plugin: str
    distribution: str
    version: str


_registry: Registry | None = None
_manager: pluggy.PluginManager | None = None


def get_plugin_manager() -> pluggy.PluginManager:
    """The loaded plugin manager (loads plugins on first use)."""
    registry()
    assert _manager is not None
    return _manager


def registry() -> Registry:
    """The registry of every plugin class, built once on first use."""
    global _registry, _manager
    if _registry is None:
        _manager, _registry = load_plugins()
    return _registry


def reset(extra_plugins: tuple[tuple[object, str], ...] = ()) -> Registry:
    """Reload everything (for tests): ``extra_plugins`` are (module-or-object, name) pairs to add."""
    global _registry, _manager
    _manager, _registry = load_plugins(extra_plugins=extra_plugins)
    return _registry


def load_plugins(
    *, extra_plugins: tuple[tuple[object, str], ...] = (), include_entry_points: bool = True
) -> tuple[pluggy.PluginManager, Registry]:
    """Build a fresh plugin manager and registry (defaults, entry points, then ``extra_plugins``)."""
    pm = pluggy.PluginManager(hookspecs.PROJECT_NAME)
    pm.add_hookspecs(hookspecs)
    reg = Registry()
    sources: dict[int, _Source] = {}
    from . import __version__

    for module_name in DEFAULT_PLUGINS:
        source = _Source(module_name, "ncframe", __version__)
        try:
            module = importlib.import_module(module_name)
        except Exception as exc:  # a built-in that cannot import (missing dependency)
            _reraise_interrupt(exc)
            reg.broken.append(BrokenPlugin(module_name, "ncframe", __version__, _describe(exc)))
            continue
        _register(pm, module, module_name, source, sources, reg)

    if include_entry_points:
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            dist = ep.dist.name if ep.dist is not None else "unknown"
            ver = ep.dist.version if ep.dist is not None else "unknown"
            source = _Source(f"{ep.name} = {ep.value}", dist, ver)
            try:
                obj = ep.load()
            except (Exception, SystemExit) as exc:  # SystemExit: a module that runs argparse on import
                _reraise_interrupt(exc)
                reg.broken.append(
                    BrokenPlugin(
                        source.plugin,
                        dist,
                        ver,
                        f"entry point {ep.name!r} of distribution {dist} {ver} failed to import: {_describe(exc)}",
                    )
                )
                continue
            _register(pm, obj, f"ep:{ep.name}", source, sources, reg)

    for obj, name in extra_plugins:
        _register(pm, obj, name, _Source(name, "(registered in-process)", ""), sources, reg)

    for kind, (hook_name, bases, human) in KINDS.items():
        hook = getattr(pm.hook, hook_name)
        for impl in hook.get_hookimpls():
            source = sources[id(impl.plugin)]
            register = _make_register(kind, bases, human, source, reg)
            before = dict(reg.entries[kind])
            clashes = {k: list(v) for k, v in reg.clashes.items()}
            reported = len(reg.broken)
            try:
                impl.function(register=register)
            except (Exception, SystemExit) as exc:
                # a hook that did not finish registered an unknown part of what it meant to: none of it is used,
                # and what it displaced (a name another plugin holds, now a clash) is put back as it was
                dropped = sorted(n for n, e in reg.entries[kind].items() if before.get(n) is not e)
                reg.entries[kind] = before
                reg.clashes.clear()
                reg.clashes.update(clashes)
                # a clash it reported is undone with it; its other refusals (a class without a name...) stay true
                reg.broken[reported:] = [b for b in reg.broken[reported:] if b not in register.clash_reports]
                reg.broken.append(
                    BrokenPlugin(
                        source.plugin,
                        source.distribution,
                        source.version,
                        f"hook {hook_name} of {source.plugin} ({source.distribution}) raised: {_describe(exc)}"
                        + (f"; what it registered before that is not used: {', '.join(dropped)}" if dropped else ""),
                    )
                )
    return pm, reg


def _register(
    pm: pluggy.PluginManager,
    obj: object,
    name: str,
    source: _Source,
    sources: dict[int, _Source],
    reg: Registry,
) -> None:
    try:
        pm.register(obj, name=name)
    except Exception as exc:  # pluggy validates hook signatures here
        reg.broken.append(BrokenPlugin(source.plugin, source.distribution, source.version, _describe(exc)))
        return
    sources[id(obj)] = source
    if source.distribution != "ncframe":  # ncframe's own files are digested once, at import (fingerprint)
        reg.digests[source.plugin] = package_digest(obj.__name__ if isinstance(obj, types.ModuleType)
                                                    else type(obj).__module__)
    for problem in _unhooked(obj):
        reg.broken.append(BrokenPlugin(source.plugin, source.distribution, source.version,
                                       f"plugin {source.plugin} ({source.distribution}): {problem}"))


HOOK_NAMES = tuple(hook for hook, _, _ in KINDS.values())


def _unhooked(obj: object) -> list[str]:
    """Hook functions that would never run, which pluggy skips without a word (the plugin's classes would just
    be missing): a marked function whose hook name (its name, or ``specname``) is not an ncframe hook, and an
    unmarked function named like one (exactly, or a near miss such as ``register_simulator``)."""
    import difflib

    marker = f"{hookspecs.PROJECT_NAME}_impl"
    problems = []
    for attr in sorted(dir(obj)):
        function = getattr(obj, attr, None)
        if not callable(function) or isinstance(function, type):
            continue
        options = getattr(function, marker, None)
        if isinstance(options, dict):
            hook = options.get("specname") or attr
            if hook not in HOOK_NAMES:
                problems.append(f"{attr} is marked @ncframe.hookimpl but {hook!r} is not an ncframe hook, so it "
                                f"never runs; the hooks are {', '.join(HOOK_NAMES)}")
        elif attr in HOOK_NAMES:
            problems.append(f"{attr} is not marked @ncframe.hookimpl, so it never runs; add the decorator")
        elif attr.startswith("register") and (near := difflib.get_close_matches(attr, HOOK_NAMES, n=1, cutoff=0.85)):
            problems.append(f"{attr} is not an ncframe hook (did you mean {near[0]}, marked @ncframe.hookimpl?), "
                            "so it never runs")
    return problems


def _make_register(kind: str, bases: tuple[type, ...], human: str, source: _Source, reg: Registry):
    def refuse(problem: str) -> None:  # recorded, not raised: the hook's other classes still register
        reg.broken.append(BrokenPlugin(source.plugin, source.distribution, source.version, problem))

    def register(cls: Any) -> None:
        where = f"plugin {source.plugin} ({source.distribution})"
        if not isinstance(cls, type) or not issubclass(cls, bases):
            expected = " or ".join(f"ncframe.api.{b.__name__}" for b in bases)
            return refuse(f"{where} registered {cls!r} as a {human}; expected a subclass of {expected}")
        name = getattr(cls, "name", None)
        if not isinstance(name, str) or not name:
            return refuse(f"{where} registered {cls.__name__} without a non-empty string 'name'")
        if kind == "simulator":  # counts set per instance are checked when the simulator is built
            for attr in ("n_inputs", "n_outputs"):
                value = getattr(cls, attr, None)
                if value is not None and not _positive_int(value):
                    return refuse(f"{where} registered the simulator {cls.__name__} whose {attr!r} is {value!r}; "
                                  f"it must be the task's number of network {attr[2:]} (a positive int)")
            speed = getattr(cls, "speed_settings", ())
            if not isinstance(speed, (tuple, list, frozenset, set)) or not all(isinstance(k, str) for k in speed):
                return refuse(f"{where} registered the simulator {cls.__name__} whose 'speed_settings' is {speed!r}; "
                              "it must be a tuple of setting names, e.g. ('threads',)")
        if (entry := reg.entries[kind].get(name)) is not None and entry.cls is cls and entry.plugin == source.plugin:
            return  # the same class registered again by the same plugin: nothing is ambiguous
        existing = reg.entries[kind].pop(name, None)
        if existing is not None or (kind, name) in reg.clashes:
            # which one would run would depend on install order: none does; the name is refused when asked for
            claims = reg.clashes.setdefault(
                (kind, name), [_claim(existing.plugin, existing.distribution, existing.version, existing.cls)]
                if existing else [])
            claims.append(_claim(source.plugin, source.distribution, source.version, cls))
            report = BrokenPlugin(source.plugin, source.distribution, source.version, reg.clash_message(kind, name))
            reg.broken.append(report)
            register.clash_reports.append(report)
            return
        description = (getattr(cls, "description", "") or (cls.__doc__ or "").strip()).splitlines()
        reg.entries[kind][name] = PluginEntry(
            kind, name, cls, description[0] if description else "", source.distribution, source.version,
            source.plugin,
        )

    register.clash_reports = []  # what a hook that then fails must take back
    return register


def _claim(plugin: str, distribution: str, version: str, cls: type) -> str:
    """One side of a name clash, with its class: a subclass that forgot its own ``name`` inherits its base's."""
    inherited = "name" not in vars(cls)
    owner = next((b for b in cls.__mro__[1:] if "name" in vars(b)), None) if inherited else None
    why = f", its 'name' inherited from {owner.__module__}.{owner.__qualname__}" if owner is not None else ""
    return f"{plugin} ({distribution} {version}: class {cls.__module__}.{cls.__qualname__}{why})"


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _first_line(text: str, limit: int = 200) -> str:
    line = text.strip().splitlines()[0] if text.strip() else ""
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _describe(exc: BaseException) -> str:
    return "".join(traceback.format_exception_only(type(exc), exc)).strip()


# ------------------------------------------------------------------ typed getters
def get_entry(kind: str, name: str) -> PluginEntry:
    """The entry for ``name`` of ``kind``; unknown names list the known ones (and broken plugins)."""
    reg = registry()
    if (kind, name) in reg.clashes:
        raise DuplicatePluginError(reg.clash_message(kind, name))
    try:
        return reg.entries[kind][name]
    except KeyError:
        import difflib

        human = KINDS[kind][2]
        known = ", ".join(sorted(reg.entries[kind])) or "(none)"
        message = f"unknown {human} {name!r}; known {PLURALS.get(human, human + 's')}: {known}"
        near = difflib.get_close_matches(str(name), list(reg.entries[kind]), n=1, cutoff=0.6)
        if near:
            message += f" (did you mean {near[0]!r}?)"
        if reg.broken:
            why = "; ".join(f"{b.plugin}: {_first_line(b.error)}" for b in reg.broken)
            message += f". Broken plugins that may have provided it: {why} (see `ncframe plugins`)"
        raise UnknownPluginError(message) from None


def distributions(components: list[tuple[str, str | None]]) -> set[str]:
    """The distributions providing these (kind, name) components (a None name: that component is not used)."""
    return {get_entry(kind, name).distribution for kind, name in components if name}


def get_growth_strategy(name: str) -> type[GrowthStrategy] | type[TopologyEvolver]:
    return get_entry("growth_strategy", name).cls


def get_simulator(name: str) -> type[Simulator]:
    return get_entry("simulator", name).cls


def get_trainer(name: str) -> type[Trainer]:
    return get_entry("trainer", name).cls


def get_executor(name: str) -> type[Executor]:
    return get_entry("executor", name).cls


def plugin_versions() -> dict[str, str]:
    """Distribution -> version for every distribution that provided a plugin (for manifests)."""
    reg = registry()
    return {e.distribution: e.version for e in reg.all_entries()}


def _reraise_interrupt(exc: BaseException) -> None:
    """Ctrl-C while an extension module initialises comes back as an ImportError ("initialization failed") with
    the KeyboardInterrupt as its context: the user stopped the command, the plugin is not broken."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            raise KeyboardInterrupt from None
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__


def construct(cls: type, settings: dict[str, Any], who: str) -> Any:
    """``cls(**settings)`` for a plugin's component, named ``who`` (e.g. "simulator 'racecar'") in errors: settings
    its constructor cannot take are a ConfigError; ncframe's own errors pass as they are; any other exception
    from inside it (a missing data file, a bug) is a PluginError with its type, message and last frames. The
    component must report every given setting in ``settings()`` (:func:`ncframe.api.check_settings_reported`)."""
    import inspect

    try:
        component = cls(**settings)
    except NcframeError:
        raise
    except Exception as exc:
        if isinstance(exc, TypeError):  # settings it cannot take, or a TypeError from inside it: the signature says
            try:
                inspect.signature(cls).bind(**settings)
            except TypeError:
                raise ConfigError(f"{who}: bad settings {sorted(settings)}: {exc}") from None
            except ValueError:  # no signature to read
                pass
        raise PluginError(f"{who} could not be constructed with settings {settings!r}:\n{failure_text(exc)}") from None
    check_settings_reported(component, settings, who)
    return component
