"""numba compilation for the package's kernels: an on-disk cache that never stops the package.

Compiled code is cached on disk (numba's cache next to the module or in ``NUMBA_CACHE_DIR``),
so only the first import on a machine compiles. A cache that cannot be used does not stop the
package: no writable cache location at all gives in-memory compilation (:func:`jit`); a cache
that fails while loading or saving (unreadable, corrupt, disk full) raises one of
``CACHE_ERRORS`` from the first call, after which the callers call :func:`disable_cache` and
call again (compiled in memory).
"""

from __future__ import annotations

import os
import pickle

# Plain error messages: with highlighting on, numba's first compilation or cache load starts
# colorama, which writes a terminal reset sequence to stdout at exit (stray output of e.g.
# ``tiltbot run --quiet`` on a terminal). Read by numba when it is first imported.
os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")

import numba  # noqa: E402
from numba.core.caching import NullCache  # noqa: E402

CACHE_ERRORS = (OSError, EOFError, pickle.UnpicklingError)
_DISPATCHERS = []


def jit(func):
    """``numba.njit(cache=True)``, or without the cache when there is no place to keep it."""
    try:
        d = numba.njit(cache=True)(func)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        d = numba.njit(func)
    _DISPATCHERS.append(d)
    return d


def disable_cache() -> None:
    """Compile the kernels in memory from now on (after a cache error, see CACHE_ERRORS)."""
    for d in _DISPATCHERS:
        d._cache = NullCache()


def preload(kernel, *args) -> None:
    """Compile ``kernel`` for the types of ``args`` (or load it from the cache) without calling
    it: a loop that times itself then starts with the compiled code at hand. After a
    compiled-code cache error, compiled in memory."""
    sig = tuple(numba.typeof(a) for a in args)
    try:
        kernel.compile(sig)
    except CACHE_ERRORS:
        disable_cache()
        kernel.compile(sig)


def call(kernel, *args):
    """``kernel(*args)``; after a compiled-code cache error, compiled in memory instead."""
    try:
        return kernel(*args)
    except CACHE_ERRORS:
        disable_cache()
        return kernel(*args)
