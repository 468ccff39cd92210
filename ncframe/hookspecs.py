"""Hook markers and specifications: nothing else lives here.

Each hook receives a ``register`` callback. Call it once per class you provide;
core checks the class, keys it by its ``name`` and records your distribution.
"""

from __future__ import annotations

from collections.abc import Callable

import pluggy

PROJECT_NAME = "ncframe"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)

Register = Callable[[type], None]


@hookspec
def register_growth_strategies(register: Register) -> None:
    """Register growth strategies.

    Call ``register(cls)`` for each subclass of :class:`ncframe.api.GrowthStrategy`
    (grows a topology between GA stages) or :class:`ncframe.api.TopologyEvolver`
    (searches topology and weights together, like NEAT). ``cls.name`` is the name
    users type (``ncframe run --strategy NAME``, ``strategy = "NAME"`` in a pipeline).
    """


@hookspec
def register_simulators(register: Register) -> None:
    """Register simulators (tasks).

    Call ``register(cls)`` for each subclass of :class:`ncframe.api.Simulator`;
    ``cls.name`` is what ``--task NAME`` selects.
    """


@hookspec
def register_trainers(register: Register) -> None:
    """Register weight trainers.

    Call ``register(cls)`` for each subclass of :class:`ncframe.api.Trainer`;
    ``cls.name`` is what ``trainer = "NAME"`` selects.
    """


@hookspec
def register_executors(register: Register) -> None:
    """Register executors that run pipeline tasks.

    Call ``register(cls)`` for each subclass of :class:`ncframe.api.Executor`;
    ``cls.name`` is what ``--executor NAME`` selects.
    """
