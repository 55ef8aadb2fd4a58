"""Named constraint blocks: what a feasible trajectory satisfies, each criterion defined once.

A block knows its rows per interior sample (the scaled rows the NLP and the QP impose,
``rows(c)``, plain arithmetic that runs on numpy arrays and on CasADi symbols alike), their
bounds, and how far a sample is from satisfying it in the evaluator's units
(``violation(p, R)`` from the rows ``R`` [samples, rows]); its ``tolerance(p)`` is the
evaluator's. The quantities come from physics.py (F_z and -M_y of eq. 2 and eq. 12 with
the central differences of eq. 19, h_C,y of eq. 27 minus r_C x p_C, the swing ankle).

The evaluator, the Formulation (its constraint vector g, block after block per sample), the
QP's criteria and the iterative stop test all read these blocks; ``verdict`` is the one
function that decides feasibility from the blocks' largest violations.
"""
from __future__ import annotations

import math

import numpy as np

from . import physics

BIG = 1e19          # a bound at or beyond this is infinite (CasADi/Ipopt convention)
FZ_MIN = 0.01       # contact row: F_z >= 1 % of the static weight M g (eq. 2)
ANKLE_BOX_MM = 0.5  # swing-ankle rows: a box of ±0.5 mm per axis keeps the Euclidean error < 1 mm
PITCH_BOX_MRAD = 0.5  # a walk's sole-pitch row: the task foot's sole within ±0.5 mrad of its pitch
LIMIT_TOL = 1e-9    # rad, joint limits
UNLOADED_MIN = 1e-3  # the smallest violation reported where F_z <= 0 (the ZMP is then meaningless)


class Block:
    """One named constraint: ``rows`` per sample with bounds ``lower``/``upper`` (scaled
    units), the evaluator's ``metric`` and the factor ``metric_scale`` from the violation's
    unit to the metric's."""

    name = ""
    rows = 0
    lower: tuple = ()
    upper: tuple = ()
    unit = ""
    metric = ""
    metric_scale = 1.0

    def g(self, c: dict) -> list:
        """The block's scaled rows for the quantities and parameters ``c`` (numpy or CasADi)."""
        raise NotImplementedError

    def violation(self, p, R: np.ndarray) -> np.ndarray:
        """Per sample, how far from satisfied (>= 0, in ``unit``), from the rows R [m, rows]."""
        raise NotImplementedError

    def tolerance(self, p) -> float:
        raise NotImplementedError

    def measure(self, p, c: dict) -> np.ndarray:
        """violation(p, rows of c) for numpy quantities ``c``: what the evaluator reports."""
        with np.errstate(divide="ignore", invalid="ignore"):
            R = np.stack([np.asarray(r, float) for r in self.g(c)], axis=-1)
            return self.violation(p, R)

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r}, rows={self.rows})"


