"""snapopt: balanced whole-body humanoid trajectories from a few posture snapshots.

    import snapopt
    problem = snapopt.Problem(snapopt.load_model("paper"), snapopt.load_motion("walk"))
    sol = snapopt.solve(problem, solver="iterative")
    sol.save("out"); snapopt.plot.report(sol, "out")
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

# Public names -> the submodule that holds them. Imported on first use (PEP 562), so that
# ``snapopt`` itself imports in milliseconds: the command line can then catch a Ctrl-C that
# comes while numpy, scipy and CasADi load, and matplotlib loads only when plotting.
_EXPORTS = {
    "InputError": "errors", "Model": "model", "load_model": "model", "Motion": "motion",
    "load_motion": "motion", "Problem": "problem", "Solution": "solution",
    "load_solution": "solution", "register": "solvers.registry", "solve": "solving",
    "available_solvers": ("solvers.registry", "available"),
}
_SUBMODULES = ("atomic", "bench", "cli", "errors", "evaluate", "formulation", "model", "motion",
               "physics", "plot", "problem", "solution", "solvers", "study", "sweep", "sweep_report",
               "tomlio", "urdf", "urdf_check", "callbacks", "constraints", "solving", "workflow", "families",
               "mjcf", "playback", "replay", "simulate", "verify", "verify_plot")
__all__ = ["InputError", "Model", "Motion", "Problem", "Solution", "available_solvers",
           "load_model", "load_motion", "load_solution", "plot", "register", "solve"]
_SUBMODULES += ("online", "online_plot")   # the receding-horizon planner and its figure


def __getattr__(name):
    if name in _EXPORTS:
        where = _EXPORTS[name]
        module, attr = where if isinstance(where, tuple) else (where, name)
        value = getattr(importlib.import_module(f".{module}", __name__), attr)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'snapopt' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS) | set(_SUBMODULES))
