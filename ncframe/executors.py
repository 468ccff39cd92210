"""Built-in executors: run independent pipeline tasks in this process or in worker processes.

Results never depend on the executor: every task derives its seed from its own identity.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, ClassVar

from .api import Executor
from .errors import ConfigError, ExecutorError


def _refuse_unknown(name: str, unknown: dict[str, Any], known: list[str]) -> None:
    if unknown:
        raise ConfigError(f"executor {name!r}: unknown setting(s) {sorted(unknown)}; known settings: {known}")


class LocalExecutor(Executor):
    """Worker processes on this machine, one per core by default; ``workers=1`` runs in-process."""

    name: ClassVar[str] = "local"
    description: ClassVar[str] = "worker processes on this machine (one per core by default)"

    def __init__(self, workers: int | None = None, **unknown: Any):
        _refuse_unknown("local", unknown, ["workers"])
        if workers is None:
            workers = os.cpu_count() or 1
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise ConfigError(f"executor 'local': workers must be a positive integer, got {workers!r}")
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None
        self._running: set = set()  # futures in flight, so that close() can tell an interrupted run

    def run(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        items = list(items)
        if self.workers == 1:
            for item in items:
                yield fn(item)
            return
        pool = self._start_pool()
        pending = self._running  # one set, updated in place: close() sees every future the moment it exists
        pending.update(pool.submit(fn, item) for item in items)
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            pending -= done
            for future in done:
                yield self._result(future)

    def run_chained(
        self, fn: Callable[[Any], Any], items: Iterable[Any], follow: Callable[[Any], Iterable[Any]]
    ) -> Iterator[Any]:
        """Follow-up items are submitted as soon as their result is taken, ahead of items still waiting
        (a lineage goes on while other lineages wait), with at most ``workers`` items in flight. After a
        failure nothing more is submitted, the items running finish and are yielded, then it raises."""
        ready = deque(items)
        if self.workers == 1:
            while ready:
                result = fn(ready.popleft())
                yield result
                ready.extendleft(reversed(list(follow(result))))
            return
        pool = self._start_pool()
        yield from _chained(lambda item: pool.submit(fn, item),
                            lambda running: wait(running, return_when=FIRST_COMPLETED)[0],
                            lambda: self.workers, ready, follow,
                            self._running,  # one set, updated in place (see run)
                            self._result_of_failure)

    def _start_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = _pool(self.workers)
        return self._pool

    def _result(self, future: Any) -> Any:
        if future.exception() is not None:
            self._result_of_failure(future.exception())
        return future.result()

    def _result_of_failure(self, failure: BaseException) -> None:
        """Raise ``failure``; a worker that died (killed, out of memory) is an ExecutorError, and the broken
        pool is dropped so that the executor can be used again."""
        if isinstance(failure, BrokenProcessPool):
            self._pool = None
            self._running = set()
            raise ExecutorError(
                f"executor 'local': a worker process died ({failure}); the stages it and the other workers were "
                "running are lost, the finished ones are kept: run the same command again to resume"
            ) from None
        raise failure

    def close(self) -> None:
        """Shut the workers down. After an interruption (Ctrl-C, kill) a worker may be mid-stage: it is not
        waited for; it exits when its stage ends, or within a second once this process is gone
        (:func:`_exit_with_parent`), which is how ``ncframe pipeline`` leaves after an interruption."""
        if self._pool is not None:
            busy = any(not f.done() for f in self._running)
            self._pool.shutdown(wait=not busy, cancel_futures=True)
            self._pool = None
            self._running = set()

    def settings(self) -> dict[str, Any]:
        return {"workers": self.workers}


def _pool(workers: int) -> ProcessPoolExecutor:
    # spawn: MuJoCo and BLAS thread pools do not survive fork reliably.
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_exit_with_parent, initargs=(os.getpid(),))


def _exit_with_parent(parent: int) -> None:
    """Worker initializer: end this worker once the process that started it is gone (``kill -9`` of a
    pipeline), instead of finishing its stage for nobody and idling on."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="ncframe-exit-with-parent", daemon=True).start()


