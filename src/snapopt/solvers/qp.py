"""Sequential quadratic programming with OSQP solving each step's QP (``--solver qp``).

The program is the NLP of :mod:`snapopt.formulation` (same variables, objective, constraints
and bounds); every derivative comes from CasADi on its symbols, never from finite differences.

Each iteration at the interior trajectory x (n angles per sample, stacked):

- linearise the constraints g with the exact CasADi Jacobian J;
- solve the elastic QP in z = [d; s] (d the step, s one slack per constraint):

      min  1/2 d'Hd + grad f(x)'d + mu sum(s)
      s.t. lbg - g(x)  <=  J d + sigma s  <=  ubg - g(x)
           max(lbx - x, -Delta)  <=  d  <=  min(ubx - x, Delta)
           0  <=  s  <=  v(x)

  H is the exact, constant Hessian of f (f is exactly quadratic, so the QP's model of the
  objective is exact; the constraints' curvature is left out).  v is each constraint's
  current violation and sigma = +1 or -1 the side it is violated on, so the QP is feasible
  for any trust radius (d = 0, s = v), never lets a satisfied constraint become violated
  in the linearisation, and is the model of the l1 merit phi(x) = f(x) + mu sum_i v_i(x);
- accept the step only if phi decreases by at least a fraction of the model's predicted
  decrease; else try one second-order correction (same matrix, shifted bounds), else
  shrink the trust radius Delta;
- stop when the violations are within the evaluator's tolerances and the step is small.

OSQP is set up once per solve with the sparsity pattern fixed; every later QP only calls
``update(q=, l=, u=, Ax=)`` and warm-starts from the last usable QP's primal (moved to the
current iterate) and dual.
See docs/backend-qp.md for the rules, the statuses and the OSQP settings.
"""
from __future__ import annotations

import atexit
import contextlib
import io
import math
import os
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import osqp
import scipy.sparse as sp

from .. import constraints as cons
from ..callbacks import IterationRecord, report
from ..errors import InputError, did_you_mean
from ..evaluate import evaluate
from ..formulation import Formulation
from ..problem import Problem
from . import compiled, memory
from .base import Backend, SolverResult, max_iter_option, option, recorded, start_option, starting_point, verbose_option
from .cache import BuildCache
from .stagemap import StageMap, objective_hessian

# ---- SQP constants (docs/backend-qp.md) ----
MAX_ITER = 100            # SQP iterations
DELTA0 = 0.2              # rad, initial trust radius (infinity norm of the step)
DELTA_MAX = 1.0           # rad, largest trust radius
DELTA_MIN = 1e-7          # rad: below this the trust region has collapsed
STEP_TOL = 1e-3           # rad: a step this small (infinity norm) counts as "small" ...
OBJ_RTOL = 1e-3           # ... if it would also lower the objective by less than this fraction
ETA = 1e-4                # accept when the merit falls by >= ETA x the predicted decrease
MU0 = 1e-2                # initial l1 penalty (objective and multipliers are O(1e-3) on 'walk')
MU_MAX = 1e4              # largest penalty
MU_FACTOR = 10.0          # penalty raise when a relaxed constraint is priced at the penalty
FEAS_RTOL = 1e-3          # removing less than this fraction of the l1 violation (linearised) is "no reduction"
BIG = 1e19                # bounds at or beyond this are infinite (formulation.BIG)
KKT_TEST = True           # stop on the KKT test at the step's multipliers (False: solve the next QP to see)
FAILED_QP_LIMIT = 4       # consecutive unusable QPs before giving up
EPS_FLOOR = 1e-6          # the tightest OSQP eps_abs/eps_rel the SQP asks for after an unpolished QP
NEAR = 100.0              # "near feasible": every criterion within NEAR x its tolerance
STALL_WINDOW = 5          # accepted steps at the largest penalty ...
STALL_RTOL = 1e-2         # ... that together remove less than this fraction of the violation: stalled

# OSQP settings used unless overridden (docs/backend-qp.md explains each)
OSQP_DEFAULTS = dict(eps_abs=1e-4, eps_rel=1e-4, polishing=True, max_iter=1000, warm_starting=True,
                     scaling=0, rho=3e-3, alpha=1.8, verbose=False)
