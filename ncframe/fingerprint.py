"""What decides a stage's results in one process: the code it runs and the numerical libraries under it.

A Dask worker is compared with the process that starts a pipeline before it gets a stage: a worker
with other ncframe or plugin code would give other results without a word. The source digests are
taken once per process, at the first call, so a long-running worker that loaded its code before
the files changed (a ``git pull`` with the workers left up) reports the code it loaded, not the
files now on disk.
"""

from __future__ import annotations

import functools
import hashlib
import platform
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

IN_PROCESS = "(registered in-process)"  # plugins a test registers in its own process: no worker can have them

#: The numerical libraries whose versions decide results besides ncframe and its plugins.
PACKAGES = ("numpy", "scipy", "mujoco", "numba", "pyarrow")


@functools.lru_cache(maxsize=1)
def environment_fingerprint() -> dict[str, Any]:
    """Python, ncframe's version and source digest, every plugin distribution's version and source digest,
    and :data:`PACKAGES`' versions; computed once per process (see the module docstring)."""
    from . import __version__
    from .plugins import registry

    plugins: dict[str, dict[str, str]] = {}
    for entry in registry().all_entries():
        if entry.distribution in plugins or entry.distribution in ("ncframe", IN_PROCESS):
            continue
        plugins[entry.distribution] = {"version": entry.version, "source": _package_digest(entry.cls.__module__)}
    packages = {}
    for name in PACKAGES:
        try:
            packages[name] = version(name)
        except PackageNotFoundError:
            packages[name] = None
    return {"python": platform.python_version(), "ncframe": __version__,
            "ncframe_source": _digest(Path(__file__).resolve().parent), "plugins": plugins, "packages": packages}


def differences(here: dict[str, Any], there: dict[str, Any]) -> list[str]:
    """What differs between two fingerprints, in words ("mujoco 3.3.0 there, 3.3.1 here")."""
    out = []
    for key, what in (("python", "Python"), ("ncframe", "ncframe"), ("ncframe_source", "ncframe's source files")):
        if here.get(key) != there.get(key):
            out.append(f"{what} {there.get(key)} there, {here.get(key)} here")
    mine, theirs = here.get("plugins") or {}, there.get("plugins") or {}
    for name in sorted(set(mine) | set(theirs)):
        a, b = mine.get(name), theirs.get(name)
        if a is None or b is None:
            out.append(f"plugin {name} {'missing' if b is None else b['version']} there, "
                       f"{'missing' if a is None else a['version']} here")
        elif a["version"] != b["version"]:
            out.append(f"plugin {name} {b['version']} there, {a['version']} here")
        elif a["source"] != b["source"]:
            out.append(f"plugin {name}'s source files {b['source']} there, {a['source']} here")
    mine, theirs = here.get("packages") or {}, there.get("packages") or {}
    for name in sorted(set(mine) | set(theirs)):
        if mine.get(name) != theirs.get(name):
            out.append(f"{name} {theirs.get(name) or 'missing'} there, {mine.get(name) or 'missing'} here")
    return out


def _package_digest(module_name: str) -> str:
    """Digest of the source files of the top-level package that holds ``module_name`` (one file for a
    single-module plugin)."""
    top = sys.modules.get(module_name.partition(".")[0])
    where = getattr(top, "__file__", None)
    if where is None:
        return "unknown"
    path = Path(where).resolve()
    return _digest(path.parent if path.name == "__init__.py" else path)


def _digest(root: Path) -> str:
    files = sorted(root.rglob("*.py")) if root.is_dir() else [root]
    digest = hashlib.sha256()
    for path in files:
        name = path.relative_to(root) if root.is_dir() else path.name
        digest.update(str(name).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]