def _chained(submit: Callable[[Any], Any], any_done: Callable[[set], set], slots: Callable[[], int],
             ready: deque, follow: Callable[[Any], Iterable[Any]], running: set,
             raise_failure: Callable[[BaseException], None]) -> Iterator[Any]:
    """The submission loop of both executors' ``run_chained``: at most ``slots()`` futures in flight, a
    result's follow-up items ahead of the items waiting; after a failure nothing more is submitted, the
    running futures finish and their results are yielded, then ``raise_failure(first failure)``."""
    failure: BaseException | None = None
    while running or (ready and failure is None):
        if failure is None:
            room = slots()
            while ready and len(running) < room:
                running.add(submit(ready.popleft()))
        done = any_done(running)
        running -= done
        for future in done:
            if future.exception() is not None:  # submit nothing more; let the others finish
                failure = failure or future.exception()
                continue
            result = future.result()
            yield result
            if failure is None:
                ready.extendleft(reversed(list(follow(result))))
    if failure is not None:
        raise_failure(failure)


FINGERPRINT_PACKAGES = ("numpy", "scipy", "mujoco", "numba", "pyarrow")  # what decides results besides ncframe


def environment_fingerprint() -> dict[str, Any]:
    """What decides a stage's results in this process: Python, ncframe's own source (its files' digest, so two
    checkouts with one version number differ), every plugin distribution and the numerical libraries."""
    import hashlib
    import platform
    from importlib.metadata import PackageNotFoundError, version
    from pathlib import Path

    from . import __version__
    from .plugins import plugin_versions

    digest = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    packages = dict(plugin_versions())
    for name in FINGERPRINT_PACKAGES:
        try:
            packages[name] = version(name)
        except PackageNotFoundError:
            packages[name] = None
    return {"python": platform.python_version(), "ncframe": __version__, "ncframe_source": digest.hexdigest()[:16],
            "packages": packages}


def _differences(here: dict[str, Any], there: dict[str, Any]) -> list[str]:
    """What differs between two fingerprints, in words ('mujoco 3.3.0 there, 3.3.1 here')."""
    out = []
    for key in ("python", "ncframe", "ncframe_source"):
        if here.get(key) != there.get(key):
            what = "ncframe's source files" if key == "ncframe_source" else key
            out.append(f"{what} {there.get(key)} there, {here.get(key)} here")
    mine, theirs = here.get("packages") or {}, there.get("packages") or {}
    for name in sorted(set(mine) | set(theirs)):
        if mine.get(name) != theirs.get(name):
            out.append(f"{name} {theirs.get(name) or 'missing'} there, {mine.get(name) or 'missing'} here")
    return out


_DASK_RECOUNT_S = 5.0  # how often a waiting dask executor counts the cluster's worker threads again


