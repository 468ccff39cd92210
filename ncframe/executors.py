"""Built-in executors: run independent pipeline tasks in this process or in worker processes.

Results never depend on the executor: every task derives its seed from its own identity.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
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
        pending.update(_submit(pool, fn, item) for item in items)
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
        yield from _chained(lambda item: _submit(pool, fn, item),
                            lambda running: wait(running, return_when=FIRST_COMPLETED)[0],
                            lambda: self.workers, ready, follow,
                            self._running,  # one set, updated in place (see run)
                            lambda failure, item: self._result_of_failure(failure))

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
        """Shut the workers down. After an interruption (Ctrl-C, kill) a worker may be mid-stage: nobody
        wants its result, so it is stopped, not waited for (a stage writes its files atomically, and a
        resumed run deletes the temporary files of one that was cut short). Stopping them lets the pool
        release its semaphores before ``ncframe pipeline`` exits, instead of multiprocessing's resource
        tracker warning about "leaked semaphore objects"."""
        if self._pool is not None:
            if any(not f.done() for f in self._running):
                workers = getattr(self._pool, "_processes", None) or {}  # the pool has no public list
                for process in list(workers.values()):
                    process.terminate()
            with _sigint_blocked():  # a Ctrl-C now would leave the pool half shut down (its semaphores leaked)
                self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
            self._running = set()

    def settings(self) -> dict[str, Any]:
        return {"workers": self.workers}


def _pool(workers: int) -> ProcessPoolExecutor:
    # spawn: MuJoCo and BLAS thread pools do not survive fork reliably.
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_exit_with_parent, initargs=(os.getpid(),))


def _submit(pool: ProcessPoolExecutor, fn: Callable[[Any], Any], item: Any) -> Any:
    """``pool.submit(fn, item)`` with SIGINT blocked in this thread meanwhile: a submit may start a worker, and a
    worker inherits the blocked signal, so it never sees Ctrl-C, which a terminal sends to the whole process
    group; the pipeline sees it and stops its workers (:meth:`LocalExecutor.close`). A worker interrupted itself
    printed a traceback, and one interrupted while idle could die holding the pool's queue lock, so that the
    shutdown hung. A Ctrl-C pressed during the submit is delivered once it returns, not lost."""
    with _sigint_blocked():
        return pool.submit(fn, item)


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """SIGINT held back in this thread while inside (and in the processes it starts); delivered on leaving."""
    if not hasattr(signal, "pthread_sigmask"):  # not on Windows
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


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
             raise_failure: Callable[[BaseException, Any], None],
             taken: Callable[[Any], None] | None = None) -> Iterator[Any]:
    """The submission loop of both executors' ``run_chained``: at most ``slots()`` futures in flight, a
    result's follow-up items ahead of the items waiting; after a failure nothing more is submitted, the
    running futures finish and their results are yielded, then ``raise_failure(first failure, its item)``.
    ``slots()`` may raise an ExecutorError to stop the run the same way (a worker that must not be used);
    ``taken(future)`` is called once a result is taken (dask releases it: a finished stage held on a worker
    would be computed again if that worker died)."""
    failure: tuple[BaseException, Any] | None = None
    item_of: dict[Any, Any] = {}
    while running or (ready and failure is None):
        if failure is None:
            try:
                room = slots()
            except ExecutorError as exc:
                failure, room = (exc, None), 0
            while ready and len(running) < room:
                item = ready.popleft()
                try:
                    future = submit(item)
                except BrokenProcessPool as exc:  # a worker died since the last wait: the pool takes no more work
                    ready.appendleft(item)
                    failure = failure or (exc, item)
                    break
                item_of[future] = item
                running.add(future)
        done = any_done(running)
        running -= done
        for future in done:
            item = item_of.pop(future, None)
            if future.exception() is not None:  # submit nothing more; let the others finish
                failure = failure or (future.exception(), item)
                continue
            result = future.result()
            if taken is not None:  # e.g. a dask future: the cluster may drop its result now
                taken(future)
            yield result
            if failure is None:
                ready.extendleft(reversed(list(follow(result))))
    if failure is not None:
        raise_failure(*failure)


def describe_item(item: Any) -> str:
    """A pipeline stage as 'stage ARM repeat R step S'; anything else by its repr (for executors' errors)."""
    key = getattr(item, "key", None)
    if isinstance(key, tuple) and len(key) == 3:
        return f"stage {key[0]} repeat {key[1]} step {key[2]}"
    return repr(item)[:80]
