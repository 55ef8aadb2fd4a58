"""Forward kinematics, ZMP and CM angular momentum, defined once.

Every function here evaluates on numpy arrays (rows are samples, vectorised, no loop over
samples or masses) and on CasADi symbols (a row vector for one sample).  The NLP and QP
backends build their CasADi Functions from these same definitions (``casadi_functions``).

Discretisation (docs/formats.md):
- accelerations: central difference, eq. (19), on interior samples k = 1..K-1;
- velocities: forward difference, eq. (37), on samples k = 0..K-1;
- both criteria (ZMP, eq. 7; h_C,y, eq. 27 minus r_C x p_C) are imposed and reported
  on the interior samples k = 1..K-1; samples 0 and K are the fixed end postures.

Two optional terms, both zero by default (the paper's model, bit for bit):
- ``ankle_height`` d: frame O (the stance ankle) sits d above the ground; the ZMP is taken
  on the ground plane, from the moment about the ground point P = O - d z_hat under O,
  M_P = M_O + (O - P) x F = M_O + d z_hat x F, whose y component is M_O,y + d F_x
  (docs/formats.md, "ZMP on the sole");
- rotational inertia I_i (kg m^2, about y through mass i's own centre) of each mass,
  turning with its carrying link: the ground moment gains the spin's rate,
  -M_y -= sum_i I_i phi_ddot_i, and h_C,y += sum_i I_i phi_dot_i, with the same central and
  forward differences as the positions.  phi_i is linear in q (phi = C q + phi0), so both
  are ``spin @ (q differences)`` with ``spin = spin_weights(kin, inertia)`` [n].
"""
from __future__ import annotations

import casadi as ca
import numpy as np

G = 9.81  # m/s^2


def _sym(a) -> bool:
    return isinstance(a, (ca.SX, ca.MX))


def _mm(a, b):
    return ca.mtimes(a, b) if _sym(a) else a @ b


def _sin(a):
    return ca.sin(a) if _sym(a) else np.sin(a)


def _cos(a):
    return ca.cos(a) if _sym(a) else np.cos(a)


def link_directions(kin, q):
    """Absolute link directions phi [.., L] (rad, from up, positive forward) for angles q [.., n]."""
    return _mm(q, kin.C.T) + kin.phi0[None, :]


def link_vectors(kin, q):
    """Each link's proximal-to-distal vector: (dx, dz), each [.., L], in m."""
    phi = link_directions(kin, q)
    return _sin(phi) * kin.lengths[None, :], _cos(phi) * kin.lengths[None, :]


def points(kin, q, rows):
    """Positions (x, z) [.., P] of points that are fixed combinations ``rows`` [P, L] of link vectors."""
    dx, dz = link_vectors(kin, q)
    return _mm(dx, rows.T), _mm(dz, rows.T)


def mass_positions(kin, q):
    """Point-mass positions (x, z), each [.., N], m in frame O."""
    return points(kin, q, kin.B)


def ankle_position(kin, q):
    """Swing-ankle position (x, z), each [.., 1], m in frame O."""
    return points(kin, q, kin.ankle[None, :])


def center_of_mass(x, z, w):
    """CM (x_C, z_C) of eq. (10), each [.., 1]."""
    M = float(np.sum(w))
    return _mm(x, w[:, None]) / M, _mm(z, w[:, None]) / M


def spin_weights(kin, inertia):
    """[n] vector s with sum_i I_i phi_dot_i = s . q_dot: s_j = the inertia (kg m^2) of the
    masses that joint j turns.  None when every inertia is zero (no spin terms at all)."""
    inertia = np.asarray(inertia, dtype=float)
    if not np.any(inertia):
        return None
    return (inertia @ kin.E) @ kin.C


def zmp_moment(xm, x, xp, zm, z, zp, w, dt, g=G, ankle_height=0.0, spin=None, qm=None, q=None, qp=None):
    """F_z (eq. 2) and -M_y (eq. 12) at a sample from the central difference of eq. (19).

    xm, x, xp (and z) are the positions at k-1, k, k+1, each [.., N]. Returns two [.., 1].
    -M_y is the moment about the ground point under O: minus d F_x (F_x = sum m_i xddot_i)
    for ``ankle_height`` d, and minus sum I phi_ddot = spin . (qp - 2q + qm)/dt^2 when
    ``spin`` [n] is given (then qm, q, qp, the angles at k-1, k, k+1 [.., n], are needed).
    """
    ax = (xp - 2 * x + xm) / dt**2
    az = (zp - 2 * z + zm) / dt**2
    Fz = _mm(az + g, w[:, None])
    minus_My = _mm((az + g) * x - ax * z, w[:, None])
    if ankle_height:
        minus_My = minus_My - ankle_height * _mm(ax, w[:, None])
    if spin is not None:
        minus_My = minus_My - _mm((qp - 2 * q + qm) / dt**2, spin[:, None])
    return Fz, minus_My


def cm_momentum(x, xp, z, zp, w, dt, spin=None, q=None, qp=None):
    """h_C,y = sum m_i((z_i - z_C) xdot_i - (x_i - x_C) zdot_i) + sum I_i phi_dot_i [.., 1], kg m^2/s.

    Velocities are the forward difference of eq. (37) between samples k and k+1.
    The point-mass part equals h_O,y (eq. 27) minus [r_C x p_C]_y; the spin part is there
    when ``spin`` [n] is given, with the angles q, qp [.., n] at k and k+1.
    """
    xd = (xp - x) / dt
    zd = (zp - z) / dt
    xc, zc = center_of_mass(x, z, w)
    h = _mm((z - zc) * xd - (x - xc) * zd, w[:, None])
    if spin is not None:
        h = h + _mm((qp - q) / dt, spin[:, None])
    return h


