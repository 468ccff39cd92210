"""The plugin hook: registers :class:`NeatEvolver` under the name ``neat``."""

from __future__ import annotations

import ncframe


@ncframe.hookimpl
def register_growth_strategies(register) -> None:
    from .evolver import NeatEvolver

    register(NeatEvolver)
