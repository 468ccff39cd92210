"""Built-in executors, registered through the same hook a third-party plugin uses."""

from __future__ import annotations

from .hookspecs import Register, hookimpl


@hookimpl
def register_executors(register: Register) -> None:
    from .dask_executor import DaskExecutor
    from .executors import LocalExecutor

    register(LocalExecutor)
    register(DaskExecutor)
