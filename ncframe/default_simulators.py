"""Built-in simulators, registered through the same hook a third-party plugin uses."""

from __future__ import annotations

from .hookspecs import Register, hookimpl


@hookimpl
def register_simulators(register: Register) -> None:
    from .racecar import RacecarSimulator
    from .xor import XorSimulator

    register(XorSimulator)
    register(RacecarSimulator)