# The settings a caller may set: the type each must have and a check of its value.
_POS = (lambda v: v > 0, "> 0")
_NONNEG = (lambda v: v >= 0, ">= 0")
_OSQP_SETTINGS = {
    "eps_abs": (float, _NONNEG), "eps_rel": (float, _NONNEG),
    "eps_prim_inf": (float, _POS), "eps_dual_inf": (float, _POS),
    "max_iter": (int, (lambda v: v >= 1, ">= 1")),
    "polishing": (bool, None), "polish_refine_iter": (int, _NONNEG),
    "warm_starting": (bool, None), "verbose": (bool, None),
    "rho": (float, _POS), "sigma": (float, _POS), "alpha": (float, (lambda v: 0 < v < 2, "in (0, 2)")),
    "delta": (float, _POS), "scaling": (int, _NONNEG), "adaptive_rho": (bool, None),
    "adaptive_rho_interval": (int, _NONNEG), "adaptive_rho_tolerance": (float, (lambda v: v >= 1, ">= 1")),
    "adaptive_rho_fraction": (float, _POS), "check_termination": (int, _NONNEG),
    "check_dualgap": (bool, None), "scaled_termination": (bool, None), "time_limit": (float, _NONNEG),
}
QP_SOLVERS = ("osqp", "piqp")   # the inner QP solver: OSQP (the default), or PIQP (optional extra)

# ---- built once per problem shape ----
CACHE_SIZE = 8
# shape_key -> _Built; BUILDS.builds counts the CasADi builds, BUILDS.events["osqp_setups"]
# the OSQP set-ups (one per solve)
BUILDS = BuildCache(CACHE_SIZE)


@dataclass
class _Built:
    form: Formulation
    evalf: ca.Function        # (x, p) -> (g, J nonzeros, f, grad f)
    hess: ca.Function         # (p) -> nonzeros of the upper triangle of the Hessian of f
    J_row: np.ndarray         # CCS pattern of J, as CasADi gives it
    J_colind: np.ndarray
    P_indptr: np.ndarray      # CSC pattern of P = triu(H), padded with empty slack columns
    P_indices: np.ndarray
    A_indptr: np.ndarray      # CSC pattern of A = [J sigma; I 0; 0 I]
    A_indices: np.ndarray
    A_const: np.ndarray       # A.data with the identities filled in, J and sigma entries zero
    A_posJ: np.ndarray        # the positions in A.data that hold J's nonzeros ...
    A_srcJ: np.ndarray        # ... and which nonzero of J each holds
    A_posS: np.ndarray        # the positions of sigma_i, i = 0..ng-1
    nx: int
    ng: int
    build_time_s: float
    derivatives: dict         # compiled.stage_functions' report


def _build(problem: Problem) -> _Built:
    # a problem that will not fit in memory is refused before anything is built (memory.py)
    memory.check_fits("qp", problem)
    t0 = time.perf_counter()
    F = Formulation(problem)
    nx, ng = F.nx, F.ng_per * (F.K - 1)
    # g, J, f and grad f from the per-sample derivatives (compiled to C when a compiler works,
    # compiled.py), mapped over the samples (stagemap.py), as in the nlp backend
    stage_fns, how = compiled.stage_functions(problem, F.stage, F.ng_per)
    S = StageMap(F, stage_fns, F.ng_per)
    # the constant Hessian of f, from the per-sample f_k (f is quadratic by construction)
    Hsp, hess = objective_hessian(F)
    Jsp = S.spJ
    evalf = ca.Function("qp_eval", [S.X, S.P], [S.g_jac, S.Jnz, S.f_grad, S.grad])
    J_row = np.array(Jsp.row(), dtype=np.int64)
    J_colind = np.array(Jsp.colind(), dtype=np.int64)
    # A = [J sigma; I 0; 0 I], rows: constraints (ng), box on d (nx), box on s (ng).
    # Label every entry, let scipy order them as CSC once, and read the order back.
    nJ = len(J_row)
    Jcol = np.repeat(np.arange(nx), np.diff(J_colind))
    rows = np.concatenate([J_row, ng + np.arange(nx), np.arange(ng), ng + nx + np.arange(ng)])
    cols = np.concatenate([Jcol, np.arange(nx), nx + np.arange(ng), nx + np.arange(ng)])
    kind = np.concatenate([np.arange(nJ), np.full(nx, -1), -2 - np.arange(ng), np.full(ng, -1)])
    lab = sp.coo_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)),
                        shape=(2 * ng + nx, nx + ng)).tocsc()
    lab.sort_indices()
    if lab.nnz != len(rows):
        raise RuntimeError("qp: duplicate entries in the QP constraint matrix")
    k = kind[lab.data.astype(np.int64) - 1]
    posS = np.empty(ng, dtype=np.int64)
    posS[-2 - k[k <= -2]] = np.flatnonzero(k <= -2)
    P_indptr = np.concatenate([np.array(Hsp.colind(), dtype=np.int64), np.full(ng, Hsp.nnz(), dtype=np.int64)])
    return _Built(form=F, evalf=evalf, hess=hess, J_row=J_row, J_colind=J_colind,
                  P_indptr=P_indptr, P_indices=np.array(Hsp.row(), dtype=np.int64),
                  A_indptr=lab.indptr.astype(np.int64), A_indices=lab.indices.astype(np.int64),
                  A_const=np.where(k == -1, 1.0, 0.0), A_posJ=np.flatnonzero(k >= 0), A_srcJ=k[k >= 0],
                  A_posS=posS, nx=nx, ng=ng, build_time_s=time.perf_counter() - t0, derivatives=how)


