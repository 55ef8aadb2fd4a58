"""The Problem as a nonlinear program, built once per problem shape (issue 3's program).

Variables: theta^k at the interior samples k = 1..K-1, stacked sample by sample
(x = [theta^1; ...; theta^{K-1}], n per sample).  Parameters p: the reference trajectory
(which also fixes the end postures), the per-sample ZMP bounds, the band, the swing-ankle
path and dt.  Constraints g, all from physics.casadi_functions (the shared definitions):

- ZMP, moment form (eqs. 4-6, no division), scaled by M g to metres:
  (-M_y - lo F_z)/(M g) >= 0 and (hi F_z - (-M_y))/(M g) >= 0;
- momentum band: h_C,y / b in [-1, 1];
- swing ankle: (ankle - ankle_ref) in mm, in [-0.5, 0.5] per axis (a box, so that the
  Euclidean error stays under the evaluator's 1 mm);
- contact: F_z/(M g) >= FZ_MIN. The two ZMP rows only add up to (hi - lo) F_z >= 0, so
  without it F_z -> 0 "satisfies" any ZMP window (0 <= -M_y <= 0), a foot that no longer
  presses on the ground; the evaluator requires F_z > 0.

Objective: sum_k ||W(theta^k - theta_ref^k)||^2 + lambda sum_k ||(Δ²theta^k)/dt^2||^2, the
same function as Problem.objective.

Besides the whole-trajectory expressions (``x``, ``p``, ``f``, ``g``), ``stage`` is the same
program cut per interior sample k: an SX Function of (theta^{k-1}, theta^k, theta^{k+1}) and
sample k's parameters that returns sample k's objective term f_k and its six constraints
g_k, so that f = sum_k f_k and g = [g_1; ...; g_{K-1}].  The NLP backend differentiates
this small Function once and maps the derivatives over the samples (issue 3).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import physics, rooting
from .problem import Problem

ANKLE_BOX_MM = 0.5
BIG = 1e19
FZ_MIN = 0.01  # F_z >= 1 % of the static weight M g (eq. 2): the foot presses on the ground
NG_PER = 6  # constraints per interior sample: zmp_lo, zmp_hi, h/band, ankle_x, ankle_z, F_z
PITCH_BOX_MRAD = 0.5  # a walk's seventh row: the task foot's sole pitch within ±0.5 mrad


class Formulation:
    """Symbolic NLP of one problem shape: ``x``, ``p``, ``f``, ``g`` and their bounds."""

    def __init__(self, problem: Problem):
        if problem.contacts:      # a walk: per-sample root, footprint and foot pitch task
            self._init_walk(problem)
            return
        self.walk = False
        pb = problem
        n, K, N = pb.n, pb.K, len(pb.w)
        self.n, self.K, self.N = n, K, N
        self.nx = n * (K - 1)
        fns = physics.casadi_functions(pb.model)
        x = ca.SX.sym("theta", self.nx)
        qref = ca.SX.sym("q_ref", n, K + 1)
        lo = ca.SX.sym("zmp_lower", 1, K - 1)
        hi = ca.SX.sym("zmp_upper", 1, K - 1)
        band = ca.SX.sym("band")
        aref = ca.SX.sym("ankle_ref", 2, K - 1)
        dt = ca.SX.sym("dt")
        Q = ca.horzcat(qref[:, 0], ca.reshape(x, n, K - 1), qref[:, K])
        X, Z, A = fns["fk"].map(K + 1)(Q)
        Fz, mMy = fns["zmp"].map(K - 1)(X[:, :-2], X[:, 1:-1], X[:, 2:], Z[:, :-2], Z[:, 1:-1],
                                        Z[:, 2:], dt)
        h = fns["hc"].map(K - 1)(X[:, 1:-1], X[:, 2:], Z[:, 1:-1], Z[:, 2:], dt)
        # interleave per sample: [zmp_lo, zmp_hi, h, ankle_x, ankle_z, F_z] for k = 1..K-1
        G = _constraints(pb, Fz, mMy, h, A[:, 1:-1], lo, hi, band, aref)
        self.ng_per = NG_PER
        g = ca.reshape(G, -1, 1)
        f = _objective(pb, Q[:, :-2], Q[:, 1:-1], Q[:, 2:], qref[:, 1:-1], dt)
        self.x, self.g, self.f = x, g, f
        self.p = ca.vertcat(ca.reshape(qref, -1, 1), lo.T, hi.T, band, ca.reshape(aref, -1, 1), dt)
        self.lbg = np.tile([0.0, 0.0, -1.0, -ANKLE_BOX_MM, -ANKLE_BOX_MM, FZ_MIN], K - 1)
        self.ubg = np.tile([BIG, BIG, 1.0, ANKLE_BOX_MM, ANKLE_BOX_MM, BIG], K - 1)
        self.lbx = np.tile(pb.limits[:, 0], K - 1)
        self.ubx = np.tile(pb.limits[:, 1], K - 1)
        self.n_p = int(self.p.shape[0])
        self.stage = _stage_function(pb, fns)

    def _init_walk(self, pb: Problem):
        """The walk's program: as the single-support one, with each sample's kinematics rooted
        at its stance foot (parameters s [F, K+1] one-hot and o [2, K+1], its footprint's
        ankle) and a seventh row per sample, the task foot's sole pitch in mrad."""
        self.walk = True
        n, K, N = pb.n, pb.K, len(pb.w)
        self.n, self.K, self.N = n, K, N
        self.nx = n * (K - 1)
        self.nf = nf = max(1, len(pb.model.feet))
        fns = physics.casadi_functions(pb.model)
        fns["fk"] = rooting.casadi_fk(pb.model)
        x = ca.SX.sym("theta", self.nx)
        qref = ca.SX.sym("q_ref", n, K + 1)
        lo = ca.SX.sym("zmp_lower", 1, K - 1)
        hi = ca.SX.sym("zmp_upper", 1, K - 1)
        band = ca.SX.sym("band")
        aref = ca.SX.sym("ankle_ref", 2, K - 1)
        dt = ca.SX.sym("dt")
        S = ca.SX.sym("root", nf, K + 1)
        O = ca.SX.sym("origin", 2, K + 1)
        pref = ca.SX.sym("pitch_ref", 1, K - 1)
        Q = ca.horzcat(qref[:, 0], ca.reshape(x, n, K - 1), qref[:, K])
        X, Z, T = fns["fk"].map(K + 1)(Q, S, O)
        Fz, mMy = fns["zmp"].map(K - 1)(X[:, :-2], X[:, 1:-1], X[:, 2:], Z[:, :-2], Z[:, 1:-1],
                                        Z[:, 2:], dt)
        h = fns["hc"].map(K - 1)(X[:, 1:-1], X[:, 2:], Z[:, 1:-1], Z[:, 2:], dt)
        G = ca.vertcat(_constraints(pb, Fz, mMy, h, T[:2, 1:-1], lo, hi, band, aref),
                       (T[2, 1:-1] - pref) * 1000.0)
        self.ng_per = NG_PER + 1
        self.g = ca.reshape(G, -1, 1)
        self.f = _objective(pb, Q[:, :-2], Q[:, 1:-1], Q[:, 2:], qref[:, 1:-1], dt)
        self.x = x
        self.p = ca.vertcat(ca.reshape(qref, -1, 1), lo.T, hi.T, band, ca.reshape(aref, -1, 1), dt,
                            ca.reshape(S, -1, 1), ca.reshape(O, -1, 1), pref.T)
        self.lbg = np.tile([0.0, 0.0, -1.0, -ANKLE_BOX_MM, -ANKLE_BOX_MM, FZ_MIN, -PITCH_BOX_MRAD], K - 1)
        self.ubg = np.tile([BIG, BIG, 1.0, ANKLE_BOX_MM, ANKLE_BOX_MM, BIG, PITCH_BOX_MRAD], K - 1)
        self.lbx = np.tile(pb.limits[:, 0], K - 1)
        self.ubx = np.tile(pb.limits[:, 1], K - 1)
        self.n_p = int(self.p.shape[0])
        # sample k's stage, with the roots and footprints of k-1, k, k+1 and its pitch target
        qm, q, qp, qr = (ca.SX.sym(s_, n) for s_ in ("q_prev", "q", "q_next", "q_ref"))
        lo1, hi1, band1, dt1, pr1 = (ca.SX.sym(s_) for s_ in ("zmp_lower", "zmp_upper", "band", "dt",
                                                             "pitch_ref"))
        ar1 = ca.SX.sym("ankle_ref", 2)
        sm, s0, sp = (ca.SX.sym(s_, nf) for s_ in ("root_prev", "root", "root_next"))
        om, o0, op = (ca.SX.sym(s_, 2) for s_ in ("origin_prev", "origin", "origin_next"))
        xm, zm, _ = fns["fk"](qm, sm, om)
        x1, z1, t1 = fns["fk"](q, s0, o0)
        xp, zp, _ = fns["fk"](qp, sp, op)
        Fz1, mMy1 = fns["zmp"](xm, x1, xp, zm, z1, zp, dt1)
        h1 = fns["hc"](x1, xp, z1, zp, dt1)
        g1 = ca.vertcat(_constraints(pb, Fz1, mMy1, h1, t1[:2], lo1, hi1, band1, ar1), (t1[2] - pr1) * 1000.0)
        f1 = _objective(pb, qm, q, qp, qr, dt1)
        names = STAGE_INPUTS + ["root_prev", "root", "root_next", "origin_prev", "origin", "origin_next",
                                "pitch_ref"]
        self.stage = ca.Function("stage", [qm, q, qp, qr, lo1, hi1, band1, ar1, dt1, sm, s0, sp, om, o0, op, pr1],
                                 [f1, g1], names, ["f", "g"])

    # ---- symbolic helpers (work on SX, MX or numbers) ----
    def unpack(self, p):
        """Split a parameter vector ``p`` into (q_ref [n, K+1], lo [1, K-1], hi [1, K-1], band,
        ankle_ref [2, K-1], dt), the layout of ``params``."""
        n, K, m = self.n, self.K, self.K - 1
        o = 0
        qref = ca.reshape(p[o:o + n * (K + 1)], n, K + 1)
        o += n * (K + 1)
        lo = p[o:o + m].T
        o += m
        hi = p[o:o + m].T
        o += m
        band = p[o]
        o += 1
        aref = ca.reshape(p[o:o + 2 * m], 2, m)
        o += 2 * m
        if not self.walk:
            return qref, lo, hi, band, aref, p[o]
        dt = p[o]
        o += 1
        S = ca.reshape(p[o:o + self.nf * (K + 1)], self.nf, K + 1)
        o += self.nf * (K + 1)
        O = ca.reshape(p[o:o + 2 * (K + 1)], 2, K + 1)
        o += 2 * (K + 1)
        return qref, lo, hi, band, aref, dt, S, O, p[o:o + m].T

    def stage_args(self, x, p):
        """The arguments of ``stage.map(K-1)`` for variables ``x`` and parameters ``p``:
        column k-1 of each is sample k's input."""
        u = self.unpack(p)
        qref, lo, hi, band, aref, dt = u[:6]
        Q = ca.horzcat(qref[:, 0], ca.reshape(x, self.n, self.K - 1), qref[:, self.K])
        args = [Q[:, :-2], Q[:, 1:-1], Q[:, 2:], qref[:, 1:-1], lo, hi, band, aref, dt]
        if self.walk:
            S, O, pref = u[6:]
            args += [S[:, :-2], S[:, 1:-1], S[:, 2:], O[:, :-2], O[:, 1:-1], O[:, 2:], pref]
        return args

    # ---- numeric helpers ----
    def params(self, pb: Problem) -> np.ndarray:
        """The parameter vector p of ``pb`` (same shape as the one this was built for)."""
        base = [pb.q_ref.ravel(),  # sample by sample = q_ref [n, K+1] column-major
                pb.zmp_lower[1:-1], pb.zmp_upper[1:-1], [pb.band], pb.ankle_ref[1:-1].ravel(), [pb.dt]]
        if self.walk:
            S = np.eye(self.nf)[pb.root]                 # [K+1, F] one-hot, column-major = row by row
            base += [S.ravel(), pb.origin.ravel(), pb.pitch_ref[1:-1]]
        return np.concatenate(base)

    def x_of(self, q: np.ndarray) -> np.ndarray:
        """Interior samples of a trajectory [K+1, n] as the variable vector."""
        return np.asarray(q)[1:-1].ravel()

    def q_of(self, x: np.ndarray, pb: Problem) -> np.ndarray:
        """The full trajectory [K+1, n] from the variable vector and the fixed end postures."""
        q = pb.q_ref.copy()
        q[1:-1] = np.asarray(x).reshape(self.K - 1, self.n)
        return q


