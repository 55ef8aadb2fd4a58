"""Pinocchio's rigid-body figures for a model imported from a URDF, and the cross-check.

Everything on the Pinocchio side is computed from the URDF and the model file's [urdf]
table alone (the joint map: signs and locked values; the stance sole and its axes), never
from snapopt's kinematics: the robot has a free-flyer root whose velocity and acceleration
are solved so that the stance sole stays still, so frame O (at the stance ankle joint,
axes of the stance sole) is inertial.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError
from .physics import G
from .urdf import AXES, frame_id, frame_O, load_robot, pinocchio

TOL = 1e-9   # m, kg, kg m^2/s


class PinSide:
    """The URDF posed through a model's joint map."""

    def __init__(self, model, urdf_path):
        self.pin = pin = pinocchio()
        u = model.urdf
        if u is None:
            raise InputError(f"{model.source}: urdf: the model has no [urdf] table (only a model written by "
                             "snapopt import-urdf maps onto a URDF)")
        self.robot, self.path = load_robot(urdf_path)
        self.data = self.robot.createData()
        r = self.robot
        self.up, self.forward = AXES[u["up"]], AXES[u["forward"]]
        self.stance = frame_id(r, u["stance_sole"], self.path, "urdf.stance_sole")
        self.q0 = pin.neutral(r)
        for j, v in u.get("locked", {}).items():
            jid = self._joint(j, "urdf.locked")
            jm = r.joints[jid]
            if jm.nq == 1:
                self.q0[jm.idx_q] = v
            else:
                self.q0[jm.idx_q:jm.idx_q + 2] = (math.cos(v), math.sin(v))
        self.kept = [self._joint(j, "joint") for j in model.joints]
        self.sign = np.array([u["signs"][j] for j in model.joints], float)
        root = next(l for l in model.links if l.parent == "ground" and l.joint)
        self.ankle = self._joint(root.joint, "the root link's joint")
        self.d = model.ankle_height

    def _joint(self, name, field):
        r = self.robot
        if not r.existJointName(name):
            raise InputError(f"{self.path}: {field} {name!r}: no joint of that name in the URDF")
        return r.getJointId(name)

    def configuration(self, theta):
        """Pinocchio q for snapopt angles theta [n] (URDF angle = sign * theta)."""
        q = self.q0.copy()
        for jid, s, t in zip(self.kept, self.sign, theta):
            jm = self.robot.joints[jid]
            if jm.nq == 1:
                q[jm.idx_q] = s * t
            else:
                q[jm.idx_q:jm.idx_q + 2] = (math.cos(s * t), math.sin(s * t))
        return q

    def _joint_velocity(self, rates):
        v = np.zeros(self.robot.nv)
        for jid, s, t in zip(self.kept, self.sign, rates):
            v[self.robot.joints[jid].idx_v] = s * t
        return v

    def state(self, theta, theta_dot=None, theta_ddot=None):
        """Pinocchio q, v, a with the kept joints' rates and the root's solved so that the
        stance sole has zero velocity and zero acceleration."""
        pin, r, d = self.pin, self.robot, self.data
        q = self.configuration(theta)
        v = self._joint_velocity(np.zeros(len(theta)) if theta_dot is None else theta_dot)
        a = self._joint_velocity(np.zeros(len(theta)) if theta_ddot is None else theta_ddot)
        J = pin.computeFrameJacobian(r, d, q, self.stance, pin.ReferenceFrame.LOCAL)
        v[:6] = -np.linalg.solve(J[:, :6], J[:, 6:] @ v[6:])
        pin.forwardKinematics(r, d, q, v, np.zeros(r.nv))
        drift = pin.getFrameAcceleration(r, d, self.stance, pin.ReferenceFrame.LOCAL).vector
        a[:6] = -np.linalg.solve(J[:, :6], J[:, 6:] @ a[6:] + drift)
        pin.forwardKinematics(r, d, q, v, a)
        pin.updateFramePlacements(r, d)
        return q, v, a

    def figures(self, theta, theta_dot=None, theta_ddot=None) -> dict:
        """Joint points (x, z) in frame O, total mass, CM, h_y about the CM and, with
        accelerations, F_z and -M_y about the ground point under O (RNEA's root wrench)."""
        pin, r, d = self.pin, self.robot, self.data
        q, v, a = self.state(theta, theta_dot, theta_ddot)
        o, R = frame_O(r, d, self.stance, self.ankle, self.up, self.forward)

        def xz(p):
            e = R.T @ (p - o)
            return np.array([e[0], e[2]])

        out = {"joints": np.array([xz(d.oMi[j].translation) for j in self.kept]),
               "mass": float(pin.computeTotalMass(r)),
               "cm": xz(pin.centerOfMass(r, d, q))}
        pin.computeCentroidalMomentum(r, d, q, v)
        out["h"] = float(d.hg.angular @ R[:, 1])
        if theta_ddot is not None:
            r.gravity.linear = -G * R[:, 2]
            tau = pin.rnea(r, d, q, v, a)
            f = d.oMi[1].act(pin.Force(tau[:6]))      # the wrench the ground applies, world axes, about 0
            P = o - self.d * R[:, 2]
            nP = f.angular - np.cross(P, f.linear)
            out["Fz"] = float(f.linear @ R[:, 2])
            out["minus_My"] = float(-nP @ R[:, 1])
        return out


