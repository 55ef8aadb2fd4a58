"""The backend contract: what a solver declares (``Backend``), takes (an options dataclass,
checked by the one ``validate_options``) and returns (``SolverResult``).

A backend module defines

- ``XOptions``, a frozen dataclass: one field per option, each with its default and
  ``metadata`` made by :func:`option` (one-line help, ``min``/``max``, ``choices``, the CLI
  ``flag``); ``max_iter`` and ``verbose`` are common to every backend;
- ``solve(problem, options, callbacks) -> SolverResult``, which reports every iterate as an
  :class:`~snapopt.callbacks.IterationRecord` to each callback and prints no progress line
  of its own;
- ``BACKEND = Backend(name, XOptions, solve, summary, builds)``, named in the registry.

``feasible`` is never part of a SolverResult: the evaluator decides it
(:func:`snapopt.solution.judge`).
"""
from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..errors import InputError, did_you_mean

STATUSES = ("converged", "max_iterations", "infeasible", "failed")
COMMON_OPTIONS = ("max_iter", "verbose")


def option(default, help: str, *, min=None, max=None, min_open: bool = False, max_open: bool = False,
           choices=None, flag: str | None = None, check: Callable | None = None, metavar: str | None = None):
    """A field of an options dataclass with its checks in ``metadata``.

    ``min``/``max`` bound a number (``min_open``/``max_open``: strictly); ``choices`` lists
    the values a string may take; ``flag`` is the ``snapopt solve`` flag that sets it (for a
    mapping field a repeatable ``KEY=VALUE`` flag); ``check(backend_name, value) -> value``
    normalises and checks what the type alone cannot (raises InputError).
    """
    md = {"help": help, "min": min, "max": max, "min_open": min_open, "max_open": max_open,
          "choices": tuple(choices) if choices is not None else None, "flag": flag, "check": check,
          "metavar": metavar}
    return field(default=default, metadata=md)


def max_iter_option(default: int, help: str = "iteration limit of the solver"):
    return option(default, help, min=0, flag="--max-iter")


def verbose_option(help: str = "one line per iteration on stderr"):
    return option(False, help, flag="-v")


def _check_start(backend_name: str, v):
    a = np.asarray(v, dtype=float) if not isinstance(v, (str, bytes)) else None
    if a is None or a.ndim != 2 or not np.all(np.isfinite(a)):
        raise InputError(f"{backend_name}: option q0: expected a finite trajectory [K+1, n] of angles in rad, "
                         f"got {type(v).__name__}")
    return a


def start_option():
    """The starting trajectory [K+1, n] rad (None: the reference); e.g. a shifted previous plan."""
    return option(None, "starting trajectory [K+1, n] rad (default: the reference)", check=_check_start)


def starting_point(problem, q0, backend_name: str) -> np.ndarray:
    """A copy of ``q0`` checked against the problem's shape, or of the reference when None."""
    if q0 is None:
        return problem.q_ref.copy()
    q0 = np.array(q0, dtype=float)
    if q0.shape != problem.q_ref.shape:
        raise InputError(f"{backend_name}: option q0: expected [{problem.K + 1}, {problem.n}] angles, "
                         f"got shape {q0.shape}")
    return q0


def recorded(options: dict) -> dict:
    """The options as a SolverResult records them: a starting trajectory by what it was, not its numbers."""
    out = dict(options)
    if out.get("q0") is not None:
        out["q0"] = "given"
    return out


@dataclass(frozen=True)
class SolverResult:
    """What a backend returns: its trajectory and its own account of the run.

    ``q`` [K+1, n] rad; ``status`` one of STATUSES (the solver's ending, not the verdict);
    ``history`` the IterationRecord dicts (filled by the front door's HistoryLogger);
    ``options`` the validated options as a dict; ``warm`` warm-start data for a later solve
    of the same shape (e.g. the NLP multipliers), never written to a file.
    """

    q: np.ndarray
    status: str
    iterations: int
    solve_time_s: float
    build_time_s: float = 0.0
    history: list = field(default_factory=list)
    info: dict = field(default_factory=dict)
    message: str = ""
    options: dict = field(default_factory=dict)
    warm: Any = None

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"unknown status {self.status!r}; expected one of {', '.join(STATUSES)}")


