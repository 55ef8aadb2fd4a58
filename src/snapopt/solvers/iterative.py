"""The paper's iterative projection scheme (§3), with the corrections of docs/paper-notes.md.

Two steps per iteration are available (option ``step``):

- ``step="joint"`` (default): both criteria and the swing-ankle task in one minimum-norm
  projection taken directly in joint space, in the objective's metric (joint_step.py),
  then halved up to ``backtrack`` times until the summed violations drop.
- ``step="mass"``, the paper's: balance adaptation (eqs. 12-24), then momentum adaptation
  (eqs. 25-41), each followed by the joint update theta += J^dagger dx (eqs. 24, 41).
  Chosen automatically when ``paper_exact`` or ``momentum_step="paper"`` is given.

The mass step's parts:

- Balance: delta u = alpha w (M_b - w^T u)/(w^T w) (eq. 18, corrected), then the
  tridiagonal A_i of every mass (eq. 22 with corrected eq. 20) solved together as one
  banded system (scipy.linalg.solve_banded).
- Momentum, ``momentum_step="paper"``: eqs. (34)-(40) as written: h_O is projected along w
  into [r_C x p_C ± b] and the bidiagonal A_i of eq. (39) is solved. Along w every mass
  moves in proportion to its mass, which adds horizontal momentum at a height within 1 mm
  of z_C: h_C moves by about 0 % of the intended amount (-0.4 % on walk), and the scheme
  diverges. A mass at the stance ankle makes its A_i singular; it is held in x and named.
- Momentum, ``momentum_step="smooth"`` (default): the same projection applied to h_C
  itself (gap = ±b - h_C, times alpha) on the out-of-band samples and the first segment
  h^0, realised by the cheapest delta x in the norm sum_i m_i (||dx_i||^2 + mu ||D2 dx_i||^2),
  mu = (``smoothing_time``/dt)^4 so that the penalty is on the added acceleration whatever
  dt is: a smooth correction close to a rotation about the CM; one banded KKT solve per
  iteration (see _momentum_dx_smooth for why the impulse forces this choice of rows).
- Joint update: per-sample least squares, batched. By default it keeps the swing ankle on
  its reference path (an equality task that also corrects drift), freezes joints at their
  limits, and penalises the side-effect motion of the masses in z with ``vertical_weight``
  (the paper's J is the x-Jacobian only; vertical jerks make F_z negative on small robots).
  ``paper_exact=True`` runs the raw theta += J_x^dagger dx instead.

Both: alpha (default 0.8) and the margins (targets 1 mm inside the ZMP bounds, 5 % inside
the band) make the loop stop cleanly inside the tolerances; a step larger than
``max_step_rad`` is scaled down (not with ``paper_exact``); growing violation for
``diverge_window`` iterations, or a step that explodes, ends with status "failed"; a run
that does not converge reports its least-violating iterate, and on a problem whose
momentum impulse cannot fit the band (Problem.ill_posed) says so.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_banded

from .. import physics, rooting
from ..callbacks import IterationRecord, report
from ..constraints import verdict
from ..errors import InputError
from ..evaluate import criteria
from ..problem import Problem
from .base import (Backend, SolverResult, max_iter_option, option, options_dict, recorded, start_option,
                   starting_point, verbose_option)
from .joint_step import joint_space_step, objective_metric


@dataclass(frozen=True)
class IterativeOptions:
    """The iterative scheme's options (docs: README "Solvers")."""

    max_iter: int = max_iter_option(100, "iterations of balance + momentum adaptation")
    step: str | None = option(None, "joint (default): one minimum-norm projection in joint space; mass: the "
                                    "paper's per-mass dx then theta += J^+ dx", choices=("joint", "mass"),
                              flag="--step")
    alpha: float = option(0.8, "step fraction of every projection (eqs. 18, 36)", min=0, min_open=True)
    paper_exact: bool = option(False, "the paper's raw theta += J^+ dx (no swing-ankle task, no limits, "
                                      "no step cap)", flag="--paper-exact")
    momentum_step: str = option("smooth", "smooth (default) or paper, the momentum step of eqs. 34-40 "
                                          "as written", choices=("smooth", "paper"), flag="--momentum-step")
    smoothing_time: float = option(0.02, "s, time scale of the smooth momentum step's penalty", min=0)
    vertical_weight: float | None = option(None, "weight of the masses' vertical side motion in the mass "
                                                 "step's joint update (default 3.0; 0.5 in a walk with "
                                                 "double support)", min=0)
    zmp_margin: float | None = option(None, "m, target inside the ZMP bounds (default min(1 mm, 10 % of "
                                            "the foot)); less than half the foot", min=0)
    momentum_margin: float = option(0.05, "target inside the band, a fraction of it", min=0, max=1,
                                    max_open=True)
    diverge_window: int = option(8, "iterations without a new best before a growing violation is "
                                    "'failed'", min=1)
    max_step_rad: float = option(0.2, "rad, largest joint step (not with paper_exact)", min=0)
    backtrack: int = option(4, "halvings of a joint-space step until the violation drops", min=0)
    q0: object = start_option()
    verbose: bool = verbose_option()


