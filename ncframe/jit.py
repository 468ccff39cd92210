"""Compile a numba kernel with numba's on-disk cache, or without it where no cache folder is writable.

Public, so that plugins compile their own hot loops the way core does (docs/plugin-guide.md).
numba's cache keys a kernel on its own file only: a constant a kernel reads from another module
is compiled in and not noticed when it changes, so pass such constants as arguments.
"""

from __future__ import annotations

from typing import Any, Callable

from numba import njit


def kernel(fn: Callable | None = None, **options: Any):
    """``numba.njit(cache=True, **options)``, falling back to ``njit(**options)`` without a cache.

    Use as ``@kernel`` or ``@kernel(error_model="numpy")``.
    """
    if fn is None:
        return lambda f: kernel(f, **options)
    try:
        return njit(cache=True, **options)(fn)
    except RuntimeError:  # numba found no writable cache location: compile in every process instead
        return njit(**options)(fn)
