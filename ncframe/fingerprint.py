"""What decides a stage's results in one process: the code it runs and the numerical libraries under it.

A Dask worker is compared with the process that starts a pipeline before its stages count: a worker
with other ncframe or plugin code would give other results without a word. The digests describe the
code the process loaded, not the files on disk now: ncframe's is taken when ``ncframe`` is imported
(this module is imported by ``ncframe/__init__``), a plugin's when the plugin registry loads it, so a
worker left running across a ``git pull`` still reports its old code. Every file of a package counts
(the shipped topologies too), compiled caches and a wheel's copy of the pipeline files (``_shipped/``) aside, so
that a wheel and a checkout of the same code give the same digest.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

IN_PROCESS = "(registered in-process)"  # plugins a test registers in its own process: no worker can have them

#: The numerical libraries whose versions decide results besides ncframe and its plugins.
PACKAGES = ("numpy", "scipy", "mujoco", "numba", "llvmlite", "pyarrow")


#: Environment variables that choose numerical code paths (OpenBLAS kernels, numpy SIMD loops, glibc's maths
#: variants, numba's target): a run's last bits may depend on them, so they are recorded where set.
NUMERICS_ENV = ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES", "GLIBC_TUNABLES",
                "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NUMBA_OPT")
#: The x86-64 CPU features by which numpy, OpenBLAS and glibc pick their kernels (docs/output-schema.md).
CPU_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f")


def cpu_flags() -> list[str] | None:
    """Which of :data:`CPU_FLAGS` this CPU has (from /proc/cpuinfo; None where it cannot be read, or not x86)."""
    try:
        text = Path("/proc/cpuinfo").read_text(encoding="utf-8")
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("flags"):
            have = set(line.split(":", 1)[1].split())
            return [flag for flag in CPU_FLAGS if flag in have]
    return None


def numerics_env() -> dict[str, str]:
    """The :data:`NUMERICS_ENV` variables set in this process."""
    return {name: os.environ[name] for name in NUMERICS_ENV if name in os.environ}


def machine_fingerprint() -> dict[str, Any]:
    """What of the machine may change a result's last bits without changing any package: architecture, C library,
    CPU features, the environment variables above."""
    return {"machine": platform.machine(), "libc": " ".join(platform.libc_ver()).strip() or None,
            "cpu_flags": cpu_flags(), "numerics_env": numerics_env()}


def machine_differences(here: dict[str, Any], there: dict[str, Any]) -> list[str]:
    """What differs between two machine fingerprints, in words (a warning: the results may still agree)."""
    return [f"{key} {there.get(key)} there, {here.get(key)} here" for key in ("machine", "libc", "cpu_flags",
                                                                           "numerics_env")
            if here.get(key) != there.get(key)]


@functools.lru_cache(maxsize=1)
def environment_fingerprint() -> dict[str, Any]:
    """Python, ncframe's version and source digest, every plugin distribution's version and source digest,
    and :data:`PACKAGES`' versions (computed once per process)."""
    from . import __version__
    from .plugins import registry

    reg = registry()
    plugins: dict[str, dict[str, str]] = {}
    for entry in reg.all_entries():
        if entry.distribution in plugins or entry.distribution in ("ncframe", IN_PROCESS):
            continue
        plugins[entry.distribution] = {"version": entry.version, "source": reg.digests.get(entry.plugin, "unknown")}
    packages = {}
    for name in PACKAGES:
        try:
            packages[name] = version(name)
        except PackageNotFoundError:
            packages[name] = None
    return {"python": platform.python_version(), "ncframe": __version__, "ncframe_source": NCFRAME_SOURCE,
            "plugins": plugins, "packages": packages, "machine": machine_fingerprint()}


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


def package_digest(module_name: str) -> str:
    """Digest of every file of the top-level package that holds ``module_name`` (one file for a single-module
    plugin), taken now."""
    top = sys.modules.get(module_name.partition(".")[0])
    where = getattr(top, "__file__", None)
    if where is None:
        return "unknown"
    path = Path(where).resolve()
    return _digest(path.parent if path.name == "__init__.py" else path)


def _digest(root: Path) -> str:
    if root.is_dir():
        files = sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts
                       and "_shipped" not in p.relative_to(root).parts and p.suffix not in (".pyc", ".nbi", ".nbc"))
    else:
        files = [root]
    digest = hashlib.sha256()
    for path in files:
        name = path.relative_to(root) if root.is_dir() else path.name
        digest.update(str(name).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


#: ncframe's own files as this process imported them.
NCFRAME_SOURCE = _digest(Path(__file__).resolve().parent)