# The scheme's own stop test: the ZMP bound and the momentum band (constraints.py); the swing
# path and the limits are kept by the joint step itself (not with paper_exact).
OWN_CRITERIA = ("zmp", "momentum")
ZMP_MARGIN = 1e-3   # m, the default zmp_margin on a foot of 2 cm or more
VERTICAL_WEIGHT = 3.0       # the default vertical_weight
WALK_VERTICAL_WEIGHT = 0.5  # the default vertical_weight in a walk with double support
EXPLODE = 50.0  # a step over EXPLODE * max_step_rad means the linear systems blew up


def _violations(p: Problem, x, z, q):
    # -M_y and h_C include the ankle-height and spin terms of the current iterate; the
    # balance and momentum steps below move the point masses to close the gap to the bounds
    # and so treat those terms as known (docs/formats.md, "ZMP on the sole").
    c = criteria(p, x, z, q)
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


SINGULAR = 1e-9  # a diagonal entry of eq. (39) below this (in 1/s, times m) makes A_i singular


def _momentum_dx(p: Problem, x, z, h, alpha, margin):
    """delta x of eq. (40): the upper-bidiagonal A_i of eq. (39) (corrected eq. 38) for every mass.

    The diagonal of A_i is -zdot_i^k - z_i^k/dt, zero for a mass that stays at the stance
    ankle (z = 0): that A_i is singular and the mass cannot carry its share of delta v. Such
    a mass is held (delta x_i = 0); returns (delta x [K-1, N], held [N] bool).
    """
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
    held = np.any(np.abs(c) * p.dt < SINGULAR * max(p.model.H, 1e-9), axis=0)
    c = np.where(held, 1.0, c)                         # A_i = I, right-hand side 0: delta x_i = 0
    d = np.where(held, 0.0, d)
    dv = np.where(held, 0.0, dv)
    m = p.K - 1
    ab = np.zeros((2, m * len(w)))
    up = d.copy()
    up[-1] = 0.0   # x^K is fixed
    ab[0, 1:] = up.T.ravel()[:-1]
    ab[1] = c.T.ravel()
    dx = solve_banded((0, 1), ab, dv.T.ravel(), check_finite=False)
    return dx.reshape(len(w), m).T, held


def _momentum_rows(p: Problem, x, z):
    """dh^k/dx^k (C) and dh^k/dx^{k+1} (D), each [K, N], of h_C,y^k for k = 0..K-1, z held.

    h^k = sum_i m_i((z_i - z_C) xdot_i - (x_i - x_C) zdot_i) with the forward differences of
    eq. (37) (eq. 27 minus r_C x p_C) is linear in x^k, x^{k+1}: sum_i m_i x_i = M x_C kills
    the x_C terms, which leaves C = -m (zeta^k/dt + zetadot^k) and D = m zeta^k/dt with
    zeta = z - z_C and zetadot its forward difference.
    """
    w, dt = p.w, p.dt
    zeta = z - (z @ w)[:, None] / w.sum()
    D = w * zeta[:-1] / dt
    C = -w * (zeta[:-1] / dt + (zeta[1:] - zeta[:-1]) / dt)
    return C, D


