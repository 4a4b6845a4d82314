"""The project's one numba on-disk cache policy: ``cached_njit``, for every compiled kernel.

numba's ``cache=True`` keys a function on its own source file's timestamp only. A cached caller in
file A that calls a kernel in file B has B's machine code compiled into it, and keeps running it
after B changes. ``cached_njit`` is ``numba.njit(cache=True)`` whose cache key also holds a digest of
the kernel's call closure: the source files and module names of every compiled function it calls,
followed transitively, and the values of the module-level constants (numbers, tuples, arrays, enums) they
read, which numba freezes into the code. An edit of any callee's file changes the key, so the
caller misses its cache and recompiles once; an unchanged closure loads from the cache as before.

Callees are found through the kernel's global names (``from m import f`` and ``m.f``, module
attributes followed up to ``MAX_ATTRIBUTE_DEPTH`` levels) and closure cells; functions registered
with ``numba.extending.overload`` are not followed (the project has none). A key that was superseded
stays in the kernel's cache index until numba resets the index, which it does when the kernel's own
file changes.

This couples to two numba internals (numba has no public hook for a cache key): the dispatcher's
``_cache`` attribute and ``FunctionCache._index_key``. If they change, ``cached_njit`` raises (at
import, or at the kernel's first call) instead of silently running stale code.
"""

from __future__ import annotations

import enum
import hashlib
import marshal
import types
from collections.abc import Callable, Iterator
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from numba.core.caching import FunctionCache
from numba.core.dispatcher import Dispatcher

#: module attributes are followed this deep (``rig.sim.damper.damper_step`` is 3)
MAX_ATTRIBUTE_DEPTH = 6


@cache
def _file_digest(path: str) -> str:
    """sha256 of a source file's bytes (once per process)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _source_digest(py_func: types.FunctionType) -> str:
    """The digest of the file that defines ``py_func``, or of its code object if the file is gone."""
    try:
        return _file_digest(py_func.__code__.co_filename)
    except OSError:
        return hashlib.sha256(marshal.dumps(py_func.__code__)).hexdigest()


def _code_names(code: types.CodeType) -> set[str]:
    """Every global or attribute name the code (and code nested in it) refers to."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _code_names(const)
    return names


def _constant_repr(value: Any) -> str | None:
    """A stable text of a value numba would freeze into compiled code, None for anything else."""
    if isinstance(value, bool | int | float | complex | str | bytes | enum.Enum | np.generic):
        return repr(value)
    if isinstance(value, np.ndarray):
        return f"ndarray{value.shape}{value.dtype}:{hashlib.sha256(np.ascontiguousarray(value).tobytes()).hexdigest()}"
    if isinstance(value, tuple):
        items = [_constant_repr(v) for v in value]
        return None if None in items else "(" + ",".join(items) + ")"
    return None


def _referenced(py_func: types.FunctionType) -> Iterator[tuple[str, Any]]:
    """(dotted name, object) of every global, module attribute and closure cell ``py_func`` uses."""
    names = _code_names(py_func.__code__)
    seen: set[int] = set()

    def walk(prefix: str, namespace: dict[str, Any], depth: int) -> Iterator[tuple[str, Any]]:
        for name in sorted(names & namespace.keys()):
            value, dotted = namespace[name], f"{prefix}{name}"
            if isinstance(value, types.ModuleType):
                if id(value) not in seen and depth < MAX_ATTRIBUTE_DEPTH:
                    seen.add(id(value))
                    yield from walk(dotted + ".", vars(value), depth + 1)
            else:
                yield dotted, value

    yield from walk("", py_func.__globals__, 0)
    for i, cell in enumerate(py_func.__closure__ or ()):
        try:
            yield f"<cell {i}>", cell.cell_contents
        except ValueError:  # an empty cell
            continue


def closure_digest(dispatcher: Dispatcher) -> str:
    """sha256 over the source files and frozen constants of ``dispatcher`` and every compiled
    function it calls, transitively."""
    parts: set[str] = set()
    todo, done = [dispatcher], set()
    while todo:
        d = todo.pop()
        if id(d) in done:
            continue
        done.add(id(d))
        py_func = d.py_func
        where = f"{py_func.__module__}.{py_func.__qualname__}"
        parts.add(f"source {py_func.__code__.co_filename} {_source_digest(py_func)}")
        parts.add(f"module {where}")  # the cached code imports its module by name: a renamed module recompiles
        for name, value in _referenced(py_func):
            if isinstance(value, Dispatcher):
                todo.append(value)
            else:
                text = _constant_repr(value)
                if text is not None:
                    parts.add(f"const {where}:{name}={text}")
    return hashlib.sha256("\n".join(sorted(parts)).encode()).hexdigest()


class ClosureKeyedCache(FunctionCache):
    """numba's function cache with ``closure_digest`` in every index key."""

    def __init__(self, dispatcher: Dispatcher) -> None:
        super().__init__(dispatcher.py_func)
        self._dispatcher = dispatcher
        self._closure_digest: str | None = None

    def _index_key(self, sig, codegen):
        if self._closure_digest is None:  # first load or save in this process: every callee exists now
            self._closure_digest = closure_digest(self._dispatcher)
        return (*super()._index_key(sig, codegen), self._closure_digest)


def uses_policy(dispatcher: Any) -> bool:
    """Whether a compiled function caches under this policy."""
    return isinstance(getattr(dispatcher, "_cache", None), ClosureKeyedCache)


def cached_njit(func: Callable | None = None, /, **options: Any) -> Any:
    """``numba.njit(cache=True, **options)`` under the project's cache policy (see the module doc).

    Use as ``@cached_njit`` or ``@cached_njit(nogil=True)``; ``cache`` is not an option.
    """
    if "cache" in options:
        raise TypeError("cached_njit always caches; do not pass cache=")

    def decorate(f: Callable) -> Any:
        dispatcher = njit(cache=True, **options)(f)
        if not isinstance(dispatcher, Dispatcher):  # NUMBA_DISABLE_JIT=1: plain Python, nothing cached
            return dispatcher
        if not isinstance(getattr(dispatcher, "_cache", None), FunctionCache):
            raise RuntimeError(
                f"pzdrig.numba_cache: numba {type(dispatcher).__name__} has no FunctionCache in _cache; "
                "the cache policy cannot be applied to this numba version"
            )
        dispatcher._cache = ClosureKeyedCache(dispatcher)
        return dispatcher

    return decorate if func is None else decorate(func)
