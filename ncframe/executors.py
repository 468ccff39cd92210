"""Built-in executors: run independent pipeline tasks in this process or in worker processes.

Results never depend on the executor: every task derives its seed from its own identity.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, ClassVar

from .api import Executor
from .errors import ConfigError


class LocalExecutor(Executor):
    """Worker processes on this machine, one per core by default; ``workers=1`` runs in-process."""

    name: ClassVar[str] = "local"
    description: ClassVar[str] = "worker processes on this machine (one per core by default)"

    def __init__(self, workers: int | None = None):
        if workers is None:
            workers = os.cpu_count() or 1
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise ConfigError(f"executor 'local': workers must be a positive integer, got {workers!r}")
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def run(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        items = list(items)
        if self.workers == 1:
            for item in items:
                yield fn(item)
            return
        if self._pool is None:
            # spawn: MuJoCo and BLAS thread pools do not survive fork reliably.
            self._pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"))
        pending = {self._pool.submit(fn, item) for item in items}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield future.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def settings(self) -> dict[str, Any]:
        return {"workers": self.workers}
