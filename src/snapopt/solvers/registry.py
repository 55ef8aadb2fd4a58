"""The solver registry: a name maps to a backend ``f(problem, **options) -> Solution``."""
from __future__ import annotations

import importlib

from ..errors import InputError, did_you_mean

# name -> "module:function"; modules are imported on first use.
_BACKENDS = {
    "iterative": "snapopt.solvers.iterative:solve",
    "nlp": "snapopt.solvers.nlp:solve",
    "qp": "snapopt.solvers.qp:solve",
}
_LOADED: dict = {}


def register(name: str, func) -> None:
    """Add (or replace) a backend under ``name``."""
    _LOADED[name] = func
    _BACKENDS.setdefault(name, "")


def available() -> list[str]:
    return list(_BACKENDS)


def get_solver(name: str):
    if name not in _BACKENDS:
        raise InputError(f"solver: unknown solver {name!r}; available: {', '.join(_BACKENDS)}"
                         f"{did_you_mean(name, _BACKENDS)}")
    if name not in _LOADED:
        mod, func = _BACKENDS[name].split(":")
        _LOADED[name] = getattr(importlib.import_module(mod), func)
    return _LOADED[name]


def solve(problem, solver: str = "iterative", **options):
    """Solve ``problem`` with the backend ``solver``; every backend returns a Solution."""
    return get_solver(solver)(problem, **options)
