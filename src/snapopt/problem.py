"""The Problem every backend solves: time grid, reference, bounds, band, task, limits."""
from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator, make_interp_spline

from . import physics, rooting, supports
from .errors import InputError
from .model import Model, load_model
from .motion import MAX_SAMPLES, Motion, load_motion

ZMP_TOL = 1e-4       # m
MOMENTUM_TOL = 1e-4  # in the band's units (h_n for a normalised band)
ANKLE_TOL = 1e-3     # m, swing-ankle path
PITCH_TOL = 1e-3     # rad, a foot's sole pitch off its task (flat on the ground) in a walk
GROUND_TOL = 1e-3    # m, how far below z = 0 the reference swing ankle may dip
SMOOTHNESS = 1e-6    # s^4, default lambda of the objective


class GroundWarning(UserWarning):
    """The reference swing ankle dips below the ground (z < 0) by more than GROUND_TOL."""


class ImpulseWarning(UserWarning):
    """The reference's angular-momentum impulse |sum_k h^k dt| exceeds band x duration: no
    correction that holds the end postures can bring h_C,y inside the band without a jolt."""
class FootprintWarning(UserWarning):
    """A fixed end posture (first or last snapshot) holds a foot on the ground off its footprint."""


class SampleTimeWarning(UserWarning):
    """The sample time asked for does not divide the duration; the one used is said."""


def check_sample_time(dt, duration: float, field: str = "sample_time", what: str = "") -> float:
    """A sample time [s] for a motion of ``duration`` s: finite, > 0, <= duration, and at most
    MAX_SAMPLES samples. InputError naming ``field`` otherwise. Returns it as a float."""
    if isinstance(dt, (bool, str, bytes)):
        raise InputError(f"{field}: expected a number of seconds, got {dt!r}")
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise InputError(f"{field}: expected a number, got {dt!r}") from None
    if not math.isfinite(dt) or dt <= 0:
        raise InputError(f"{field}: must be a finite number > 0, got {dt:g}")
    if dt > duration:
        raise InputError(f"{field}: {dt:g} s is larger than the duration {duration:g} s{what}")
    if round(duration / dt) < 2:
        raise InputError(f"{field}: {dt:g} s gives fewer than 2 intervals over the duration {duration:g} s{what} "
                         f"(the criteria need an interior sample); use at most {duration / 2:g} s")
    if duration / dt > MAX_SAMPLES:
        raise InputError(f"{field}: {dt:g} s over {duration:g} s gives {duration / dt:.3g} samples; "
                         f"at most {MAX_SAMPLES} are allowed")
    return dt


def snapshot_angles(motion: Motion, model: Model) -> np.ndarray:
    """The snapshots' angles [S, n] rad in the model's joint order. A foot's own ankle joint
    left out of a snapshot is the angle that puts that sole flat with the model's root foot
    on the ground (docs/formats.md)."""
    joints = model.joints
    ys = np.array([[s.angles.get(j, 0.0) for j in joints] for s in motion.snapshots], dtype=float)
    for f, foot in enumerate(model.feet):
        if foot.root:
            continue
        j = joints.index(foot.joint)
        gap = np.array([foot.joint not in s.angles for s in motion.snapshots])
        if gap.any():
            ys[gap, j] = rooting.flat_angle(model, ys[gap], f)
    return ys


def interpolate(motion: Motion, joints, t: np.ndarray) -> np.ndarray:
    """The snapshots splined in joint space (scipy.interpolate), sampled at ``t``: [len(t), n] rad.

    ``joints``: the model (whose snapshot_angles are splined) or a list of joint names that
    every snapshot gives."""
    ts = np.array([s.t for s in motion.snapshots])
    if isinstance(joints, Model):
        ys = snapshot_angles(motion, joints)
    else:
        ys = np.array([[s.angles[j] for j in joints] for s in motion.snapshots])
    if motion.interpolation == "pchip":
        f = PchipInterpolator(ts, ys, axis=0)
    elif motion.interpolation == "linear" or len(ts) == 2:
        f = make_interp_spline(ts, ys, k=1, axis=0)
    else:
        f = CubicSpline(ts, ys, axis=0, bc_type="not-a-knot")
    return f(t)