def _band_gap(h, b, alpha):
    """alpha (+-b - h) where |h| > b, 0 inside the band (the projection of eq. 36 on h_C)."""
    return np.where(h > b, b - h, np.where(h < -b, -b - h, 0.0)) * alpha


def _momentum_dx_smooth(p: Problem, x, z, h, alpha, margin, mu):
    """delta x that moves every out-of-band h_C,y^k by the projected gap (eq. 36 on h_C), at least cost.

    The cost is sum_i m_i (||dx_i||^2 + mu ||D2 dx_i||^2), D2 the second difference over the
    samples (dx = 0 at the fixed ends): a mass-weighted, smooth correction, close to a
    rotation about the CM.

    Two things make the target reachable. With z held, an x-only correction barely changes
    the angular impulse: sum_{k=0}^{K-1} delta h^k dt = -sum_i m_i sum_k dx_i^k
    (zeta_i^{k+1} - zeta_i^{k-1}) (see _momentum_rows). So (1) only the samples outside the
    band are constrained; the in-band ones are free to take the impulse that the
    correction moves; and (2) the first segment h^0 (x^0 fixed -> x^1), which is not a
    criterion, is constrained like the others: left free, it takes the impulse as a
    position offset of x^1 whose size does not depend on dt, which the ZMP at k = 1 sees
    as an acceleration growing as 1/dt^2 (a start jolt).

    h^k is linear in x^k, x^{k+1}, so G is sparse and the KKT system [R G^T; G 0] is banded
    when ordered sample by sample; a free row is the equation lam^k = 0.
    """
    w, m, N = p.w, p.K - 1, len(p.w)
    C, D = _momentum_rows(p, x, z)                    # rows k = 0..K-1
    h0 = physics.cm_momentum(x[:1], x[1:2], z[:1], z[1:2], w, p.dt)[:, 0]
    hk = np.concatenate([h0, h])                      # h^0..h^{K-1}
    gap = _band_gap(hk, p.band * (1 - margin), alpha)
    act = gap != 0.0
    wt = w / w.mean()
    # unknowns (lam^0, dx_1^1..dx_N^1, lam^1, dx^2, lam^2, ...): half-bandwidth 2(N+1)
    B = N + 1
    bw = 2 * B
    size = 1 + B * m
    ab = np.zeros((2 * bw + 1, size))
    j = np.arange(m)
    pos = 1 + j[:, None] * B + np.arange(N)[None, :]  # [m, N] dx^{j+1}
    lam = np.concatenate([[0], 1 + j * B + N])        # [m+1] lam^k, k = 0..K-1

    def put(r, c, v):
        ab[bw + r - c, c] = v

    diag = np.full(m, 1.0 + 6.0 * mu)
    diag[[0, -1]] = 1.0 + 5.0 * mu
    put(pos, pos, diag[:, None] * wt[None, :])
    put(pos[1:], pos[:-1], -4.0 * mu * np.broadcast_to(wt, (m - 1, N)))
    put(pos[:-1], pos[1:], -4.0 * mu * np.broadcast_to(wt, (m - 1, N)))
    put(pos[2:], pos[:-2], mu * np.broadcast_to(wt, (m - 2, N)))
    put(pos[:-2], pos[2:], mu * np.broadcast_to(wt, (m - 2, N)))
    a = act[:, None]
    Lk = np.broadcast_to(lam[1:, None], (m, N))       # rows k = 1..K-1 against dx^k
    Ck = np.where(a[1:], C[1:], 0.0)
    put(Lk, pos, Ck)
    put(pos, Lk, Ck)
    Lp = np.broadcast_to(lam[:-1, None], (m, N))      # rows k = 0..K-2 against dx^{k+1} (x^K fixed)
    Dk = np.where(a[:-1], D[:-1], 0.0)
    put(Lp, pos, Dk)
    put(pos, Lp, Dk)
    put(lam, lam, np.where(act, 0.0, 1.0))            # a free row: lam^k = 0
    rhs = np.zeros(size)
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
        lo, hi = p.q_lower[1:-1], p.q_upper[1:-1]       # per-sample bounds (fixed: lo = hi)
        over = (new > hi) | (new < lo)
        if not np.any(over & free):
            break
        free &= ~over
        target = np.where(free, 0.0, np.clip(new, lo, hi) - qi)
    return step


