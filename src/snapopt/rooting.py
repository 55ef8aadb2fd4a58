"""Kinematics rooted at either foot, in the world frame (x forward, z up, z = 0 the floor).

The model's tree is written from its root link (the stance shank of foot "A", whose ankle
is the root's proximal end). Link directions are affine in the joint angles,
phi = C q + phi0 (model.Kinematics), and a whole-body rotation adds the same angle to every
link. The sole pitch of a foot in the model's own rooting is affine in q too:

- root foot A: pitch_A = 0 (its ankle joint is the root link's joint);
- other foot B, ankle at the distal end of its shank: the shank's ankle-to-knee direction
  is phi_B - pi, and the ankle angle q_B is that direction relative to the sole's normal,
  so pitch_B = phi_B - pi - q_B = c_B q + d_B.

Rooting at B (its sole flat, pitch 0) rotates the body by -pitch_B:
phi^B = (C - 1 c_B) q + (phi0 - d_B), an affine map of the same q. Positions follow from
the link vectors v_l = length_l (sin phi_l, cos phi_l): a point with rows R (a fixed
combination of link vectors from A's ankle) is, seen from B's ankle, (R - a_B) v with a_B
the row of B's ankle; in the world it sits at B's footprint (x_B, ankle_height_B) plus that.

``rooted(model, f)`` returns a Kinematics whose C, phi0 and point rows already carry that
map, so every function of snapopt.physics (positions, Jacobians, CasADi) works on it
unchanged; only the footprint offset is added.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .model import Kinematics, Model


@dataclass(frozen=True)
class FootRows:
    """Foot ``name`` in the model's own rooting: pitch = c @ q + d (rad), ankle = row @ v."""

    name: str
    c: np.ndarray     # [n]
    d: float
    row: np.ndarray   # [L]


def foot_rows(model: Model) -> list[FootRows]:
    """Each foot's pitch and ankle rows in the model's own rooting (one root foot if the
    model declares no [[feet]]: the stance ankle, pitch 0)."""
    kin = model.kinematics()
    L, n = kin.C.shape
    if not model.feet:
        return [FootRows("stance", np.zeros(n), 0.0, np.zeros(L))]
    names = [l.name for l in model.links]
    joints = model.joints
    out = []
    for f in model.feet:
        if f.root:
            out.append(FootRows(f.name, np.zeros(n), 0.0, np.zeros(L)))
        else:
            i = names.index(f.link)
            c = kin.C[i].copy()
            c[joints.index(f.joint)] -= 1.0
            out.append(FootRows(f.name, c, float(kin.phi0[i] - math.pi), kin.dist[i].copy()))
    return out


def rooted(model: Model, foot: int) -> Kinematics:
    """The model's Kinematics rooted at foot index ``foot`` (sole flat, ankle at the origin).

    Point rows (B, ankle, prox, dist) are relative to that foot's ankle; ``ankle`` is the
    row of the other foot's ankle (the swing ankle), or the model's swing_ankle link end if
    the model declares no feet.
    """
    kin = model.kinematics()
    rows = foot_rows(model)
    r = rows[foot]
    L = kin.C.shape[0]
    C = kin.C - np.outer(np.ones(L), r.c)
    phi0 = kin.phi0 - r.d
    other = [fr for i, fr in enumerate(rows) if i != foot]
    ankle = (other[0].row if other else kin.ankle) - r.row
    return replace(kin, C=C, phi0=phi0, B=kin.B - r.row, ankle=ankle,
                   prox=kin.prox - r.row, dist=kin.dist - r.row)


def pitch(model: Model, q, foot: int, root: int):
    """Sole pitch of ``foot`` [..] (rad, signed like every angle, 0 when flat) when ``root`` is on the ground."""
    rows = foot_rows(model)
    q = np.asarray(q, float)
    return q @ (rows[foot].c - rows[root].c) + (rows[foot].d - rows[root].d)


def flat_angle(model: Model, q, foot: int) -> np.ndarray:
    """The ankle angle of non-root ``foot`` that puts its sole flat (pitch 0) with the model's
    root foot on the ground, for angles q [.., n] (its own entry is ignored)."""
    rows = foot_rows(model)
    j = model.joints.index(model.feet[foot].joint)
    q = np.array(q, float)
    q[..., j] = 0.0
    return q @ rows[foot].c + rows[foot].d   # pitch with q_B = 0, which q_B must cancel


def casadi_fk(model):
    """CasADi fk(q[n], s[F], o[2]) -> (x[N], z[N], task[3]) in the world frame, rooted at the
    foot the one-hot ``s`` selects with its footprint's ankle at ``o``: the point masses and
    the other foot's ankle (x, z) and sole pitch. Built on physics.link_directions; the
    re-rooting is the affine shift of every direction by the root's pitch (module doc)."""
    import casadi as ca

    from . import physics
    kin = model.kinematics()
    rows = foot_rows(model)
    F = len(rows)
    n = model.n_joints
    q, s, o = ca.SX.sym("q", n), ca.SX.sym("s", F), ca.SX.sym("o", 2)
    c = np.array([r.c for r in rows])            # [F, n]
    d = np.array([r.d for r in rows])            # [F]
    a = np.array([r.row for r in rows])          # [F, L]
    other = [1 - f if F == 2 else f for f in range(F)]
    root_pitch = ca.dot(s, ca.mtimes(ca.DM(c), q) + ca.DM(d))
    phi = physics.link_directions(kin, q.T) - root_pitch        # [1, L]
    vx = ca.sin(phi) * kin.lengths[None, :]
    vz = ca.cos(phi) * kin.lengths[None, :]
    root_row = ca.mtimes(s.T, ca.DM(a))                          # [1, L]
    other_row = ca.mtimes(s.T, ca.DM(a[other]))
    x = ca.mtimes(vx, ca.DM(kin.B).T) - ca.dot(root_row, vx) + o[0]
    z = ca.mtimes(vz, ca.DM(kin.B).T) - ca.dot(root_row, vz) + o[1]
    ax = ca.dot(other_row - root_row, vx) + o[0]
    az = ca.dot(other_row - root_row, vz) + o[1]
    pitch = ca.dot(s, ca.mtimes(ca.DM(c[other] - c), q) + ca.DM(d[other] - d))
    return ca.Function("fk_walk", [q, s, o], [x.T, z.T, ca.vertcat(ax, az, pitch)],
                       ["q", "s", "o"], ["x", "z", "task"])