class DaskExecutor(Executor):
    """A Dask cluster: ``scheduler`` is an existing scheduler's address; without one a local cluster starts.

    Installed with the ``dask`` extra (``pip install 'ncframe[dask]'``). The local cluster
    uses one single-threaded worker process per core (``workers``), bound to 127.0.0.1.
    """

    name: ClassVar[str] = "dask"
    description: ClassVar[str] = "a Dask cluster (an existing scheduler, or a local cluster on 127.0.0.1)"

    def __init__(self, scheduler: str | None = None, workers: int | None = None, **unknown: Any):
        _refuse_unknown("dask", unknown, ["scheduler", "workers"])
        if scheduler is not None and not isinstance(scheduler, str):
            raise ConfigError(f"executor 'dask': scheduler must be an address string, got {scheduler!r}")
        if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
            raise ConfigError(f"executor 'dask': workers must be a positive integer, got {workers!r}")
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise ConfigError(
                "executor 'dask' needs dask.distributed: pip install 'ncframe[dask]'"
            ) from None
        self.scheduler = scheduler
        self.workers = workers or (None if scheduler else os.cpu_count() or 1)
        self._client = None
        self._cluster = None
        self._checked: set[str] = set()  # worker addresses whose environment matched this one

    def start(self) -> None:
        self._connect()
        self._check_new_workers()

    def _slots(self) -> int:
        """Worker threads of the cluster now (at least 1: an item waits for a worker), after checking the
        environment of workers that joined since the last count."""
        self._check_new_workers()
        return max(1, sum(self._client.nthreads().values()))

    def _check_new_workers(self, expected: dict[str, Any] | None = None) -> None:
        """Refuse workers whose ncframe, plugins or numerical libraries differ from this process's: their
        stages would silently differ from a local run's (or fail far from the cause)."""
        client = self._client
        new = [w for w in client.nthreads() if w not in self._checked]
        if not new:
            return
        expected = expected or environment_fingerprint()
        try:
            found = client.run(environment_fingerprint, workers=new)
        except Exception as exc:  # e.g. ncframe not importable there: the function cannot even be unpickled
            raise ExecutorError(
                f"executor 'dask': cannot run ncframe on worker(s) {', '.join(new)} ({type(exc).__name__}: {exc}); "
                "install the same ncframe and plugins there as here (e.g. the same virtual environment) and "
                "start the workers again"
            ) from None
        for worker, fingerprint in found.items():
            differences = _differences(expected, fingerprint)
            if differences:
                raise ExecutorError(
                    f"executor 'dask': worker {worker} runs another environment than this process "
                    f"({'; '.join(differences)}); its stages could differ from a local run's, so the run stops "
                    "before it starts any: install the same versions there (e.g. the same virtual environment) and "
                    "start the workers again"
                )
            self._checked.add(worker)

    def _connect(self):
        from distributed import Client, LocalCluster

        if self._client is None:
            if self.scheduler:
                try:
                    self._client = Client(self.scheduler)
                except (OSError, ValueError, TypeError) as exc:  # unreachable, or not an address
                    raise ExecutorError(
                        f"executor 'dask': cannot connect to the scheduler at {self.scheduler!r} ({exc}); start one "
                        "there (`dask scheduler` and `dask worker ADDRESS`), check --scheduler (e.g. "
                        "tcp://HOST:8786), or leave it out for a local cluster"
                    ) from None
            else:
                self._cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                )
                self._client = Client(self._cluster)
        return self._client

    def run(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        from distributed import as_completed

        client = self._connect()
        self._check_new_workers()
        futures = client.map(fn, list(items), pure=False)
        for future in as_completed(futures):
            yield future.result()

    def run_chained(
        self, fn: Callable[[Any], Any], items: Iterable[Any], follow: Callable[[Any], Iterable[Any]]
    ) -> Iterator[Any]:
        """As the local executor: follow-up items go ahead of items still waiting, and at most as many items
        are in flight as the cluster has worker threads (counted again every few seconds, so that workers
        joining later get work). After a failure nothing more is submitted, the items running finish and are
        yielded, then it raises: only those, not every first stage of the pipeline, run on after an error."""
        from distributed import TimeoutError as DaskTimeout
        from distributed import wait as dask_wait

        client = self._connect()

        def any_done(running: set) -> set:
            try:
                return set(dask_wait(list(running), timeout=_DASK_RECOUNT_S, return_when="FIRST_COMPLETED")[0])
            except DaskTimeout:  # nothing finished: count the threads again
                return set()

        def raise_failure(failure: BaseException) -> None:
            raise failure

        yield from _chained(lambda item: client.submit(fn, item, pure=False), any_done,
                            self._slots, deque(items), follow, set(), raise_failure)

    def close(self) -> None:
        self._checked = set()
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def settings(self) -> dict[str, Any]:
        return {"scheduler": self.scheduler, "workers": self.workers}
