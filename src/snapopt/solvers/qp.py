"""Sequential quadratic programming with OSQP solving each step's QP (issue 4, ``--solver qp``).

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

from ..errors import InputError, did_you_mean
from ..evaluate import evaluate
from ..formulation import Formulation
from ..problem import Problem
from ..solution import Solution
from .cache import ShapeCache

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
_OPTIONS = ("max_iter", "osqp_options", "verbose")

# ---- built once per problem shape ----
_CACHE_SIZE = 8
_CACHE = ShapeCache(_CACHE_SIZE)   # shape_key -> _Built
SETUP_COUNT = 0           # OSQP setups so far (the tests check: one per solve)
BUILD_COUNT = 0           # CasADi builds so far (one per problem shape)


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


def _build(problem: Problem) -> _Built:
    global BUILD_COUNT
    t0 = time.perf_counter()
    F = Formulation(problem)
    x, p, f, g = F.x, F.p, F.f, F.g
    nx, ng = int(x.numel()), int(g.numel())
    J = ca.jacobian(g, x)
    grad = ca.gradient(f, x)
    Hu = ca.triu(ca.hessian(f, x)[0])
    if ca.depends_on(Hu, x):   # f is quadratic by construction (formulation.py)
        raise RuntimeError("qp: the objective's Hessian depends on x; the SQP needs a quadratic f")
    Jsp, Hsp = J.sparsity(), Hu.sparsity()
    evalf = ca.Function("qp_eval", [x, p], [g, J.get_nz(False, ca.Slice()), f, grad])
    hess = ca.Function("qp_hess", [p], [Hu.get_nz(False, ca.Slice())])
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
    BUILD_COUNT += 1
    P_indptr = np.concatenate([np.array(Hsp.colind(), dtype=np.int64), np.full(ng, Hsp.nnz(), dtype=np.int64)])
    return _Built(form=F, evalf=evalf, hess=hess, J_row=J_row, J_colind=J_colind,
                  P_indptr=P_indptr, P_indices=np.array(Hsp.row(), dtype=np.int64),
                  A_indptr=lab.indptr.astype(np.int64), A_indices=lab.indices.astype(np.int64),
                  A_const=np.where(k == -1, 1.0, 0.0), A_posJ=np.flatnonzero(k >= 0), A_srcJ=k[k >= 0],
                  A_posS=posS, nx=nx, ng=ng, build_time_s=time.perf_counter() - t0)


def _get_built(problem: Problem) -> tuple[_Built, bool]:
    b, built, _ = _CACHE.get(problem, _build)
    return b, built


class _Held:
    text = ""


_FD_LOCK = threading.Lock()
_FD_FILE = []     # one temporary file, reused by every QP solve (main thread only, under _FD_LOCK)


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

def _check_osqp_options(opts) -> dict:
    if opts is None:
        return {}
    if not isinstance(opts, dict):
        raise InputError(f"qp: osqp_options: expected a table of OSQP settings, got {type(opts).__name__}")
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


def _check_max_iter(v) -> int:
    if v is None:
        return MAX_ITER
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer, float, np.floating)) or \
            not math.isfinite(float(v)) or float(v) != int(v) or int(v) < 0:
        raise InputError(f"qp: max_iter: expected an integer >= 0, got {v!r}")
    return int(v)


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
    """What is evaluated at one iterate: g, J, f, grad f, the violations and the criteria."""
    __slots__ = ("x", "g", "Jnz", "f", "grad", "v", "sigma", "viol", "zmp", "mom", "ankle", "pitch", "finite")

    def __init__(self, ev: _Evaluator, x, lbg, ubg, ctx):
        self.x = x
        self.g, self.Jnz, self.f, self.grad = ev(x)
        self.finite = bool(np.isfinite(self.f) and np.all(np.isfinite(self.g)))
        v_lo = np.maximum(lbg - self.g, 0.0)
        v_hi = np.maximum(self.g - ubg, 0.0)
        self.v = v_lo + v_hi
        self.sigma = np.where(v_hi > 0, -1.0, 1.0)
        self.viol = float(np.sum(self.v)) if self.finite else math.inf
        self.zmp, self.mom, self.ankle, self.pitch = _criteria(self.g, ctx) if self.finite else (math.inf,) * 4


def _criteria(g, ctx):
    """The evaluator's maxima from g: ZMP violation (m), momentum violation (band units),
    swing-ankle error (m) and, in a walk, the task foot's pitch error (rad; else 0).  g per sample is [zmp_lo, zmp_hi, h/band, ankle_x mm, ankle_z mm, ...]
    (formulation.py); the ZMP rows are F_z (zmp - lo)/(M g) and F_z (hi - zmp)/(M g), whose
    sum is (hi - lo) F_z/(M g)."""
    G = g.reshape(-1, ctx["ng_per"])
    s = G[:, 0] + G[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        zv = np.where(s > 0, np.maximum(np.maximum(-G[:, 0], -G[:, 1]), 0.0) * ctx["width"] / s, np.inf)
    mv = np.maximum(np.abs(G[:, 2]) - 1.0, 0.0) * ctx["band_n"]
    av = np.hypot(G[:, 3], G[:, 4]) / 1000.0
    # a walk's seventh row: the task foot's sole pitch off its target, mrad -> rad
    pv = np.abs(G[:, 6]) / 1000.0 if G.shape[1] > 6 else np.zeros(1)
    return float(np.max(zv)), float(np.max(mv)), float(np.max(av)), float(np.max(pv))


def _lin_viol(gl, lbg, ubg, tol=0.0):
    """l1 violation of the linearised constraints, each row's first ``tol`` (the QP's accuracy) forgiven."""
    return float(np.sum(np.maximum(lbg - gl - tol, 0.0)) + np.sum(np.maximum(gl - ubg - tol, 0.0)))


def solve(problem: Problem, max_iter=None, osqp_options=None, verbose=False, **unknown) -> Solution:
    """SQP from the reference trajectory, one OSQP QP per step. Returns a Solution."""
    if unknown:
        first = sorted(unknown)[0]
        raise InputError(f"qp: unknown option(s) {', '.join(sorted(unknown))}{did_you_mean(first, _OPTIONS)}; "
                         f"options are {', '.join(_OPTIONS)}")
    max_iter = _check_max_iter(max_iter)
    user_osqp = _check_osqp_options(osqp_options)
    settings = dict(OSQP_DEFAULTS)
    settings.update(user_osqp)
    verbose = bool(verbose)
    global SETUP_COUNT

    p = problem
    b, built = _get_built(p)
    build_time = b.build_time_s if built else 0.0
    t_start = time.perf_counter()
    F, nx, ng = b.form, b.nx, b.ng
    pp = F.params(p)
    ev = _Evaluator(b, pp)
    lbg, ubg = np.asarray(F.lbg, float), np.asarray(F.ubg, float)
    lbg = np.where(lbg <= -BIG, -np.inf, lbg)
    ubg = np.where(ubg >= BIG, np.inf, ubg)
    lbx, ubx = np.asarray(F.lbx, float), np.asarray(F.ubx, float)
    ctx = {"ng_per": F.ng_per, "band_n": p.band_n,
           "width": np.asarray(p.zmp_upper[1:-1] - p.zmp_lower[1:-1], float)}
    J = sp.csc_matrix((np.zeros(len(b.J_row)), b.J_row, b.J_colind), shape=(ng, nx))
    Hdata = np.asarray(b.hess(pp)).ravel()
    P = sp.csc_matrix((Hdata, b.P_indices, b.P_indptr), shape=(nx + ng, nx + ng))
    Hu = sp.csc_matrix((Hdata, b.P_indices, b.P_indptr[:nx + 1]), shape=(nx, nx))
    Hfull = (Hu + sp.triu(Hu, 1).T).tocsr()
    m = 2 * ng + nx

    def feasible(pt, factor=1.0):
        """Every criterion within ``factor`` times the evaluator's tolerance."""
        return (pt.zmp <= factor * problem.zmp_tol and pt.mom <= factor * problem.momentum_tol
                and pt.ankle <= factor * problem.ankle_tol and pt.pitch <= factor * problem.pitch_tol)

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

    cur = _Point(ev, np.clip(F.x_of(p.q_ref), lbx, ubx), lbg, ubg, ctx)
    J.data = cur.Jnz
    mu, delta = MU0, DELTA0
    A = sp.csc_matrix((Ax_of(cur), b.A_indices, b.A_indptr), shape=(m, nx + ng))
    solver = osqp.OSQP()
    try:
        solver.setup(P, qvec(cur, mu), A, *bounds(cur, delta), **settings)
    except (ValueError, TypeError, osqp.OSQPException) as e:   # a setting OSQP refuses
        raise InputError(f"qp: osqp_options: OSQP rejected the settings "
                         f"{', '.join(f'{k}={v!r}' for k, v in user_osqp.items()) or '(defaults)'}: {e}") from None
    SETUP_COUNT += 1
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
            if settings["polishing"] and res.info.status_polish != 1 and eps[0] > EPS_FLOOR and near[0]:
                # an unpolished answer is only as good as eps: ask for more from now on
                counts["unpolished"] += 1
                eps[0] = max(eps[0] * 0.1, EPS_FLOOR)
                eps[1] = max(eps[1] * 0.1, EPS_FLOOR)
                solver.update_settings(eps_abs=eps[0], eps_rel=eps[1])
            warm[0] = (np.array(res.x), np.array(res.y))
            return status, int(res.info.iter), warm[0][0][:nx].copy(), warm[0][1]
        return status, int(res.info.iter), None, None

    history = []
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
            history.append(rec)
            if verbose:
                _print(rec)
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
            history.append(rec)
            if verbose:
                _print(rec)
            status = "converged"
            message = f"violations within tolerance, step {step:.2e} rad"
            break
        if not feasible(cur) and mu >= MU_MAX and red <= FEAS_RTOL * cur.viol and \
                (not tr_active or delta >= DELTA_MAX):
            rec["accepted"] = False
            history.append(rec)
            if verbose:
                _print(rec)
            status = "infeasible"
            message = (f"at the largest penalty the linearised constraints admit no reduction of the "
                       f"l1 violation {cur.viol:.4g} (best {lv:.4g}, trust radius {delta:g} rad): "
                       f"a local minimum of the violation")
            break
        if it >= max_iter:
            rec["accepted"] = False
            history.append(rec)
            if verbose:
                _print(rec)
            message = f"{max_iter} iterations"
            break
        # --- trial point, merit test, second-order correction ---
        phi0 = cur.f + mu * cur.viol
        trial = _Point(ev, np.clip(cur.x + d, lbx, ubx), lbg, ubg, ctx)
        ared = phi0 - (trial.f + mu * trial.viol) if trial.finite else -math.inf
        accepted = ared > 0 and ared >= ETA * pred
        soc = False
        if not accepted and trial.finite:
            # the linearisation's error at the trial step, put back into the bounds
            g_soc = cur.g + (trial.g - cur.g - J @ d)
            _, qit3, d3, _ = qp(*bounds(cur, delta, g_soc))
            rec["osqp_iterations"] += qit3
            rec["qp_solves"] += 1
            if d3 is not None:
                t2 = _Point(ev, np.clip(cur.x + d3, lbx, ubx), lbg, ubg, ctx)
                a2 = phi0 - (t2.f + mu * t2.viol) if t2.finite else -math.inf
                if a2 > 0 and a2 >= ETA * pred:
                    trial, ared, accepted, soc = t2, a2, True, True
                    step = float(np.max(np.abs(d3)))
        ratio = ared / pred if pred > 0 and np.isfinite(ared) else 0.0
        rec.update(accepted=bool(accepted), second_order_correction=soc,
                   merit_trial=float(phi0 - ared) if np.isfinite(ared) else None,
                   actual_decrease=float(ared) if np.isfinite(ared) else None, ratio=float(ratio))
        history.append(rec)
        if verbose:
            _print(rec)
        if saturated and mu < MU_MAX:
            mu = min(MU_FACTOR * mu, MU_MAX)
        if accepted:
            if mu >= MU_MAX and not feasible(trial):
                stall.append(trial.viol)
                if len(stall) > STALL_WINDOW and stall[-1] >= (1 - STALL_RTOL) * stall[-1 - STALL_WINDOW]:
                    cur = trial
                    it += 1
                    history.append({"iteration": it, "max_zmp_violation_m": cur.zmp,
                                    "max_momentum_violation": cur.mom, "max_swing_ankle_error_m": cur.ankle,
                                    "objective": cur.f, "violation_l1": cur.viol, "penalty": mu,
                                    "merit": cur.f + mu * cur.viol, "trust_radius": delta,
                                    "qp_status": "not solved", "qp_solves": 0, "osqp_iterations": 0,
                                    "accepted": False})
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
            "osqp_settings": dict(settings), "osqp_messages": list(messages)}
    return Solution(problem=p, solver="qp", q=q, status=status, iterations=it, solve_time_s=elapsed,
                    build_time_s=build_time, history=history, info=info, message=message,
                    options={"max_iter": max_iter, "osqp_options": dict(user_osqp), "verbose": verbose})


def _print(rec):
    print(f"qp {rec['iteration']:3d}: zmp {rec['max_zmp_violation_m'] * 1000:9.4f} mm  mom "
          f"{rec['max_momentum_violation']:.2e}  f {rec['objective']:.6g}  merit {rec['merit']:.6g}  "
          f"mu {rec['penalty']:.1e}  Delta {rec['trust_radius']:.1e}  "
          f"step {rec.get('step_inf_rad', 0):.2e}  {'acc' if rec.get('accepted') else 'rej'}"
          f"{' soc' if rec.get('second_order_correction') else ''}  {rec['qp_status']} "
          f"({rec['qp_solves']} QP, {rec['osqp_iterations']} it)", file=sys.stderr)
