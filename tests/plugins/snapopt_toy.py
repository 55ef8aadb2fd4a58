"""A toy backend for the contract tests: it returns the reference (one record, no step) or,
with ``fail=True``, raises. Installed through the ``snapopt.backends`` entry point by the
tests (a dist-info written into a temporary folder on PYTHONPATH), or registered in-process."""
import time
from dataclasses import dataclass

from snapopt import physics
from snapopt.callbacks import IterationRecord, report
from snapopt.evaluate import criteria
from snapopt.solvers.base import Backend, SolverResult, max_iter_option, option, options_dict, verbose_option


@dataclass(frozen=True)
class ToyOptions:
    max_iter: int = max_iter_option(10)
    step: float = option(0.5, "fraction of nothing at all", min=0, max=1, flag="--toy-step")
    verbose: bool = verbose_option()


def solve(problem, options, callbacks):
    t0 = time.perf_counter()
    q = problem.q_ref.copy()
    x, z = physics.mass_positions(problem.kin, q)
    c = criteria(problem, x, z)
    report(callbacks, IterationRecord(0, problem.objective(q), float(c["zmp_violation"].max()),
                                      float(c["momentum_violation"].max()), {"step": options.step}))
    return SolverResult(q=q, status="max_iterations", iterations=0, solve_time_s=time.perf_counter() - t0,
                        options=options_dict(options), message="the toy backend returns the reference")


BACKEND = Backend(name="toy", options=ToyOptions, solve=solve, summary="returns the reference (a test backend)")
NOT_A_BACKEND = 42
