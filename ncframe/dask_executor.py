"""The ``dask`` executor: pipeline stages on a Dask cluster (an existing scheduler, or a local cluster).

Results never depend on the executor (every task derives its seed from its own identity), so the
only ways a cluster could change them are workers running other code or libraries: each worker's
:func:`ncframe.fingerprint.environment_fingerprint` is compared with this process's before it gets a
stage: the run stops (its running stages finish first) rather than use one that differs.
"""

from __future__ import annotations

import functools
import logging
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any, ClassVar, TextIO

from .api import Executor
from .errors import ConfigError, ExecutorError
from .executors import _chained, _refuse_unknown, describe_item
from .fingerprint import differences, environment_fingerprint, machine_differences

RECOUNT_S = 5.0  # how often a waiting executor counts the cluster's workers again
NO_WORKER_NOTICE_S = 60.0  # how often it says so while no usable worker is there
CONNECT_TIMEOUT_S = 10  # dask's default is 30 s of silence before "cannot connect"
RESUME = "the finished stages are kept: run the same command again to resume"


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
        if scheduler is not None and not scheduler.strip():  # an unset shell variable: not a local cluster
            raise ConfigError("executor 'dask': --scheduler is empty; give the scheduler's address (e.g. "
                              "tcp://10.0.0.5:8786), or leave it out for a local cluster (is a shell variable unset?)")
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
        self.notices: TextIO = sys.stderr  # where waiting for workers and refused workers are reported
        self._client = None
        self._cluster = None
        self._good: set[str] = set()  # worker addresses whose environment matched this process's
        self._expected: dict[str, Any] | None = None  # what the check of new workers expects (None: this process)
        self._last_notice = 0.0

    def start(self) -> None:
        """Connect, and refuse a cluster with a worker of another environment before any stage runs."""
        self._connect()
        self._check_new_workers()

    def _connect(self):
        from distributed import Client, LocalCluster

        if self._client is None:
            if self.scheduler:
                try:
                    _check_it_speaks(self.scheduler, CONNECT_TIMEOUT_S)
                    self._client = Client(self.scheduler, timeout=CONNECT_TIMEOUT_S)
                except Exception as exc:  # unreachable, not an address, or something else listening there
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
                    scheduler_kwargs={"dashboard_address": ":0"},  # its HTTP endpoints: any free port, no warning
                    preload=[__name__],  # dask_setup below, in each worker
                )
                self._client = Client(self._cluster)
        return self._client

    # ------------------------------------------------------------------ workers
    def _check_new_workers(self, threads: dict[str, int] | None = None) -> None:
        """Compare the environment of workers not seen before with this process's; a mismatch is an
        ExecutorError naming only the workers that differ (at start: before any stage runs; later: the
        pipeline submits nothing more, lets the running stages finish, then raises it)."""
        client = self._client
        new = [w for w in (client.nthreads() if threads is None else threads) if w not in self._good]
        if not new:
            return
        expected = self._expected or environment_fingerprint()
        found = client.run(environment_fingerprint, workers=new, on_error="return")
        still_there = set(client.nthreads())
        refused = []
        for worker in new:
            there = found.get(worker)
            if worker not in still_there or _is_connection_failure(there):
                continue  # it left, or could not be reached this time: checked when it is counted again
            if isinstance(there, dict):
                problems = differences(expected, there)
            else:  # e.g. ncframe not importable there: the function cannot even be unpickled
                problems = [f"it cannot run this ncframe ({type(there).__name__}: {there})"]
            if problems:
                refused.append(f"worker {worker} runs another environment than this process ({'; '.join(problems)})")
            else:
                self._good.add(worker)
                other = machine_differences(expected.get("machine") or {}, there.get("machine") or {})
                if other:  # the same code on another kind of machine: said, not refused (the digits usually agree)
                    self._notice(f"worker {worker} runs on another kind of machine than this process "
                                 f"({'; '.join(other)}): its stages may differ from a local run's in the last bits "
                                 "(docs/output-schema.md, \"Determinism\")")
        if refused:
            raise ExecutorError(
                f"executor 'dask': {'; '.join(refused)}. {'Its' if len(refused) == 1 else 'Their'} stages could "
                f"differ from a local run's, so no stage goes to the cluster while "
                f"{'it is' if len(refused) == 1 else 'they are'} there: install the same ncframe, plugins and "
                "libraries there as here (e.g. the same virtual environment and checkout), or stop "
                f"{'that worker' if len(refused) == 1 else 'those workers'}; {RESUME}")

    def _slots(self) -> int:
        """Threads of the workers now (0 while there is none: the pipeline waits), after checking those that
        joined since the last count."""
        counts = self._client.nthreads()
        self._check_new_workers(counts)
        threads = sum(counts.values())
        if not threads and time.monotonic() - self._last_notice > NO_WORKER_NOTICE_S:
            self._last_notice = time.monotonic()
            self._notice(f"no worker at {self.scheduler or 'the local cluster'}; waiting (start one with "
                         f"`dask worker {self.scheduler or 'ADDRESS'}`)")
        return threads

    def _notice(self, text: str) -> None:
        self.notices.write(f"executor 'dask': {text}\n")
        self.notices.flush()

    def _submit(self, fn: Callable[[Any], Any], item: Any):
        """Every stage checks, on the worker that runs it, that the worker's environment is this process's
        (the check above only sees workers before they get work; a restarted one, or a stage moved after a
        worker died, could land elsewhere)."""
        return self._client.submit(functools.partial(_run_checked, fn, environment_fingerprint()), item, pure=False)

    # ---------------------------------------------------------------- running
    def run(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        from distributed import as_completed

        self._connect()
        self._check_new_workers()
        futures = [self._submit(fn, item) for item in items]
        try:
            for future in as_completed(futures):
                yield future.result()
        except Exception as exc:
            self._raise(exc, None)

    def run_chained(
        self, fn: Callable[[Any], Any], items: Iterable[Any], follow: Callable[[Any], Iterable[Any]]
    ) -> Iterator[Any]:
        """As the local executor: follow-up items go ahead of items still waiting, and at most as many items
        are in flight as the workers have threads (counted again every few seconds, so that workers
        joining later get work). After a failure nothing more is submitted, the items running finish and are
        yielded, then it raises: only those, not every first stage of the pipeline, run on after an error."""
        from distributed import TimeoutError as DaskTimeout
        from distributed import wait as dask_wait

        self._connect()

        def any_done(running: set) -> set:
            if not running:  # no worker to give a stage to yet
                time.sleep(RECOUNT_S)
                return set()
            try:
                return set(dask_wait(list(running), timeout=RECOUNT_S, return_when="FIRST_COMPLETED")[0])
            except DaskTimeout:  # nothing finished: count the workers again
                return set()

        try:
            with _quiet_client_log():
                yield from _chained(lambda item: self._submit(fn, item), any_done, self._slots, deque(items), follow,
                                    set(), self._raise, taken=lambda future: future.release())
        except ExecutorError:
            raise
        except Exception as exc:  # the connection to the scheduler lost while waiting
            if not _is_cluster_failure(exc):
                raise
            self._raise(exc, None)

    def _raise(self, failure: BaseException, item: Any) -> None:
        """Raise ``failure``; the cluster's own failures as an ExecutorError that says what to do."""
        from distributed.scheduler import KilledWorker

        what = describe_item(item) if item is not None else "a stage"
        if isinstance(failure, KilledWorker):
            raise ExecutorError(
                f"executor 'dask': {what} ended the worker process that ran it, as many times as the cluster allows "
                f"(its `allowed-failures`; dask gave up: {failure}); out of memory, or a crash in compiled code? "
                f"{RESUME}"
            ) from None
        if _is_cluster_failure(failure):
            raise ExecutorError(
                f"executor 'dask': the connection to the scheduler at {self.scheduler or 'the local cluster'} was "
                f"lost ({type(failure).__name__}: {str(failure).splitlines()[0] if str(failure) else 'no details'}); "
                f"{RESUME} once the scheduler and workers are up"
            ) from None
        raise failure

    def close(self) -> None:
        """Disconnect. A stage a worker is computing cannot be interrupted: after Ctrl-C it runs to its end on
        the cluster for nobody, and a resume started at once queues behind it."""
        self._good = set()
        if self._client is not None:
            with _quiet_client_log():  # closing a client that lost its scheduler logs the cancelled reconnection
                self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def settings(self) -> dict[str, Any]:
        return {"scheduler": self.scheduler, "workers": self.workers}

    def capacity(self) -> int:
        """The cluster's worker threads now (an existing scheduler's workers are not in ``settings()``)."""
        if self._client is not None:
            try:
                threads = sum(self._client.nthreads().values())
            except Exception:  # the scheduler went away: the run's own loop says so
                threads = 0
            if threads:
                return threads
        return self.workers or 1


@contextmanager
def _quiet_client_log() -> Iterator[None]:
    """A lost scheduler is said once, as the ExecutorError the run raises: not also as the client's reconnection
    tracebacks (logged by distributed while the run waits, and when the client is closed)."""
    client_log = logging.getLogger("distributed.client")
    level = client_log.level
    client_log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        client_log.setLevel(level)


def _check_it_speaks(address: str, seconds: float) -> None:
    """Raise unless something at the TCP ``address`` speaks first within ``seconds``, as a Dask scheduler does (its
    handshake): ``Client(timeout=)`` bounds the connect, not the handshake, so a port where another service
    accepts and stays silent would hang the pipeline for good. Other transports (tls://, ...) are left to dask."""
    import socket

    from distributed.comm import parse_address, parse_host_port

    scheme, location = parse_address(address)
    if scheme != "tcp":
        return
    host, port = parse_host_port(location)
    # (the scheduler logs "Connection from ... closed before handshake completed" for this probe, at INFO: harmless)
    with socket.create_connection((host, port), timeout=seconds) as probe:
        probe.settimeout(seconds)
        try:
            first = probe.recv(1)
        except socket.timeout:
            raise TimeoutError(f"something accepted the connection but said nothing for {seconds:.0f} s, which a "
                               "Dask scheduler would have; is another service listening on that port?") from None
    if not first:
        raise ConnectionError("something accepted the connection and closed it without a word: not a Dask scheduler")


def _run_checked(fn: Callable[[Any], Any], expected: dict[str, Any], item: Any) -> Any:
    """Run ``fn(item)`` on a worker, unless the worker's environment differs from ``expected``."""
    problems = differences(expected, environment_fingerprint())
    if problems:
        from distributed import get_worker

        raise ExecutorError(f"executor 'dask': worker {get_worker().address} runs another environment than the "
                            f"pipeline's process ({'; '.join(problems)}), so it did not run {describe_item(item)}: "
                            f"install the same ncframe, plugins and libraries there, or stop that worker; {RESUME}")
    return fn(item)


def _comm_closed() -> type:
    try:
        from distributed.comm.core import CommClosedError
    except ImportError:  # pragma: no cover - moved in some distributed versions
        return OSError
    return CommClosedError


def _is_connection_failure(value: Any) -> bool:
    """``client.run``'s answer for a worker it could not reach (left, or a dropped connection)."""
    return isinstance(value, (OSError, _comm_closed(), TimeoutError))


def _is_cluster_failure(exc: BaseException) -> bool:
    """A failure of the cluster rather than of a stage: cancelled futures, a lost scheduler connection."""
    from concurrent.futures import CancelledError

    from distributed.client import FuturesCancelledError

    return isinstance(exc, (CancelledError, FuturesCancelledError, _comm_closed()))


def dask_setup(worker: Any) -> None:
    """Dask's preload hook, run in each worker of the local cluster: a Ctrl-C in the terminal reaches the whole
    process group, and the workers would each print a KeyboardInterrupt traceback, then a warning per cancelled
    stage; the pipeline stops them and says so itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
