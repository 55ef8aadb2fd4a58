"""The NLP backend: the Problem as a nonlinear program, solved by Ipopt via CasADi.

The program is ``formulation.Formulation`` (variables theta^1..theta^{K-1}, ZMP bound in
moment form, momentum band, swing ankle in a ±0.5 mm box per axis, joint limits as variable
bounds; objective = ``Problem.objective``). Ipopt and MUMPS ship inside the casadi wheel.

Build once, solve many:

- ``Formulation.stage`` (sample k's objective term and six constraints (seven in a walk), an SX Function
  built from the physics definitions) is differentiated once with SX AD: its Jacobian and
  the exact Hessian of its Lagrangian, two small SX Functions with common-subexpression
  elimination, compiled to C once per (model, weights, lambda) and cached on disk when a C
  compiler works (``compiled.py``). They are ``map``-ped over the K-1 interior samples and
  scattered into the global sparse Jacobian/Hessian by constant 0/1 sparse matrices
  (``stagemap.py``), and handed to ``nlpsol`` as ``jac_g`` and ``hess_lag``; f, g and grad f
  come from the same per-sample map. Nothing is differentiated over the whole trajectory, which
  is what made the plain ``nlpsol`` build take ~1.5 s.
- The reference, ZMP bounds, band, swing-ankle path and dt enter through ``p``; the bounds
  ``lbx/ubx/lbg/ubg`` are passed per solve. The derivatives are cached by
  ``Problem.shape_key`` (model, K, weights, smoothness; ``cache.BuildCache``, least recently
  used out): a new motion of the same shape reuses them. ``BUILDS.builds`` counts the builds.
- Ipopt instances are cheap once the derivatives exist (~10 ms); one is kept per shape and
  per option set (the warm-start options are Ipopt options, fixed at creation).

Ctrl-C: a SIGINT during Ipopt reaches Python only through CasADi's interrupt check, which
stops Ipopt (``NonIpopt_Exception_Thrown`` or ``User_Requested_Stop``) and swallows the
``KeyboardInterrupt``. ``_sigint_watch`` installs a handler for the duration of the solve
that chains to the previous one and remembers what it raised; the solve re-raises that
(see docs/backend-nlp.md).
"""
from __future__ import annotations

import contextlib
import io
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .. import constraints as cons
from ..callbacks import IterationRecord, report
from ..errors import InputError
from ..formulation import Formulation
from ..problem import Problem
from . import compiled, memory
from .base import Backend, SolverResult, max_iter_option, option, verbose_option
from .cache import BuildCache
from .stagemap import StageMap

MAP_THREADS = 1          # >1: evaluate the mapped stage derivatives on that many threads
CACHE_SIZE = 8
# shape_key -> _Built; BUILDS.builds counts derivative builds, BUILDS.events["ipopt_instances"]
# the Ipopt instances created
BUILDS = BuildCache(CACHE_SIZE)
DEFAULT_MAX_ITER = 200

# This backend's Ipopt settings; the user's ipopt_options override any of them.
# - Feasibility: Ipopt's default constr_viol_tol (1e-4) equals the evaluator's tolerance in
#   the constraints' units (m of ZMP x F_z/Mg, fraction of the band, mm of ankle error), so
#   ask for 1e-6, also at the "acceptable" level, so that a converged point passes the
#   evaluator with margin.
# - tol 1e-6 (Ipopt: 1e-8): 7 instead of 11 iterations on paper/walk, for an objective 0.1 %
#   above the tight optimum. Pass tol=1e-8 for the tight one.
# - mu_strategy adaptive, no gradient scaling (formulation.py scales the constraints to O(1))
#   and small initial bound multipliers/pushes (the reference is close to the optimum) took
#   the fewest iterations on the bundled problems and on ±5° perturbed families.
IPOPT_DEFAULTS = {
    "tol": 1e-6,
    "constr_viol_tol": 1e-6,
    "acceptable_tol": 1e-5,
    "acceptable_constr_viol_tol": 1e-6,
    "mu_strategy": "adaptive",
    "nlp_scaling_method": "none",
    "bound_mult_init_val": 1e-3,
    "bound_push": 1e-3,
    "bound_frac": 1e-3,
    # MUMPS: no scaling (the formulation's rows are O(1) already) and AMD ordering; then no
    # compulsory iterative refinement. Same iterates (to 1e-14), a third less time
    # (docs/backend-nlp.md, "Ipopt options" for the measurements).
    "mumps_permuting_scaling": 0,
    "mumps_scaling": 0,
    "mumps_pivot_order": 0,
    "min_refinement_steps": 0,
}
# Added when starting from a previous NLP Solution's multipliers.
IPOPT_WARM = {
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-4,
    "warm_start_bound_frac": 1e-4,
    "warm_start_slack_bound_push": 1e-4,
    "warm_start_slack_bound_frac": 1e-4,
    "warm_start_mult_bound_push": 1e-4,
    "mu_init": 1e-6,
}

