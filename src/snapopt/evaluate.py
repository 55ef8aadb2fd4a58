"""The one evaluator: every reported figure is recomputed here from the final trajectory."""
from __future__ import annotations

import math

import numpy as np

from . import constraints as cons
from . import physics
from .constraints import largest
from .problem import Problem


def criteria(p: Problem, x, z, q=None) -> dict:
    """ZMP, F_z, -M_y, h_C,y and the two violations on the interior samples, from positions [K+1, N].

    ZMP on the ground plane (the model's ankle_height) and -M_y about the ground point under
    O; with the links' inertia (``p.spin``) the joint angles ``q`` [K+1, n] are needed too.
    The violations are the ZmpBound and MomentumBand blocks' (constraints.py): ZMP in m
    (where F_z <= 0 the moment-form violation, at least 1 mm), momentum in the band's units
    (|h_n| - band, h_n = h_C,y / scale).
    """
    if p.spin is not None and q is None:
        raise ValueError("criteria: the model has rotational inertia, pass the joint angles q")
    zmp, Fz, mMy = physics.zmp_trajectory(x, z, p.w, p.dt, physics.G, p.ankle_height, p.spin, q)
    h = physics.momentum_trajectory(x, z, p.w, p.dt, p.spin, q)
    c = cons.parameters(p, Fz, mMy, h)
    return {"zmp": zmp, "Fz": Fz, "minus_My": mMy, "h": h, "zmp_violation": cons.ZMP.measure(p, c),
            "momentum_violation": cons.MOMENTUM.measure(p, c)}


def evaluate(problem: Problem, q: np.ndarray) -> dict:
    """Recompute positions, ZMP, h_n and every metric of trajectory ``q`` [K+1, n].

    ZMP and h are NaN at samples 0 and K, where they are not defined (JSON null).
    ``feasible`` is True only when all is finite and every constraint block holds within its
    tolerance (``constraints.verdict``); ``violations`` holds each block's largest violation.
    """
    p = problem
    q = np.asarray(q, dtype=float)
    K = p.K
    x, z = p.positions(q)            # world frame, rooted at each sample's stance foot
    ax, az = p.task_ankle(q)
    ankle = np.hstack([ax, az])
    c = criteria(p, x, z, q)
    zmp, fz, h = (np.concatenate([[np.nan], c[k], [np.nan]]) for k in ("zmp", "Fz", "h"))
    hn = h / p.scale
    xc, zc = physics.center_of_mass(x, z, p.w)
    inner = slice(1, K)
    zmp_v, mom_v = c["zmp_violation"], c["momentum_violation"]
    # the swing path on every sample (the end postures included), the contact on the interior ones
    ankle_err = cons.SWING.measure(p, cons.parameters(p, None, None, None, ax[:, 0], az[:, 0], interior=False))
    contact_v = cons.CONTACT.measure(p, cons.parameters(p, c["Fz"], c["minus_My"], c["h"]))
    lim_v = cons.LIMITS.violation_of(p, q)
    acc = (q[2:] - 2 * q[1:-1] + q[:-2]) / p.dt**2
    finite = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(zmp[inner])) and np.all(np.isfinite(fz[inner]))
                  and np.all(np.isfinite(h[inner])) and np.all(fz[inner] > 0))
    violations = {"zmp": largest(zmp_v), "momentum": largest(mom_v), "swing_ankle": largest(ankle_err),
                  "contact": largest(contact_v), "limits": largest(lim_v)}
    if cons.is_walk(p):
        # a walk's task foot at its sole pitch on every sample, as the swing path
        pitch_v = cons.PITCH.measure(p, cons.parameters(p, None, None, None, interior=False,
                                                        pitch=p.task_pitch(q)))
        violations["pitch"] = largest(pitch_v)
    metrics = {
        "max_zmp_violation_m": violations["zmp"],
        "max_momentum_violation": violations["momentum"],
        "rms_deviation_deg": math.degrees(float(np.sqrt(np.mean((q - p.q_ref) ** 2)))),
        "max_swing_ankle_error_m": violations["swing_ankle"],
        "max_foot_pitch_error_rad": violations.get("pitch", 0.0),
        "max_limit_violation_deg": math.degrees(violations["limits"]),
        "objective": p.objective(q) if np.all(np.isfinite(q)) else math.inf,
        "rms_joint_acceleration_rad_s2": float(np.sqrt(np.mean(acc**2))),
        "max_abs_momentum": largest(np.abs(hn[inner])),
        "min_normal_force_N": float(np.min(fz[inner])) if np.all(np.isfinite(fz[inner])) else -math.inf,
    }
    feasible = finite and cons.verdict(p, violations)
    return {"q": q, "x": x, "z": z, "ankle": ankle, "zmp": zmp, "fz": fz, "h": h, "hn": hn,
            "cm": np.hstack([xc, zc]), "zmp_violation": zmp_v, "momentum_violation": mom_v,
            "violations": violations, "metrics": metrics, "finite": finite, "feasible": bool(feasible)}


def reference_evaluation(problem: Problem) -> dict:
    """``evaluate(problem, problem.q_ref)``, computed once per Problem and kept on it."""
    cached = problem.__dict__.get("_reference_evaluation")
    if cached is None:
        cached = evaluate(problem, problem.q_ref)
        problem.__dict__["_reference_evaluation"] = cached
    return cached
