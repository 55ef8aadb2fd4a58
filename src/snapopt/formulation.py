"""The Problem as a nonlinear program, built once per problem shape.

Variables: theta^k at the interior samples k = 1..K-1, stacked sample by sample
(x = [theta^1; ...; theta^{K-1}], n per sample).  Parameters p: the reference trajectory
(which also fixes the end postures), the per-sample ZMP bounds, the band, the swing-ankle
path and dt; in a walk also each sample's root foot (one-hot) and its footprint's ankle, and
the task foot's sole pitch target.  Constraints g: the rows of the named blocks of constraints.py
(``constraints.G_BLOCKS``: ZmpBound, MomentumBand, SwingPath, Contact; a walk adds
SolePitch, ``constraints.WALK_G_BLOCKS``), block after block
at each interior sample, of the quantities physics.casadi_functions gives (the shared
definitions); ``offsets`` names each block's first row within a sample's rows. The joint
limits (JointLimits) are the variables' bounds.

Objective: sum_k ||W(theta^k - theta_ref^k)||^2 + lambda sum_k ||(Δ²theta^k)/dt^2||^2, the
same function as Problem.objective.

Besides the whole-trajectory expressions (``x``, ``p``, ``f``, ``g``), ``stage`` is the same
program cut per interior sample k: an SX Function of (theta^{k-1}, theta^k, theta^{k+1}) and
sample k's parameters that returns sample k's objective term f_k and its NG_PER constraints
g_k, so that f = sum_k f_k and g = [g_1; ...; g_{K-1}].  The NLP backend differentiates
this small Function once and maps the derivatives over the samples.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

import dataclasses

from . import constraints as cons
from . import physics, rooting
from .constraints import ANKLE_BOX_MM, BIG, FZ_MIN, NG_PER, PITCH_BOX_MRAD  # noqa: F401 - the program's constants
from .problem import Problem


class Formulation:
    """Symbolic NLP of one problem shape: ``x``, ``p``, ``f``, ``g`` and their bounds."""

    def __init__(self, problem: Problem):
        pb = problem
        n, K, N = pb.n, pb.K, len(pb.w)
        self.n, self.K, self.N = n, K, N
        self.nx = n * (K - 1)
        self._pb = pb
        # A walk (a motion with contacts): each sample's kinematics rooted at its stance foot
        # (rooting.casadi_fk with the one-hot root s and the footprint o as parameters), world
        # positions with z = 0 the floor (so the ZMP's moment is about the ground without the
        # ankle-height term), and the task foot's sole pitch as one more block (SolePitch).
        self.walk = cons.is_walk(pb)
        self.nf = max(1, len(pb.model.feet))
        if self.walk:
            self._fns = physics.casadi_functions(dataclasses.replace(pb.model, ankle_height=0.0))
            self._fns["fk"] = rooting.casadi_fk(pb.model)
        else:
            self._fns = physics.casadi_functions(pb.model)
        self._whole = None
        self.blocks = cons.g_blocks(self.walk)
        self.ng_per = cons.ng_per(self.walk)
        self.offsets = cons.offsets(self.walk)
        self.lbg = np.tile([v for b in self.blocks for v in b.lower], K - 1)
        self.ubg = np.tile([v for b in self.blocks for v in b.upper], K - 1)
        self.lbx, self.ubx = self.bounds_x(pb)
        # p = [q_ref (n (K+1)); lo (K-1); hi (K-1); band; ankle_ref (2 (K-1)); dt]
        # and in a walk [root S (F (K+1)); origin O (2 (K+1)); pitch_ref (K-1)]
        self.n_p = n * (K + 1) + 4 * (K - 1) + 2
        if self.walk:
            self.n_p += (self.nf + 2) * (K + 1) + (K - 1)
        self.stage = _stage_function(pb, self._fns, self.walk, self.nf)

    # The whole-trajectory expressions x, p, f, g are built on first use only: the backends
    # work from ``stage`` mapped over the samples, and at K = 10 000 these SX graphs take
    # seconds and hundreds of MB.
    @property
    def x(self):
        return self._build_whole()[0]

    @property
    def p(self):
        return self._build_whole()[1]

    @property
    def f(self):
        return self._build_whole()[2]

    @property
    def g(self):
        return self._build_whole()[3]

    def _build_whole(self):
        if self._whole is not None:
            return self._whole
        pb, fns, n, K = self._pb, self._fns, self.n, self.K
        x = ca.SX.sym("theta", self.nx)
        qref = ca.SX.sym("q_ref", n, K + 1)
        lo = ca.SX.sym("zmp_lower", 1, K - 1)
        hi = ca.SX.sym("zmp_upper", 1, K - 1)
        band = ca.SX.sym("band")
        aref = ca.SX.sym("ankle_ref", 2, K - 1)
        dt = ca.SX.sym("dt")
        Q = ca.horzcat(qref[:, 0], ca.reshape(x, n, K - 1), qref[:, K])
        if self.walk:
            S = ca.SX.sym("root", self.nf, K + 1)
            O = ca.SX.sym("origin", 2, K + 1)
            pref = ca.SX.sym("pitch_ref", 1, K - 1)
            X, Z, A = fns["fk"].map(K + 1)(Q, S, O)      # A: the task foot's ankle x, z and pitch
        else:
            X, Z, A = fns["fk"].map(K + 1)(Q)
            pref = None
        Fz, mMy = fns["zmp"].map(K - 1)(X[:, :-2], X[:, 1:-1], X[:, 2:], Z[:, :-2], Z[:, 1:-1],
                                        Z[:, 2:], dt, Q[:, :-2], Q[:, 1:-1], Q[:, 2:])
        h = fns["hc"].map(K - 1)(X[:, 1:-1], X[:, 2:], Z[:, 1:-1], Z[:, 2:], dt, Q[:, 1:-1], Q[:, 2:])
        # per sample k = 1..K-1, the blocks' rows one after the other (cons.OFFSETS)
        G = _constraints(pb, Fz, mMy, h, A[:, 1:-1], lo, hi, band, aref, pref, self.walk)
        g = ca.reshape(G, -1, 1)
        f = _objective(pb, Q[:, :-2], Q[:, 1:-1], Q[:, 2:], qref[:, 1:-1], dt)
        p = ca.vertcat(ca.reshape(qref, -1, 1), lo.T, hi.T, band, ca.reshape(aref, -1, 1), dt)
        if self.walk:
            p = ca.vertcat(p, ca.reshape(S, -1, 1), ca.reshape(O, -1, 1), pref.T)
        assert p.shape[0] == self.n_p
        self._whole = (x, p, f, g)
        return self._whole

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

    def bounds_x(self, pb: Problem) -> tuple[np.ndarray, np.ndarray]:
        """The variable bounds (lbx, ubx) of ``pb``: its per-sample joint bounds q_lower,
        q_upper at the interior samples (equal where a sample is fixed). ``lbx``/``ubx`` hold
        those of the problem this was built for; a solve passes its own problem's."""
        lo, hi = cons.LIMITS.bounds(pb)
        return np.asarray(lo, float)[1:-1].ravel().copy(), np.asarray(hi, float)[1:-1].ravel().copy()

    def x_of(self, q: np.ndarray) -> np.ndarray:
        """Interior samples of a trajectory [K+1, n] as the variable vector."""
        return np.asarray(q)[1:-1].ravel()

    def q_of(self, x: np.ndarray, pb: Problem) -> np.ndarray:
        """The full trajectory [K+1, n] from the variable vector and the fixed end postures."""
        q = pb.q_ref.copy()
        q[1:-1] = np.asarray(x).reshape(self.K - 1, self.n)
        return q


