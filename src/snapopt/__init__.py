"""snapopt: balanced whole-body humanoid trajectories from a few posture snapshots.

    import snapopt
    problem = snapopt.Problem(snapopt.load_model("paper"), snapopt.load_motion("walk"))
    sol = snapopt.solve(problem, solver="iterative")
    sol.save("out"); snapopt.plot.report(sol, "out")
"""
from __future__ import annotations

from .errors import InputError
from .model import Model, load_model
from .motion import Motion, load_motion
from .problem import Problem
from .solution import Solution, load_solution
from .solvers.registry import available as available_solvers
from .solvers.registry import register, solve

__version__ = "0.1.0"
__all__ = ["InputError", "Model", "Motion", "Problem", "Solution", "available_solvers",
           "load_model", "load_motion", "load_solution", "plot", "register", "solve"]


def __getattr__(name):
    # matplotlib is imported only when plotting is asked for.
    if name == "plot":
        import importlib
        return importlib.import_module(".plot", __name__)
    raise AttributeError(name)