def _score(p: Problem, zv, hv) -> float:
    """Both violations in one number: the largest ZMP violation per foot length plus the
    largest momentum violation per band width."""
    return (float(zv.max()) / max(p.model.toe + p.model.heel, 1e-9)
            + float(hv.max()) / max(p.band_n, 1e-12))


def _merit(p: Problem, zv, hv) -> float:
    """The backtracking's merit: the summed violations, per foot length and per band width."""
    return (float(zv.sum()) / max(p.model.toe + p.model.heel, 1e-9)
            + float(hv.sum()) / max(p.band_n, 1e-12))


def _backtrack(p: Problem, q, step, score, tries: int):
    """q + t step (t = 1, 1/2, ..., 2^-tries, limits clipped), the first t whose violation
    score is below ``score``; the smallest t if none is. The step is a linearisation: far
    from feasible (a ZMP tens of mm outside the foot) the full step can overshoot."""
    t = 1.0
    for i in range(tries + 1):
        q1 = q.copy()
        q1[1:-1] += t * step
        q1 = np.clip(q1, p.q_lower, p.q_upper)
        if i == tries:
            break
        x, z = p.positions(q1)
        zv, hv = _violations(p, x, z, q1)[:2]
        if _merit(p, zv, hv) < score:
            break
        t *= 0.5
    return q1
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


def _choose_step(o: dict) -> dict:
    """``step`` left unset is "joint", unless the paper's raw update or its momentum step is
    asked for: those belong to the paper's mass-space scheme, so it is "mass"; asking for them
    with step="joint" is an error."""
    mass_only = [k for k in ("paper_exact", "momentum_step")
                 if (k == "paper_exact" and o[k]) or (k == "momentum_step" and o[k] != "smooth")]
    if o["step"] is None:
        o["step"] = "mass" if mass_only else "joint"
    elif mass_only and o["step"] == "joint":
        raise InputError(f"iterative: option {mass_only[0]} applies to step='mass' (the paper's per-mass step), "
                         f"not step='joint'")
    return o


