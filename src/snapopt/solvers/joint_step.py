"""The joint-space step of the iterative scheme (``step="joint"``): one minimum-norm projection.

The paper's step (``step="mass"``) asks each point mass for a delta x (eqs. 23, 40) and
then maps it to the joints with theta += J^dagger delta x (eqs. 24, 41). This step goes
straight to the joints: per iteration it solves

    min_dtheta  dtheta^T H dtheta   s.t.   A_zmp dtheta = t_zmp,   A_h dtheta = t_h,
                                            A_ankle dtheta = e_ankle,  frozen joints at their limits,

with H the Hessian of the reported objective, sum_k ||W dtheta^k||^2 + lambda sum_k
||D2 dtheta^k / dt^2||^2 (its own metric), on the rows that are violated now:

- ZMP rows (eqs. 4-6 in moment form): r^k = -M_y^k - c F_z^k where -M_y^k leaves
  [M_b1, M_b2] = [(lo + margin) F_z, (hi - margin) F_z] (eqs. 15-16), c the crossed bound;
  the projection of eq. (18) asks delta r = -alpha r, here with F_z's own variation kept;
- momentum rows: h_C,y^k outside +-b(1 - margin), for k = 0..K-1 (the first segment h^0
  included, see iterative._momentum_dx_smooth), asked to move by alpha (+-b' - h);
- the swing-ankle task on every interior sample (its drift corrected too); in a walk the
  task foot's ankle and sole pitch (three rows), with the positions in the world frame and
  the Jacobians of each sample's rooted kinematics (Problem.positions, rooting.py).

The rows inside their bounds are free, but a step must not push them out: after each
solve, the free rows that the linearised step would take across a bound are added, held
at that bound, and the joints that would leave their limits are frozen there; then the
system is solved again (at most MAX_ROUNDS solves; a round whose step grows more than
GROWTH times, a sign that the rows cannot all be held, is dropped for the previous one).

Both criteria are linearised through the positions: d/dtheta = sum_i d/dx_i J_x,i +
d/dz_i J_z,i, with J from physics.jacobians (computed once per step). Every unknown and
every row belongs to a sample; ordered by sample the KKT matrix is banded (half-bandwidth
about 3(n - 2) + 4 whatever K is) and is solved with LAPACK's dgbsv (scipy.linalg.lapack; a general
sparse LU, SuperLU, was 5-10x slower on it at K = 100).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dgbsv

from .. import physics, rooting
from ..problem import Problem

REG = 1e-10      # the KKT's (2,2) block: keeps it regular if frozen joints cost the ankle rank
MAX_ROUNDS = 5   # solves per step: rows added or joints frozen after each
GROWTH = 3.0     # a round whose step is this many times larger than the last is rejected


def objective_metric(p: Problem):
    """The objective's Hessian H = S (x) I_n + I (x) W^2 over the interior samples' angles,
    S = lambda D2^T D2 / dt^4 (D2 the second difference, the ends fixed), as S's three
    diagonals [(K-1)], [(K-2)], [(K-3)] and W^2 [n] (+1e-9, so that H is regular)."""
    m = p.K - 1
    D2 = sp.diags([np.ones(m - 1), -2 * np.ones(m), np.ones(m - 1)], [-1, 0, 1], shape=(m, m))
    S = ((D2.T @ D2) * (p.smoothness / p.dt**4)).todia()
    return tuple(S.diagonal(d) for d in range(3)) + (p.weights**2 + 1e-9,)


def _pair(d_x, d_z, Jx, Jz):
    """sum_i d/dx_i J_x,i + d/dz_i J_z,i per row: [R, n] from [R, N] and [R, N, n]."""
    return (d_x[:, None, :] @ Jx)[:, 0] + (d_z[:, None, :] @ Jz)[:, 0]


def zmp_linearisation(p: Problem, x, z, Jx, Jz, q=None):
    """-M_y^k and F_z^k (eqs. 12, 2 with the central differences of eq. 19; physics.zmp_moment,
    with the ground-plane and spin terms of the model) on k = 1..K-1, and their derivatives
    with respect to theta^{k-1}, theta^k, theta^{k+1}: [K-1, 3, n] each. ``q`` [K+1, n] is
    needed when the model has rotational inertia."""
    w, dt, d = p.w, p.dt, p.ankle_height
    qs = (None, None, None) if p.spin is None else (q[:-2], q[1:-1], q[2:])
    Fz, mMy = physics.zmp_moment(x[:-2], x[1:-1], x[2:], z[:-2], z[1:-1], z[2:], w, dt, physics.G, d,
                                 p.spin, *qs)
    Fz, mMy = Fz[:, 0], mMy[:, 0]
    xi, zi = x[1:-1], z[1:-1]
    ax = (x[2:] - 2 * xi + x[:-2]) / dt**2
    az = (z[2:] - 2 * zi + z[:-2]) / dt**2
    # -M_y = sum m((zdd + g) x - xdd (z + d)) - spin . qdd: d/dx at k, k+-1; d/dz at k, k+-1
    dxc, dxs = w * (az + physics.G + 2 * (zi + d) / dt**2), -w * (zi + d) / dt**2
    dzc, dzs = w * (-2 * xi / dt**2 - ax), w * xi / dt**2
    zero = np.zeros_like(xi)
    fzc, fzs = np.broadcast_to(-2 * w / dt**2, xi.shape), np.broadcast_to(w / dt**2, xi.shape)
    B_My = np.stack([_pair(dxs, dzs, Jx[:-2], Jz[:-2]), _pair(dxc, dzc, Jx[1:-1], Jz[1:-1]),
                     _pair(dxs, dzs, Jx[2:], Jz[2:])], axis=1)
    if p.spin is not None:
        B_My = B_My + np.array([-1.0, 2.0, -1.0])[None, :, None] * p.spin[None, None, :] / dt**2
    B_Fz = np.stack([_pair(zero, fzs, Jx[:-2], Jz[:-2]), _pair(zero, fzc, Jx[1:-1], Jz[1:-1]),
                     _pair(zero, fzs, Jx[2:], Jz[2:])], axis=1)
    return mMy, Fz, B_My, B_Fz


def momentum_linearisation(p: Problem, x, z, Jx, Jz, q=None):
    """h_C,y^k for k = 0..K-1 (forward differences, eq. 37; physics.cm_momentum, with the spin
    term of the model) and its derivatives with respect to theta^k, theta^{k+1}: [K, 2, n].
    With xi = x - x_C, zeta = z - z_C: dh/dx^k = -m zeta^{k+1}/dt, dh/dx^{k+1} = m zeta^k/dt,
    dh/dz^k = m xi^{k+1}/dt, dh/dz^{k+1} = -m xi^k/dt (the CM terms cancel since
    sum_i m_i xi_i = 0), and -spin/dt, +spin/dt from sum I phi_dot."""
    w, dt = p.w, p.dt
    M = w.sum()
    xi = x - ((x @ w) / M)[:, None]
    zeta = z - ((z @ w) / M)[:, None]
    qs = (None, None) if p.spin is None else (q[:-1], q[1:])
    h = physics.cm_momentum(x[:-1], x[1:], z[:-1], z[1:], w, dt, p.spin, *qs)[:, 0]
    B_h = np.stack([_pair(-w * zeta[1:] / dt, w * xi[1:] / dt, Jx[:-1], Jz[:-1]),
                    _pair(w * zeta[:-1] / dt, -w * xi[:-1] / dt, Jx[1:], Jz[1:])], axis=1)
    if p.spin is not None:
        B_h = B_h + np.array([-1.0, 1.0])[None, :, None] * p.spin[None, None, :] / dt
    return h, B_h


def _apply(B, d, first):
    """B [R, J, n] times the step d [K+1, n]: row r takes d[first + r + j] for block j."""
    R, J = B.shape[:2]
    return np.sum(B * np.stack([d[first + j:first + j + R] for j in range(J)], axis=1), axis=(1, 2))


def _solve_by_sample(r, c, v, key, rhs):
    """Solve the symmetric system given by its entries (r, c, v) (each pair once) as a banded
    system, unknowns and rows ordered by their sample ``key``."""
    order = np.argsort(key, kind="stable")
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    r, c = inv[r], inv[c]
    bw = int(np.max(np.abs(r - c)))
    # LAPACK's gbsv band storage, with bw extra rows for the pivoting's fill
    ab = np.zeros((3 * bw + 1, len(key)), order="F")
    ab[2 * bw + r - c, c] = v
    _, _, u, info = dgbsv(bw, bw, ab, rhs[order], overwrite_ab=True, overwrite_b=True)
    if info > 0:
        raise np.linalg.LinAlgError("joint step: singular KKT matrix")
    return u[inv]


def _task(p: Problem, q):
    """The task rows per interior sample: the swing ankle's (x, z), and in a walk the task
    foot's (the one that is not the root) ankle and sole pitch, from each sample's rooted
    kinematics (rooting.py). Returns J_t [K-1, t, n] and the errors e_t [K-1, t] (target -
    current; m, and rad for the pitch)."""
    qi = q[1:-1]
    Ja = p._by_root(qi, lambda kin, qq: (physics.ankle_jacobian(kin, qq),))[0]     # [K-1, 2, n]
    ax, az = p.task_ankle(qi)
    e = p.ankle_ref[1:-1] - np.hstack([ax, az])
    if p.pitch_ref is None:
        return Ja, e
    # the pitch is affine in q: d pitch / dq = c_other - c_root (rooting.foot_rows)
    fr = rooting.foot_rows(p.model)
    c = np.array([fr[1 - f].c - fr[f].c for f in range(len(fr))])                  # [F, n]
    Jp = c[p.root[1:-1]][:, None, :]
    ep = (p.pitch_ref[1:-1] - p.task_pitch(qi))[:, None]
    return np.concatenate([Ja, Jp], axis=1), np.hstack([e, ep])


def _ankle_null_space(p: Problem, q):
    """Per interior sample, the task J_t dtheta = e_t (_task: the swing ankle, and a walk's
    task-foot pitch; t rows) solved in closed form: dtheta = dp + N u with dp = J_t^+ e_t and
    N [n, n-t] an orthonormal basis of J_t's null space (numpy SVD, batched). Returned on all
    samples k = 0..K (zero at the fixed ends)."""
    K, n = p.K, p.n
    Ja, ea = _task(p, q)                                            # [K-1, t, n], [K-1, t]
    t = Ja.shape[1]
    U, sv, Vt = np.linalg.svd(Ja)                                   # Vt [K-1, n, n]
    N = np.zeros((K + 1, n, n - t))
    N[1:-1] = np.transpose(Vt[:, t:, :], (0, 2, 1))
    dp = np.zeros((K + 1, n))
    # J_t^+ e_t = V_r diag(1/s) U^T e_t
    dp[1:-1] = np.einsum("kin,ki->kn", Vt[:, :t, :], np.einsum("kji,kj->ki", U, ea) / sv)
    return N, dp


def joint_space_step(p: Problem, q, alpha: float, zmp_margin: float, momentum_margin: float, H=None):
    """delta theta [K-1, n] of one projection (module docstring); ``H`` from objective_metric if cached.

    The ankle task is eliminated per sample (_ankle_null_space): the unknowns are the n - t
    null-space coordinates u^k (t = 2 task rows, 3 in a walk), which narrows the banded KKT
    system."""
    K, n = p.K, p.n
    # world-frame positions and each sample's rooted Jacobians (the same q in every rooting)
    x, z = p.positions(q)
    Jx, Jz = p._by_root(q, lambda kin, qq: physics.jacobians(kin, qq, kin.B))   # [K+1, N, n], once per step
    mMy, Fz, B_My, B_Fz = zmp_linearisation(p, x, z, Jx, Jz, q)    # rows k = 1..K-1
    h, B_h = momentum_linearisation(p, x, z, Jx, Jz, q)             # rows k = 0..K-1
    N, dp = _ankle_null_space(p, q)
    m, r = K - 1, N.shape[2]                                        # r = n - (task rows)
    nv = m * r
    s0, s1, s2, wd = objective_metric(p) if H is None else H
    # the metric in u: H'_{j,j+d} = s_d N_j^T N_{j+d} (+ N_j^T W^2 N_j for d = 0), and the
    # linear term g = N^T H dp
    Ni = N[1:-1]
    NiT = np.transpose(Ni, (0, 2, 1))
    blocks = [s0[:, None, None] * np.eye(r) + (NiT * wd) @ Ni]
    Sdp = s0[:, None] * dp[1:-1]
    for d_, s_ in ((1, s1), (2, s2)):
        blocks.append(s_[:, None, None] * (NiT[:-d_] @ Ni[d_:]))
        Sdp[:-d_] += s_[:, None] * dp[1 + d_:K]
        Sdp[d_:] += s_[:, None] * dp[1:K - d_]
    g = ((Sdp + wd * dp[1:-1])[:, None, :] @ Ni).ravel()
    ui = np.arange(m)[:, None, None] * r
    hr, hc, hv = [], [], []
    for d_, blk in enumerate(blocks):
        rr = (ui[:m - d_] + np.arange(r)[None, :, None]) + 0 * np.arange(r)[None, None, :]
        cc = (ui[d_:] + np.arange(r)[None, None, :]) + 0 * np.arange(r)[None, :, None]
        hr.append(rr.ravel()), hc.append(cc.ravel()), hv.append(blk.ravel())
        if d_:
            hr.append(cc.ravel()), hc.append(rr.ravel()), hv.append(blk.ravel())
    Hr, Hc, Hv = np.concatenate(hr), np.concatenate(hc), np.concatenate(hv)
    lo_c, hi_c = p.zmp_lower[1:-1] + zmp_margin, p.zmp_upper[1:-1] - zmp_margin
    band = p.band * (1 - momentum_margin)
    # which bound a row is held at (+1 upper, -1 lower, 0 free) and its target change:
    # violated rows move by alpha times their excess (eqs. 18, 36); rows that the step would
    # push across a bound are added (below) and held at it
    zs = np.where(mMy > hi_c * Fz, 1, np.where(mMy < lo_c * Fz, -1, 0))
    hs = np.where(h > band, 1, np.where(h < -band, -1, 0))
    zt = -alpha * (mMy - np.where(zs > 0, hi_c, lo_c) * Fz)
    ht = alpha * (hs * band - h)
    # the rows in u: B N, and what dp already does to them
    BN_My = np.stack([(B_My[:, j, None, :] @ N[j:K - 1 + j])[:, 0] for j in range(3)], axis=1)
    BN_Fz = np.stack([(B_Fz[:, j, None, :] @ N[j:K - 1 + j])[:, 0] for j in range(3)], axis=1)
    BN_h = np.stack([(B_h[:, j, None, :] @ N[j:K + j])[:, 0] for j in range(2)], axis=1)
    My_p0, Fz_p0, h_p0 = _apply(B_My, dp, 0), _apply(B_Fz, dp, 0), _apply(B_h, dp, 0)
    qi = q[1:-1]
    lo, hi = p.q_lower[1:-1], p.q_upper[1:-1]      # per-sample bounds (a fixed sample: lo = hi)
    frozen = lo == hi
    target = np.zeros((m, n))
    var_key = np.repeat(np.arange(1, K), r).astype(float)
    d = dp.copy()
    prev = None
    # rows held at a bound because the step would push them across it are inequalities held
    # as equalities (an active set): one whose multiplier says the bound pulls rather than
    # pushes is released, and not held again in this step
    held_z, held_h = np.zeros(len(zs), bool), np.zeros(len(hs), bool)
    free_z, free_h = np.zeros(len(zs), bool), np.zeros(len(hs), bool)
    for _ in range(MAX_ROUNDS):
        rows, cols, vals, rhs, keys = [], [], [], [], []
        nrow = 0

        def add(ks, offsets, blk, tgt):
            """Rows whose block j [r] sits at sample ks + offsets[j]; the fixed end samples dropped."""
            nonlocal nrow
            rw = nrow + np.arange(len(ks))
            keys.append(ks + 0.5 * (offsets[0] + offsets[-1]) + 0.25)   # after the unknowns of ks
            for j, off in enumerate(offsets):
                s = ks + off
                keep = (s >= 1) & (s <= K - 1)
                rows.append(np.repeat(rw[keep], r))
                cols.append(((s[keep] - 1)[:, None] * r + np.arange(r)[None, :]).ravel())
                vals.append(blk[keep, j].ravel())
            rhs.append(tgt)
            nrow += len(ks)

        a = np.flatnonzero(zs)
        za = a
        c_ = np.where(zs[a] > 0, hi_c[a], lo_c[a])
        add(a + 1, (-1, 0, 1), BN_My[a] - c_[:, None, None] * BN_Fz[a],
            zt[a] - (My_p0[a] - c_ * Fz_p0[a]))                     # r = -M_y - c F_z
        a = np.flatnonzero(hs)
        ha = a
        add(a, (0, 1), BN_h[a], ht[a] - h_p0[a])
        fk, fj = np.nonzero(frozen)                                 # frozen joints: dtheta = target
        add(fk + 1, (0,), N[fk + 1, fj][:, None, :], target[fk, fj] - dp[fk + 1, fj])
        ar, ac, av = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
        diag = nv + np.arange(nrow)
        # [H' C^T; C -REG I]
        rr_ = np.concatenate([Hr, ar + nv, ac, diag])
        cc_ = np.concatenate([Hc, ac, ar + nv, diag])
        vv_ = np.concatenate([Hv, av, av, np.full(nrow, -REG)])
        sol = _solve_by_sample(rr_, cc_, vv_, np.concatenate([var_key] + keys),
                               np.concatenate([-g] + rhs))
        u = sol[:nv].reshape(m, r)
        step = dp[1:-1] + (Ni @ u[:, :, None])[..., 0]
        if prev is not None and not np.max(np.abs(step)) <= GROWTH * max(np.max(np.abs(prev)), 1e-12):
            return prev                      # the rows added cannot all be held: keep the last step
        prev = step
        d[1:-1] = step
        new = qi + step
        over = ((new > hi) | (new < lo)) & ~frozen
        mMy_p, Fz_p = mMy + _apply(B_My, d, 0), Fz + _apply(B_Fz, d, 0)
        h_p = h + _apply(B_h, d, 0)
        # the multipliers of the held rows (upper bound: >= 0 when it pushes; lower: <= 0)
        lam = sol[nv:nv + len(za) + len(ha)]
        lz, lh = lam[:len(za)], lam[len(za):]
        rel_z = np.zeros(len(zs), bool)
        rel_z[za] = held_z[za] & (zs[za] * lz < 0)
        rel_h = np.zeros(len(hs), bool)
        rel_h[ha] = held_h[ha] & (hs[ha] * lh < 0)
        z_up = (zs == 0) & ~free_z & (mMy_p > hi_c * Fz_p)
        z_dn = (zs == 0) & ~free_z & (mMy_p < lo_c * Fz_p)
        h_up = (hs == 0) & ~free_h & (h_p > band)
        h_dn = (hs == 0) & ~free_h & (h_p < -band)
        if not (over.any() or z_up.any() or z_dn.any() or h_up.any() or h_dn.any() or rel_z.any()
                or rel_h.any()):
            break
        zs, hs = np.where(rel_z, 0, zs), np.where(rel_h, 0, hs)
        held_z &= ~rel_z
        held_h &= ~rel_h
        free_z |= rel_z
        free_h |= rel_h
        held_z |= z_up | z_dn
        held_h |= h_up | h_dn
        frozen |= over
        target = np.clip(new, lo, hi) - qi
        zs = np.where(z_up, 1, np.where(z_dn, -1, zs))
        zt = np.where(z_up | z_dn, -(mMy - np.where(zs > 0, hi_c, lo_c) * Fz), zt)
        hs = np.where(h_up, 1, np.where(h_dn, -1, hs))
        ht = np.where(h_up | h_dn, hs * band - h, ht)
    return step
