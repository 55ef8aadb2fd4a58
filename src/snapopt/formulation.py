"""The Problem as a nonlinear program, built once per problem shape (issue 3's program).

Variables: theta^k at the interior samples k = 1..K-1, stacked sample by sample
(x = [theta^1; ...; theta^{K-1}], n per sample).  Parameters p: the reference trajectory
(which also fixes the end postures), the per-sample ZMP bounds, the band, the swing-ankle
path and dt.  Constraints g, all from physics.casadi_functions (the shared definitions):

- ZMP, moment form (eqs. 4-6, no division), scaled by M g to metres:
  (-M_y - lo F_z)/(M g) >= 0 and (hi F_z - (-M_y))/(M g) >= 0;
- momentum band: h_C,y / b in [-1, 1];
- swing ankle: (ankle - ankle_ref) in mm, in [-0.5, 0.5] per axis (a box, so that the
  Euclidean error stays under the evaluator's 1 mm).

Objective: sum_k ||W(theta^k - theta_ref^k)||^2 + lambda sum_k ||(Δ²theta^k)/dt^2||^2, the
same function as Problem.objective.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import physics
from .problem import Problem

ANKLE_BOX_MM = 0.5
BIG = 1e19


class Formulation:
    """Symbolic NLP of one problem shape: ``x``, ``p``, ``f``, ``g`` and their bounds."""

    def __init__(self, problem: Problem):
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
        Mg = float(pb.w.sum()) * physics.G
        g_lo = (mMy - lo * Fz) / Mg
        g_hi = (hi * Fz - mMy) / Mg
        g_h = h / band
        g_a = (A[:, 1:-1] - aref) * 1000.0
        # interleave per sample: [zmp_lo, zmp_hi, h, ankle_x, ankle_z] for k = 1..K-1
        G = ca.vertcat(g_lo, g_hi, g_h, g_a)
        self.ng_per = 5
        g = ca.reshape(G, -1, 1)
        W = ca.DM(pb.weights)
        dev = (Q[:, 1:-1] - qref[:, 1:-1]) * ca.repmat(W, 1, K - 1)
        acc = (Q[:, 2:] - 2 * Q[:, 1:-1] + Q[:, :-2]) / dt**2
        f = ca.sumsqr(dev) + pb.smoothness * ca.sumsqr(acc)
        self.x, self.g, self.f = x, g, f
        self.p = ca.vertcat(ca.reshape(qref, -1, 1), lo.T, hi.T, band, ca.reshape(aref, -1, 1), dt)
        self.lbg = np.tile([0.0, 0.0, -1.0, -ANKLE_BOX_MM, -ANKLE_BOX_MM], K - 1)
        self.ubg = np.tile([BIG, BIG, 1.0, ANKLE_BOX_MM, ANKLE_BOX_MM], K - 1)
        self.lbx = np.tile(pb.limits[:, 0], K - 1)
        self.ubx = np.tile(pb.limits[:, 1], K - 1)

    # ---- numeric helpers ----
    def params(self, pb: Problem) -> np.ndarray:
        """The parameter vector p of ``pb`` (same shape as the one this was built for)."""
        return np.concatenate([pb.q_ref.T.ravel(order="F").reshape(-1) if False else pb.q_ref.ravel(),
                               pb.zmp_lower[1:-1], pb.zmp_upper[1:-1], [pb.band],
                               pb.ankle_ref[1:-1].ravel(), [pb.dt]])

    def x_of(self, q: np.ndarray) -> np.ndarray:
        """Interior samples of a trajectory [K+1, n] as the variable vector."""
        return np.asarray(q)[1:-1].ravel()

    def q_of(self, x: np.ndarray, pb: Problem) -> np.ndarray:
        """The full trajectory [K+1, n] from the variable vector and the fixed end postures."""
        q = pb.q_ref.copy()
        q[1:-1] = np.asarray(x).reshape(self.K - 1, self.n)
        return q
