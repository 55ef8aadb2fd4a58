"""Sequential quadratic programming with OSQP solving each step's QP (issue 4, ``--solver qp``).

The program is the NLP of :mod:`snapopt.formulation` (same variables, objective, constraints
and bounds); every derivative comes from CasADi on its symbols, never from finite differences.

Each iteration at the interior trajectory x (n angles per sample, stacked):

- linearise the constraints g with the exact CasADi Jacobian J;
- solve the elastic (S-l1) QP in z = [d; s], d the step, s >= 0 one slack per constraint:

      min  1/2 d'Hd + grad f'd + mu sum(s)
      s.t. J_i d + s_i >= lbg_i - g_i        (rows where lbg_i is finite)
           J_i d - s_i <= ubg_i - g_i        (rows where ubg_i is finite)
           max(lbx - x, -Delta) <= d <= min(ubx - x, Delta)   (joint limits and trust region)
           s >= 0

  H is the exact, constant Hessian of f (f is exactly quadratic, so the QP's model of the
  objective is exact; the constraints' curvature is left out).  The QP is always feasible,
  and it is the model of the l1 merit  phi(x) = f(x) + mu * sum_i viol_i(x);
- accept the step only if phi decreases by at least a fraction of the model's predicted
  decrease, else try one second-order correction (same matrix, shifted bounds), else shrink
  the trust region;
- stop when the violations are within the evaluator's tolerances and the step is small.

OSQP is set up once per solve with the sparsity pattern fixed; every later QP only calls
``update(q=, l=, u=, Ax=)`` and warm-starts from the last good primal/dual pair.
See docs/backend-qp.md.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import osqp
import scipy.sparse as sp

from ..errors import InputError, did_you_mean
from ..formulation import Formulation
from ..problem import ANKLE_TOL, MOMENTUM_TOL, ZMP_TOL, Problem
from ..solution import Solution

# ---- SQP constants (documented in docs/backend-qp.md) ----
MAX_ITER = 100            # SQP iterations (QP solves may be more: corrections, penalty raises)
DELTA0 = 0.2              # rad, initial trust radius (infinity norm on the step)
DELTA_MAX = 1.0           # rad, largest trust radius
DELTA_MIN = 1e-7          # rad, the trust region has collapsed below this
STEP_TOL = 1e-4           # rad, a step this small (infinity norm) counts as "small"
ETA = 1e-4                # accept when actual merit decrease >= ETA * predicted decrease
MU0 = 1.0                 # initial l1 penalty (the objective is O(1e-3) and |lambda| O(1e-3))
MU_MAX = 1e4              # largest penalty
MU_FACTOR = 10.0
FEAS_RTOL = 1e-3          # linearised violation counts as "removable" below this fraction
BIG = 1e19                # bounds at or beyond this are infinite (formulation.BIG)
FAILED_QP_LIMIT = 5       # consecutive unusable QPs before giving up

# OSQP settings used unless overridden (docs/backend-qp.md explains them)
OSQP_DEFAULTS = dict(eps_abs=1e-6, eps_rel=1e-6, polishing=True, max_iter=4000,
                     warm_starting=True, verbose=False, polish_refine_iter=3)
# Settings a caller may set, with the type each must have and a check of its value.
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
_USABLE = ("solved", "solved inaccurate", "maximum iterations reached")

# ---- what is built once per problem shape ----
_CACHE: dict = {}
_CACHE_LOCK = threading.Lock()
_CACHE_SIZE = 8
# Counts OSQP setups (tests assert one per solve).
SETUP_COUNT = 0


@dataclass
class _Built:
    form: Formulation
    evalf: ca.Function        # (x, p) -> (g, J nonzeros, f, grad f)
    hess: ca.Function         # (p) -> upper-triangle nonzeros of the Hessian of f
    J_row: np.ndarray         # CCS pattern of J (CasADi)
    J_colind: np.ndarray
    P_indptr: np.ndarray      # CSC pattern of P (z x z, upper triangle, slack block empty)
    P_indices: np.ndarray
    A_indptr: np.ndarray      # CSC pattern of A
    A_indices: np.ndarray
    A_const: np.ndarray       # A.data with the constant entries filled, J entries zero
    A_posJ: np.ndarray        # positions in A.data that take J nonzeros ...
    A_srcJ: np.ndarray        # ... and which J nonzero each takes
    i_lo: np.ndarray          # constraints with a finite lower bound (their lower rows)
    i_hi: np.ndarray          # constraints with a finite upper bound (their upper rows)
    nx: int
    ng: int
    build_time_s: float


def _build(problem: Problem) -> _Built:
    t0 = time.perf_counter()
    F = Formulation(problem)
    x, p, f, g = F.x, F.p, F.f, F.g
    nx, ng = int(x.numel()), int(g.numel())
    J = ca.jacobian(g, x)
    grad = ca.gradient(f, x)
    Hu = ca.triu(ca.hessian(f, x)[0])
    if ca.depends_on(Hu, x):   # f is quadratic by construction (formulation.py)
        raise RuntimeError("qp: the objective's Hessian depends on x; the SQP assumes a quadratic f")
    Jsp = J.sparsity()
    Jnz = J.get_nz(False, ca.Slice())
    evalf = ca.Function("qp_eval", [x, p], [g, Jnz, f, grad], {"cse": True})
    hess = ca.Function("qp_hess", [p], [Hu.get_nz(False, ca.Slice())])
    J_row = np.array(Jsp.row(), dtype=np.int64)
    J_colind = np.array(Jsp.colind(), dtype=np.int64)
    Hsp = Hu.sparsity()
    nz = nx + ng
    P_indptr = np.concatenate([np.array(Hsp.colind(), dtype=np.int64),
                               np.full(ng, Hsp.nnz(), dtype=np.int64)])
    P_indices = np.array(Hsp.row(), dtype=np.int64)
    assert len(P_indptr) == nz + 1

    lbg, ubg = np.asarray(F.lbg, float), np.asarray(F.ubg, float)
    i_lo = np.flatnonzero(lbg > -BIG)
    i_hi = np.flatnonzero(ubg < BIG)
    nlo, nhi = len(i_lo), len(i_hi)
    r_lo = np.full(ng, -1)
    r_lo[i_lo] = np.arange(nlo)
    r_hi = np.full(ng, -1)
    r_hi[i_hi] = nlo + np.arange(nhi)
    box0, slack0 = nlo + nhi, nlo + nhi + nx
    m = slack0 + ng
    # entries of A: (row, col, value, source J nonzero or -1)
    Jcol = np.repeat(np.arange(nx), np.diff(J_colind))
    tJ = np.arange(len(J_row))
    rows, cols, vals, src = [], [], [], []
    for rmap in (r_lo, r_hi):
        keep = rmap[J_row] >= 0
        rows.append(rmap[J_row[keep]]); cols.append(Jcol[keep])
        vals.append(np.zeros(keep.sum())); src.append(tJ[keep])
    rows += [r_lo[i_lo], r_hi[i_hi], box0 + np.arange(nx), slack0 + np.arange(ng)]
    cols += [nx + i_lo, nx + i_hi, np.arange(nx), nx + np.arange(ng)]
    vals += [np.ones(nlo), -np.ones(nhi), np.ones(nx), np.ones(ng)]
    src += [np.full(nlo, -1), np.full(nhi, -1), np.full(nx, -1), np.full(ng, -1)]
    rows, cols, vals, src = (np.concatenate(a) for a in (rows, cols, vals, src))
    # label each entry, let scipy order them as CSC, and read the order back once
    lab = sp.coo_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)), shape=(m, nz)).tocsc()
    lab.sort_indices()
    if lab.nnz != len(rows):
        raise RuntimeError("qp: duplicate entries in the QP constraint matrix")
    order = lab.data.astype(np.int64) - 1
    A_const = vals[order]
    isJ = src[order] >= 0
    return _Built(form=F, evalf=evalf, hess=hess, J_row=J_row, J_colind=J_colind,
                  P_indptr=P_indptr, P_indices=P_indices,
                  A_indptr=lab.indptr.astype(np.int64), A_indices=lab.indices.astype(np.int64),
                  A_const=A_const, A_posJ=np.flatnonzero(isJ), A_srcJ=src[order][isJ],
                  i_lo=i_lo, i_hi=i_hi, nx=nx, ng=ng, build_time_s=time.perf_counter() - t0)


def _get_built(problem: Problem) -> tuple[_Built, bool]:
    key = problem.shape_key
    with _CACHE_LOCK:
        b = _CACHE.get(key)
        if b is not None:
            return b, False
    b = _build(problem)
    with _CACHE_LOCK:
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = b
    return b, True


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
    return out


def _check_max_iter(v) -> int:
    if v is None:
        return MAX_ITER
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer, float)) or \
            not math.isfinite(float(v)) or float(v) != int(v) or int(v) < 0:
        raise InputError(f"qp: max_iter: expected an integer >= 0, got {v!r}")
    return int(v)


# ---- the solve ----

class _Point:
    """Everything evaluated at one iterate."""
    __slots__ = ("x", "g", "Jnz", "f", "grad", "viol", "zmp", "mom", "ankle")

    def __init__(self, b: _Built, x, pp, lbg, ubg, ctx):
        self.x = x
        g, Jnz, f, grad = b.evalf(x, pp)
        self.g = np.asarray(g).ravel()
        self.Jnz = np.asarray(Jnz).ravel()
        self.f = float(f)
        self.grad = np.asarray(grad).ravel()
        self.viol = float(np.sum(np.maximum(lbg - self.g, 0.0)) + np.sum(np.maximum(self.g - ubg, 0.0)))
        self.zmp, self.mom, self.ankle = _criteria(self.g, ctx)


def _criteria(g, ctx):
    """Evaluator-equivalent maxima from g: ZMP violation (m), momentum violation (band units),
    swing-ankle error (m).  g per sample is [zmp_lo, zmp_hi, h/band, ankle_x mm, ankle_z mm]
    (formulation.py), the ZMP rows being F_z (zmp - lo) / (M g) and F_z (hi - zmp) / (M g)."""
    G = g.reshape(-1, ctx["ng_per"])
    s = G[:, 0] + G[:, 1]                       # (hi - lo) F_z / (M g) > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        zv = np.where(s > 0, np.maximum(np.maximum(-G[:, 0], -G[:, 1]), 0.0) * ctx["width"] / s, np.inf)
    mv = np.maximum(np.abs(G[:, 2]) - 1.0, 0.0) * ctx["band_n"]
    av = np.hypot(G[:, 3], G[:, 4]) / 1000.0
    return float(np.max(zv)), float(np.max(mv)), float(np.max(av))


def _lin_viol(gl, lbg, ubg):
    return float(np.sum(np.maximum(lbg - gl, 0.0)) + np.sum(np.maximum(gl - ubg, 0.0)))


def solve(problem: Problem, max_iter=None, osqp_options=None, verbose=False, **unknown) -> Solution:
    """SQP from the reference trajectory, one OSQP QP per step. Returns a Solution."""
    if unknown:
        raise InputError(f"qp: unknown option(s) {', '.join(sorted(unknown))}; options are "
                         f"{', '.join(_OPTIONS)}"
                         f"{did_you_mean(sorted(unknown)[0], _OPTIONS)}")
    max_iter = _check_max_iter(max_iter)
    user_osqp = _check_osqp_options(osqp_options)
    settings = dict(OSQP_DEFAULTS)
    settings.update(user_osqp)
    verbose = bool(verbose)
    global SETUP_COUNT

    p = problem
    t0 = time.perf_counter()
    b, built = _get_built(p)
    build_time = b.build_time_s if built else 0.0
    t_start = time.perf_counter()
    F, nx, ng = b.form, b.nx, b.ng
    pp = F.params(p)
    lbg = np.asarray(F.lbg, float)
    ubg = np.asarray(F.ubg, float)
    lbx, ubx = np.asarray(F.lbx, float), np.asarray(F.ubx, float)
    ctx = {"ng_per": F.ng_per, "band_n": p.band_n,
           "width": np.asarray(p.zmp_upper[1:-1] - p.zmp_lower[1:-1], float)}
    lbg_lo, ubg_hi = lbg[b.i_lo], ubg[b.i_hi]
    nlo, nhi = len(b.i_lo), len(b.i_hi)
    m = nlo + nhi + nx + ng
    J = sp.csc_matrix((np.zeros(len(b.J_row)), b.J_row, b.J_colind), shape=(ng, nx))
    Hdata = np.asarray(b.hess(pp)).ravel()
    Hu = sp.csc_matrix((Hdata, b.P_indices, b.P_indptr[:nx + 1]), shape=(nx, nx))
    Hfull = Hu + sp.triu(Hu, 1).T

    def feasible(pt):
        return pt.zmp <= ZMP_TOL and pt.mom <= MOMENTUM_TOL and pt.ankle <= ANKLE_TOL

    def merit(pt, mu):
        return pt.f + mu * pt.viol

    def bounds(pt, delta, shift=None):
        g = pt.g if shift is None else pt.g + shift
        l = np.empty(m)
        u = np.empty(m)
        l[:nlo] = lbg_lo - g[b.i_lo]
        u[:nlo] = np.inf
        l[nlo:nlo + nhi] = -np.inf
        u[nlo:nlo + nhi] = ubg_hi - g[b.i_hi]
        l[nlo + nhi:nlo + nhi + nx] = np.maximum(lbx - pt.x, -delta)
        u[nlo + nhi:nlo + nhi + nx] = np.minimum(ubx - pt.x, delta)
        l[nlo + nhi + nx:] = 0.0
        u[nlo + nhi + nx:] = np.inf
        return l, u

    def qvec(pt, mu):
        return np.concatenate([pt.grad, np.full(ng, mu)])

    def Ax_of(pt):
        a = b.A_const.copy()
        a[b.A_posJ] = pt.Jnz[b.A_srcJ]
        return a

    x0 = np.clip(F.x_of(p.q_ref), lbx, ubx)
    cur = _Point(b, x0, pp, lbg, ubg, ctx)
    mu, delta = MU0, DELTA0
    P = sp.csc_matrix((np.concatenate([Hdata]), b.P_indices, b.P_indptr), shape=(nx + ng, nx + ng))
    A = sp.csc_matrix((Ax_of(cur), b.A_indices, b.A_indptr), shape=(m, nx + ng))
    l0, u0 = bounds(cur, delta)
    solver = osqp.OSQP()
    try:
        solver.setup(P, qvec(cur, mu), A, l0, u0, **settings)
    except (ValueError, TypeError, osqp.OSQPException) as e:   # a setting OSQP refuses
        raise InputError(f"qp: osqp_options: OSQP rejected the settings "
                         f"{', '.join(f'{k}={v!r}' for k, v in user_osqp.items()) or '(defaults)'}: {e}") from None
    SETUP_COUNT += 1
    n_qp, osqp_iters = 0, 0
    last_x, last_y = None, None

    def qp(q=None, l=None, u=None, Ax=None):
        nonlocal n_qp, osqp_iters, last_x, last_y
        kw = {k: v for k, v in dict(q=q, l=l, u=u, Ax=Ax).items() if v is not None}
        if kw:
            solver.update(**kw)
        if last_x is not None:
            solver.warm_start(x=last_x, y=last_y)
        res = solver.solve(raise_error=False)
        n_qp += 1
        osqp_iters += int(res.info.iter)
        status = str(res.info.status)
        if status in _USABLE and np.all(np.isfinite(res.x)):
            last_x, last_y = np.array(res.x), np.array(res.y)
            return status, int(res.info.iter), np.array(res.x[:nx])
        return status, int(res.info.iter), None

    history = []
    status, message = "max_iterations", ""
    it = 0
    bad_qps = 0
    need_Ax = False          # setup already holds the current Jacobian
    J.data = cur.Jnz
    while True:
        if not (np.isfinite(cur.f) and np.all(np.isfinite(cur.g))):
            status, message = "failed", f"non-finite objective or constraints at iteration {it}"
            break
        rec = {"iteration": it, "max_zmp_violation_m": cur.zmp, "max_momentum_violation": cur.mom,
               "max_swing_ankle_error_m": cur.ankle, "objective": cur.f}
        # --- the QP at the current point, raising the penalty while that buys feasibility ---
        l, u = bounds(cur, delta)
        qst, qit, d = qp(q=qvec(cur, mu), l=l, u=u, Ax=Ax_of(cur) if need_Ax else None)
        need_Ax = False
        osqp_it_iter = qit
        statuses = [qst]
        if d is not None:
            lv = _lin_viol(cur.g + J @ d, lbg, ubg)
            while lv > FEAS_RTOL * max(cur.viol, 1e-12) and lv > 1e-12 and mu < MU_MAX:
                mu2 = min(mu * MU_FACTOR, MU_MAX)
                qst2, qit2, d2 = qp(q=qvec(cur, mu2))
                osqp_it_iter += qit2
                statuses.append(qst2)
                if d2 is None:
                    break
                lv2 = _lin_viol(cur.g + J @ d2, lbg, ubg)
                mu, d = mu2, d2
                if lv2 > 0.9 * lv:      # a larger penalty buys no more feasibility here
                    lv = lv2
                    break
                lv = lv2
        rec.update(merit=merit(cur, mu), penalty=mu, trust_radius=delta,
                   qp_status=statuses[-1], osqp_iterations=osqp_it_iter)
        if d is None:
            bad_qps += 1
            rec.update(accepted=False, step_inf_rad=0.0)
            history.append(rec)
            if verbose:
                _print(rec)
            if bad_qps >= FAILED_QP_LIMIT:
                status, message = "failed", f"{bad_qps} QPs in a row unusable (OSQP status {qst!r})"
                break
            delta = max(delta * 0.25, DELTA_MIN)
            last_x = last_y = None
            it += 1
            if it > max_iter:
                break
            continue
        bad_qps = 0
        step = float(np.max(np.abs(d))) if d.size else 0.0
        rec["step_inf_rad"] = step
        pred = -(cur.grad @ d + 0.5 * d @ (Hfull @ d)) + mu * (cur.viol - lv)
        tr_active = step >= 0.99 * delta
        # --- stop? ---
        if feasible(cur) and (step <= STEP_TOL and not tr_active or pred <= 1e-12 * max(1.0, abs(cur.f))):
            rec.update(accepted=False)
            history.append(rec)
            if verbose:
                _print(rec)
            status = "converged"
            message = f"violations within tolerance and step {step:.2e} rad"
            break
        if not feasible(cur) and mu >= MU_MAX and cur.viol - lv <= FEAS_RTOL * cur.viol and not tr_active:
            rec.update(accepted=False)
            history.append(rec)
            if verbose:
                _print(rec)
            status = "infeasible"
            message = ("the linearised constraints admit no reduction of the violation "
                       f"(l1 violation {cur.viol:.3g}, best linearised {lv:.3g}) at the largest penalty: "
                       "a local minimum of the violation")
            break
        if it >= max_iter:
            rec.update(accepted=False)
            history.append(rec)
            if verbose:
                _print(rec)
            break
        # --- trial point, merit test, second-order correction ---
        xt = np.clip(cur.x + d, lbx, ubx)
        trial = _Point(b, xt, pp, lbg, ubg, ctx)
        phi0 = merit(cur, mu)
        ared = phi0 - merit(trial, mu)
        accepted = np.isfinite(trial.f) and np.all(np.isfinite(trial.g)) and ared >= ETA * pred and ared > 0
        soc = False
        if not accepted and np.all(np.isfinite(trial.g)):
            shift = trial.g - cur.g - J @ d        # the linearisation's error at the trial step
            ls, us = bounds(cur, delta, shift)
            qst3, qit3, d3 = qp(l=ls, u=us)
            rec["osqp_iterations"] += qit3
            if d3 is not None:
                xs = np.clip(cur.x + d3, lbx, ubx)
                t2 = _Point(b, xs, pp, lbg, ubg, ctx)
                a2 = phi0 - merit(t2, mu)
                if np.isfinite(t2.f) and np.all(np.isfinite(t2.g)) and a2 >= ETA * pred and a2 > 0:
                    trial, ared, accepted, soc, d = t2, a2, True, True, d3
        ratio = ared / pred if pred > 0 else 0.0
        rec.update(accepted=bool(accepted), second_order_correction=soc, predicted_decrease=pred,
                   actual_decrease=float(ared) if np.isfinite(ared) else None, ratio=float(ratio)
                   if np.isfinite(ratio) else None)
        history.append(rec)
        if verbose:
            _print(rec)
        if accepted:
            cur = trial
            J.data = cur.Jnz
            need_Ax = True
            if ratio > 0.75 and tr_active:
                delta = min(2.0 * delta, DELTA_MAX)
            elif ratio < 0.25:
                delta = max(0.25 * step, DELTA_MIN)
        else:
            delta = 0.25 * step
            if delta < DELTA_MIN:
                if feasible(cur):
                    status = "failed"
                    message = "trust region collapsed at a feasible point (no merit decrease possible)"
                else:
                    status = "infeasible"
                    message = "trust region collapsed at an infeasible point: no step reduces the merit"
                break
        it += 1

    q = F.q_of(cur.x, p)
    elapsed = time.perf_counter() - t_start
    info = {"qp_count": n_qp, "osqp_iterations_total": osqp_iters, "osqp_setups": 1,
            "penalty": mu, "trust_radius": delta, "n_variables": nx, "n_constraints": ng,
            "qp_variables": nx + ng, "qp_rows": m,
            "osqp_settings": {k: (v if isinstance(v, (bool, int, float, str)) else str(v))
                              for k, v in settings.items()}}
    return Solution(problem=p, solver="qp", q=q, status=status, iterations=it, solve_time_s=elapsed,
                    build_time_s=build_time, history=history, info=info, message=message,
                    options={"max_iter": max_iter, "osqp_options": dict(user_osqp), "verbose": verbose})


def _print(rec):
    print(f"qp {rec['iteration']:3d}: zmp {rec['max_zmp_violation_m'] * 1000:8.4f} mm  mom "
          f"{rec['max_momentum_violation']:.2e}  f {rec['objective']:.6g}  merit {rec['merit']:.6g}  "
          f"mu {rec['penalty']:.0e}  Delta {rec['trust_radius']:.2e}  step {rec.get('step_inf_rad', 0):.2e}  "
          f"{'acc' if rec['accepted'] else 'rej'}  {rec['qp_status']} ({rec['osqp_iterations']} it)",
          file=sys.stderr)