def _get_built(problem: Problem) -> tuple[_Built, bool]:
    b, built, _ = BUILDS.get(problem, _build)
    return b, built


class _Held:
    text = ""


_FD_LOCK = threading.Lock()
_FD_FILE = []     # one temporary file, reused by every QP solve (main thread only, under _FD_LOCK)


@atexit.register
def _close_fd_file() -> None:
    """Close the reused temporary file at exit (else Python warns of an unclosed file)."""
    with _FD_LOCK:
        while _FD_FILE:
            _FD_FILE.pop().close()


@contextlib.contextmanager
def _c_stderr_held():
    """Hold what C code writes to file descriptor 2 during the block (``held.text``).

    OSQP's C error messages bypass Python's sys.stderr. Only in the main thread (fd 2 is the
    whole process's) and only when fd 2 exists; otherwise nothing is held."""
    held = _Held()
    if threading.current_thread() is not threading.main_thread() or not _FD_LOCK.acquire(blocking=False):
        yield held
        return
    try:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError, AttributeError):
            yield held
            return
        if not _FD_FILE:
            _FD_FILE.append(tempfile.TemporaryFile())
        tmp = _FD_FILE[0]
        tmp.seek(0)
        tmp.truncate()
        os.dup2(tmp.fileno(), 2)
        try:
            yield held
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            held.text = tmp.read().decode("utf-8", "replace")
    finally:
        _FD_LOCK.release()


def _interrupted() -> None:
    """OSQP caught a Ctrl-C (status "interrupted"): its own SIGINT handler, installed for the
    duration of ``solve``, took the signal, so Python never saw it. Hand it on: raise
    KeyboardInterrupt, unless the program ignores SIGINT (SIG_IGN) or has a handler of its
    own, which then gets the signal (``signal.raise_signal``) and decides; if that returns,
    the QP counts as unusable and the SQP goes on."""
    try:
        h = signal.getsignal(signal.SIGINT)
    except (ValueError, AttributeError):   # pragma: no cover - no SIGINT on this platform
        h = signal.default_int_handler
    if h is signal.SIG_IGN:
        return
    if callable(h) and h is not signal.default_int_handler and \
            threading.current_thread() is threading.main_thread():
        signal.raise_signal(signal.SIGINT)
        return
    raise KeyboardInterrupt("OSQP interrupted")


# ---- options ----

def _check_osqp_options(backend: str, opts) -> dict:
    if opts is None:
        return {}
    out = {}
    for k, v in opts.items():
        if k not in _OSQP_SETTINGS:
            raise InputError(f"qp: osqp_options: unknown OSQP setting {k!r}{did_you_mean(k, _OSQP_SETTINGS)}; "
                             f"settings are {', '.join(sorted(_OSQP_SETTINGS))}")
        typ, check = _OSQP_SETTINGS[k]
        bad = f"qp: osqp_options: {k}: expected "
        if typ is bool:
            if isinstance(v, (bool, np.bool_)) or (isinstance(v, (int, np.integer)) and v in (0, 1)):
                out[k] = bool(v)
                continue
            raise InputError(bad + f"true or false, got {v!r}")
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise InputError(bad + f"a number, got {v!r}")
        if not math.isfinite(float(v)):
            raise InputError(bad + f"a finite number, got {v!r}")
        if typ is int:
            if float(v) != int(v):
                raise InputError(bad + f"an integer, got {v!r}")
            v = int(v)
        else:
            v = float(v)
        if check is not None and not check[0](v):
            raise InputError(bad + f"a value {check[1]}, got {v!r}")
        out[k] = v
    eps = {k: out.get(k, OSQP_DEFAULTS[k]) for k in ("eps_abs", "eps_rel")}
    if eps["eps_abs"] == 0 and eps["eps_rel"] == 0:
        raise InputError("qp: osqp_options: eps_abs and eps_rel: at least one must be > 0")
    return out


