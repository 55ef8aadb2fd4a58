"""The paper's iterative projection scheme (§3), with the corrections of PAPER_NOTES.md.

Each iteration: balance adaptation (eqs. 12-24), then momentum adaptation (eqs. 25-41),
each followed by the joint update theta += J^dagger dx (eqs. 24, 41).

- Balance: delta u = alpha w (M_b - w^T u)/(w^T w) (eq. 18, corrected), then the
  tridiagonal A_i of every mass (eq. 22 with corrected eq. 20) solved together as one
  banded system (scipy.linalg.solve_banded).
- Momentum, ``momentum_step="paper"``: eqs. (34)-(40) as written: h_O is projected along w
  into [r_C x p_C ± b] and the bidiagonal A_i of eq. (39) is solved.  Along w every mass
  moves in proportion to its mass, which is nearly a translation: on the bundled models it
  changes h_C by only a few per cent of the intended amount, and the scheme stalls or drifts.
- Momentum, ``momentum_step="smooth"`` (default): the same projection applied to h_C
  itself (gap = ±b - h_C, times alpha), realised by the cheapest delta x in the norm
  sum_i m_i (||dx_i||^2 + mu ||D2 dx_i||^2), mu = (``smoothing_time``/dt)^4 so that the
  penalty is on the added acceleration whatever dt is: a smooth correction close to a
  rotation about the CM. One small dense solve per iteration (see _momentum_dx_smooth).
- Joint update: per-sample least squares, batched. By default it keeps the swing ankle on
  its reference path (an equality task that also corrects drift), freezes joints at their
  limits, and penalises the side-effect motion of the masses in z with ``vertical_weight``
  (the paper's J is the x-Jacobian only; vertical jerks make F_z negative on small robots).
  ``paper_exact=True`` runs the raw theta += J_x^dagger dx instead.
- alpha (default 0.8) and the margins (targets 1 mm inside the ZMP bounds, 5 % inside
  the band) make the loop stop cleanly inside the tolerances; a step larger than
  ``max_step_rad`` is scaled down (not with ``paper_exact``); growing violation for
  ``diverge_window`` iterations, or a step that explodes, ends with status "failed"; a run
  that does not converge reports its least-violating iterate.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from scipy.linalg import solve_banded

from .. import physics, rooting
from ..errors import InputError
from ..evaluate import criteria
from ..problem import Problem
from ..solution import Solution

DEFAULTS = dict(alpha=0.8, max_iter=100, paper_exact=False, momentum_step="smooth", smoothing_time=0.02,
                vertical_weight=3.0, zmp_margin=1e-3, momentum_margin=0.05, diverge_window=8,
                max_step_rad=0.2, verbose=False)
_FLAGS = ("paper_exact", "verbose")
WALK_VERTICAL_WEIGHT = 0.5  # the default vertical_weight in a walk with double support
EXPLODE = 50.0  # a step over EXPLODE * max_step_rad means the linear systems blew up


def _violations(p: Problem, x, z):
    c = criteria(p, x, z)
    return c["zmp_violation"], c["momentum_violation"], c["Fz"], c["minus_My"], c["h"]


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


def _momentum_dx_smooth(p: Problem, x, z, h, alpha, margin, mu):
    """delta x that moves h_C,y by the projected gap (eq. 36 on h_C) at least cost.

    The cost is sum_i m_i (||dx_i||^2 + mu ||D2 dx_i||^2), D2 the second difference over the
    samples (dx = 0 at the fixed ends): a mass-weighted, smooth correction, close to a
    rotation about the CM. h_C^k is linear in x^k, x^{k+1} (z held), so G is sparse and the
    KKT system [R G^T; G 0] is banded when ordered sample by sample.
    """
    w, dt, m, N = p.w, p.dt, p.K - 1, len(p.w)
    zd = (z[2:] - z[1:-1]) / dt
    zi = z[1:-1]
    zc = (zi @ w)[:, None] / w.sum()
    zcd = (zd @ w)[:, None] / w.sum()
    D = w * (zi - zc) / dt                      # d h^k / d x_i^{k+1}
    C = -w * ((zi - zc) / dt + zd - zcd)        # d h^k / d x_i^k
    b = p.band * (1 - margin)
    gap = np.where(h > b, b - h, np.where(h < -b, -b - h, 0.0)) * alpha
    wt = w / w.mean()
    # KKT system [R G^T; G 0] [dx; lam] = [0; gap], unknowns interleaved per sample
    # (dx_1^k..dx_N^k, lam^k): banded with half-bandwidth 2(N+1); one solve_banded.
    B = N + 1
    bw = 2 * B
    ab = np.zeros((2 * bw + 1, B * m))
    j = np.arange(m)
    i = np.arange(N)
    pos = j[:, None] * B + i[None, :]                 # [m, N]
    lam = j * B + N                                   # [m]

    def put(r, c, v):
        ab[bw + r - c, c] = v

    diag = np.full(m, 1.0 + 6.0 * mu)
    diag[[0, -1]] = 1.0 + 5.0 * mu
    put(pos, pos, diag[:, None] * wt[None, :])
    put(pos[1:], pos[:-1], -4.0 * mu * np.broadcast_to(wt, (m - 1, N)))
    put(pos[:-1], pos[1:], -4.0 * mu * np.broadcast_to(wt, (m - 1, N)))
    put(pos[2:], pos[:-2], mu * np.broadcast_to(wt, (m - 2, N)))
    put(pos[:-2], pos[2:], mu * np.broadcast_to(wt, (m - 2, N)))
    L = np.broadcast_to(lam[:, None], (m, N))
    put(L, pos, C)                                    # dh^k/dx^k
    put(pos, L, C)
    put(L[:-1], pos[1:], D[:-1])                      # dh^k/dx^{k+1} (x^K fixed)
    put(pos[1:], L[:-1], D[:-1])
    rhs = np.zeros(B * m)
    rhs[lam] = gap
    sol = solve_banded((bw, bw), ab, rhs, check_finite=False)
    return sol[pos]


def _joint_step(p: Problem, q, dx, paper_exact: bool, vertical_weight: float = 0.0):
    """delta theta = J^dagger delta x per sample (eqs. 24, 41), batched.

    By default the step keeps the swing ankle on its reference path (a task whose error is
    corrected too) and the joints inside their limits (active joints are frozen at the limit).
    """
    qi = q[1:-1]
    # Jacobians of each sample's rooted kinematics (rooting.py; translation-free)
    J, Jz = p._by_root(qi, lambda kin, qq: physics.jacobians(kin, qq, kin.B))   # [K-1, N, n] each
    if paper_exact:
        return (np.linalg.pinv(J) @ dx[..., None])[..., 0]
    n = p.n
    Ja = p._by_root(qi, lambda kin, qq: (physics.ankle_jacobian(kin, qq),))[0]  # [K-1, 2, n]
    ax, az = p.task_ankle(qi)
    ea = p.ankle_ref[1:-1] - np.hstack([ax, az])
    if p.pitch_ref is not None:
        # a walk: the task foot's sole pitch too (flat on the ground, its path in swing);
        # pitch is affine in q, so its Jacobian is the constant row of rooting.pitch
        Jp = _pitch_rows(p)[p.root[1:-1]]                                       # [K-1, n]
        Ja = np.concatenate([Ja, Jp[:, None, :]], axis=1)
        ea = np.concatenate([ea, (p.pitch_ref[1:-1] - p.task_pitch(qi))[:, None]], axis=1)
    nt = Ja.shape[1]
    Jt = np.transpose(J, (0, 2, 1))
    H = Jt @ J + 1e-9 * np.eye(n)
    if vertical_weight:
        H = H + vertical_weight**2 * (np.transpose(Jz, (0, 2, 1)) @ Jz)
    g = (Jt @ dx[..., None])[..., 0]
    free = np.ones_like(qi, dtype=bool)
    target = np.zeros_like(qi)
    for _ in range(3):
        KKT = np.zeros((len(qi), n + nt, n + nt))
        KKT[:, :n, :n] = np.where(free[:, :, None] & free[:, None, :], H, 0.0)
        KKT[:, :n, n:] = np.where(free[:, :, None], np.transpose(Ja, (0, 2, 1)), 0.0)
        KKT[:, n:, :n] = np.where(free[:, None, :], Ja, 0.0)
        idx = np.arange(n)
        KKT[:, idx, idx] += np.where(free, 0.0, 1.0)
        KKT[:, n:, n:] = -1e-10 * np.eye(nt)  # keeps the system regular if frozen joints cost ankle rank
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


def _pitch_rows(p: Problem) -> np.ndarray:
    """d(task-foot pitch)/dq for each root foot [F, n] (the other foot's pitch, rooting.py)."""
    rows = rooting.foot_rows(p.model)
    return np.array([rows[1 - f].c - rows[f].c for f in range(len(rows))])


def _bounded(step, limit, cap=True):
    """Scale a joint step down to ``limit`` rad at most (unless not ``cap``: paper_exact takes
    the raw step); report one that is non-finite or absurd (over EXPLODE * limit) either way."""
    size = float(np.max(np.abs(step))) if step.size else 0.0
    if not np.isfinite(size) or size > EXPLODE * limit:
        return step, f"max |delta theta| = {size:.3g} rad"
    if cap and size > limit:
        step = step * (limit / size)
    return step, ""


def _options(given: dict) -> dict:
    unknown = sorted(set(given) - set(DEFAULTS))
    if unknown:
        raise InputError(f"iterative: unknown option(s) {', '.join(unknown)}; "
                         f"options are {', '.join(sorted(DEFAULTS))}")
    o = dict(DEFAULTS)
    o.update({k: v for k, v in given.items() if v is not None})
    for k, v in o.items():
        if k == "momentum_step":
            if v not in ("smooth", "paper"):
                raise InputError(f"iterative: momentum_step must be 'smooth' or 'paper', got {v!r}")
        elif k in _FLAGS:
            if not isinstance(v, (bool, np.bool_)):
                raise InputError(f"iterative: option {k} must be True or False, got {v!r}")
            o[k] = bool(v)
        elif k == "max_iter":
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise InputError(f"iterative: option max_iter must be an integer >= 0, got {v!r}")
        elif isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
            raise InputError(f"iterative: option {k} must be a finite number >= 0, got {v!r}")
    if o["alpha"] <= 0:
        raise InputError(f"iterative: option alpha must be > 0, got {o['alpha']!r}")
    if isinstance(o["diverge_window"], bool) or o["diverge_window"] < 1 or o["diverge_window"] != int(o["diverge_window"]):
        raise InputError(f"iterative: option diverge_window must be an integer >= 1, got {o['diverge_window']!r}")
    if o["momentum_margin"] >= 1:
        raise InputError(f"iterative: option momentum_margin must be < 1 (a fraction of the band), "
                         f"got {o['momentum_margin']!r}")
    o["max_iter"] = int(o["max_iter"])
    return o


def solve(problem: Problem, callback=None, q0=None, **options) -> Solution:
    """Run the iterative scheme from the reference (or ``q0`` [K+1, n]); options in DEFAULTS."""
    o = _options(options)
    p = problem
    if options.get("vertical_weight") is None and p.contacts and bool(np.any(p.plan.contact.sum(axis=1) > 1)):
        # A walk: in double support both feet are held, and the closed chain realises the
        # balance step's delta x only with some vertical motion; the single-support default
        # (3.0) then slows the scheme to a linear crawl (walk3: 41 iterations, 9 at 0.5).
        o["vertical_weight"] = WALK_VERTICAL_WEIGHT
    width = float(np.min(p.zmp_upper - p.zmp_lower))
    if options.get("zmp_margin") is None:          # the default: at most 10 % of a small foot
        o["zmp_margin"] = min(o["zmp_margin"], 0.1 * width)
    elif o["zmp_margin"] >= 0.5 * width:
        raise InputError(f"iterative: option zmp_margin must be less than half the foot "
                         f"({0.5 * width * 1000:g} mm), got {o['zmp_margin'] * 1000:g} mm")
    t0 = time.perf_counter()
    q = (p.q_ref if q0 is None else np.asarray(q0, float)).copy()
    history, status, message = [], "max_iterations", ""
    best = np.inf
    best_q, best_it, best_score = q.copy(), 0, np.inf   # the least-violating iterate (reported if not converged)
    worse = 0
    it = 0
    alpha = o["alpha"]
    while True:
        x, z = p.positions(q)
        zv, hv, Fz, mMy, h = _violations(p, x, z)
        zmax, hmax = float(zv.max()), float(hv.max())
        score = zmax / max(p.model.toe + p.model.heel, 1e-9) + hmax / max(p.band_n, 1e-12)
        history.append({"iteration": it, "max_zmp_violation_m": zmax, "max_momentum_violation": hmax,
                        "objective": p.objective(q)})
        if o["verbose"]:
            print(f"iterative {it:4d}: max ZMP violation {zmax * 1000:10.4f} mm, max momentum violation "
                  f"{hmax:.3e}, objective {history[-1]['objective']:.6g}", file=sys.stderr)
        if callback is not None:
            callback(it, q)
        if not (np.isfinite(zmax) and np.isfinite(hmax)):
            status, message = "failed", f"non-finite criteria at iteration {it}"
            break
        if zmax <= p.zmp_tol and hmax <= p.momentum_tol:
            status = "converged"
            break
        if score < best_score:
            best_q, best_it, best_score = q.copy(), it, score
        if score < best * (1 - 1e-3):
            best, worse = score, 0
        else:
            worse += 1
        if worse >= o["diverge_window"] and score > 2 * best:
            status = "failed"
            message = (f"diverging: no new best for {worse} iterations and the violation is now "
                       f"{score / best:.3g} times its best")
            break
        if it >= o["max_iter"]:
            break
        it += 1
        # balance adaptation (eqs. 12-24)
        dx = _balance_dx(p, x, z, Fz, mMy, alpha, o["zmp_margin"])
        step, bad = _bounded(_joint_step(p, q, dx, o["paper_exact"], o["vertical_weight"]), o["max_step_rad"],
                             cap=not o["paper_exact"])
        if bad:
            status, message = "failed", f"balance step exploded at iteration {it} ({bad})"
            break
        # momentum adaptation (eqs. 25-41), from the updated positions
        q1 = q.copy()
        q1[1:-1] += step
        x, z = p.positions(q1)
        h = physics.momentum_trajectory(x, z, p.w, p.dt)
        if o["momentum_step"] == "paper":
            dx = _momentum_dx(p, x, z, h, alpha, o["momentum_margin"])
        else:
            dx = _momentum_dx_smooth(p, x, z, h, alpha, o["momentum_margin"],
                                         (o["smoothing_time"] / p.dt) ** 4)
        step2, bad = _bounded(_joint_step(p, q1, dx, o["paper_exact"], o["vertical_weight"]), o["max_step_rad"],
                              cap=not o["paper_exact"])
        if bad:
            status, message = "failed", f"momentum step exploded at iteration {it} ({bad})"
            break
        q1[1:-1] += step2
        if not o["paper_exact"]:
            q1 = np.clip(q1, p.limits[:, 0], p.limits[:, 1])
        q = q1
    info = {"reported_iteration": it}
    if status != "converged" and best_it != it and np.all(np.isfinite(best_q)):
        # Not converged: hand back the least-violating iterate, not the last one (after a
        # divergence the last can be far worse than the start).
        q = best_q
        info["reported_iteration"] = best_it
        message = (message + "; " if message else "") + (
            f"the least-violating iterate is reported (iteration {best_it} of {it}; "
            f"max ZMP violation {history[best_it]['max_zmp_violation_m'] * 1000:.3g} mm, "
            f"max momentum violation {history[best_it]['max_momentum_violation']:.3g})")
    elapsed = time.perf_counter() - t0
    return Solution(problem=p, solver="iterative", q=q, status=status, iterations=it,
                    solve_time_s=elapsed, history=history, message=message, info=info,
                    options=o)