class Problem:
    """A model and a motion turned into arrays on one time grid of K+1 samples.

    Attributes (units): ``t`` [K+1] s; ``dt`` s; ``q_ref`` [K+1, n] rad; ``zmp_lower``,
    ``zmp_upper`` [K+1] m (constant -L1, L2 in single support); ``band`` on |h_C,y| in
    kg·m²/s and ``scale`` (M·H·V, or 1 for an absolute band) so that h_n = h_C,y/scale;
    ``ankle_ref`` [K+1, 2] m, the swing-ankle path to keep; ``limits`` [n, 2] rad;
    ``q_lower``, ``q_upper`` [K+1, n] rad, the bounds of every sample (the model's limits at
    every sample unless ``fix_samples`` fixed some: lower = upper = the posture); ``q_start``,
    ``q_end`` the fixed end postures; ``weights`` [n] and ``smoothness`` (lambda, s^4) of the
    objective.
    """

    def __init__(self, model: Model | str, motion: Motion | str, sample_time: float | None = None,
                 weights=None, smoothness: float = SMOOTHNESS, *, sample_time_name: str = "sample_time"):
        self.model = load_model(model)
        self.motion = load_motion(motion)
        self.motion.check_against(self.model)
        m = self.motion
        # checked here too: a Motion made in code (or changed with dataclasses.replace) has not
        # been through the file's validation
        # ``sample_time_name`` is how the caller's user wrote an override (the CLI: --sample-time)
        where = f"{m.source}: sample_time" if sample_time is None else sample_time_name
        dt = check_sample_time(m.sample_time if sample_time is None else sample_time, m.duration,
                               where, f" of motion {m.name!r}")
        self.K = int(round(m.duration / dt))
        self.dt = m.duration / self.K
        self.warnings: list[str] = []
        if abs(self.dt - dt) > 1e-9 * dt:
            # K = round(duration / sample_time) intervals of equal length: say so when that
            # is not the sample time asked for (a warning: the run goes on).
            self._warn(f"{where}: {dt:g} s does not divide the duration {m.duration:g} s of motion {m.name!r}; "
                       f"using {self.dt:.6g} s (K = {self.K})", SampleTimeWarning)
        self.t = np.linspace(0.0, m.duration, self.K + 1)
        self.joints = self.model.joints
        self.q_ref = interpolate(m, self.model, self.t)
        self.limits = self.model.limits
        self.q_ref = np.clip(self.q_ref, self.limits[:, 0], self.limits[:, 1])
        self.q_start, self.q_end = self.q_ref[0].copy(), self.q_ref[-1].copy()
        self.q_lower = np.tile(self.limits[:, 0], (self.K + 1, 1))
        self.q_upper = np.tile(self.limits[:, 1], (self.K + 1, 1))
        self.kin = self.model.kinematics()
        self.w = self.model.mass_vector
        # kinematics rooted at each foot (rooting.py); rooted(model, 0) is the model's own
        self.kins = [rooting.rooted(self.model, f) for f in range(max(1, len(self.model.feet)))]
        self._root_of_kin = {id(k): f for f, k in enumerate(self.kins)}
        self.root = np.zeros(self.K + 1, dtype=int)     # the foot the kinematics stand on, per sample
        self.origin = np.zeros((self.K + 1, 2))          # its footprint's ankle (x, z), world frame
        self.contacts = m.contacts(self.model)
        self.pitch_ref = None                            # [K+1] rad: the task foot's sole pitch (walks)
        # the two optional terms of the ZMP and h_C,y (physics.py): None / 0 = point masses at the ground
        self.spin = physics.spin_weights(self.kin, self.model.inertia_vector)
        self.ankle_height = self.model.ankle_height
        if self.contacts:
            if self.spin is not None:
                # the spin terms need each link's absolute angle, which a walk's root switch
                # changes; the rooted kinematics carry point masses only
                raise InputError(f"{self.model.source}: masses.inertia: a walk (contacts in "
                                 f"{m.source}) needs point masses (inertia = 0)")
            # a walk's positions are in the world frame, z = 0 the floor: the ZMP's moment is
            # already about the ground (each footprint's origin carries its ankle height)
            self.ankle_height = 0.0
            self._walk_arrays()
            az = self.ankle_ref[:, 1:2] - self.model.feet[0].ankle_height
        else:
            self.zmp_lower = np.full(self.K + 1, -self.model.heel)
            self.zmp_upper = np.full(self.K + 1, self.model.toe)
            ax, az = physics.ankle_position(self.kin, self.q_ref)
            self.ankle_ref = np.hstack([ax, az])
        low = int(np.argmin(az[:, 0]))
        if az[low, 0] < -GROUND_TOL:
            # A warning, not an error (docs/formats.md): the path is still a valid task, and
            # perturbed motions (bench families) must stay solvable.
            msg = (f"{m.source}: snapshots: the interpolated swing ankle goes below the ground "
                   f"(z = {az[low, 0] * 1000:.1f} mm at t = {self.t[low]:.3f} s)")
            self._warn(msg, GroundWarning)
        if m.band_kind == "normalized":
            if m.height == "cm":
                x, z = physics.mass_positions(self.kin, self.q_ref)
                H = float(np.mean(physics.center_of_mass(x, z, self.w)[1]))
            else:
                H = self.model.H
            self.height = H
            self.scale = self.model.total_mass * H * m.V
        else:
            self.height = self.model.H
            self.scale = 1.0
        self.band_n = m.band                   # in reported units (h_n or kg m^2/s)
        self.band = m.band * self.scale        # kg m^2/s on h_C,y
        self.impulse_n, self.ill_posed = self._impulse()
        if self.ill_posed:
            unit = "s" if m.band_kind == "normalized" else "kg m^2"
            self._warn(f"{m.source}: snapshots: the reference's momentum impulse |sum h_n dt| = {abs(self.impulse_n):.3g} "
                       f"{unit} exceeds band x duration = {self.band_n * m.duration:.3g} {unit}: with the end postures "
                       f"fixed, a correction of the masses' x alone (the paper's scheme) barely changes it, so h_n cannot "
                       f"stay inside the band without an impulsive start or large vertical motion (ill-posed)", ImpulseWarning)
        # feasibility tolerances: 1e-4 (m, band units), or 1 % of a smaller foot or band
        self.zmp_tol = min(ZMP_TOL, 0.01 * (self.model.heel + self.model.toe))
        self.momentum_tol = min(MOMENTUM_TOL, 0.01 * self.band_n)
        self.ankle_tol = ANKLE_TOL
        self.pitch_tol = PITCH_TOL
        self.weights = np.ones(len(self.joints)) if weights is None else np.asarray(weights, float)
        if (self.weights.shape != (len(self.joints),) or not np.all(np.isfinite(self.weights))
                or np.any(self.weights < 0)):
            raise InputError(f"weights: expected {len(self.joints)} finite numbers >= 0 (one per joint)")
        self.smoothness = float(smoothness)
        if not math.isfinite(self.smoothness) or self.smoothness < 0:
            raise InputError(f"smoothness: must be a finite number >= 0 (s^4), got {smoothness!r}")

    def _impulse(self) -> tuple[float, bool]:
        """The reference's impulse sum_{k=0}^{K-1} h_n^k dt (forward differences, eq. 37) and
        whether it exceeds band x duration, the most that h_n inside the band can carry.

        With z held and x^0, x^K fixed, sum_k delta h^k dt = -sum_i m_i sum_k delta x_i^k
        (zeta_i^{k+1} - zeta_i^{k-1}), zeta = z - z_C: an x-only correction moves the
        impulse only through the slow change of the masses' heights about the CM.
        """
        x, z = self.positions(self.q_ref)      # world frame (each sample rooted in a walk)
        h = physics.cm_momentum(x[:-1], x[1:], z[:-1], z[1:], self.w, self.dt)[:, 0]
        impulse = float(np.sum(h) * self.dt / self.scale)
        return impulse, abs(impulse) > self.band_n * self.motion.duration
    def _walk_arrays(self) -> None:
        """Per-sample arrays of a walk from its contact list (supports.Plan): the root foot and
        its footprint, the ZMP bounds in the world frame, and the task of the other foot
        (``ankle_ref`` [K+1, 2] m and ``pitch_ref`` [K+1] rad): on the ground, its footprint
        and a flat sole; swinging, its reference path (the reference posture rooted at the
        stance footprint) blended to leave and land on its footprints flat."""
        feet = self.model.feet
        plan = supports.Plan.build(self.contacts, self.model, self.t)
        self.plan = plan
        k = np.arange(self.K + 1)
        self.root = plan.root.copy()
        h = np.array([f.ankle_height for f in feet])
        self.origin = np.stack([plan.footprint[k, self.root], h[self.root]], axis=1)
        self.zmp_lower, self.zmp_upper = plan.zmp_lower.copy(), plan.zmp_upper.copy()
        other = 1 - self.root
        target = np.zeros((self.K + 1, 3))
        for g, foot in enumerate(feet):
            mine = other == g
            if not np.any(mine):
                continue
            ax, az = self.foot_ankle(self.q_ref, g)
            ref = np.concatenate([np.hstack([ax, az]), self.foot_pitch(self.q_ref, g)[:, None]], axis=1)
            path = supports.swing_blend(self.t, self.contacts, foot.name, ref,
                                        lambda c, hg=foot.ankle_height: np.array([c.x, hg, 0.0]))
            on = mine & plan.contact[:, g]
            path[on] = np.stack([plan.footprint[on, g], np.full(on.sum(), foot.ankle_height),
                                 np.zeros(on.sum())], axis=1)
            target[mine] = path[mine]
        # The end postures are fixed (the first and last snapshots): there the task is what
        # they give, and a contact foot they hold off its footprint is said in a warning.
        ax, az = self.task_ankle(self.q_ref)
        ends = [0, self.K]
        have = np.concatenate([np.hstack([ax, az]), self.task_pitch(self.q_ref)[:, None]], axis=1)
        for k in ends:
            off = float(np.hypot(*(have[k, :2] - target[k, :2])))
            tilt = abs(float(have[k, 2] - target[k, 2]))
            if off > ANKLE_TOL or tilt > PITCH_TOL:
                foot = feet[int(other[k])].name
                self._warn(f"{self.motion.source}: snapshots: the {'first' if k == 0 else 'last'} snapshot holds "
                           f"foot {foot!r} {off * 1000:.1f} mm from its footprint (sole pitch {tilt * 1000:.1f} mrad); "
                           "the end postures stay fixed, so the walk cannot be feasible", FootprintWarning)
            target[k] = have[k]
        self.ankle_ref = target[:, :2].copy()
        self.pitch_ref = target[:, 2].copy()

    # ---- world-frame kinematics with the per-sample root (rooting.py) ----
    def _by_root(self, q, fn, with_root=False):
        """fn(kin, q_rows) (with_root: fn(kin, q_rows, root)) evaluated with each sample's
        rooted kinematics; q [K+1, n] or the interior samples [K-1, n]."""
        if with_root:
            return self._by_root(q, lambda kin, qq: fn(kin, qq, self._root_of_kin[id(kin)]))
        q = np.asarray(q, float)
        roots = self.root if len(q) == self.K + 1 else self.root[1:-1]
        if len(self.kins) == 1 or np.all(roots == roots[0]):
            return fn(self.kins[int(roots[0]) if len(roots) else 0], q)
        parts = {f: fn(self.kins[f], q[roots == f]) for f in np.unique(roots)}
        first = next(iter(parts.values()))
        outs = []
        for i in range(len(first)):
            a = np.zeros((len(q),) + first[i].shape[1:])
            for f, v in parts.items():
                a[roots == f] = v[i]
            outs.append(a)
        return tuple(outs)

    def _origin_of(self, q):
        return self.origin if len(q) == self.K + 1 else self.origin[1:-1]

    def positions(self, q):
        """Point-mass positions (x, z) [.., N] in the world frame (x forward, z up, z = 0 the floor)."""
        x, z = self._by_root(q, physics.mass_positions)
        o = self._origin_of(q)
        return x + o[:, :1], z + o[:, 1:]

    def task_ankle(self, q):
        """The task foot's ankle (x, z) [.., 1] in the world frame: the swing ankle in single
        support (the foot that is not the root in a walk)."""
        x, z = self._by_root(q, physics.ankle_position)
        o = self._origin_of(q)
        return x + o[:, :1], z + o[:, 1:]

    def task_pitch(self, q):
        """Sole pitch [..] (rad) of the task foot (the one that is not the root)."""
        return self._pitch(q, lambda f: 1 - f)

    def foot_pitch(self, q, g: int):
        """Sole pitch [..] (rad, 0 flat, + toe down) of foot ``g`` (model.feet order)."""
        return self._pitch(q, lambda f: g)

    def _pitch(self, q, which):
        q = np.asarray(q, float)
        roots = self.root if len(q) == self.K + 1 else self.root[1:-1]
        out = np.zeros(len(q))
        for f in np.unique(roots):
            sel = roots == f
            out[sel] = rooting.pitch(self.model, q[sel], which(int(f)), int(f))
        return out

    def foot_ankle(self, q, g: int):
        """Ankle (x, z) [.., 1] of foot ``g`` in the world frame, whichever foot is the root."""
        rows = rooting.foot_rows(self.model)
        x, z = self._by_root(q, lambda kin, qq, f: physics.points(
            kin, qq, (rows[g].row - rows[f].row)[None, :]), with_root=True)
        o = self._origin_of(q)
        return x + o[:, :1], z + o[:, 1:]

    def link_ends(self, q):
        """Each link's proximal and distal ends (x0, z0, x1, z1) [K+1, L] in the world frame."""
        def ends(kin, qq):
            a = physics.points(kin, qq, kin.prox)
            b = physics.points(kin, qq, kin.dist)
            return a[0], a[1], b[0], b[1]
        x0, z0, x1, z1 = self._by_root(q, ends)
        o = self._origin_of(q)
        return x0 + o[:, :1], z0 + o[:, 1:], x1 + o[:, :1], z1 + o[:, 1:]

    def _warn(self, msg: str, category) -> None:
        """Keep ``msg`` in ``warnings`` (and so in solution.json) and issue it."""
        self.warnings.append(msg)
        warnings.warn(msg, category, stacklevel=3)

    def fix_samples(self, samples, postures) -> None:
        """Fix the samples ``samples`` (indices into ``t``) to ``postures`` [len(samples), n] rad
        through the per-sample bounds (q_lower = q_upper = the posture).

        Samples 0 and K are fixed by the formulation at q_ref[0] and q_ref[K]; fixing one of
        them here also sets that row of q_ref (the objective does not weigh the end samples'
        deviation). A posture outside the model's limits is an InputError.
        """
        idx = np.atleast_1d(np.asarray(samples))
        if idx.dtype.kind not in "iu" or idx.ndim != 1:
            raise InputError(f"fix_samples: samples: expected integer sample indices, got {samples!r}")
        post = np.asarray(postures, dtype=float).reshape(len(idx), -1) if len(idx) else np.zeros((0, self.n))
        if post.shape != (len(idx), self.n):
            raise InputError(f"fix_samples: postures: expected [{len(idx)}, {self.n}] angles, got {post.shape}")
        for i, k in enumerate(idx):
            if not 0 <= k <= self.K:
                raise InputError(f"fix_samples: samples: {k} is not in 0..{self.K}")
            if not np.all(np.isfinite(post[i])):
                raise InputError(f"fix_samples: postures: non-finite angle at sample {k}")
            lo, hi = self.limits[:, 0], self.limits[:, 1]
            bad = np.flatnonzero((post[i] < lo - 1e-12) | (post[i] > hi + 1e-12))
            if bad.size:
                j = bad[0]
                raise InputError(f"fix_samples: postures: joint {self.joints[j]} at sample {k} is "
                                 f"{math.degrees(post[i, j]):.3f} deg, outside its limits "
                                 f"[{math.degrees(lo[j]):g}, {math.degrees(hi[j]):g}] deg")
        post = np.clip(post, self.limits[:, 0], self.limits[:, 1])
        self.q_lower[idx] = post
        self.q_upper[idx] = post
        for i, k in enumerate(idx):
            if k in (0, self.K):
                self.q_ref[k] = post[i]
        self.q_start, self.q_end = self.q_ref[0].copy(), self.q_ref[-1].copy()

    @property
    def fixed(self) -> np.ndarray:
        """[K+1, n] bool: the joint angles that the bounds fix (q_lower == q_upper)."""
        return self.q_lower == self.q_upper

    @property
    def n(self) -> int:
        return len(self.joints)

    @property
    def shape_key(self) -> tuple:
        """What fixes the shape of a built solver: the model, K, the weights and whether it is
        a walk (whose roots, footprints and bounds are parameters)."""
        return (repr(self.model.to_dict()), self.K, tuple(self.weights), self.smoothness, bool(self.contacts))

    def objective(self, q: np.ndarray) -> float:
        """sum_k ||W(q^k - q_ref^k)||^2 + lambda sum_k ||(q^{k+1} - 2q^k + q^{k-1})/dt^2||^2, k = 1..K-1."""
        return physics.tracking_objective(q[:-2], q[1:-1], q[2:], self.q_ref[1:-1], self.weights,
                                          self.smoothness, self.dt)

    def __repr__(self) -> str:
        return (f"Problem(model={self.model.name!r}, motion={self.motion.name!r}, K={self.K}, "
                f"dt={self.dt:g} s, n={self.n})")
