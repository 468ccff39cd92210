"""ncframe: grow neural-network topologies and reproduce Jorgensen, Haynes and Norlund's experiments.

The public API a plugin author may use is re-exported here and in :mod:`ncframe.api`.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from .api import (
    Evaluation,
    Executor,
    GenerationRecord,
    GrowthResult,
    GrowthStrategy,
    Policy,
    Simulator,
    TopologyEvolver,
    Trainer,
    TrainingResult,
    as_seed_sequence,
)
from . import fingerprint  # noqa: F401  (digests ncframe's files as this process imports them)
from .compiled import CompiledNetwork, PopulationPolicy
from .hookspecs import hookimpl
from .network import Connection, Network, Neuron, layered_network

try:
    __version__ = version("ncframe")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+unknown"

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
