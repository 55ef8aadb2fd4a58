"""A small least-recently-used cache of built solvers, keyed by ``Problem.shape_key``.

The nlp and qp backends build CasADi derivatives once per problem shape (the model, K, the
weights and the smoothness weight) and reuse them for every motion of that shape; this is
the one copy of that logic.
"""
from __future__ import annotations

import threading
import time
from collections import OrderedDict


class ShapeCache:
    """At most ``size`` built values, keyed by ``problem.shape_key``, least recently used out.

    ``get(problem, build)`` returns ``(value, built_now, seconds)``: the cached value of the
    problem's shape, or ``build(problem)`` (then kept), whether this call built it and how
    long the build took (0.0 when cached).  Thread-safe: the lock is not held while building,
    so two threads may build the same new shape at once; the first one stored is kept.
    """

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"ShapeCache: size must be >= 1, got {size}")
        self.size = int(size)
        self._entries: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, problem, build):
        key = problem.shape_key
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                return self._entries[key], False, 0.0
        t0 = time.perf_counter()
        value = build(problem)
        seconds = time.perf_counter() - t0
        with self._lock:
            if key in self._entries:            # another thread built it meanwhile
                self._entries.move_to_end(key)
                return self._entries[key], True, seconds
            self._entries[key] = value
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        return value, True, seconds

    def pop(self, key, default=None):
        """Forget one shape (returns its value, or ``default``)."""
        with self._lock:
            return self._entries.pop(key, default)

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()

    def keys(self) -> list:
        with self._lock:
            return list(self._entries)

    def __contains__(self, key) -> bool:
        with self._lock:
            return key in self._entries

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)