# Ipopt return status -> Solution.status; anything else is "failed" (Ipopt's word is kept
# in info["return_status"] and in the message). Solved_To_Acceptable_Level is "failed" too:
# Ipopt's acceptable tolerances are looser than tol on optimality (docs/backend-nlp.md).
STATUS = {
    "Solve_Succeeded": "converged",
    "Infeasible_Problem_Detected": "infeasible",
    "Maximum_Iterations_Exceeded": "max_iterations",
}


@dataclass
class _Built:
    """The derivative Functions of one problem shape and the Ipopt instances made from them."""

    form: Formulation
    fns: dict
    build_time_s: float
    solvers: dict = field(default_factory=dict)
    recorder: "_IterateRecorder | None" = None
    derivatives: dict = field(default_factory=dict)   # compiled.stage_functions' report


def clear_cache() -> None:
    """Forget every built solver (the next solve of any shape builds again)."""
    BUILDS.clear()


_G_IN = ca.nlpsol_out().index("g")   # the iteration callback's inputs are nlpsol's outputs


class _IterateRecorder(ca.Callback):
    """Ipopt's iteration callback: the largest violation of ``lbg <= g <= ubg`` at each iterate.

    Ipopt's intermediate callback (what CasADi records in ``stats()["iterations"]``) reports
    the primal infeasibility of its internal problem, slacks included (``d(x) - s``), which
    can stay above ``constr_viol_tol`` at a solution whose constraints hold. This records the
    violation of the NLP itself, the quantity Ipopt prints in its ``inf_pr`` column, and
    keeps g itself (``gs``), from which the constraint blocks give the evaluator's criteria:
    one entry per callback, as CasADi's record has.
    """

    def __init__(self, lbg, ubg):
        ca.Callback.__init__(self)
        self.lbg, self.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self._g = ca.Sparsity.dense(self.lbg.size)
        self.rows: list = []
        self.gs: list = []
        self.construct("snapopt_nlp_iterates", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        # only g is passed (x, f and the multipliers are empty: converting them costs time)
        return self._g if ca.nlpsol_out(i) == "g" else ca.Sparsity(0, 0)

    def eval(self, arg):
        try:
            g = np.asarray(arg[_G_IN], float).ravel()
            v = float(max(np.max(self.lbg - g, initial=0.0), np.max(g - self.ubg, initial=0.0)))
            self.rows.append(v if math.isfinite(v) else None)
            self.gs.append(g.copy())
        except Exception:        # noqa: BLE001 - a record must never stop the solve
            self.rows.append(None)
            self.gs.append(None)
        except BaseException:    # a Ctrl-C handled in here (_sigint_watch keeps it): stop Ipopt
            return [1]           # (User_Requested_Stop)
        return [0]


# ---------------------------------------------------------------- build

def _build(problem: Problem) -> _Built:
    # a problem that will not fit in memory is refused before anything is built (memory.py)
    memory.check_fits("nlp", problem)
    t0 = time.perf_counter()
    F = Formulation(problem)
    # Sample k's f_k, g_k and their derivatives in (theta^{k-1}, theta^k, theta^{k+1}): the
    # Jacobian of g_k and the exact Hessian of sigma f_k + lam_k' g_k (upper triangle), compiled
    # to C once per (model, weights, lambda) when a compiler works (compiled.py), mapped over
    # the K-1 samples and assembled (stagemap.py). f and g come from the same per-sample map.
    stage_fns, how = compiled.stage_functions(problem, F.stage, F.ng_per)
    S = StageMap(F, stage_fns, F.ng_per, MAP_THREADS)
    X, P, SIG, LAM = S.X, S.P, S.SIG, S.LAM
    fns = {
        "nlp": ca.Function("nlp", [X, P], [S.f, S.g], ["x", "p"], ["f", "g"]),
        "grad_f": ca.Function("nlp_grad_f", [X, P], [S.f_grad, S.grad], ["x", "p"], ["f", "grad_f_x"]),
        "jac_g": ca.Function("nlp_jac_g", [X, P], [S.g_jac, S.J], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function("nlp_hess_l", [X, P, SIG, LAM], [S.H],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
    }
    return _Built(form=F, fns=fns, build_time_s=time.perf_counter() - t0, derivatives=how)


def _get_built(problem: Problem) -> tuple[_Built, bool]:
    b, built, _ = BUILDS.get(problem, _build)
    return b, built


# ---------------------------------------------------------------- Ipopt options

def _normalise_options(backend: str, ipopt_options) -> dict:
    """User Ipopt options: names with or without ``ipopt.``; True/False -> "yes"/"no"."""
    if ipopt_options is None:
        return {}
    out = {}
    for k, v in ipopt_options.items():
        if not isinstance(k, str) or not k.strip():
            raise InputError(f"nlp: ipopt_options: option names must be non-empty strings, got {k!r}")
        name = k.strip()
        name = name[len("ipopt."):] if name.startswith("ipopt.") else name
        if isinstance(v, (bool, np.bool_)):
            v = "yes" if v else "no"
        elif isinstance(v, np.integer):
            v = int(v)
        elif isinstance(v, np.floating):
            v = float(v)
        if not isinstance(v, (int, float, str)):
            raise InputError(f"nlp: ipopt option {name}: expected a number or a string, got "
                             f"{type(v).__name__} {v!r}")
        if isinstance(v, float) and not math.isfinite(v):
            raise InputError(f"nlp: ipopt option {name}: must be finite, got {v}")
        out[name] = v
    return out


def _nlpsol(b: _Built, ipopt: dict, verbose: bool, record: bool = False):
    opts = {f"ipopt.{k}": v for k, v in ipopt.items()}
    opts.update({"print_time": bool(verbose), "record_time": True, "hess_lag": b.fns["hess_lag"],
                 "jac_g": b.fns["jac_g"], "grad_f": b.fns["grad_f"], "no_nlp_grad": True,
                 "calc_lam_p": False})
    if record:
        if b.recorder is None:
            F = b.form
            b.recorder = _IterateRecorder(F.lbg, F.ubg)
        opts["iteration_callback"] = b.recorder
    return ca.nlpsol("snapopt_nlp", "ipopt", b.fns["nlp"], opts)


def _create_solver(b: _Built, ipopt: dict, user: dict, verbose: bool):
    """An Ipopt instance on the cached derivatives; a bad option -> InputError naming it."""
    said = io.StringIO()
    try:
        # Ipopt explains a bad value on stdout even at print_level 0: keep it for the message.
        with contextlib.redirect_stdout(said):
            S = _nlpsol(b, ipopt, verbose, record=True)
    except RuntimeError as e:
        raise _option_error(b, str(e), said.getvalue(), ipopt, user, verbose) from None
    BUILDS.count("ipopt_instances")
    return S


def _option_error(b: _Built, text: str, said: str, ipopt: dict, user: dict, verbose: bool) -> Exception:
    if "No such IPOPT option" in text:
        name = text.rsplit("No such IPOPT option:", 1)[1].split()[0].strip()
        return InputError(f"nlp: ipopt option {name}: no such Ipopt option")
    if "type mismatch" in text or "Invalid options" in text:
        bad = [k for k in ipopt if f"Option: {k}." in said or f"Option: {k} " in said]
        if not bad:  # find it: each option on its own
            bad = [k for k in user if not _option_ok(b, k, user[k])]
        names = ", ".join(f"{k}={ipopt[k]!r}" for k in bad) or "(one of) " + ", ".join(
            f"{k}={v!r}" for k, v in user.items())
        first = next((ln.strip() for ln in said.splitlines() if ln.strip()), "")
        why = first if first else ("wrong type of value" if "type mismatch" in text else "rejected by Ipopt")
        return InputError(f"nlp: ipopt option {names}: invalid value ({why})")
    return RuntimeError(text)


def _option_ok(b: _Built, k, v) -> bool:
    """Whether Ipopt accepts option ``k`` = ``v`` alone (used to name a bad option)."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            _nlpsol(b, {"sb": "yes", "print_level": 0, k: v}, False)
        return True
    except RuntimeError:
        return False


# ---------------------------------------------------------------- Ctrl-C

@contextlib.contextmanager
def _sigint_watch():
    """Around an Ipopt solve: notice a Ctrl-C that CasADi turns into an Ipopt status.

    CasADi checks for signals in its callbacks (``PyErr_CheckSignals``); when the Python
    SIGINT handler raises there, CasADi stops Ipopt (``NonIpopt_Exception_Thrown`` or
    ``User_Requested_Stop``), clears the exception and returns normally. This installs, for
    the duration of the block, a handler that calls the previous one and keeps whatever it
    raised in ``state["raised"]`` (then raises it on, so that CasADi still stops Ipopt). The
    caller re-raises it after the solve: the solve raises exactly when a SIGINT arrived and
    the program's own handler turned it into an exception (KeyboardInterrupt for Python's
    default handler). A previous handler that is not a Python callable (SIG_IGN, SIG_DFL, a
    C handler) is left in place, and so is everything outside the main thread, where Python
    cannot set handlers.
    """
    state = {"raised": None}
    prev = None
    if threading.current_thread() is threading.main_thread():
        try:
            prev = signal.getsignal(signal.SIGINT)
        except (ValueError, AttributeError):   # pragma: no cover - no SIGINT on this platform
            prev = None
    if not callable(prev):
        yield state
        return

    def handler(signum, frame):
        try:
            prev(signum, frame)
        except BaseException as e:   # KeyboardInterrupt, or whatever the program's handler raises
            state["raised"] = e
            raise

    signal.signal(signal.SIGINT, handler)
    try:
        yield state
    finally:
        signal.signal(signal.SIGINT, prev)


def _replay_stderr(text: str, interrupted: bool) -> None:
    """What CasADi wrote to sys.stderr during the solve, minus its notes about the interrupt."""
    if interrupted:
        text = "".join(ln for ln in text.splitlines(keepends=True) if "KeyboardInterrupt" not in ln)
    if text:
        sys.stderr.write(text)


def _history(problem: Problem, stats: dict, violations: list, gs: list) -> list[IterationRecord]:
    """One record per call of Ipopt's intermediate callback, from Ipopt's own record (CasADi's
    ``stats()["iterations"]``) and the recorder's violations (one entry per call each).

    Row 0 is the starting point, then one row per iteration; Ipopt calls back twice for the
    iterate where a restoration phase ends, so after one the rows run one ahead of Ipopt's
    iteration count (docs/backend-nlp.md)."""
    its = stats.get("iterations") or {}
    obj = list(its.get("obj", []))

    def num(v):
        v = float(v)
        return v if math.isfinite(v) else None

    rows = []
    for i, f in enumerate(obj):
        extra = {"max_constraint_violation": violations[i] if i < len(violations) else None}
        for key, name in (("inf_pr", "ipopt_inf_pr"), ("inf_du", "ipopt_inf_du"), ("mu", "ipopt_mu"),
                          ("alpha_pr", "alpha_pr"), ("alpha_du", "alpha_du")):
            vals = its.get(key)
            if vals is not None and i < len(vals):
                extra[name] = num(vals[i])
        blocks = cons.violations_from_g(problem, gs[i]) if i < len(gs) and gs[i] is not None else {}
        rows.append(IterationRecord(i, num(f), _finite(blocks.get("zmp")), _finite(blocks.get("momentum")),
                                    extra))
    return rows


def _finite(v):
    return v if v is not None and math.isfinite(v) else None


# ---------------------------------------------------------------- solve

def _check_warm_start(backend: str, v):
    """"reference", "iterative" or a previous Solution (anything with problem, q, solver, warm)."""
    if isinstance(v, str) and v in ("reference", "iterative"):
        return v
    if not isinstance(v, str) and all(hasattr(v, a) for a in ("problem", "q", "solver", "warm")):
        return v
    raise InputError(f"{backend}: option warm_start: expected 'reference', 'iterative' or a Solution, got {v!r}")


@dataclass(frozen=True)
class NLPOptions:
    """The NLP backend's options (docs/backend-nlp.md)."""

    max_iter: int = max_iter_option(DEFAULT_MAX_ITER, "Ipopt iterations")
    warm_start: object = option("reference", "start at the reference, at the iterative answer, or at a "
                                             "previous Solution of the same shape (with its multipliers)",
                                check=_check_warm_start, flag="--warm-start", choices=("reference", "iterative"))
    ipopt_options: dict | None = option(None, "Ipopt options by name, overriding this backend's",
                                        check=_normalise_options, flag="--ipopt-option", metavar="KEY=VALUE")
    verbose: bool = verbose_option("Ipopt's own log (print_level 5) and one line per iteration")


def solve(problem: Problem, options: NLPOptions, callbacks=()) -> SolverResult:
    """Solve ``problem`` with Ipopt; every Ipopt iterate goes to ``callbacks`` after the solve.

    warm_start: "reference" (start at theta_ref), "iterative" (run the iterative backend,
    start at its answer) or a previous Solution of the same shape (docs/backend-nlp.md).
    """
    p = problem
    max_iter, warm_start, verbose = options.max_iter, options.warm_start, options.verbose
    user = dict(options.ipopt_options or {})
    if "max_iter" in user and user["max_iter"] != max_iter and max_iter != DEFAULT_MAX_ITER:
        raise InputError(f"nlp: max_iter given twice: {max_iter} and ipopt option "
                         f"max_iter={user['max_iter']!r}")
    user.setdefault("max_iter", int(max_iter))
    b, built = _get_built(p)
    build_time = b.build_time_s if built else 0.0
    F = b.form
    if verbose and built and b.derivatives.get("note"):
        print(f"nlp: {b.derivatives['note']}", file=sys.stderr)

    # ---- starting point ----
    info: dict = {}
    lam_x0 = lam_g0 = None
    if not isinstance(warm_start, str):
        prev = warm_start
        if prev.problem.shape_key != p.shape_key:
            raise InputError(f"nlp: warm_start: the previous Solution is of another problem shape "
                             f"({prev.problem!r}, here {p!r}); it needs the same model, K and weights")
        # Same reference (another band, other bounds or options): start at the previous
        # answer. Another reference (another motion): start at the new reference, which is
        # already close to its optimum; the previous correction does not carry over (shifting
        # it onto the new reference cost more iterations than it saved). The multipliers of
        # an NLP Solution are used in both cases, with warm_start_init_point.
        same_ref = np.array_equal(prev.problem.q_ref, p.q_ref)
        x0 = F.x_of(prev.q) if same_ref else F.x_of(p.q_ref)
        warm = prev.warm
        if warm is not None:
            lam_x0, lam_g0 = warm["lam_x"], warm["lam_g"]
        start = f"solution ({prev.solver}{', same reference' if same_ref else ''})"
    elif warm_start == "reference":
        x0, start = F.x_of(p.q_ref), "reference"
    else:   # "iterative": the iterative backend's answer, judged by the evaluator
        from ..evaluate import evaluate
        from .iterative import BACKEND as ITERATIVE
        it = ITERATIVE.solve(p, ITERATIVE.options(), ())
        x0, start = F.x_of(it.q), "iterative"
        info.update(iterative_status=it.status, iterative_iterations=int(it.iterations),
                    iterative_time_s=float(it.solve_time_s),
                    iterative_feasible=bool(np.all(np.isfinite(it.q)) and evaluate(p, it.q)["feasible"]))
    lbx, ubx = F.bounds_x(p)      # the problem's per-sample joint bounds (fixed samples: equal)
    x0 = np.clip(np.asarray(x0, float), lbx, ubx)

    ipopt = {"sb": "yes", "print_level": 5 if verbose else 0}
    ipopt.update(IPOPT_DEFAULTS)
    if lam_g0 is not None:
        ipopt.update(IPOPT_WARM)
    ipopt.update(user)
    key = (tuple(sorted((k, repr(v)) for k, v in ipopt.items())), bool(verbose))
    S = b.solvers.get(key)
    if S is None:
        t_create = time.perf_counter()
        S = b.solvers[key] = _create_solver(b, ipopt, user, verbose)
        build_time += time.perf_counter() - t_create

    args = dict(x0=x0, p=F.params(p), lbx=lbx, ubx=ubx, lbg=F.lbg, ubg=F.ubg)
    if lam_g0 is not None:
        args.update(lam_x0=lam_x0, lam_g0=lam_g0)
    b.recorder.rows, b.recorder.gs = [], []
    said = io.StringIO()
    t0 = time.perf_counter()
    with _sigint_watch() as sigint:
        try:
            # CasADi's warnings land on sys.stderr: hold them, to drop the interrupt's own
            with contextlib.redirect_stderr(said):
                r = S(**args)
        finally:
            _replay_stderr(said.getvalue(), sigint["raised"] is not None)
    wall = time.perf_counter() - t0
    if sigint["raised"] is not None:
        raise sigint["raised"]       # Ctrl-C: no Solution (the CLI exits 130, writes nothing)
    stats = S.stats()
    rs = str(stats.get("return_status", "unknown"))
    if rs == "Invalid_Option":
        raise InputError("nlp: ipopt options: Ipopt rejected them when solving (Invalid_Option, e.g. "
                         "a linear solver that is not installed): "
                         + (", ".join(f"{k}={v!r}" for k, v in user.items()) or "(the built-in ones)"))
    status = STATUS.get(rs, "failed")
    iters = int(stats.get("iter_count", 0))
    solve_time = float(stats.get("t_wall_total", wall))
    x = np.asarray(r["x"], float).ravel()
    # Ipopt's honor_original_bounds already projects x into the limits; clip the last ulp.
    q = F.q_of(np.clip(x, lbx, ubx), p)
    info.update(return_status=rs, iter_count=iters, t_wall=solve_time,
                t_proc=float(stats.get("t_proc_total", 0.0)), objective_ipopt=float(r["f"]),
                built=bool(built), derivatives_build_time_s=b.build_time_s,
                derivatives=b.derivatives.get("mode", "sx"), warm_start=start,
                warm_start_init_point=lam_g0 is not None)
    if rs == "Solve_Succeeded":
        message = ""
    elif rs == "Solved_To_Acceptable_Level":
        message = ("Ipopt: Solved_To_Acceptable_Level (stopped at its acceptable tolerances, looser than "
                   "tol on optimality: not counted as converged; feasibility is the evaluator's verdict)")
    else:
        message = f"Ipopt: {rs}"
    for rec in _history(p, stats, list(b.recorder.rows), list(b.recorder.gs)):
        report(callbacks, rec)
    lam_x = np.asarray(r["lam_x"], float).ravel()
    lam_g = np.asarray(r["lam_g"], float).ravel()
    finite = np.all(np.isfinite(x)) and np.all(np.isfinite(lam_x)) and np.all(np.isfinite(lam_g))
    return SolverResult(q=q, status=status, iterations=iters, solve_time_s=solve_time, build_time_s=build_time,
                        info=info, message=message,
                        options={"max_iter": ipopt["max_iter"], "warm_start": start, "ipopt_options": dict(ipopt),
                                 "verbose": bool(verbose)},
                        # for a warm start from this Solution (not written to files)
                        warm={"x": x, "lam_x": lam_x, "lam_g": lam_g} if finite else None)


BACKEND = Backend(name="nlp", options=NLPOptions, solve=solve, builds=BUILDS,
                  goals={"solve_s": 0.060, "build_s": 0.5, "family_success": 1.0},
                  summary="Ipopt (CasADi) on the whole-trajectory NLP; derivatives built once per shape")