def _constraints(pb: Problem, Fz, mMy, h, ankle, lo, hi, band, aref):
    """The six scaled constraint rows [zmp_lo; zmp_hi; h/band; ankle_x mm; ankle_z mm; F_z/(M g)],
    one column per sample (one sample or all of them)."""
    Mg = float(pb.w.sum()) * physics.G
    return ca.vertcat((mMy - lo * Fz) / Mg, (hi * Fz - mMy) / Mg, h / band, (ankle - aref) * 1000.0,
                      Fz / Mg)


def _objective(pb: Problem, qm, q, qp, qref, dt):
    """sum ||W(q - q_ref)||^2 + lambda ||(qp - 2q + qm)/dt^2||^2 over the columns (samples)."""
    return physics.tracking_objective(qm, q, qp, qref, pb.weights, pb.smoothness, dt)


STAGE_INPUTS = ["q_prev", "q", "q_next", "q_ref", "zmp_lower", "zmp_upper", "band", "ankle_ref", "dt"]


def _stage_function(pb: Problem, fns: dict) -> ca.Function:
    """Sample k's objective term and constraints, from the same physics Functions as ``g``.

    stage(q_prev[n], q[n], q_next[n], q_ref[n], lo, hi, band, ankle_ref[2], dt) -> (f_k, g_k[6]),
    f_k = ||W(q - q_ref)||^2 + lambda ||(q_next - 2 q + q_prev)/dt^2||^2.
    """
    n = pb.n
    qm, q, qp, qr = (ca.SX.sym(s, n) for s in ("q_prev", "q", "q_next", "q_ref"))
    lo, hi, band, dt = (ca.SX.sym(s) for s in ("zmp_lower", "zmp_upper", "band", "dt"))
    aref = ca.SX.sym("ankle_ref", 2)
    xm, zm, _ = fns["fk"](qm)
    x, z, a = fns["fk"](q)
    xp, zp, _ = fns["fk"](qp)
    Fz, mMy = fns["zmp"](xm, x, xp, zm, z, zp, dt)
    h = fns["hc"](x, xp, z, zp, dt)
    g = _constraints(pb, Fz, mMy, h, a, lo, hi, band, aref)
    f = _objective(pb, qm, q, qp, qr, dt)
    return ca.Function("stage", [qm, q, qp, qr, lo, hi, band, aref, dt], [f, g], STAGE_INPUTS, ["f", "g"])
