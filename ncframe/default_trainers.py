"""Built-in trainers, registered through the same hook a third-party plugin uses."""

from __future__ import annotations

from .hookspecs import Register, hookimpl


@hookimpl
def register_trainers(register: Register) -> None:
    del register  # the GA trainer registers here once it lands
