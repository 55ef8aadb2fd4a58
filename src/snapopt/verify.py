"""``snapopt verify``: an independent physics check of a solution.json, in MuJoCo.

The multibody comes from the file's ``model`` table only (snapopt/mjcf.py), never from
snapopt's kinematics. Three groups of checks, each with a stated tolerance:

1. **Inverse dynamics on the samples.** ``mj_inverse`` with the planar base at O fixed
   (zero base velocity and acceleration) gives the ground's wrench on the robot at O,
   (F_x, F_z, M_y); the ZMP on the ground plane z = 0 is where that wrench has no moment
   about y, ``x = -M_y / F_z`` (the form of eq. 7). It is compared with the file's ZMP
   - with *matched rates*: joint rates and accelerations such that every link's direction
     unit vector e = (sin phi, cos phi) has exactly the acceleration of snapopt's central
     difference, eq. (19) (phi'' = a . e_perp, phi'^2 = -a . e, per link), so that every
     point mass, a fixed combination of the e's, has exactly snapopt's acceleration;
   - with joint-space central differences (q' = (q+ - q-)/2dt, q'' = (q+ - 2q + q-)/dt^2),
     what a user without snapopt's scheme would feed.
   The CM angular momentum about y (``mj_subtreeVel``, the base's subtree) is compared with
   the file's h_C,y: snapopt's forward difference of eq. (37) makes h^k the midpoint value
   (r x dr is the same for r^k, r^k+1 or their mean), so MuJoCo is evaluated at the
   midpoint state q = (q^k + q^k+1)/2, q' = (q^k+1 - q^k)/dt; the value at t_k itself
   is reported too (first-order off).
2. **Between the samples.** A playback (snapopt/playback.py: by default snapopt's
   documented one, or the not-a-knot spline) at ``rate`` Hz, its derivatives fed to
   ``mj_inverse`` and ``mj_subtreeVel``; the ZMP and h_n excursions
   beyond the bounds on [t_1, t_K-1], where the criteria are imposed (the two end
   intervals are reported apart).
3. **Forward simulation** (``simulate=True``, snapopt/simulate.py).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError

SIM_EXTRA = "pip install 'snapopt[sim]'"
ZMP_MATCHED_TOL = 1e-6       # m
ZMP_CENTRAL_TOL = 1e-3       # m
DENSE_ZMP_TOL = 1e-3         # m beyond the foot on the dense grid
DENSE_MOMENTUM_FRACTION = 0.05   # of the band, beyond the band on the dense grid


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


def inverse_dynamics(tr: Trajectory, mb: Multibody) -> tuple[list, dict]:
    """Checks of group 1 and the series for the figures."""
    t, q, dt, K = tr.t, tr.q, tr.dt, len(tr.t) - 1
    qd_m, qa_m = mb.matched_rates(q, dt)
    z_m = np.full(K + 1, math.nan)
    z_c = np.full(K + 1, math.nan)
    h_mid = np.full(K + 1, math.nan)
    h_at = np.full(K + 1, math.nan)
    for k in range(1, K):
        z_m[k] = mb.zmp(q[k], qd_m[k], qa_m[k])
        z_c[k] = mb.zmp(q[k], (q[k + 1] - q[k - 1]) / (2 * dt), (q[k + 1] - 2 * q[k] + q[k - 1]) / dt**2)
        rate = (q[k + 1] - q[k]) / dt
        h_mid[k] = mb.momentum((q[k] + q[k + 1]) / 2, rate)
        h_at[k] = mb.momentum(q[k], rate)
    inner = slice(1, K)
    ti = t[inner]
    wm, wc = _worst(z_m[inner] - tr.zmp[inner], ti), _worst(z_c[inner] - tr.zmp[inner], ti)
    hm = _worst((h_mid[inner] - tr.h[inner]) / tr.scale, ti)
    ha = _worst((h_at[inner] - tr.h[inner]) / tr.scale, ti)
    lo, hi = tr.lower[inner], tr.upper[inner]
    out_z = np.maximum(np.maximum(lo - z_m[inner], z_m[inner] - hi), 0.0)
    out_z = np.where(np.isfinite(out_z), out_z, math.inf)
    out_h = np.maximum(np.abs(h_mid[inner] / tr.scale) - tr.band, 0.0)
    hunit = "1 (h_C,y / scale)" if tr.band_kind == "normalized" else "kg m^2/s"
    checks = [
        _check("zmp_matched_rates", wm["max"], ZMP_MATCHED_TOL, "m",
               "largest ZMP difference MuJoCo - file on the samples, matched rates", t_s=wm["t_s"]),
        _check("zmp_central_differences", wc["max"], ZMP_CENTRAL_TOL, "m",
               "largest ZMP difference MuJoCo - file on the samples, joint central differences", t_s=wc["t_s"]),
        _check("momentum_midpoint", hm["max"], tr.momentum_tol, hunit,
               "largest h difference MuJoCo - file / scale, MuJoCo at the midpoint state (h^k is the midpoint value)",
               t_s=hm["t_s"]),
        _check("zmp_on_samples", float(np.max(out_z)), tr.zmp_tol, "m",
               "MuJoCo's ZMP (matched rates) beyond the foot on the interior samples",
               t_s=float(ti[int(np.argmax(out_z))])),
        _check("momentum_on_samples", float(np.max(out_h)), tr.momentum_tol, hunit,
               "MuJoCo's h_n (midpoint state) beyond the band on the interior samples",
               t_s=float(ti[int(np.argmax(out_h))])),
    ]
    info = {"momentum_at_sample_time": {**ha, "note": "h from MuJoCo at t_k with the forward-difference rate, "
                                        "against the file's h^k: first-order off, for comparison"}}
    series = {"t": t, "zmp_matched": z_m, "zmp_central": z_c, "h_mid": h_mid}
    return checks, {"info": info, "series": series}


def dense(tr: Trajectory, mb: Multibody, rate: float, kind: str = "snapopt") -> tuple[list, dict]:
    """Checks of group 2: the playback ``kind`` (snapopt/playback.py) at ``rate`` Hz."""
    from .playback import resample
    ts, q, qd, qa = resample(tr.t, tr.q, rate, kind)
    z = np.array([mb.zmp(*s) for s in zip(q, qd, qa)])
    h = np.array([mb.momentum(a, b) for a, b in zip(q, qd)])
    lo, hi = np.interp(ts, tr.t, tr.lower), np.interp(ts, tr.t, tr.upper)
    out_z = np.maximum(np.maximum(lo - z, z - hi), 0.0)
    out_z = np.where(np.isfinite(out_z), out_z, math.inf)   # F_z <= 0: the foot lifts
    out_h = np.maximum(np.abs(h / tr.scale) - tr.band, 0.0)
    inner = (ts >= tr.t[1] - 1e-12) & (ts <= tr.t[-2] + 1e-12)
    ends = ~inner
    hunit = "1 (h_C,y / scale)" if tr.band_kind == "normalized" else "kg m^2/s"

    def at(mask, v):
        k = int(np.argmax(np.where(mask, v, -1.0)))
        return float(v[k]), float(ts[k]), float(z[k]), float(h[k] / tr.scale)

    vz, tz, zz, _ = at(inner, out_z)
    vh, th, _, hh = at(inner, out_h)
    how = f"{kind} playback at {rate:g} Hz, t_1..t_K-1"
    checks = [
        _check("dense_zmp", vz, DENSE_ZMP_TOL, "m", f"ZMP beyond the foot between the samples ({how})",
               t_s=tz, zmp_m=zz, playback=kind),
        _check("dense_momentum", vh, DENSE_MOMENTUM_FRACTION * tr.band, hunit,
               f"h_n beyond the band between the samples ({how})", t_s=th, h_n=hh, playback=kind),
    ]
    ez = at(ends, out_z) if ends.any() else (0.0, 0.0, 0.0, 0.0)
    info = {"playback": kind, "rate_hz": rate, "points": int(len(ts)),
            "end_intervals": {"note": "[t_0, t_1] and [t_K-1, t_K], where snapopt imposes nothing",
                              "max_zmp_excursion_m": ez[0], "t_s": ez[1]}}
    return checks, {"info": info, "series": {"t": ts, "zmp": z, "hn": h / tr.scale, "lower": lo, "upper": hi}}


def run(path, rate: float = 1000.0, simulate: bool = False, reference: bool = False,
        playback: str = "snapopt") -> dict:
    """Every check on one solution.json; the report (a JSON-ready dict) with ``passed``.

    ``playback`` chooses the interpolation between the samples for the dense-grid checks and
    the simulation (snapopt/playback.py); the other playback's excursions are reported too.
    """
    from .playback import PLAYBACKS, velocity_jumps
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise InputError(f"--rate: expected a positive number of Hz, got {rate!r}")
    if playback not in PLAYBACKS:
        raise InputError(f"--playback: expected one of {', '.join(PLAYBACKS)}, got {playback!r}")
    tr = read(path, reference=reference)
    if rate * tr.dt < 1:
        raise InputError(f"--rate: {rate:g} Hz is coarser than the samples ({1 / tr.dt:g} Hz)")
    require_mujoco()
    mb = Multibody(tr.model, tr.gravity)
    id_checks, id_out = inverse_dynamics(tr, mb)
    dn_checks, dn_out = dense(tr, mb, rate, playback)
    other = next(k for k in PLAYBACKS if k != playback)
    oc, _ = dense(tr, mb, rate, other)
    dn_out["info"]["other_playback"] = {c["name"]: {k: c[k] for k in ("value", "tolerance", "unit", "t_s", "passed")}
                                        | {"playback": other} for c in oc}
    jumps = velocity_jumps(tr.t, tr.q)
    kj = np.unravel_index(int(np.argmax(jumps)), jumps.shape)
    dn_out["info"]["snapopt_playback_velocity_jump"] = {
        "max_rad_s": float(jumps[kj]), "t_s": float(tr.t[kj[0] + 1]), "joint": tr.joints[kj[1]],
        "note": "the snapopt playback's joint rate jumps at the samples by dt (2 a_k - a_k-1 - a_k+1) / 6"}
    report = {"schema": "snapopt.verify/1", "solution": str(tr.path), "solver": tr.solver,
              "trajectory": "q_ref (interpolated, unadapted)" if reference else "q (the solver's answer)",
              "model": tr.model.name, "samples": len(tr.t), "sample_time_s": tr.dt,
              "checks": id_checks + dn_checks,
              "inverse_dynamics": id_out["info"], "between_samples": dn_out["info"]}
    series = {"id": id_out["series"], "dense": dn_out["series"]}
    if simulate:
        from .simulate import simulate as sim
        sim_checks, sim_info, sim_series = sim(tr, rate, playback)
        report["checks"] += sim_checks
        report["simulation"] = sim_info
        series["sim"] = sim_series
    failed = [c["name"] for c in report["checks"] if not c["passed"]]
    report["passed"] = not failed
    report["failed"] = failed
    report["_series"] = series
    return report


# ---------------------------------------------------------------- report files

def _fmt(v, unit):
    if unit == "m":
        return f"{v * 1000:.3g} mm"
    if unit == "deg":
        return f"{v:.3g} deg"
    return f"{v:.3g}"


def markdown(report: dict) -> str:
    lines = [f"# snapopt verify: {report['solution']}", "",
             f"Solver {report['solver']}, model {report['model']}, {report['trajectory']}, "
             f"{report['samples']} samples every {report['sample_time_s'] * 1000:g} ms.", "",
             f"**{'PASSED' if report['passed'] else 'FAILED'}**"
             + ("" if report["passed"] else f": {', '.join(report['failed'])}"), "",
             "| check | value | tolerance | where (t) | result | what |", "|---|---:|---:|---:|---|---|"]
    for c in report["checks"]:
        where = f"{c['t_s']:.3f} s" if "t_s" in c else ""
        lines.append(f"| {c['name']} | {_fmt(c['value'], c['unit'])} | {_fmt(c['tolerance'], c['unit'])} | "
                     f"{where} | {'ok' if c['passed'] else '**FAIL**'} | {c['what']} |")
    m = report["inverse_dynamics"]["momentum_at_sample_time"]
    bs = report["between_samples"]
    lines += ["", "Between the samples with the other playback (reported, not a check of this run):", ""]
    for name, c in bs["other_playback"].items():
        lines.append(f"- {name} ({c['playback']} playback): {_fmt(c['value'], c['unit'])} "
                     f"(tolerance {_fmt(c['tolerance'], c['unit'])}, at t = {c['t_s']:.3f} s)")
    j = bs["snapopt_playback_velocity_jump"]
    lines += ["", "Notes:", "",
              f"- the snapopt playback's joint rates jump at the samples by up to {j['max_rad_s']:.3g} rad/s "
              f"({j['joint']}, t = {j['t_s']:.3f} s)"]
    lines += [f"- h from MuJoCo at t_k (not the midpoint) differs from the file by up to {m['max']:.3g} "
              f"(at t = {m['t_s']:.3f} s): snapopt's h^k is the midpoint value.",
              f"- End intervals (nothing is imposed there): ZMP up to "
              f"{report['between_samples']['end_intervals']['max_zmp_excursion_m'] * 1000:.3g} mm beyond the foot."]
    if "simulation" in report:
        s = report["simulation"]
        lines += [f"- Simulation: {s['summary']}"]
    for f in report.get("files", []):
        lines.append(f"- wrote {f}")
    return "\n".join(lines) + "\n"


def summary(report: dict) -> str:
    """A few lines for the terminal: the verdict and, for every failed check, why."""
    lines = [f"verify {report['solution']} ({report['solver']}, {report['trajectory']}): "
             + ("every check within its tolerance" if report["passed"] else f"{len(report['failed'])} check(s) fail")]
    for c in report["checks"]:
        if not c["passed"]:
            where = f" at t = {c['t_s']:.3f} s" if "t_s" in c else ""
            lines.append(f"  FAIL {c['name']}: {_fmt(c['value'], c['unit'])} > {_fmt(c['tolerance'], c['unit'])}"
                         f"{where} ({c['what']})")
    for name, c in report["between_samples"]["other_playback"].items():
        if not c["passed"]:
            lines.append(f"  note: with the {c['playback']} playback, {name} would be {_fmt(c['value'], c['unit'])} "
                         f"(at t = {c['t_s']:.3f} s; tolerance {_fmt(c['tolerance'], c['unit'])})")
    if "simulation" in report:
        lines.append(f"  simulation: {report['simulation']['summary']}")
    return "\n".join(lines)


def write(report: dict, out, stem: str = "verify") -> list[Path]:
    """verify.json and verify.md (and the figures) into ``out``, atomically."""
    from .atomic import atomic_write_text
    from .solution import jsonable
    out = Path(out)
    series = report.pop("_series", {})
    files = []
    if series:
        from .verify_plot import figures
        files += figures(report, series, out, stem)
    report["files"] = [f.name for f in files]
    files.append(atomic_write_text(out / f"{stem}.md", markdown(report)))
    files.insert(0, atomic_write_text(out / f"{stem}.json", json.dumps(jsonable(report), indent=1, allow_nan=False)))
    return files