def _constraints(pb: Problem, Fz, mMy, h, task, lo, hi, band, aref, pref=None, walk=False):
    """The scaled constraint rows of the blocks (cons.g_blocks(walk), in order), one column per
    sample (one sample or all of them). ``task``: the swing ankle's x, z (and in a walk the task
    foot's sole pitch as a third row, with its target ``pref``)."""
    c = {"Fz": Fz, "minus_My": mMy, "h": h, "zmp_lower": lo, "zmp_upper": hi, "band": band,
         "Mg": float(pb.w.sum()) * physics.G, "ankle_x": task[0, :], "ankle_z": task[1, :],
         "ankle_ref_x": aref[0, :], "ankle_ref_z": aref[1, :]}
    if walk:
        c.update(pitch=task[2, :], pitch_ref=pref)
    return ca.vertcat(*[row for b in cons.g_blocks(walk) for row in b.g(c)])


def _objective(pb: Problem, qm, q, qp, qref, dt):
    """sum ||W(q - q_ref)||^2 + lambda ||(qp - 2q + qm)/dt^2||^2 over the columns (samples)."""
    return physics.tracking_objective(qm, q, qp, qref, pb.weights, pb.smoothness, dt)


STAGE_INPUTS = ["q_prev", "q", "q_next", "q_ref", "zmp_lower", "zmp_upper", "band", "ankle_ref", "dt"]


WALK_INPUTS = ["root_prev", "root", "root_next", "origin_prev", "origin", "origin_next", "pitch_ref"]


def _stage_function(pb: Problem, fns: dict, walk: bool = False, nf: int = 1) -> ca.Function:
    """Sample k's objective term and constraints, from the same physics Functions as ``g``.

    stage(q_prev[n], q[n], q_next[n], q_ref[n], lo, hi, band, ankle_ref[2], dt) -> (f_k, g_k[6]),
    f_k = ||W(q - q_ref)||^2 + lambda ||(q_next - 2 q + q_prev)/dt^2||^2. A walk's stage also
    takes the one-hot roots [F] and footprints [2] of k-1, k, k+1 and the pitch target of k,
    and gives g_k[7] (the SolePitch row last).
    """
    n = pb.n
    qm, q, qp, qr = (ca.SX.sym(s, n) for s in ("q_prev", "q", "q_next", "q_ref"))
    lo, hi, band, dt = (ca.SX.sym(s) for s in ("zmp_lower", "zmp_upper", "band", "dt"))
    aref = ca.SX.sym("ankle_ref", 2)
    ins = [qm, q, qp, qr, lo, hi, band, aref, dt]
    if walk:
        sm, s0, sp = (ca.SX.sym(s, nf) for s in WALK_INPUTS[:3])
        om, o0, op = (ca.SX.sym(s, 2) for s in WALK_INPUTS[3:6])
        pref = ca.SX.sym("pitch_ref")
        ins += [sm, s0, sp, om, o0, op, pref]
        xm, zm, _ = fns["fk"](qm, sm, om)
        x, z, a = fns["fk"](q, s0, o0)
        xp, zp, _ = fns["fk"](qp, sp, op)
    else:
        pref = None
        xm, zm, _ = fns["fk"](qm)
        x, z, a = fns["fk"](q)
        xp, zp, _ = fns["fk"](qp)
    Fz, mMy = fns["zmp"](xm, x, xp, zm, z, zp, dt, qm, q, qp)
    h = fns["hc"](x, xp, z, zp, dt, q, qp)
    g = _constraints(pb, Fz, mMy, h, a, lo, hi, band, aref, pref, walk)
    f = _objective(pb, qm, q, qp, qr, dt)
    names = STAGE_INPUTS + (WALK_INPUTS if walk else [])
    return ca.Function("stage", ins, [f, g], names, ["f", "g"])
