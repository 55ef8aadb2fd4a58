"""The joint-space step of the iterative scheme (``step="joint"``): one minimum-norm projection.

The paper's step (``step="mass"``) asks each point mass for a delta x (eqs. 23, 40) and
then maps it to the joints with theta += J^dagger delta x (eqs. 24, 41). This step goes
straight to the joints: per iteration it solves

    min_dtheta  dtheta^T H dtheta   s.t.   A_zmp dtheta = -alpha r,   A_h dtheta = alpha gap,
                                            A_ankle dtheta = e_ankle,  frozen joints at their limits,

with H the Hessian of the reported objective, sum_k ||W dtheta^k||^2 + lambda sum_k
||D2 dtheta^k / dt^2||^2 (its own metric), and only the rows that are violated now:

- ZMP rows (eqs. 4-6 in moment form): r^k = -M_y^k - c F_z^k where -M_y^k leaves
  [M_b1, M_b2] = [(lo + margin) F_z, (hi - margin) F_z] (eqs. 15-16), c the crossed bound;
  the projection of eq. (18) asks delta r = -alpha r, here with F_z's own variation kept;
- momentum rows: h_C,y^k outside +-b(1 - margin), for k = 0..K-1 (the first segment h^0
  included, see iterative._momentum_dx_smooth), asked to move by alpha (+-b' - h);
- the swing-ankle task on every interior sample (its drift corrected too).

Both criteria are linearised through the positions: d/dtheta = sum_i d/dx_i J_x,i +
d/dz_i J_z,i, with J from physics.jacobians (computed once per step). The KKT system is
one banded solve (scipy.linalg.solve_banded): every unknown and every row belongs to a
sample, and ordered by sample the KKT matrix has a half-bandwidth of about 2(n + 4) + n
whatever K is (a general sparse LU, SuperLU, was 5-10x slower on it at K = 100). A joint
that would leave its limits is frozen at the limit and the system solved again (at most
three times).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.linalg import solve_banded

from .. import physics
from ..problem import Problem

REG = 1e-10      # the KKT's (2,2) block: keeps it regular if frozen joints cost the ankle rank
MAX_FREEZE = 3   # solves with newly frozen joints


def objective_metric(p: Problem) -> sp.coo_matrix:
    """H = W^2 (x) I + lambda D2^T D2 / dt^4 over the interior samples' angles, [(K-1) n]^2."""
    m, n = p.K - 1, p.n
    D2 = sp.diags([np.ones(m - 1), -2 * np.ones(m), np.ones(m - 1)], [-1, 0, 1], shape=(m, m)) if m > 1 \
        else sp.identity(m) * -2.0
    S = (D2.T @ D2) * (p.smoothness / p.dt**4)
    H = sp.kron(S, sp.identity(n)) + sp.kron(sp.identity(m), sp.diags(p.weights**2 + 1e-9))
    return H.tocsr().tocoo()   # each entry once


def _zmp_rows(p: Problem, x, z, Jx, Jz, alpha, margin):
    """Active ZMP rows: (sample k, d r^k / d theta^{k-1,k,k+1} [3, n], target) for r outside the bounds."""
    w, dt = p.w, p.dt
    xi, zi = x[1:-1], z[1:-1]
    ax = (x[2:] - 2 * xi + x[:-2]) / dt**2
    az = (z[2:] - 2 * zi + z[:-2]) / dt**2
    Fz = (az + physics.G) @ w
    mMy = ((az + physics.G) * xi - ax * zi) @ w
    lo = (p.zmp_lower[1:-1] + margin) * Fz
    hi = (p.zmp_upper[1:-1] - margin) * Fz
    c = np.where(mMy > hi, p.zmp_upper[1:-1] - margin, p.zmp_lower[1:-1] + margin)
    act = np.flatnonzero((mMy > hi) | (mMy < lo))
    c = c[act][:, None]
    xi, zi, ax, az = xi[act], zi[act], ax[act], az[act]
    k = act + 1
    # d r / d x, d z at k (centre) and k +- 1 (sides); r = -M_y - c F_z
    dxc = w * (az + physics.G + 2 * zi / dt**2)
    dxs = -w * zi / dt**2
    dzc = w * (-2 * xi / dt**2 - ax + 2 * c / dt**2)
    dzs = w * (xi - c) / dt**2
    blocks = np.stack([np.einsum("ri,rij->rj", dxs, Jx[k - 1]) + np.einsum("ri,rij->rj", dzs, Jz[k - 1]),
                       np.einsum("ri,rij->rj", dxc, Jx[k]) + np.einsum("ri,rij->rj", dzc, Jz[k]),
                       np.einsum("ri,rij->rj", dxs, Jx[k + 1]) + np.einsum("ri,rij->rj", dzs, Jz[k + 1])], axis=1)
    r = mMy[act] - c[:, 0] * Fz[act]
    return k, blocks, -alpha * r


