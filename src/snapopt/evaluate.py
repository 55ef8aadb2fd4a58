"""The one evaluator: every reported figure is recomputed here from the final trajectory."""
from __future__ import annotations

import math

import numpy as np

from . import physics
from .problem import Problem

LIMIT_TOL = 1e-9  # rad


def criteria(p: Problem, x, z) -> dict:
    """ZMP, F_z, -M_y, h_C,y and the two violations on the interior samples, from positions [K+1, N].

    ZMP violation in m (where F_z <= 0: ``unloaded_violation``); momentum violation in the
    band's units (|h_n| - band, h_n = h_C,y / scale).
    """
    zmp, Fz, mMy = physics.zmp_trajectory(x, z, p.w, p.dt)
    h = physics.momentum_trajectory(x, z, p.w, p.dt)
    zv = np.maximum(np.maximum(p.zmp_lower[1:-1] - zmp, zmp - p.zmp_upper[1:-1]), 0.0)
    zv = np.where(Fz > 0, zv, unloaded_violation(p, Fz, mMy))
    hv = np.maximum(np.abs(h / p.scale) - p.band_n, 0.0)
    return {"zmp": zmp, "Fz": Fz, "minus_My": mMy, "h": h, "zmp_violation": zv, "momentum_violation": hv}


def evaluate(problem: Problem, q: np.ndarray) -> dict:
    """Recompute positions, ZMP, h_n and every metric of trajectory ``q`` [K+1, n].

    ZMP and h are NaN at samples 0 and K, where they are not defined (JSON null).
    ``feasible`` is True only when every criterion holds within tolerance and all is finite.
    """
    p = problem
    q = np.asarray(q, dtype=float)
    K = p.K
    x, z = p.positions(q)            # world frame, rooted at each sample's stance foot
    ax, az = p.task_ankle(q)
    ankle = np.hstack([ax, az])
    pitch_err = (np.abs(p.task_pitch(q) - p.pitch_ref) if p.pitch_ref is not None
                 else np.zeros(K + 1))
    c = criteria(p, x, z)
    zmp, fz, h = (np.concatenate([[np.nan], c[k], [np.nan]]) for k in ("zmp", "Fz", "h"))
    hn = h / p.scale
    xc, zc = physics.center_of_mass(x, z, p.w)
    inner = slice(1, K)
    zmp_v, mom_v = c["zmp_violation"], c["momentum_violation"]
    ankle_err = np.linalg.norm(ankle - p.ankle_ref, axis=1)
    lim_v = np.maximum.reduce([p.limits[:, 0] - q, q - p.limits[:, 1], np.zeros_like(q)])
    acc = (q[2:] - 2 * q[1:-1] + q[:-2]) / p.dt**2
    finite = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(zmp[inner])) and np.all(np.isfinite(fz[inner]))
                  and np.all(np.isfinite(h[inner])) and np.all(fz[inner] > 0))
    metrics = {
        "max_zmp_violation_m": _max(zmp_v),
        "max_momentum_violation": _max(mom_v),
        "rms_deviation_deg": math.degrees(float(np.sqrt(np.mean((q - p.q_ref) ** 2)))),
        "max_swing_ankle_error_m": _max(ankle_err),
        "max_foot_pitch_error_rad": _max(pitch_err),
        "max_limit_violation_deg": math.degrees(_max(lim_v)),
        "objective": p.objective(q) if np.all(np.isfinite(q)) else math.inf,
        "rms_joint_acceleration_rad_s2": float(np.sqrt(np.mean(acc**2))),
        "max_abs_momentum": _max(np.abs(hn[inner])),
        "min_normal_force_N": float(np.min(fz[inner])) if np.all(np.isfinite(fz[inner])) else -math.inf,
    }
    feasible = (finite and metrics["max_zmp_violation_m"] <= p.zmp_tol
                and metrics["max_momentum_violation"] <= p.momentum_tol
                and metrics["max_swing_ankle_error_m"] <= p.ankle_tol + 1e-9
                and metrics["max_foot_pitch_error_rad"] <= p.pitch_tol + 1e-12
                and metrics["max_limit_violation_deg"] <= math.degrees(LIMIT_TOL))
    return {"q": q, "x": x, "z": z, "ankle": ankle, "zmp": zmp, "fz": fz, "h": h, "hn": hn,
            "cm": np.hstack([xc, zc]), "zmp_violation": zmp_v, "momentum_violation": mom_v,
            "metrics": metrics, "finite": finite, "feasible": bool(feasible)}


def unloaded_violation(p: Problem, Fz, minus_My):
    """ZMP violation [m] where F_z <= 0 (the foot is pulled, the ZMP ratio means nothing).

    The moment-form violation of eqs. (4)-(6), max(lo F_z + M_y, -M_y - hi F_z), divided by
    the static weight M g: positive whenever F_z < 0, since then hi F_z < lo F_z.
    """
    lo, hi = p.zmp_lower[1:-1], p.zmp_upper[1:-1]
    v = np.maximum(lo * Fz - minus_My, minus_My - hi * Fz) / (p.w.sum() * physics.G)
    return np.maximum(v, 1e-3)


def _max(a) -> float:
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return 0.0
    if not np.all(np.isfinite(a)):
        return math.inf
    return float(np.max(a))
