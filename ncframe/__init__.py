"""ncframe: grow neural-network topologies and reproduce Jorgensen, Haynes and Norlund's experiments.

The public API a plugin author may use is re-exported here and in :mod:`ncframe.api`.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

from . import fingerprint  # noqa: F401  (digests ncframe's files as this process imports them)

try:
    __version__ = version("ncframe")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+unknown"

#: public name -> the module that defines it. Imported on first use (PEP 562), so that ``import ncframe`` and the
#: ``ncframe`` command start without numpy, numba and pyarrow: ``ncframe --version`` in a fraction of a second, and
#: a Ctrl-C in a command's first moments lands where the command reports it, not in an import.
_EXPORTS = {
    **dict.fromkeys(("Evaluation", "Executor", "GenerationRecord", "GrowthResult", "GrowthStrategy", "Policy",
                     "Simulator", "TopologyEvolver", "Trainer", "TrainingResult", "as_seed_sequence"), "api"),
    **dict.fromkeys(("CompiledNetwork", "PopulationPolicy"), "compiled"),
    "hookimpl": "hookspecs",
    **dict.fromkeys(("Connection", "Network", "Neuron", "layered_network"), "network"),
}

if TYPE_CHECKING:  # what type checkers and IDEs see; at run time __getattr__ imports on demand
    from .api import (Evaluation, Executor, GenerationRecord, GrowthResult, GrowthStrategy, Policy, Simulator,
                      TopologyEvolver, Trainer, TrainingResult, as_seed_sequence)
    from .compiled import CompiledNetwork, PopulationPolicy
    from .hookspecs import hookimpl
    from .network import Connection, Network, Neuron, layered_network


if not TYPE_CHECKING:  # hidden from type checkers: a module __getattr__ makes every ncframe.X typo pass as Any

    def __getattr__(name: str) -> Any:
        """A public name, or a submodule (``ncframe.complexity``), imported when first asked for."""
        if name in _EXPORTS:
            value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
            globals()[name] = value  # once: later lookups are plain attribute reads
            return value
        if not name.startswith("_"):
            try:
                return importlib.import_module(f".{name}", __name__)
            except ModuleNotFoundError as exc:
                if exc.name != f"{__name__}.{name}":  # the submodule exists but an import inside it failed
                    raise
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


__all__ = [
    "CompiledNetwork",
    "Connection",
    "Evaluation",
    "Executor",
    "GenerationRecord",
    "GrowthResult",
    "GrowthStrategy",
    "Network",
    "Neuron",
    "Policy",
    "PopulationPolicy",
    "Simulator",
    "TopologyEvolver",
    "Trainer",
    "TrainingResult",
    "__version__",
    "as_seed_sequence",
    "hookimpl",
    "layered_network",
]