def ours(model, theta, theta_dot):
    """snapopt's own figures on the same posture: joint points, mass, CM and h_y (through
    physics.cm_momentum, with the forward difference made exact: dt = 1, x^{k+1} = x + x_dot)."""
    from . import physics
    kin = model.kinematics()
    names = [l.name for l in model.links]
    th = np.asarray(theta, float)[None, :]
    px, pz = physics.points(kin, th, kin.prox)
    jointed = [names.index(l.name) for l in model.links if l.joint]
    x, z = physics.mass_positions(kin, th)
    Jx, Jz = physics.jacobians(kin, th, kin.B)
    xd, zd = Jx[0] @ theta_dot, Jz[0] @ theta_dot
    w = model.mass_vector
    xc, zc = physics.center_of_mass(x, z, w)
    spin = physics.spin_weights(kin, model.inertia_vector)
    h = physics.cm_momentum(x, x + xd, z, z + zd, w, 1.0, spin, th, th + np.asarray(theta_dot)[None, :])
    return {"joints": np.column_stack([px[0, jointed], pz[0, jointed]]), "mass": model.total_mass,
            "cm": np.array([xc[0, 0], zc[0, 0]]), "h": float(h[0, 0])}


def compare(model, urdf_path, postures: int = 20, seed: int = 0) -> list[dict]:
    """Largest differences snapopt - Pinocchio over random postures of the kept joints (and
    random joint rates), one row per quantity: name, unit, max |difference|, where, ok."""
    pin_side = PinSide(model, urdf_path)
    rng = np.random.default_rng(seed)
    lo, hi = model.limits.T
    lo, hi = np.maximum(lo, -math.pi), np.minimum(hi, math.pi)
    rows = {k: [0.0, ""] for k in ("joint positions", "total mass", "CM", "h_y")}
    for i in range(postures):
        th = rng.uniform(lo, hi)
        thd = rng.uniform(-2.0, 2.0, len(th))
        a, b = ours(model, th, thd), pin_side.figures(th, thd)
        dj = np.abs(a["joints"] - b["joints"]).max(axis=1)
        k = int(np.argmax(dj))
        for key, val, where in (("joint positions", dj[k], f"posture {i}, {model.joints[k]}"),
                                ("total mass", abs(a["mass"] - b["mass"]), ""),
                                ("CM", float(np.abs(a["cm"] - b["cm"]).max()), f"posture {i}"),
                                ("h_y", abs(a["h"] - b["h"]), f"posture {i}")):
            if not val <= rows[key][0]:
                rows[key] = [float(val), where]
    units = {"joint positions": "m", "total mass": "kg", "CM": "m", "h_y": "kg m^2/s"}
    return [{"quantity": k, "unit": units[k], "max_difference": v, "where": w, "ok": v <= TOL}
            for k, (v, w) in rows.items()]