@dataclass(frozen=True)
class QPOptions:
    """The SQP backend's options (docs/backend-qp.md)."""

    max_iter: int = max_iter_option(MAX_ITER, "SQP iterations")
    osqp_options: dict | None = option(None, "OSQP settings by name (eps_abs, polishing, ...)",
                                       check=_check_osqp_options, flag="--osqp-option", metavar="KEY=VALUE")
    qp_solver: str = option("osqp", "the inner QP solver: osqp (default) or piqp (pip install 'snapopt[piqp]')",
                            choices=QP_SOLVERS, flag="--qp-solver")
    q0: object = start_option()
    verbose: bool = verbose_option()


# ---- the solve ----

class _Evaluator:
    """Calls the built CasADi Function through one buffer (no conversions per call)."""

    def __init__(self, b: _Built, pp):
        f = b.evalf
        self.buf, self.call = f.buffer()
        self.x = np.zeros(b.nx)
        self.p = np.array(pp, dtype=float)
        self.out = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self.buf.set_arg(0, memoryview(self.x))
        self.buf.set_arg(1, memoryview(self.p))
        for i, o in enumerate(self.out):
            self.buf.set_res(i, memoryview(o))

    def __call__(self, x):
        self.x[:] = x
        self.call()
        g, Jnz, f, grad = (o.copy() for o in self.out)
        return g, Jnz, float(f[0]), grad


class _Point:
    """What is evaluated at one iterate: g, J, f, grad f, the violations and the criteria
    (``blocks``: each constraint block's largest violation in the evaluator's units)."""
    __slots__ = ("x", "g", "Jnz", "f", "grad", "v", "sigma", "viol", "blocks", "zmp", "mom", "ankle", "finite")

    def __init__(self, ev: _Evaluator, x, lbg, ubg, problem):
        self.x = x
        self.g, self.Jnz, self.f, self.grad = ev(x)
        self.finite = bool(np.isfinite(self.f) and np.all(np.isfinite(self.g)))
        v_lo = np.maximum(lbg - self.g, 0.0)
        v_hi = np.maximum(self.g - ubg, 0.0)
        self.v = v_lo + v_hi
        self.sigma = np.where(v_hi > 0, -1.0, 1.0)
        self.viol = float(np.sum(self.v)) if self.finite else math.inf
        self.blocks = cons.violations_from_g(problem, self.g) if self.finite else \
            {b.name: math.inf for b in cons.g_blocks(cons.is_walk(problem))}
        self.zmp, self.mom, self.ankle = (self.blocks[n] for n in ("zmp", "momentum", "swing_ankle"))


class _KKT:
    """The convergence test from the multipliers y of the QP that gave the step (no second QP).

    At the new iterate x+ with the QP's multipliers (OSQP's sign convention: y > 0 where an
    upper bound is active, y < 0 at a lower one; y_g on the ng constraint rows, y_x on the
    nx joint-limit rows), the NLP's stationarity residual is
    r = grad f(x+) + J(x+)' y_g + y_x. As f is quadratic with constant Hessian H, the next
    QP with the same active set would step d ~ -H^-1 r, lowering f by about 1/2 r' H^-1 r.
    Releasing a constraint that y prices but that is not active at x+ would change f by
    about |y_i| times its distance to the bound (complementarity; distances capped at 1).
    The test passes, with
    the next step estimated as ||H^-1 r||_inf, when that estimate is <= STEP_TOL and both
    objective changes are <= OBJ_RTOL |f|: the old stopping rule's two thresholds (a small
    step that lowers f by less than 0.1 %), applied to the step the QP would take.
    """

    def __init__(self, H, lbx, ubx, lbg, ubg, nx, ng):
        self.H, self.nx, self.ng = H, nx, ng
        self.lbx, self.ubx, self.lbg, self.ubg = lbx, ubx, lbg, ubg
        self._lu = None
        self.J = None

    def _solve(self, r):
        if self._lu is None:
            import scipy.sparse.linalg as spla
            try:
                self._lu = spla.splu(self.H.tocsc())
            except RuntimeError:      # a singular H (zero weights and no smoothness): no test
                self._lu = False
        return None if self._lu is False else self._lu.solve(r)

    def next_step(self, pt, y):
        """The estimated next step (rad) if the test passes at ``pt``, else None."""
        ng, nx = self.ng, self.nx
        yg, yx = y[:ng], y[ng:ng + nx]
        J = sp.csc_matrix((pt.Jnz, self.J.indices, self.J.indptr), shape=self.J.shape)
        r = pt.grad + J.T @ yg + yx
        d = self._solve(-r)
        if d is None or not np.all(np.isfinite(d)):
            return None
        est = float(np.max(np.abs(d))) if nx else 0.0
        model = 0.5 * float(-r @ d)
        # distances to the priced bound, capped at 1 (the rows are scaled to O(1), rad for the
        # limits), so that OSQP's round-off multipliers on an infinite bound count as what they are
        dist_g = np.minimum(np.where(yg > 0, self.ubg - pt.g, pt.g - self.lbg), 1.0)
        dist_x = np.minimum(np.where(yx > 0, self.ubx - pt.x, pt.x - self.lbx), 1.0)
        compl = float(np.abs(yg) @ np.maximum(dist_g, 0.0) + np.abs(yx) @ np.maximum(dist_x, 0.0))
        lim = OBJ_RTOL * abs(pt.f)
        if est <= STEP_TOL and model <= lim and math.isfinite(compl) and compl <= lim:
            return est
        return None


