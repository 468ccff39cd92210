"""Built-in trainers, registered through the same hook a third-party plugin uses."""

from __future__ import annotations

from .hookspecs import Register, hookimpl


@hookimpl
def register_trainers(register: Register) -> None:
    from .ga import GATrainer

    register(GATrainer)