class ZmpBound(Block):
    """-L1 < x_ZMP < L2 (eq. 8) in moment form (eqs. 4-6, no division by F_z), scaled by M g to
    metres: (-M_y - lo F_z)/(M g) >= 0 and (hi F_z + M_y)/(M g) >= 0. Their sum is
    (hi - lo) F_z/(M g), so the ZMP's distance outside [lo, hi] is the most negative row
    times (hi - lo)/sum where F_z > 0; where F_z <= 0 it is the moment-form violation itself
    (at least UNLOADED_MIN): the foot would have to pull."""

    name, rows, unit, metric = "zmp", 2, "m", "max_zmp_violation_m"
    lower, upper = (0.0, 0.0), (BIG, BIG)

    def g(self, c):
        return [(c["minus_My"] - c["zmp_lower"] * c["Fz"]) / c["Mg"],
                (c["zmp_upper"] * c["Fz"] - c["minus_My"]) / c["Mg"]]

    def violation(self, p, R):
        lo_row, hi_row = R[..., 0], R[..., 1]
        s = lo_row + hi_row
        worst = np.maximum(-lo_row, -hi_row)
        width = np.broadcast_to(np.asarray(p.zmp_upper[1:-1] - p.zmp_lower[1:-1], float), s.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            loaded = np.maximum(worst, 0.0) * width / s
        return np.where(s > 0, loaded, np.maximum(worst, UNLOADED_MIN))

    def tolerance(self, p):
        return p.zmp_tol


class MomentumBand(Block):
    """|h_C,y| <= b (§3.3), as h_C,y / b in [-1, 1]; the violation in the band's units
    (h_n = h_C,y / scale for a normalised band)."""

    name, rows, unit, metric = "momentum", 1, "band units", "max_momentum_violation"
    lower, upper = (-1.0,), (1.0,)

    def g(self, c):
        return [c["h"] / c["band"]]

    def violation(self, p, R):
        return np.maximum(np.abs(R[..., 0]) - 1.0, 0.0) * p.band_n

    def tolerance(self, p):
        return p.momentum_tol


class SwingPath(Block):
    """The swing ankle on its reference path: (ankle - ankle_ref) in mm, a box of
    ±ANKLE_BOX_MM per axis; the violation is the Euclidean error in m."""

    name, rows, unit, metric = "swing_ankle", 2, "m", "max_swing_ankle_error_m"
    lower, upper = (-ANKLE_BOX_MM, -ANKLE_BOX_MM), (ANKLE_BOX_MM, ANKLE_BOX_MM)

    def g(self, c):
        return [(c["ankle_x"] - c["ankle_ref_x"]) * 1000.0, (c["ankle_z"] - c["ankle_ref_z"]) * 1000.0]

    def violation(self, p, R):
        return np.hypot(R[..., 0], R[..., 1]) / 1000.0

    def tolerance(self, p):
        return p.ankle_tol + 1e-9


class SolePitch(Block):
    """A walk's task foot (the one that is not the root) at its sole pitch: (pitch -
    pitch_ref) in mrad within ±PITCH_BOX_MRAD, so a foot on the ground is flat and a swinging
    one leaves and lands flat (Problem.pitch_ref); the violation is |pitch - pitch_ref| in rad.
    Only a walk (a motion with contacts) has this row."""

    name, rows, unit, metric = "pitch", 1, "rad", "max_foot_pitch_error_rad"
    lower, upper = (-PITCH_BOX_MRAD,), (PITCH_BOX_MRAD,)

    def g(self, c):
        return [(c["pitch"] - c["pitch_ref"]) * 1000.0]

    def violation(self, p, R):
        return np.abs(R[..., 0]) / 1000.0

    def tolerance(self, p):
        return p.pitch_tol + 1e-12


class Contact(Block):
    """The stance foot presses on the ground. The program asks F_z/(M g) >= FZ_MIN: the two
    ZMP rows alone only add up to (hi - lo) F_z >= 0, which an unloaded foot (F_z -> 0)
    satisfies for any ZMP window. The evaluator requires F_z > 0: the violation (in units of
    M g) is 0 where F_z > 0, else -F_z/(M g) and at least UNLOADED_MIN."""

    name, rows, unit, metric = "contact", 1, "M g", ""
    lower, upper = (FZ_MIN,), (BIG,)

    def g(self, c):
        return [c["Fz"] / c["Mg"]]

    def violation(self, p, R):
        r = R[..., 0]
        return np.where(r > 0, 0.0, np.maximum(-r, UNLOADED_MIN))

    def tolerance(self, p):
        return 0.0


class JointLimits(Block):
    """Every joint inside its per-sample bounds [q_lower, q_upper] (the model's limits, or a
    fixed posture where Problem.fix_samples set lower = upper): bounds on the variables, not
    rows of g; the violation is in rad (the metric in degrees)."""

    name, rows, unit, metric = "limits", 0, "rad", "max_limit_violation_deg"
    metric_scale = 180.0 / math.pi

    def g(self, c):
        return []

    def bounds(self, p):
        """Lower and upper bound of every sample's angles, [K+1, n] each."""
        return p.q_lower, p.q_upper

    def violation_of(self, p, q: np.ndarray) -> np.ndarray:
        """Per sample of ``q`` [K+1, n]: the largest distance beyond its bounds, rad."""
        lo, hi = self.bounds(p)
        return np.max(np.maximum.reduce([lo - q, q - hi, np.zeros_like(q)]), axis=-1)

    def violation(self, p, R):
        raise TypeError("JointLimits has no rows: use violation_of(p, q)")

    def tolerance(self, p):
        return LIMIT_TOL


ZMP, MOMENTUM, SWING, CONTACT, LIMITS = ZmpBound(), MomentumBand(), SwingPath(), Contact(), JointLimits()
PITCH = SolePitch()
BLOCKS = (ZMP, MOMENTUM, SWING, CONTACT, LIMITS)              # single support
WALK_BLOCKS = (ZMP, MOMENTUM, SWING, CONTACT, PITCH, LIMITS)  # a walk: the sole pitch besides
G_BLOCKS = tuple(b for b in BLOCKS if b.rows)      # the rows of g, in this order per sample
WALK_G_BLOCKS = tuple(b for b in WALK_BLOCKS if b.rows)
BY_NAME = {b.name: b for b in WALK_BLOCKS}


def is_walk(p) -> bool:
    """Whether problem ``p`` is a walk (its motion has contacts): then the pitch row is imposed."""
    return bool(getattr(p, "contacts", None))


def blocks_of(p) -> tuple:
    """The blocks problem ``p`` is judged by (WALK_BLOCKS for a walk, else BLOCKS)."""
    return WALK_BLOCKS if is_walk(p) else BLOCKS


def g_blocks(walk: bool) -> tuple:
    """The blocks with rows in g, in their order per sample."""
    return WALK_G_BLOCKS if walk else G_BLOCKS


def parameters(p, Fz, minus_My, h, ankle_x=None, ankle_z=None, interior=True, pitch=None) -> dict:
    """The quantities and parameters the blocks read, on the interior samples of ``p`` (numpy);
    ``pitch``: the task foot's sole pitch (a walk)."""
    s = slice(1, -1) if interior else slice(None)
    c = {"Fz": Fz, "minus_My": minus_My, "h": h, "zmp_lower": p.zmp_lower[s], "zmp_upper": p.zmp_upper[s],
         "band": p.band, "Mg": float(p.w.sum()) * physics.G,
         "ankle_ref_x": p.ankle_ref[s, 0], "ankle_ref_z": p.ankle_ref[s, 1]}
    if ankle_x is not None:
        c.update(ankle_x=ankle_x, ankle_z=ankle_z)
    if pitch is not None and getattr(p, "pitch_ref", None) is not None:
        c.update(pitch=pitch, pitch_ref=p.pitch_ref[s])
    return c


def verdict(p, maxima: dict, factor: float = 1.0, names=None) -> bool:
    """True when every block in ``names`` (default all of ``blocks_of(p)``) has its largest
    violation ``maxima[name]`` within ``factor`` times its tolerance (NaN fails). The one
    feasibility test."""
    for name in names or [b.name for b in blocks_of(p)]:
        v = maxima[name]
        if not v <= factor * BY_NAME[name].tolerance(p):
            return False
    return True


def shortfalls(p, maxima: dict) -> list[str]:
    """The blocks whose violation exceeds the tolerance, in words."""
    out = []
    for b in WALK_BLOCKS:
        v = maxima.get(b.name)
        if v is None or v <= b.tolerance(p):
            continue
        if b is ZMP:
            out.append(f"ZMP {v * 1000:.3g} mm outside the foot")
        elif b is MOMENTUM:
            out.append(f"|h_n| {v:.3g} beyond the band")
        elif b is SWING:
            out.append(f"swing ankle {v * 1000:.3g} mm off its path (tolerance {p.ankle_tol * 1000:g} mm)")
        elif b is CONTACT:
            out.append("the vertical ground force F_z <= 0 at some sample")
        elif b is PITCH:
            out.append(f"a foot's sole {v * 1000:.3g} mrad off its pitch (tolerance {p.pitch_tol * 1000:g} mrad)")
        else:
            out.append(f"a joint {math.degrees(v):.3g} deg beyond its limit")
    return out or ["non-finite values"]


def offsets(walk: bool = False) -> dict:
    """Row offset of each block of g within one sample's rows."""
    out, o = {}, 0
    for b in g_blocks(walk):
        out[b.name] = o
        o += b.rows
    return out


def ng_per(walk: bool = False) -> int:
    """Rows of g per interior sample (6; 7 in a walk)."""
    return sum(b.rows for b in g_blocks(walk))


NG_PER = ng_per(False)
OFFSETS = offsets(False)


def split_rows(g: np.ndarray, walk: bool = False) -> dict:
    """The constraint vector g [(K-1) * ng_per(walk)] as block name -> rows [K-1, block rows]."""
    G = np.asarray(g, float).reshape(-1, ng_per(walk))
    off = offsets(walk)
    return {b.name: G[:, off[b.name]:off[b.name] + b.rows] for b in g_blocks(walk)}


def violations_from_g(p, g) -> dict:
    """Block name -> largest violation (evaluator's units) of the constraint vector g; limits
    are not in g and are left out."""
    R = split_rows(g, is_walk(p))
    with np.errstate(divide="ignore", invalid="ignore"):
        return {name: largest(BY_NAME[name].violation(p, rows)) for name, rows in R.items()}


def largest(a) -> float:
    """The largest value of ``a`` (0.0 when empty, inf when any is not finite)."""
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return 0.0
    if not np.all(np.isfinite(a)):
        return math.inf
    return float(np.max(a))