def _momentum_rows(p: Problem, x, z, Jx, Jz, alpha, margin):
    """Active momentum rows: (k, d h^k / d theta^{k,k+1} [2, n], target), k = 0..K-1, |h^k| > b'."""
    w, dt = p.w, p.dt
    M = w.sum()
    xc, zc = (x @ w) / M, (z @ w) / M
    xi, zeta = x - xc[:, None], z - zc[:, None]
    h = physics.cm_momentum(x[:-1], x[1:], z[:-1], z[1:], w, dt)[:, 0]   # h^0..h^{K-1}
    b = p.band * (1 - margin)
    gap = np.where(h > b, b - h, np.where(h < -b, -b - h, 0.0)) * alpha
    act = np.flatnonzero(gap)
    k = act
    z0, z1, x0, x1 = zeta[k], zeta[k + 1], xi[k], xi[k + 1]
    dx0 = -w * z1 / dt          # = -m (zeta^k/dt + (zeta^{k+1} - zeta^k)/dt)
    dx1 = w * z0 / dt
    dz0 = w * x1 / dt           # = m ((xi^{k+1} - xi^k)/dt + xi^k/dt)
    dz1 = -w * x0 / dt
    blocks = np.stack([np.einsum("ri,rij->rj", dx0, Jx[k]) + np.einsum("ri,rij->rj", dz0, Jz[k]),
                       np.einsum("ri,rij->rj", dx1, Jx[k + 1]) + np.einsum("ri,rij->rj", dz1, Jz[k + 1])], axis=1)
    return k, blocks, gap[act]


def _solve_by_sample(r, c, v, key, rhs):
    """Solve the symmetric system given by its entries (r, c, v) (each pair once) as a banded
    system, unknowns and rows ordered by their sample ``key``."""
    order = np.argsort(key, kind="stable")
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    r, c = inv[r], inv[c]
    bw = int(np.max(np.abs(r - c)))
    ab = np.zeros((2 * bw + 1, len(key)))
    ab[bw + r - c, c] = v
    u = solve_banded((bw, bw), ab, rhs[order], check_finite=False)
    return u[inv]


def joint_space_step(p: Problem, q, alpha: float, zmp_margin: float, momentum_margin: float, H=None):
    """delta theta [K-1, n] of one projection (module docstring); ``H`` from objective_metric if cached."""
    K, n = p.K, p.n
    m = K - 1
    x, z = physics.mass_positions(p.kin, q)
    Jx, Jz = physics.jacobians(p.kin, q, p.kin.B)                  # [K+1, N, n], once per step
    rows, cols, vals, rhs, keys = [], [], [], [], []
    nrow = 0

    def add(ks, offsets, blocks, target):
        """Rows whose block j sits at sample ks + offsets[j]; fixed end samples dropped."""
        nonlocal nrow
        r = nrow + np.arange(len(ks))
        keys.append(ks + 0.5 * (offsets[0] + offsets[-1]) + 0.25)   # ordered after the angles of ks
        for j, off in enumerate(offsets):
            s = ks + off
            keep = (s >= 1) & (s <= K - 1)
            rr = np.repeat(r[keep], n)
            cc = ((s[keep] - 1)[:, None] * n + np.arange(n)[None, :]).ravel()
            rows.append(rr), cols.append(cc), vals.append(blocks[keep, j].ravel())
        rhs.append(target)
        nrow += len(ks)

    k, bl, t = _zmp_rows(p, x, z, Jx, Jz, alpha, zmp_margin)
    add(k, (-1, 0, 1), bl, t)
    k, bl, t = _momentum_rows(p, x, z, Jx, Jz, alpha, momentum_margin)
    add(k, (0, 1), bl, t)
    Ja = physics.ankle_jacobian(p.kin, q[1:-1])                     # [K-1, 2, n]
    ax, az = physics.ankle_position(p.kin, q[1:-1])
    ea = p.ankle_ref[1:-1] - np.hstack([ax, az])
    ks = np.arange(1, K)
    add(ks, (0,), Ja[:, 0][:, None, :], ea[:, 0])
    add(ks, (0,), Ja[:, 1][:, None, :], ea[:, 1])
    ar, ac, av = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    b = np.concatenate(rhs)
    row_key = np.concatenate(keys)
    var_key = np.repeat(np.arange(1, K), n).astype(float)
    H = objective_metric(p) if H is None else H
    qi = q[1:-1].ravel()
    nv = m * n
    lo, hi = p.q_lower[1:-1].ravel(), p.q_upper[1:-1].ravel()   # per-sample bounds (fixed: lo = hi)
    frozen = lo == hi
    target = np.zeros(nv)
    for _ in range(MAX_FREEZE + 1):
        f = np.flatnonzero(frozen)
        fr = nrow + np.arange(len(f))            # rows dtheta_f = target_f
        nc = nrow + len(f)
        cr = np.concatenate([ar, fr]) + nv       # constraint rows, after the angles
        cc = np.concatenate([ac, f])
        cv = np.concatenate([av, np.ones(len(f))])
        diag = nv + np.arange(nc)
        # [H C^T; C -REG I]
        r = np.concatenate([H.row, cr, cc, diag])
        c = np.concatenate([H.col, cc, cr, diag])
        v = np.concatenate([H.data, cv, cv, np.full(nc, -REG)])
        sol = _solve_by_sample(r, c, v, np.concatenate([var_key, row_key, var_key[f] + 0.25]),
                               np.concatenate([np.zeros(nv), b, target[f]]))
        step = sol[:nv]
        new = qi + step
        over = ((new > hi) | (new < lo)) & ~frozen
        if not over.any():
            break
        frozen |= over
        target = np.clip(new, lo, hi) - qi
    return step.reshape(m, n)