@dataclass(frozen=True)
class Backend:
    """A solver as the registry holds it.

    ``options``: the options dataclass type; ``solve(problem, options, callbacks)``;
    ``summary``: one line for ``snapopt list`` and ``--solver`` help; ``builds``: the
    backend's BuildCache (solvers/cache.py), or None when it builds nothing; ``goals``: the
    targets ``snapopt bench`` holds its figures against on paper / walk at K = 100, any of
    ``solve_s`` and ``build_s`` (s, medians), ``scaling_p`` (largest p in time ∝ K^p),
    ``family_success`` (fraction feasible at ±5 deg), ``faster_than`` ((other backend, factor)).
    """

    name: str
    options: type
    solve: Callable
    summary: str
    builds: Any = None
    goals: dict = field(default_factory=dict)

    def __post_init__(self):
        if not (dataclasses.is_dataclass(self.options) and isinstance(self.options, type)):
            raise TypeError(f"backend {self.name!r}: options must be a dataclass type")
        names = [f.name for f in dataclasses.fields(self.options)]
        missing = [n for n in COMMON_OPTIONS if n not in names]
        if missing:
            raise TypeError(f"backend {self.name!r}: options lack the common field(s) {', '.join(missing)}")
        if not callable(self.solve):
            raise TypeError(f"backend {self.name!r}: solve must be callable")

    def option_fields(self) -> list:
        return list(dataclasses.fields(self.options))

    def defaults(self):
        return self.options()


# ---------------------------------------------------------------- validation

def _range_text(md) -> str:
    lo, hi = md.get("min"), md.get("max")
    if lo is not None and hi is not None:
        return f" in {'(' if md.get('min_open') else '['}{lo:g}, {hi:g}{')' if md.get('max_open') else ']'}"
    if lo is not None:
        return f" {'>' if md.get('min_open') else '>='} {lo:g}"
    if hi is not None:
        return f" {'<' if md.get('max_open') else '<='} {hi:g}"
    return ""


def _in_range(v, md) -> bool:
    lo, hi = md.get("min"), md.get("max")
    if lo is not None and (v < lo or (md.get("min_open") and v == lo)):
        return False
    if hi is not None and (v > hi or (md.get("max_open") and v == hi)):
        return False
    return True


def _base_type(tp):
    """int, float, bool, str, dict or object, from a field's annotation (Optional[...] unwrapped)."""
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and args:
        tp = args[0] if len(args) == 1 else object
    origin = typing.get_origin(tp)
    if origin is not None:
        tp = origin
    return tp if tp in (int, float, bool, str, dict) else object


def type_of(options_cls, name: str):
    hints = typing.get_type_hints(options_cls)
    return _base_type(hints[name])


def check_value(backend_name: str, f: dataclasses.Field, tp, v):
    """One option's value, checked and converted (an InputError in the common format otherwise)."""
    md = f.metadata
    where = f"{backend_name}: option {f.name}: expected "
    given = v

    def bad(what):
        return InputError(where + f"{what}, got {given!r}")

    if tp is bool:
        if not isinstance(v, (bool, np.bool_)):
            raise bad("True or False")
        v = bool(v)
    elif tp is int:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise bad("an integer" + _range_text(md))
        v = int(v)
        if not _in_range(v, md):
            raise bad("an integer" + _range_text(md))
    elif tp is float:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(v)):
            raise bad("a finite number" + _range_text(md))
        v = float(v)
        if not _in_range(v, md):
            raise bad("a finite number" + _range_text(md))
    elif tp is str:
        choices = md.get("choices")
        if not isinstance(v, str) or (choices and v not in choices):
            what = ("one of " + ", ".join(repr(c) for c in choices)) if choices else "a string"
            raise bad(what)
    elif tp is dict:
        if not isinstance(v, typing.Mapping):
            raise bad("a mapping of names to values")
        v = dict(v)
    check = md.get("check")
    if check is not None:
        v = check(backend_name, v)
    return v


def validate_options(backend: Backend, given: dict):
    """The options dataclass of ``backend`` from keyword options ``given``.

    Unknown names, wrong types (an int field rejects 2.0 and True, a float field accepts
    ints, a bool field only bools), values out of range or not among the choices are an
    InputError ``<backend>: option <name>: expected ..., got ...``; a value None means the
    default. The same rules and messages for every backend.
    """
    fields = {f.name: f for f in dataclasses.fields(backend.options)}
    unknown = [k for k in given if k not in fields]
    if unknown:
        raise InputError(f"{backend.name}: unknown option(s) {', '.join(sorted(unknown))}; options are "
                         f"{', '.join(fields)}{did_you_mean(sorted(unknown)[0], fields)}")
    hints = typing.get_type_hints(backend.options)
    values = {}
    for name, v in given.items():
        if v is None:
            continue
        values[name] = check_value(backend.name, fields[name], _base_type(hints[name]), v)
    return backend.options(**values)


def options_dict(options) -> dict:
    """The validated options as a plain dict (what a SolverResult records)."""
    return {f.name: getattr(options, f.name) for f in dataclasses.fields(options)}
