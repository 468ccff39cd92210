"""``DIR/.ncframe.lock``: one ncframe command writing into a folder at a time.

Why: two runs into one folder (two ``ncframe pipeline`` or two ``ncframe run`` commands given the same
``--out``) would delete each other's temporary files and leave a mixture of both runs' files, each
looking finished. The second one is refused instead, naming the first one's process.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import ConfigError

LOCK = ".ncframe.lock"


@contextmanager
def folder_lock(root: str | os.PathLike[str]) -> Iterator[None]:
    """Hold ``root/.ncframe.lock`` (an advisory ``flock``; no locking where the OS has none) while inside."""
    root = Path(root)
    try:
        import fcntl
    except ImportError:  # not POSIX: no locking
        yield
        return
    try:
        handle = open(root / LOCK, "a+", encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot open the run's lock file {root / LOCK}: {exc.strerror or exc}") from None
    with handle:
        if not _take(fcntl, handle):
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            raise ConfigError(f"{root} is being written by another ncframe run ({holder}); wait for it "
                              "to end, or choose another --out") from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()} on {platform.node()}\n")
        handle.flush()
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _take(fcntl, handle, patience_s: float = 0.5) -> bool:
    """Take the lock, trying again for ``patience_s``: :func:`lock_holder` holds it for an instant, and a run
    started in that instant must not be refused as running twice (a real holder keeps it for minutes)."""
    deadline = time.monotonic() + patience_s
    while True:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)


def lock_holder(root: str | os.PathLike[str]) -> str | None:
    """Who holds ``root/.ncframe.lock`` now ("pid N on HOST"), or None when nobody does (or the OS has no locks).
    Only looks: creates nothing, takes the lock for no longer than the test."""
    try:
        import fcntl
    except ImportError:
        return None
    try:
        handle = open(Path(root) / LOCK, encoding="utf-8")
    except OSError:
        return None
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return handle.read().strip() or "another process"
        fcntl.flock(handle, fcntl.LOCK_UN)
    return None
