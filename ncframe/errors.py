"""One error tree for ncframe.

Library code raises these; only the CLI turns them into ``click.ClickException``.
Every message names the offending thing and says what to do about it.
"""

from __future__ import annotations


class NcframeError(Exception):
    """Base of every error ncframe raises on purpose."""


class ConfigError(NcframeError, ValueError):
    """A configuration value (pipeline file, trainer or strategy settings) is invalid."""


class NetworkError(NcframeError, ValueError):
    """A network is malformed: unknown ids, duplicate connections, cycles, bad JSON."""


class NetworkFormatError(NetworkError):
    """A network JSON document cannot be read (wrong format name, version, or fields)."""


class ComplexityError(NcframeError, ValueError):
    """Neural complexity cannot be computed for this input (e.g. no stationary covariance)."""


class SimulationError(NcframeError):
    """A simulator was asked to do something it cannot (wrong network shape, bad settings)."""


class ExecutorError(NcframeError):
    """An executor cannot start or reach its workers (e.g. a Dask scheduler out of reach)."""


class StageError(NcframeError):
    """A pipeline stage failed (a plugin raised, or its result was unusable); the message names the stage."""


class ReportError(NcframeError):
    """A folder cannot be reported on at all (no results, not a run folder)."""


class PluginError(NcframeError):
    """Base for plugin loading and lookup failures."""


class PluginLoadError(PluginError):
    """A plugin's entry point failed to import or its hook raised."""


class DuplicatePluginError(PluginError):
    """Two plugins registered the same name for the same kind."""


class UnknownPluginError(PluginError, KeyError):
    """A name was asked for that no loaded plugin registered."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0]) if self.args else ""


class PluginTypeError(PluginError, TypeError):
    """A plugin registered something that is not the expected kind of class."""


class PluginResultError(PluginError):
    """A plugin returned something that breaks its contract (a malformed TrainingResult, Evaluation, ...)."""


def failure_text(exc: BaseException) -> str:
    """How a failure inside a plugin is shown: anything but ncframe's own errors (a bug in the plugin) with its
    type, message and last three frames, which point at the plugin's code; ncframe's own errors as their message,
    and, when plugin code made the call that failed (a strategy building a malformed Network), that call's frame."""
    import traceback

    if isinstance(exc, NcframeError):
        caller = plugin_frame(exc)
        return f"{type(exc).__name__}: {exc}" + (f"\n  raised by a call from plugin code:\n{caller}" if caller else "")
    return "".join(traceback.format_exception(exc, limit=-3)).rstrip()


def plugin_frame(exc: BaseException) -> str | None:
    """For an error ncframe's code raised: the deepest frame of ``exc``'s traceback outside ncframe's own package
    and Python's standard library (the plugin code that called into ncframe), formatted as a traceback line. None
    when there is none, or when the error was raised outside ncframe (a plugin raising ConfigError on purpose:
    its message is meant as one clean line)."""
    import os
    import sysconfig
    import traceback

    paths = sysconfig.get_paths()
    own = os.path.dirname(os.path.abspath(__file__)) + os.sep
    stdlib = os.path.abspath(paths["stdlib"]) + os.sep
    installed = tuple(os.path.abspath(paths[k]) + os.sep for k in ("purelib", "platlib"))  # may lie inside stdlib

    def ours(filename: str) -> bool:
        path = os.path.abspath(filename)
        return filename.startswith("<") or path.startswith(own) or (
            path.startswith(stdlib) and not path.startswith(installed))

    if getattr(exc, "about_result", False):  # the simulator's result was refused, not the caller's call
        return None
    frames = traceback.extract_tb(exc.__traceback__)
    if not frames or not os.path.abspath(frames[-1].filename).startswith(own):
        return None
    outside = [f for f in frames if not ours(f.filename)]
    return "".join(traceback.format_list(outside[-1:])).rstrip() if outside else None
