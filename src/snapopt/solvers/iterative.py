"""The paper's iterative projection scheme (§3), with the corrections of PAPER_NOTES.md.

Each iteration: balance adaptation (eqs. 12-24), then momentum adaptation (eqs. 25-41).
The A_i systems of all masses are solved together as one banded system
(scipy.linalg.solve_banded) and the per-sample least-squares maps J^dagger are batched.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.linalg import solve_banded

from .. import physics
from ..problem import MOMENTUM_TOL, ZMP_TOL, Problem
from ..solution import Solution

DEFAULTS = dict(alpha=0.8, momentum_step="minnorm", max_iter=100, paper_exact=False, zmp_margin=1e-3, momentum_margin=0.05,
                diverge_window=8, max_step_rad=0.5)


def _violations(p: Problem, x, z):
    zmp, Fz, mMy = physics.zmp_trajectory(x, z, p.w, p.dt)
    h = physics.momentum_trajectory(x, z, p.w, p.dt)
    zv = np.maximum(np.maximum(p.zmp_lower[1:-1] - zmp, zmp - p.zmp_upper[1:-1]), 0.0)
    hv = np.maximum(np.abs(h / p.scale) - p.band_n, 0.0)
    return zv, hv, Fz, mMy, h


def _projection(target_lo, target_hi, value, w, alpha):
    """delta u (or v) of eqs. (18)/(36): alpha w (bound - w^T u)/(w^T w) where a bound is crossed."""
    gap = np.where(value > target_hi, target_hi - value, np.where(value < target_lo, target_lo - value, 0.0))
    return alpha * gap[:, None] * w[None, :] / (w @ w)


def _balance_dx(p: Problem, x, z, Fz, mMy, alpha, margin):
    """delta x of eq. (23): solve the tridiagonal A_i (eq. 22, corrected eq. 20) for every mass."""
    lo = (p.zmp_lower[1:-1] + margin) * Fz     # M_b1, eq. (15)
    hi = (p.zmp_upper[1:-1] - margin) * Fz     # M_b2, eq. (16)
    du = _projection(lo, hi, mMy, p.w, alpha)  # [K-1, N]
    zi = z[1:-1]
    az = (z[2:] - 2 * z[1:-1] + z[:-2]) / p.dt**2
    a = -zi / p.dt**2
    b = az + physics.G + 2 * zi / p.dt**2
    m = p.K - 1
    ab = np.zeros((3, m * len(p.w)))
    up = a.copy()
    up[-1] = 0.0   # no coupling across masses: block ends
    dn = a.copy()
    dn[0] = 0.0
    ab[0, 1:] = up.T.ravel()[:-1]
    ab[1] = b.T.ravel()
    ab[2, :-1] = dn.T.ravel()[1:]
    dx = solve_banded((1, 1), ab, du.T.ravel(), check_finite=False)
    return dx.reshape(len(p.w), m).T


def _momentum_dx(p: Problem, x, z, h, alpha, margin):
    """delta x of eq. (40): the upper-bidiagonal A_i of eq. (39) (corrected eq. 38) for every mass."""
    w = p.w
    xd = (x[2:] - x[1:-1]) / p.dt
    zd = (z[2:] - z[1:-1]) / p.dt
    xi, zi = x[1:-1], z[1:-1]
    hO = ((zi * xd - xi * zd) @ w)                      # eq. (27)
    rcpc = hO - h                                       # [r_C x p_C]_y
    b = p.band * (1 - margin)
    dv = _projection(rcpc - b, rcpc + b, hO, w, alpha)  # eq. (36)
    c = -zd - zi / p.dt
    d = zi / p.dt
    m = p.K - 1
    ab = np.zeros((2, m * len(w)))
    up = d.copy()
    up[-1] = 0.0   # x^K is fixed
    ab[0, 1:] = up.T.ravel()[:-1]
    ab[1] = c.T.ravel()
    dx = solve_banded((0, 1), ab, dv.T.ravel(), check_finite=False)
    return dx.reshape(len(w), m).T


def _momentum_dx_minnorm(p: Problem, x, z, h, alpha, margin):
    """delta x of least norm that moves h_C,y by the projected gap (eq. 36 on h_C directly).

    h_C^k is linear in the x^k, x^{k+1} of every mass (z held): its Jacobian G is
    block-bidiagonal, so G G^T is tridiagonal and one banded solve gives delta x = G^T lam.
    """
    w, dt = p.w, p.dt
    xd = (x[2:] - x[1:-1]) / dt
    zd = (z[2:] - z[1:-1]) / dt
    zi = z[1:-1]
    zc = (zi @ w)[:, None] / w.sum()
    zcd = (zd @ w)[:, None] / w.sum()
    D = w * (zi - zc) / dt                      # d h^k / d x_i^{k+1}
    C = -w * ((zi - zc) / dt + zd - zcd)        # d h^k / d x_i^k
    b = p.band * (1 - margin)
    gap = np.where(h > b, b - h, np.where(h < -b, -b - h, 0.0)) * alpha
    D = D.copy()
    D[-1] = 0.0                                 # x^K is fixed
    diag = np.sum(C * C, axis=1) + np.sum(D * D, axis=1)
    off = np.sum(D[:-1] * C[1:], axis=1)
    ab = np.zeros((3, len(diag)))
    ab[0, 1:] = off
    ab[1] = diag
    ab[2, :-1] = off
    lam = solve_banded((1, 1), ab, gap, check_finite=False)
    dx = C * lam[:, None]
    dx[1:] += D[:-1] * lam[:-1, None]
    return dx


def _joint_step(p: Problem, q, dx, paper_exact: bool):
    """delta theta = J^dagger delta x per sample (eqs. 24, 41), batched.

    By default the step keeps the swing ankle on its reference path (a task whose error is
    corrected too) and the joints inside their limits (active joints are frozen at the limit).
    """
    qi = q[1:-1]
    J = physics.mass_jacobian_x(p.kin, qi)               # [K-1, N, n]
    if paper_exact:
        return (np.linalg.pinv(J) @ dx[..., None])[..., 0]
    n = p.n
    Ja = physics.ankle_jacobian(p.kin, qi)              # [K-1, 2, n]
    ax, az = physics.ankle_position(p.kin, qi)
    ea = p.ankle_ref[1:-1] - np.hstack([ax, az])
    Jt = np.transpose(J, (0, 2, 1))
    H = Jt @ J + 1e-9 * np.eye(n)
    g = (Jt @ dx[..., None])[..., 0]
    free = np.ones_like(qi, dtype=bool)
    target = np.zeros_like(qi)
    for _ in range(3):
        KKT = np.zeros((len(qi), n + 2, n + 2))
        KKT[:, :n, :n] = np.where(free[:, :, None] & free[:, None, :], H, 0.0)
        KKT[:, :n, n:] = np.where(free[:, :, None], np.transpose(Ja, (0, 2, 1)), 0.0)
        KKT[:, n:, :n] = np.where(free[:, None, :], Ja, 0.0)
        idx = np.arange(n)
        KKT[:, idx, idx] += np.where(free, 0.0, 1.0)
        fixed = ~free
        tfix = np.where(fixed, target, 0.0)[..., None]
        rhs_top = np.where(free, g - (H @ tfix)[..., 0], target)
        rhs_bot = ea - (Ja @ tfix)[..., 0]
        sol = np.linalg.solve(KKT, np.concatenate([rhs_top, rhs_bot], axis=1)[..., None])[..., 0]
        step = sol[:, :n]
        new = qi + step
        over = (new > p.limits[:, 1]) | (new < p.limits[:, 0])
        if not np.any(over & free):
            break
        free &= ~over
        target = np.where(free, 0.0, np.clip(new, p.limits[:, 0], p.limits[:, 1]) - qi)
    return step


def solve(problem: Problem, alpha=None, max_iter=None, paper_exact=None, zmp_margin=None,
          momentum_margin=None, momentum_step=None, callback=None, q0=None, **unknown) -> Solution:
    """Run the iterative scheme from the reference (or ``q0``). Returns a Solution."""
    if unknown:
        from ..errors import InputError
        raise InputError(f"iterative: unknown option(s) {', '.join(sorted(unknown))}; "
                         f"options are {', '.join(sorted(DEFAULTS))}")
    o = dict(DEFAULTS)
    for k, v in dict(alpha=alpha, max_iter=max_iter, paper_exact=paper_exact, zmp_margin=zmp_margin,
                     momentum_margin=momentum_margin, momentum_step=momentum_step).items():
        if v is not None:
            o[k] = v
    p = problem
    t0 = time.perf_counter()
    q = (p.q_ref if q0 is None else np.asarray(q0, float)).copy()
    history, status, message = [], "max_iterations", ""
    best = np.inf
    worse = 0
    it = 0
    while True:
        x, z = physics.mass_positions(p.kin, q)
        zv, hv, Fz, mMy, h = _violations(p, x, z)
        zmax, hmax = float(zv.max()), float(hv.max())
        history.append({"iteration": it, "max_zmp_violation_m": zmax, "max_momentum_violation": hmax,
                        "objective": p.objective(q)})
        if callback is not None:
            callback(it, q)
        if not (np.isfinite(zmax) and np.isfinite(hmax)):
            status, message = "failed", f"non-finite criteria at iteration {it}"
            break
        if zmax <= ZMP_TOL and hmax <= MOMENTUM_TOL:
            status = "converged"
            break
        score = zmax / max(p.model.toe + p.model.heel, 1e-9) + hmax / max(p.band_n, 1e-12)
        if score < best * (1 - 1e-3):
            best, worse = score, 0
        else:
            worse += 1
        if worse >= o["diverge_window"] and score > 2 * best:
            status, message = "failed", f"diverging: violation grew for {worse} iterations"
            break
        if it >= o["max_iter"]:
            break
        it += 1
        # balance adaptation (eqs. 12-24)
        dx = _balance_dx(p, x, z, Fz, mMy, o["alpha"], o["zmp_margin"])
        step = _joint_step(p, q, dx, o["paper_exact"])
        # momentum adaptation (eqs. 25-41), from the updated positions
        q1 = q.copy()
        q1[1:-1] += step
        x, z = physics.mass_positions(p.kin, q1)
        h = physics.momentum_trajectory(x, z, p.w, p.dt)
        mdx = _momentum_dx_minnorm if o["momentum_step"] == "minnorm" else _momentum_dx
        dx = mdx(p, x, z, h, o["alpha"], o["momentum_margin"])
        step2 = _joint_step(p, q1, dx, o["paper_exact"])
        total = step + step2
        if not np.all(np.isfinite(total)) or np.max(np.abs(total)) > o["max_step_rad"]:
            status = "failed"
            message = f"step exploded at iteration {it} (max |delta theta| = {np.max(np.abs(total)):.3g} rad)"
            break
        q1[1:-1] += step2
        if not o["paper_exact"]:
            q1 = np.clip(q1, p.limits[:, 0], p.limits[:, 1])
        q = q1
    elapsed = time.perf_counter() - t0
    return Solution(problem=p, solver="iterative", q=q, status=status, iterations=it,
                    solve_time_s=elapsed, history=history, message=message,
                    options={k: o[k] for k in ("alpha", "max_iter", "paper_exact", "zmp_margin",
                                               "momentum_margin", "momentum_step")})