def tracking_objective(qm, q, qp, qref, weights, smoothness, dt):
    """sum_k ||W(q^k - q_ref^k)||^2 + lambda sum_k ||(q^{k+1} - 2q^k + q^{k-1})/dt^2||^2.

    The objective every backend reports. qm, q, qp are the angles at k-1, k, k+1: numpy
    arrays with samples as rows [.., n], or CasADi matrices with samples as columns [n, ..].
    """
    if _sym(q):
        W = ca.repmat(ca.DM(weights), 1, q.shape[1])
        return ca.sumsqr((q - qref) * W) + smoothness * ca.sumsqr((qp - 2 * q + qm) / dt**2)
    return float(np.sum(((q - qref) * weights) ** 2) + smoothness * np.sum(((qp - 2 * q + qm) / dt**2) ** 2))


# ---- trajectory-level numpy helpers (interior samples k = 1..K-1) ----

def zmp_trajectory(x, z, w, dt, g=G, ankle_height=0.0, spin=None, q=None):
    """ZMP x (eq. 7, on the ground plane) on the interior samples, [K-1], from positions
    [K+1, N] (and the angles q [K+1, n] when ``spin`` is given)."""
    qs = (None, None, None) if spin is None else (q[:-2], q[1:-1], q[2:])
    Fz, mMy = zmp_moment(x[:-2], x[1:-1], x[2:], z[:-2], z[1:-1], z[2:], w, dt, g, ankle_height, spin, *qs)
    return (mMy / Fz)[:, 0], Fz[:, 0], mMy[:, 0]


def momentum_trajectory(x, z, w, dt, spin=None, q=None):
    """h_C,y on the interior samples, [K-1], from positions [K+1, N] (and q [K+1, n] with ``spin``)."""
    qs = (None, None) if spin is None else (q[1:-1], q[2:])
    return cm_momentum(x[1:-1], x[2:], z[1:-1], z[2:], w, dt, spin, *qs)[:, 0]


# ---- analytic Jacobians (numpy) ----

def jacobians(kin, q, rows):
    """d(x, z)/dq of the points ``rows`` [P, L]: two arrays [K+1, P, n]."""
    phi = link_directions(kin, q)
    lc = np.cos(phi) * kin.lengths
    ls = np.sin(phi) * kin.lengths
    Jx = (rows[None, :, :] * lc[:, None, :]) @ kin.C
    Jz = -(rows[None, :, :] * ls[:, None, :]) @ kin.C
    return Jx, Jz


def mass_jacobian_x(kin, q):
    """J of eqs. (24)/(41): d x_i / d theta per sample, [K+1, N, n]."""
    return jacobians(kin, q, kin.B)[0]


def ankle_jacobian(kin, q):
    """d(ankle x, ankle z)/d theta per sample, [K+1, 2, n]."""
    Jx, Jz = jacobians(kin, q, kin.ankle[None, :])
    return np.concatenate([Jx, Jz], axis=1)


# ---- CasADi Functions of the same definitions ----

def casadi_functions(model):
    """Per-sample CasADi Functions (column-vector inputs) built from the definitions above.

    fk(q[n]) -> (x[N], z[N], ankle[2]);
    zmp(xm, x, xp, zm, z, zp, dt, qm, q, qp) -> (F_z, -M_y);
    hc(x, xp, z, zp, dt, q, qp) -> h_C,y.
    The angle inputs (q at k-1, k, k+1) carry the spin terms of the links' inertia; a
    model without inertia leaves them unused.  The ankle height is a constant of the model.
    """
    kin = model.kinematics()
    w = model.mass_vector
    d = model.ankle_height
    spin = spin_weights(kin, model.inertia_vector)
    n, N = model.n_joints, len(w)
    q = ca.SX.sym("q", n)
    x, z = mass_positions(kin, q.T)
    ax, az = ankle_position(kin, q.T)
    fk = ca.Function("fk", [q], [x.T, z.T, ca.vertcat(ax, az)], ["q"], ["x", "z", "ankle"])
    s = {k: ca.SX.sym(k, N) for k in ("xm", "x", "xp", "zm", "z", "zp")}
    dt = ca.SX.sym("dt")
    qm, qc, qp = (ca.SX.sym(k, n) for k in ("qm", "q", "qp"))
    Fz, mMy = zmp_moment(s["xm"].T, s["x"].T, s["xp"].T, s["zm"].T, s["z"].T, s["zp"].T, w, dt, G, d, spin,
                         qm.T, qc.T, qp.T)
    zmp = ca.Function("zmp", [s["xm"], s["x"], s["xp"], s["zm"], s["z"], s["zp"], dt, qm, qc, qp], [Fz, mMy],
                      ["xm", "x", "xp", "zm", "z", "zp", "dt", "qm", "q", "qp"], ["Fz", "minus_My"])
    h = cm_momentum(s["x"].T, s["xp"].T, s["z"].T, s["zp"].T, w, dt, spin, qc.T, qp.T)
    hc = ca.Function("hc", [s["x"], s["xp"], s["z"], s["zp"], dt, qc, qp], [h],
                     ["x", "xp", "z", "zp", "dt", "q", "qp"], ["h"])
    return {"fk": fk, "zmp": zmp, "hc": hc}
