"""A solution.json read back for an independent check, and its multibody in MuJoCo.

What ``snapopt verify`` (verify.py) and its forward simulation (simulate.py) share: the
trajectory and the model table as the file holds them (``read``), the MuJoCo model built
from that table (``Multibody``, snapopt/mjcf.py; never snapopt's kinematics), and the
record of one check (``_check``).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError

SIM_EXTRA = "pip install 'snapopt[sim]'"


def require_mujoco():
    """The mujoco module, or InputError with the one line saying what to install."""
    try:
        import mujoco
    except ImportError:
        raise InputError(f"snapopt verify needs MuJoCo, which is not installed: {SIM_EXTRA}") from None
    return mujoco


# ---------------------------------------------------------------- reading the file

@dataclass
class Trajectory:
    """What verify reads from a solution.json (SI units, rad)."""

    path: Path
    model: object           # snapopt.model.Model parsed from the file's model table
    joints: list
    t: np.ndarray           # [K+1] s
    q: np.ndarray           # [K+1, n] rad: the final q, or q_ref with reference=True
    gravity: float
    zmp: np.ndarray         # [K+1] m, NaN at the end samples
    lower: np.ndarray
    upper: np.ndarray
    h: np.ndarray           # [K+1] kg m^2/s h_C,y, NaN at the end samples
    scale: float            # h_n = h / scale
    band: float
    band_kind: str
    solver: str
    reference: bool

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    @property
    def zmp_tol(self) -> float:       # the evaluator's tolerances (docs/formats.md)
        return min(1e-4, 0.01 * (self.model.heel + self.model.toe))

    @property
    def momentum_tol(self) -> float:
        return min(1e-4, 0.01 * self.band)


def _array(path, d, dotted: str, shape=None, nullable=False) -> np.ndarray:
    cur = d
    for key in dotted.split("."):
        if not isinstance(cur, dict) or key not in cur:
            raise InputError(f"{path}: missing required field {dotted!r}")
        cur = cur[key]
    try:
        a = np.array([math.nan if v is None else v for v in cur] if nullable and isinstance(cur, list) else cur,
                     dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{path}: {dotted}: expected an array of numbers") from None
    if shape is not None and a.shape != shape:
        raise InputError(f"{path}: {dotted}: expected shape {list(shape)}, got {list(a.shape)}")
    if not nullable and not np.all(np.isfinite(a)):
        raise InputError(f"{path}: {dotted}: non-finite value")
    return a


def read(path, reference: bool = False) -> Trajectory:
    """Read and check the fields verify needs; InputError names the file and the field."""
    from .model import model_from_dict
    path = Path(path)
    if path.is_dir():
        path = path / "solution.json"
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise InputError(f"{path}: cannot read solution: {e.strerror or e}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: not a solution.json: not JSON text ({e})") from None
    if not isinstance(d, dict) or d.get("schema") not in ("snapopt.solution/1", "snapopt.solution/2"):
        raise InputError(f"{path}: schema: expected 'snapopt.solution/2' (or 'snapopt.solution/1')")
    if not isinstance(d.get("model"), dict):
        raise InputError(f"{path}: missing required field 'model'")
    model = model_from_dict(d["model"], source=f"{path}:model")   # parsing and validation only
    joints = d.get("joints")
    if not isinstance(joints, list) or sorted(map(str, joints)) != sorted(model.joints):
        raise InputError(f"{path}: joints: expected the model's joints {model.joints}, got {joints!r}")
    if model.feet:
        # single support: the other foot's own ankle joint ([[feet]]) turns a massless sole and
        # is not part of the multibody; the model without [[feet]] has the same masses and links
        model = model_from_dict({k: v for k, v in d["model"].items() if k != "feet"}, source=f"{path}:model")
    stance = d.get("stance")
    if isinstance(stance, list) and len(set(map(str, stance))) > 1:
        # the multibody's base is held at O, the one stance ankle: a walk's root switch is not modelled
        raise InputError(f"{path}: stance: verify checks single support only; this walk stands on "
                         f"{', '.join(sorted(set(map(str, stance))))} in turn")
    t = _array(path, d, "time")
    K = len(t) - 1
    if K < 2 or not np.all(np.diff(t) > 0) or np.ptp(np.diff(t)) > 1e-9 * max(1.0, t[-1]):
        raise InputError(f"{path}: time: expected at least 3 equally spaced, increasing sample times")
    n = len(joints)
    key = "q_ref" if reference else "q"
    q = _array(path, d, key, (K + 1, n))
    block = d.get("initial") if reference else d
    where = "initial." if reference else ""
    if not isinstance(block, dict):
        raise InputError(f"{path}: missing required field 'initial'")
    zmp = _array(path, block, "zmp.x", (K + 1,), nullable=True)
    h = _array(path, block, "momentum.h_cy", (K + 1,), nullable=True)
    for name, a in ((f"{where}zmp.x", zmp), (f"{where}momentum.h_cy", h)):
        if not np.all(np.isfinite(a[1:-1])):
            raise InputError(f"{path}: {name}: null or non-finite at an interior sample")
    lower = _array(path, d, "zmp.lower", (K + 1,))
    upper = _array(path, d, "zmp.upper", (K + 1,))
    g = d.get("gravity")
    if not isinstance(g, (int, float)) or isinstance(g, bool) or not g > 0:
        raise InputError(f"{path}: gravity: expected a positive number (m/s^2), got {g!r}")
    mom = d.get("momentum") or {}
    scale, band = mom.get("scale"), mom.get("band")
    for name, v in (("momentum.scale", scale), ("momentum.band", band)):
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0:
            raise InputError(f"{path}: {name}: expected a positive number, got {v!r}")
    # the columns of q follow ``joints``; reorder to the model's joint order
    order = [joints.index(j) for j in model.joints]
    return Trajectory(path=path, model=model, joints=list(model.joints), t=t, q=q[:, order],
                      gravity=float(g), zmp=zmp, lower=lower, upper=upper, h=h, scale=float(scale),
                      band=float(band), band_kind=str((d.get("motion") or {}).get("band_kind", "normalized")),
                      solver=str(d.get("solver", "?")), reference=reference)


# ---------------------------------------------------------------- MuJoCo multibody

class Multibody:
    """The inverse-dynamics model of a Trajectory's model table in MuJoCo (planar base at O)."""

    def __init__(self, model, gravity: float):
        from . import mjcf
        self.mj, self.m = mjcf.load(model, gravity)
        self.d = self.mj.MjData(self.m)
        self.g = gravity
        self.qadr = np.array([self.m.joint(j).qposadr[0] for j in model.joints])
        self.vadr = np.array([self.m.joint(j).dofadr[0] for j in model.joints])
        self.base = self.m.body("base").id
        self.link_ids = np.array([self.m.body("link:" + l.name).id for l in model.links])
        names = [l.name for l in model.links]
        self.parent = np.array([names.index(l.parent) if l.parent != "ground" else -1 for l in model.links])
        self.jointed = np.array([i for i, l in enumerate(model.links) if l.joint])

    def _state(self, q, qd=None, qa=None):
        d = self.d
        d.qpos[:] = 0.0
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        d.qpos[self.qadr] = q
        if qd is not None:
            d.qvel[self.vadr] = qd
        if qa is not None:
            d.qacc[self.vadr] = qa

    def wrench(self, q, qd, qa):
        """Ground wrench on the robot at O, (F_x, F_z, M_y) in N, N, N m, the base held fixed."""
        self._state(q, qd, qa)
        self.mj.mj_inverse(self.m, self.d)
        f = self.d.qfrc_inverse[:3].copy()
        f[1] -= self.m.body_mass[self.base] * self.g   # the base's own (tiny) weight, at O
        return f

    def zmp(self, q, qd, qa) -> float:
        """ZMP x on z = 0 [m]: where the ground wrench has no moment about y, -M_y / F_z."""
        fx, fz, my = self.wrench(q, qd, qa)
        return -my / fz if fz > 0 else math.nan

    def momentum(self, q, qd) -> float:
        """h_C,y [kg m^2/s]: angular momentum about the CM of everything above the base."""
        self._state(q, qd)
        self.mj.mj_forward(self.m, self.d)
        self.mj.mj_subtreeVel(self.m, self.d)
        return float(self.d.subtree_angmom[self.base][1])

    def directions(self, q) -> np.ndarray:
        """Absolute link directions [L] (rad, from up, positive forward) from MuJoCo's frames."""
        self._state(q)
        self.mj.mj_kinematics(self.m, self.d)
        R = self.d.xmat[self.link_ids].reshape(-1, 3, 3)
        return np.arctan2(R[:, 0, 2], R[:, 2, 2])

    def matched_rates(self, q, dt):
        """Joint rates and accelerations [K+1, n] (interior rows) that give every link's unit
        vector e = (sin phi, cos phi) the central-difference acceleration of eq. (19)."""
        phi = np.unwrap(np.array([self.directions(qk) for qk in q]), axis=0)
        e = np.stack([np.sin(phi), np.cos(phi)], -1)                   # [K+1, L, 2]
        a = (e[2:] - 2 * e[1:-1] + e[:-2]) / dt**2
        ei = e[1:-1]
        eperp = np.stack([ei[..., 1], -ei[..., 0]], -1)                # de/dphi
        phidd = np.sum(a * eperp, -1)
        # e . (e+ + e- - 2e) = cos(d+) + cos(d-) - 2 <= 0: the square root is real
        phid = np.sqrt(np.maximum(-np.sum(a * ei, -1), 0.0)) * np.sign(phi[2:] - phi[:-2])

        def joint(v):   # a jointed link's rate minus its parent's
            par = self.parent[self.jointed]
            return v[:, self.jointed] - np.where(par >= 0, v[:, np.maximum(par, 0)], 0.0)

        K1 = len(q)
        qd, qa = np.zeros((K1, len(self.jointed))), np.zeros((K1, len(self.jointed)))
        qd[1:-1], qa[1:-1] = joint(phid), joint(phidd)
        return qd, qa


# ---------------------------------------------------------------- checks

def _worst(diff, t) -> dict:
    k = int(np.nanargmax(np.abs(diff)))
    return {"max": float(np.abs(diff[k])), "t_s": float(t[k]), "sample": k}


def _check(name, value, tol, unit, what, **extra) -> dict:
    return {"name": name, "what": what, "value": float(value), "tolerance": float(tol), "unit": unit,
            "passed": bool(value <= tol), **extra}