def solve(problem: Problem, options: IterativeOptions, callbacks=()) -> SolverResult:
    """Run the iterative scheme from the reference (or ``options.q0``); each iterate goes to
    ``callbacks``."""
    p = problem
    o = _choose_step(options_dict(options))
    if o["vertical_weight"] is None:
        # A walk: in double support both feet are held, and the closed chain realises the
        # balance step's delta x only with some vertical motion; the single-support default
        # (3.0) then slows the scheme to a linear crawl (walk3: 41 iterations, 9 at 0.5).
        double = p.contacts and bool(np.any(p.plan.contact.sum(axis=1) > 1))
        o["vertical_weight"] = WALK_VERTICAL_WEIGHT if double else VERTICAL_WEIGHT
    width = float(np.min(p.zmp_upper - p.zmp_lower))
    if o["zmp_margin"] is None:          # the default: at most 10 % of a small foot
        o["zmp_margin"] = min(ZMP_MARGIN, 0.1 * width)
    elif o["zmp_margin"] >= 0.5 * width:
        raise InputError(f"iterative: option zmp_margin must be less than half the foot "
                         f"({0.5 * width * 1000:g} mm), got {o['zmp_margin'] * 1000:g} mm")
    t0 = time.perf_counter()
    q = starting_point(p, o["q0"], "iterative")
    fixed = p.fixed
    q[fixed] = p.q_lower[fixed]          # a fixed sample (Problem.fix_samples) never moves
    history, status, message = [], "max_iterations", ""
    best = np.inf
    best_q, best_it, best_score = q.copy(), 0, np.inf   # the least-violating iterate (reported if not converged)
    worse = 0
    it = 0
    alpha = o["alpha"]
    H = objective_metric(p) if o["step"] == "joint" else None     # the objective's metric, fixed per problem
    held = np.zeros(len(p.w), bool)    # masses whose A_i of eq. (39) was singular (paper step)
    while True:
        x, z = p.positions(q)           # world frame, each sample rooted at its stance foot
        zv, hv, Fz, mMy, h = _violations(p, x, z, q)
        zmax, hmax = float(zv.max()), float(hv.max())
        score = _score(p, zv, hv)
        history.append(IterationRecord(it, p.objective(q), zmax, hmax))
        report(callbacks, history[-1])
        if not (np.isfinite(zmax) and np.isfinite(hmax)):
            status, message = "failed", f"non-finite criteria at iteration {it}"
            break
        if verdict(p, {"zmp": zmax, "momentum": hmax}, names=OWN_CRITERIA):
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
        if o["step"] == "joint":
            # both criteria and the ankle task in one projection in joint space (joint_step.py)
            step, bad = _bounded(joint_space_step(p, q, alpha, o["zmp_margin"], o["momentum_margin"], H),
                                 o["max_step_rad"])
            if bad:
                status, message = "failed", f"joint-space step exploded at iteration {it} ({bad})"
                break
            q1 = _backtrack(p, q, step, _merit(p, zv, hv), o["backtrack"])
        else:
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
            h = physics.momentum_trajectory(x, z, p.w, p.dt, p.spin, q1)
            if o["momentum_step"] == "paper":
                dx, held_now = _momentum_dx(p, x, z, h, alpha, o["momentum_margin"])
                held |= held_now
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
                q1 = np.clip(q1, p.q_lower, p.q_upper)
        q1[fixed] = p.q_lower[fixed]
        q = q1
    info = {"reported_iteration": it}
    if status != "converged" and getattr(p, "ill_posed", False):
        message = (message + "; " if message else "") + (
            f"ill-posed: the reference's momentum impulse |sum h_n dt| = {abs(p.impulse_n):.3g} exceeds "
            f"band x duration = {p.band_n * p.motion.duration:.3g}, which no correction of the masses' x "
            f"can fix without an impulsive start")
    if held.any():
        names = [n for n, hd in zip(p.model.mass_names, held) if hd]
        info["held_masses"] = names
        message = (message + "; " if message else "") + (
            f"momentum_step='paper': A_i of eq. (39) is singular for {', '.join(names)} (z = 0 at the stance "
            f"ankle), so that mass was held in x by the momentum step")
    if status != "converged" and best_it != it and np.all(np.isfinite(best_q)):
        # Not converged: hand back the least-violating iterate, not the last one (after a
        # divergence the last can be far worse than the start).
        q = best_q
        info["reported_iteration"] = best_it
        message = (message + "; " if message else "") + (
            f"the least-violating iterate is reported (iteration {best_it} of {it}; "
            f"max ZMP violation {history[best_it].max_zmp_violation_m * 1000:.3g} mm, "
            f"max momentum violation {history[best_it].max_momentum_violation:.3g})")
    elapsed = time.perf_counter() - t0
    return SolverResult(q=q, status=status, iterations=it, solve_time_s=elapsed, message=message, info=info,
                        options=recorded(o))


BACKEND = Backend(name="iterative", options=IterativeOptions, solve=solve,
                  goals={"solve_s": 0.020, "faster_than": ("nlp", 3.0), "scaling_p": 1.2, "family_success": 0.9},
                  summary="the paper's iterative projection scheme (§3), the reference; no build")
