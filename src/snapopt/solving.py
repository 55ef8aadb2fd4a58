"""The front door: ``snapopt.solve(problem, solver, callbacks, **options)``.

Get the backend from the registry, validate the options against its options dataclass,
run it with the callbacks (the history is always kept), and let the evaluator judge the
result (solution.judge).
"""
from __future__ import annotations

from .callbacks import HistoryLogger, VerbosePrinter
from .errors import InputError
from .problem import Problem
from .solution import judge
from .solvers.base import validate_options
from .solvers.registry import get


def solve(problem, solver: str = "iterative", callbacks=None, **options):
    """Solve ``problem`` with the backend ``solver``: validate the options, run, judge.

    ``callbacks``: callables given each IterationRecord (snapopt.callbacks); the history is
    always kept, and ``verbose=True`` adds a VerbosePrinter. Returns a Solution whose
    ``feasible`` is the evaluator's verdict.
    """
    if not isinstance(problem, Problem):
        raise InputError(f"solve: expected a snapopt.Problem as the first argument, got "
                         f"{type(problem).__name__} {problem!r:.60}")
    backend = get(solver)
    opts = validate_options(backend, options)
    logger = HistoryLogger()
    cbs = [logger]
    if opts.verbose:
        cbs.append(VerbosePrinter(backend.name))
    cbs += list(callbacks or ())
    result = backend.solve(problem, opts, cbs)
    return judge(problem, result, solver=backend.name, history=logger.rows)
