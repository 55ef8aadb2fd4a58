"""Per-iteration reporting, as Crocoddyl's CallbackVerbose / CallbackLogger.

Every backend hands each iterate to every callback as an :class:`IterationRecord`; a
callback is any callable ``cb(record)``. :class:`HistoryLogger` keeps the rows (they become
``Solution.history`` and solution.json's ``history``); :class:`VerbosePrinter` prints one
line per iteration on stderr (``-v``, ``verbose=True``). A backend prints no progress line
of its own; its native logs (Ipopt's print_level, OSQP's verbose) stay its own options.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field

RECORD_KEYS = ("iteration", "objective", "max_zmp_violation_m", "max_momentum_violation", "extra")


@dataclass(frozen=True)
class IterationRecord:
    """One iterate: ``iteration`` (0 = the start), ``objective`` (Problem.objective's value, or
    the backend's equivalent), ``max_zmp_violation_m`` (m), ``max_momentum_violation`` (band
    units); None where the backend cannot say. ``extra``: the backend's own figures."""

    iteration: int
    objective: float | None
    max_zmp_violation_m: float | None
    max_momentum_violation: float | None
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"iteration": int(self.iteration), "objective": _num(self.objective),
                "max_zmp_violation_m": _num(self.max_zmp_violation_m),
                "max_momentum_violation": _num(self.max_momentum_violation), "extra": dict(self.extra)}


def _num(v):
    return None if v is None else float(v)


def report(callbacks, record: IterationRecord) -> None:
    """Hand ``record`` to every callback, in order."""
    for cb in callbacks or ():
        cb(record)


class HistoryLogger:
    """Keeps every record as a dict (``rows``)."""

    def __init__(self):
        self.rows: list[dict] = []

    def __call__(self, record: IterationRecord) -> None:
        self.rows.append(record.as_dict())


class VerbosePrinter:
    """One line per iteration on ``stream`` (stderr): ``<solver> <it>: max ZMP violation ...``."""

    def __init__(self, solver: str, stream=None):
        self.solver = solver
        self.stream = stream

    def __call__(self, r: IterationRecord) -> None:
        def fmt(v, scale=1.0, spec=".4f"):
            return "-" if v is None or not math.isfinite(v) else format(v * scale, spec)
        extra = "  ".join(f"{k} {_short(v)}" for k, v in r.extra.items())
        print(f"{self.solver} {r.iteration:4d}: max ZMP violation {fmt(r.max_zmp_violation_m, 1000, '10.4f')} mm, "
              f"max momentum violation {fmt(r.max_momentum_violation, 1, '.3e')}, objective "
              f"{fmt(r.objective, 1, '.6g')}" + (f"  [{extra}]" if extra else ""),
              file=self.stream or sys.stderr)


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)