def _lin_viol(gl, lbg, ubg, tol=0.0):
    """l1 violation of the linearised constraints, each row's first ``tol`` (the QP's accuracy) forgiven."""
    return float(np.sum(np.maximum(lbg - gl - tol, 0.0)) + np.sum(np.maximum(gl - ubg - tol, 0.0)))


def solve(problem: Problem, options: QPOptions, callbacks=()) -> SolverResult:
    """SQP from the reference trajectory (or ``options.q0``, e.g. a shifted previous plan), one QP
    per step (OSQP, or PIQP with qp_solver="piqp"); each iterate goes to ``callbacks``."""
    max_iter = options.max_iter
    user_osqp = dict(options.osqp_options or {})
    qp_solver = options.qp_solver
    if qp_solver == "piqp":
        if user_osqp:
            raise InputError(f"qp: osqp_options: {', '.join(sorted(user_osqp))}: OSQP settings, but "
                             f"qp_solver is 'piqp'")
        from .piqp_qp import PIQP_DEFAULTS, import_piqp
        import_piqp()                   # missing: a one-line InputError before any work
        settings = dict(PIQP_DEFAULTS, verbose=False)
    else:
        settings = dict(OSQP_DEFAULTS)
        settings.update(user_osqp)
    verbose = options.verbose

    p = problem
    b, built = _get_built(p)
    build_time = b.build_time_s if built else 0.0
    if verbose and built and b.derivatives.get("note"):
        print(f"qp: {b.derivatives['note']}", file=sys.stderr)
    t_start = time.perf_counter()
    F, nx, ng = b.form, b.nx, b.ng
    pp = F.params(p)
    ev = _Evaluator(b, pp)
    lbg, ubg = np.asarray(F.lbg, float), np.asarray(F.ubg, float)
    lbg = np.where(lbg <= -BIG, -np.inf, lbg)
    ubg = np.where(ubg >= BIG, np.inf, ubg)
    lbx, ubx = F.bounds_x(p)      # the problem's per-sample joint bounds (fixed samples: equal)
    J = sp.csc_matrix((np.zeros(len(b.J_row)), b.J_row, b.J_colind), shape=(ng, nx))
    Hdata = np.asarray(b.hess(pp)).ravel()
    P = sp.csc_matrix((Hdata, b.P_indices, b.P_indptr), shape=(nx + ng, nx + ng))
    Hu = sp.csc_matrix((Hdata, b.P_indices, b.P_indptr[:nx + 1]), shape=(nx, nx))
    Hfull = (Hu + sp.triu(Hu, 1).T).tocsr()
    kkt = _KKT(Hfull, lbx, ubx, lbg, ubg, nx, ng)
    m = 2 * ng + nx

    def feasible(pt, factor=1.0):
        """Every block of g within ``factor`` times the evaluator's tolerance."""
        return cons.verdict(problem, pt.blocks, factor, names=pt.blocks)

    def bounds(pt, delta, g=None):
        g = pt.g if g is None else g
        l = np.empty(m)
        u = np.empty(m)
        l[:ng] = lbg - g
        u[:ng] = ubg - g
        l[ng:ng + nx] = np.maximum(lbx - pt.x, -delta)
        u[ng:ng + nx] = np.minimum(ubx - pt.x, delta)
        l[ng + nx:] = 0.0
        u[ng + nx:] = pt.v
        return l, u

    def Ax_of(pt):
        a = b.A_const.copy()
        a[b.A_posJ] = pt.Jnz[b.A_srcJ]
        a[b.A_posS] = pt.sigma
        return a

    def qvec(pt, mu):
        return np.concatenate([pt.grad, np.full(ng, mu)])

    q0 = starting_point(p, options.q0, "qp")
    cur = _Point(ev, np.clip(F.x_of(q0), lbx, ubx), lbg, ubg, p)
    J.data = cur.Jnz
    kkt.J = J          # its pattern
    mu, delta = MU0, DELTA0
    A = sp.csc_matrix((Ax_of(cur), b.A_indices, b.A_indptr), shape=(m, nx + ng))
    if qp_solver == "piqp":
        from .piqp_qp import PiqpQP
        solver = PiqpQP(ng)
    else:
        solver = osqp.OSQP()
    try:
        solver.setup(P, qvec(cur, mu), A, *bounds(cur, delta), **settings)
    except (ValueError, TypeError, osqp.OSQPException) as e:   # a setting OSQP refuses
        raise InputError(f"qp: osqp_options: OSQP rejected the settings "
                         f"{', '.join(f'{k}={v!r}' for k, v in user_osqp.items()) or '(defaults)'}: {e}") from None
    BUILDS.count("osqp_setups")
    counts = {"qp": 0, "osqp": 0, "unpolished": 0, "setups": 1}
    eps = [settings["eps_abs"], settings["eps_rel"]]
    # The next QP's starting point: the last usable QP's primal z = [d; s], moved to the
    # current iterate (d minus the step taken since), and its dual; zero after an unusable QP.
    # None: OSQP's own state (zero after setup).
    warm = [None]
    near = [False]               # the current iterate is near feasible (QP accuracy matters)
    said = io.StringIO()
    messages: list = []          # OSQP's own messages (not printed unless verbose)

    def qp(l=None, u=None, **data):
        """One QP solve after updating its data: (status, iterations, d or None, y or None)."""
        if l is not None:
            data.update(l=l, u=u)
        if data:
            solver.update(**data)
        if warm[0] is not None:
            solver.warm_start(x=warm[0][0], y=warm[0][1])
        if settings["verbose"]:                     # OSQP's own log, as it comes
            res = solver.solve(raise_error=False)
        else:
            # Even when not verbose OSQP prints: "Solver interrupted" on Ctrl-C, and errors
            # such as a failed polishing ("ERROR in LDL_factor ...") through Python's
            # sys.stdout and again on the C stderr. Hold both; keep the messages in info.
            said.seek(0)
            said.truncate()
            with contextlib.redirect_stdout(said), _c_stderr_held() as held:
                res = solver.solve(raise_error=False)
            for ln in (said.getvalue() + held.text).splitlines():
                ln = ln.strip()
                if ln and ln != "Solver interrupted" and ln not in messages and len(messages) < 20:
                    messages.append(ln)
        counts["qp"] += 1
        counts["osqp"] += int(res.info.iter)
        status = str(res.info.status)
        if status == "interrupted":      # Ctrl-C inside OSQP: stop the whole solve
            _interrupted()
        # Check the status before touching x: it is garbage unless OSQP solved the QP, or
        # stopped at its iteration limit (x is then the last, approximate, iterate; the merit
        # test judges it).  The elastic QP is feasible by construction, so "primal
        # infeasible" would be a numerical failure.
        usable = status in ("solved", "solved inaccurate", "maximum iterations reached")
        if usable and np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.y)):
            if settings.get("polishing") and res.info.status_polish != 1 and eps[0] > EPS_FLOOR and near[0]:
                # an unpolished answer is only as good as eps: ask for more from now on
                counts["unpolished"] += 1
                eps[0] = max(eps[0] * 0.1, EPS_FLOOR)
                eps[1] = max(eps[1] * 0.1, EPS_FLOOR)
                solver.update_settings(eps_abs=eps[0], eps_rel=eps[1])
            warm[0] = (np.array(res.x), np.array(res.y))
            return status, int(res.info.iter), warm[0][0][:nx].copy(), warm[0][1]
        return status, int(res.info.iter), None, None

    def last_row(pt, qp_status, **extra):
        """The record of the reported iterate ``pt``, reached without solving another QP."""
        _emit(callbacks, {"iteration": it, "max_zmp_violation_m": pt.zmp, "max_momentum_violation": pt.mom,
                          "max_swing_ankle_error_m": pt.ankle, "objective": pt.f, "violation_l1": pt.viol,
                          "penalty": mu, "merit": pt.f + mu * pt.viol, "trust_radius": delta,
                          "qp_status": qp_status, "qp_solves": 0, "osqp_iterations": 0, "accepted": False,
                          **extra})
    status, message = "max_iterations", ""
    it, bad_qps = 0, 0
    pending = {}                 # Ax of a new iterate, sent with the next QP
    stall = []                   # l1 violation after each accepted step at the largest penalty
    while True:
        if not cur.finite:
            status, message = "failed", f"non-finite objective or constraints at iteration {it}"
            break
        rec = {"iteration": it, "max_zmp_violation_m": cur.zmp, "max_momentum_violation": cur.mom,
               "max_swing_ankle_error_m": cur.ankle, "objective": cur.f, "violation_l1": cur.viol,
               "penalty": mu, "merit": cur.f + mu * cur.viol, "trust_radius": delta}
        near[0] = feasible(cur, NEAR)
        tol = eps[0] + eps[1]            # what the QP's answer is accurate to, per row
        qst, qits, d, y = qp(*bounds(cur, delta), q=qvec(cur, mu), **pending)
        pending.clear()
        rec.update(qp_status=qst, qp_solves=1, osqp_iterations=qits)
        if d is None:
            bad_qps += 1
            rec.update(accepted=False, step_inf_rad=0.0)
            _emit(callbacks, rec)
            if bad_qps >= FAILED_QP_LIMIT:
                status = "failed"
                message = f"{bad_qps} unusable QPs in a row (last OSQP status {qst!r})"
                break
            if it >= max_iter:           # the iteration limit, whatever the last QP gave
                status = "max_iterations"
                message = f"{max_iter} iterations (the last QP was unusable: OSQP status {qst!r})"
                break
            delta = max(0.25 * delta, DELTA_MIN)
            warm[0] = (np.zeros(nx + ng), np.zeros(m))    # x was garbage: start the next QP cold
            it += 1
            continue
        bad_qps = 0
        step = float(np.max(np.abs(d))) if nx else 0.0
        lv = _lin_viol(cur.g + J @ d, lbg, ubg, tol)
        dq = float(cur.grad @ d + 0.5 * d @ (Hfull @ d))      # the objective's change (exact)
        red = cur.viol - lv                                     # linearised violation removed
        if red > FEAS_RTOL * cur.viol and dq > 0:               # make d a descent direction of phi
            mu = min(max(mu, dq / (0.5 * red)), MU_MAX)
        pred = -dq + mu * red
        tr_active = step >= 0.99 * delta
        # a constraint priced at the penalty (|y| = mu) is being relaxed: raise mu for the next QP
        saturated = bool(ng) and float(np.max(np.abs(y[:ng]) * (cur.v > tol))) >= 0.9 * mu
        rec.update(penalty=mu, merit=cur.f + mu * cur.viol, step_inf_rad=step, predicted_decrease=pred,
                   linearised_violation_l1=lv)
        # --- stop? ---
        small = (step <= STEP_TOL and not tr_active and -dq <= OBJ_RTOL * abs(cur.f)) or \
            abs(pred) <= 1e-12 * max(1.0, abs(cur.f))
        if feasible(cur) and small and evaluate(p, F.q_of(cur.x, p))["feasible"]:
            rec["accepted"] = False
            _emit(callbacks, rec)
            status = "converged"
            message = f"violations within tolerance, step {step:.2e} rad"
            break
        if not feasible(cur) and mu >= MU_MAX and red <= FEAS_RTOL * cur.viol and \
                (not tr_active or delta >= DELTA_MAX):
            rec["accepted"] = False
            _emit(callbacks, rec)
            status = "infeasible"
            message = (f"at the largest penalty the linearised constraints admit no reduction of the "
                       f"l1 violation {cur.viol:.4g} (best {lv:.4g}, trust radius {delta:g} rad): "
                       f"a local minimum of the violation")
            break
        if it >= max_iter:
            rec["accepted"] = False
            _emit(callbacks, rec)
            message = f"{max_iter} iterations"
            break
        # --- trial point, merit test, second-order correction ---
        phi0 = cur.f + mu * cur.viol
        trial = _Point(ev, np.clip(cur.x + d, lbx, ubx), lbg, ubg, p)
        ared = phi0 - (trial.f + mu * trial.viol) if trial.finite else -math.inf
        accepted = ared > 0 and ared >= ETA * pred
        soc = False
        y_step = y.copy() if y is not None else None      # the multipliers of the step taken
        if not accepted and trial.finite:
            # the linearisation's error at the trial step, put back into the bounds
            g_soc = cur.g + (trial.g - cur.g - J @ d)
            _, qit3, d3, y3 = qp(*bounds(cur, delta, g_soc))
            rec["osqp_iterations"] += qit3
            rec["qp_solves"] += 1
            if d3 is not None:
                t2 = _Point(ev, np.clip(cur.x + d3, lbx, ubx), lbg, ubg, p)
                a2 = phi0 - (t2.f + mu * t2.viol) if t2.finite else -math.inf
                if a2 > 0 and a2 >= ETA * pred:
                    trial, ared, accepted, soc = t2, a2, True, True
                    step = float(np.max(np.abs(d3)))
                    y_step = y3.copy()
        ratio = ared / pred if pred > 0 and np.isfinite(ared) else 0.0
        rec.update(accepted=bool(accepted), second_order_correction=soc,
                   merit_trial=float(phi0 - ared) if np.isfinite(ared) else None,
                   actual_decrease=float(ared) if np.isfinite(ared) else None, ratio=float(ratio))
        _emit(callbacks, rec)
        if saturated and mu < MU_MAX:
            mu = min(MU_FACTOR * mu, MU_MAX)
        if accepted:
            in_box = step < 0.99 * delta     # the trust box did not bind (its multipliers are not the NLP's)
            if mu >= MU_MAX and not feasible(trial):
                stall.append(trial.viol)
                if len(stall) > STALL_WINDOW and stall[-1] >= (1 - STALL_RTOL) * stall[-1 - STALL_WINDOW]:
                    cur = trial
                    it += 1
                    last_row(cur, "not solved")
                    status = "infeasible"
                    message = (f"stalled at the largest penalty: {STALL_WINDOW} accepted steps removed "
                               f"{100 * (1 - stall[-1] / stall[-1 - STALL_WINDOW]):.2g} % of the l1 violation "
                               f"{stall[-1]:.4g}: a local minimum of the violation")
                    break
            if warm[0] is not None:      # the last QP's step, seen from the new iterate
                warm[0][0][:nx] -= trial.x - cur.x
            cur = trial
            J.data = cur.Jnz
            pending["Ax"] = Ax_of(cur)
            if ratio > 0.75 and tr_active:
                delta = min(2.0 * delta, DELTA_MAX)
            elif ratio < 0.25:
                delta = max(0.25 * step, DELTA_MIN)
            est = kkt.next_step(cur, y_step) if KKT_TEST and in_box and y_step is not None \
                and feasible(cur) else None
            if est is not None and evaluate(p, F.q_of(cur.x, p))["feasible"]:
                # converged without another QP: the KKT test at the step's multipliers
                it += 1
                last_row(cur, "not solved (KKT test)", kkt_step_estimate_rad=est)
                status = "converged"
                message = (f"violations within tolerance; KKT test at the last step's multipliers: "
                           f"next step estimated {est:.2e} rad")
                break
        else:
            delta = 0.25 * min(step, delta)
            if delta < DELTA_MIN:
                if feasible(cur):
                    status = "failed"
                    message = "the trust region collapsed at a feasible point: no step decreases the merit"
                else:
                    status = "infeasible"
                    message = "the trust region collapsed at an infeasible point: no step decreases the merit"
                break
        it += 1

    q = F.q_of(cur.x, p)
    elapsed = time.perf_counter() - t_start
    info = {"qp_count": counts["qp"], "osqp_iterations_total": counts["osqp"], "osqp_setups": counts["setups"],
            "unpolished_qps": counts["unpolished"], "final_eps_abs": eps[0], "final_eps_rel": eps[1],
            "penalty": mu, "trust_radius": delta, "n_variables": nx, "n_constraints": ng,
            "osqp_settings": dict(settings), "osqp_messages": list(messages),
            "derivatives": b.derivatives.get("mode", "sx"), "qp_solver": qp_solver}
    return SolverResult(q=q, status=status, iterations=it, solve_time_s=elapsed, build_time_s=build_time,
                        info=info, message=message,
                        options=recorded({"max_iter": max_iter, "osqp_options": dict(user_osqp),
                                          "qp_solver": qp_solver, "q0": options.q0, "verbose": verbose}))


_COMMON = ("iteration", "objective", "max_zmp_violation_m", "max_momentum_violation")


def _emit(callbacks, rec: dict) -> None:
    """One SQP iteration's row as an IterationRecord (the SQP's own figures under ``extra``)."""
    report(callbacks, IterationRecord(rec["iteration"], rec["objective"], rec["max_zmp_violation_m"],
                                      rec["max_momentum_violation"],
                                      {k: v for k, v in rec.items() if k not in _COMMON}))


BACKEND = Backend(name="qp", options=QPOptions, solve=solve, builds=BUILDS,
                  goals={"solve_s": 0.040, "scaling_p": 1.2, "family_success": 1.0},
                  summary="sequential QP (OSQP) with an l1 merit and a trust region; derivatives built once per shape")
