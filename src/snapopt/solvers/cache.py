"""The one cache of built solvers, keyed by ``Problem.shape_key``, least recently used out.

The nlp and qp backends build CasADi derivatives once per problem shape (the model, K, the
weights and the smoothness weight) and reuse them for every motion of that shape. Each
holds one BuildCache (its ``Backend.builds``); the counters are attributes of the cache:
``builds`` (values built), ``hits`` (served from the cache) and ``events`` (other counts a
backend keeps, e.g. Ipopt instances created or OSQP set-ups).
"""
from __future__ import annotations

import threading
import time
from collections import Counter, OrderedDict


class BuildCache:
    """At most ``size`` built values, keyed by ``problem.shape_key``, least recently used out.

    ``get(problem, build)`` returns ``(value, built_now, seconds)``: the cached value of the
    problem's shape, or ``build(problem)`` (then kept), whether this call built it and how
    long the build took (0.0 when cached).  Thread-safe: the lock is not held while building,
    so two threads may build the same new shape at once; the first one stored is kept.
    """

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"BuildCache: size must be >= 1, got {size}")
        self.size = int(size)
        self.builds = 0
        self.hits = 0
        self.events: Counter = Counter()
        self._entries: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, problem, build):
        key = problem.shape_key
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                self.hits += 1
                return self._entries[key], False, 0.0
        t0 = time.perf_counter()
        value = build(problem)
        seconds = time.perf_counter() - t0
        with self._lock:
            self.builds += 1
            if key in self._entries:            # another thread built it meanwhile
                self._entries.move_to_end(key)
                return self._entries[key], True, seconds
            self._entries[key] = value
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        return value, True, seconds

    def count(self, event: str, n: int = 1) -> None:
        """Count ``n`` more of ``event`` (under the lock)."""
        with self._lock:
            self.events[event] += n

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
