"""A motion: snapshots (desired postures) in time, plus the sampling and the momentum band."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from . import rooting, supports as supports_
from .errors import InputError, Problems, did_you_mean, kind
from .tomlio import as_written_degrees, read_toml, resolve

_MOTION_KEYS = ("name", "model", "description", "duration", "sample_time", "V", "band",
                "band_absolute", "height", "interpolation", "snapshots", "contacts", "steps")
_SNAP_KEYS = ("t", "angles")
INTERPOLATIONS = ("cubic", "pchip", "linear")
HEIGHTS = ("stature", "cm")
MAX_SAMPLES = 100_000  # K = duration / sample_time at most


@dataclass(frozen=True)
class Snapshot:
    """A desired posture at time ``t`` (s); ``angles`` maps joint name to angle in rad.

    ``degrees`` keeps the numbers as a file wrote them (joint name -> degrees), so that a saved
    definition holds ``14.76`` and not its radians round trip ``14.760000000000002``.
    """

    t: float
    angles: dict
    degrees: dict | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Motion:
    """A motion file, validated.

    duration, sample_time: s. V: walking speed in m/s (0 for a motion that is not a walk).
    band: the |h_C,y| band; dimensionless h_n when ``band_kind == "normalized"``
    (default 0.02), kg·m²/s when ``"absolute"``. height: which H normalises h_n,
    the model's stature or the mean CM height of the reference.
    """

    name: str
    duration: float
    snapshots: tuple[Snapshot, ...]
    sample_time: float = 0.01
    V: float = 0.0
    band: float = 0.02
    band_kind: str = "normalized"
    height: str = "stature"
    interpolation: str = "cubic"
    model: str | None = None
    description: str | None = None
    supports: tuple = ()     # supports.Contact list, or the [steps] short form (supports.py)
    source: str = "<dict>"
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    def to_dict(self) -> dict:
        """The motion as a motion-file table (angles in degrees); ``motion_from_dict`` reads it back."""
        d = {"name": self.name, "duration": self.duration, "sample_time": self.sample_time,
             "V": self.V, "height": self.height, "interpolation": self.interpolation,
             "band_absolute" if self.band_kind == "absolute" else "band": self.band,
             "snapshots": [{"t": s.t, "angles": {k: as_written_degrees(v, (s.degrees or {}).get(k))
                                                 for k, v in s.angles.items()}}
                           for s in self.snapshots]}
        if self.model:
            d["model"] = self.model
        if self.description:
            d["description"] = self.description
        if self.supports and isinstance(self.supports[0], supports_.Contact):
            d["contacts"] = [{"foot": c.foot, "x": c.x, "from": c.t_from, "to": c.t_to} for c in self.supports]
        elif self.supports:
            st = self.supports[0]
            d["steps"] = {"first": st.first, "lengths": list(st.lengths), "single": st.single,
                          "double": st.double, "start": st.start, "x": st.x}
        return d

    def check_against(self, model) -> None:
        """Check that the snapshots name exactly the model's joints, inside their limits, and
        that the supports (if any) are a valid contact list for the model's feet."""
        pr = Problems(self.source)
        _check_snapshots(pr, list(enumerate(self.snapshots)), model)
        pr.raise_if_any()
        self.contacts(model)

    def contacts(self, model) -> tuple:
        """The contact list (supports.Contact, the short form expanded) for ``model``, validated;
        () when the motion gives no supports."""
        if not self.supports:
            return ()
        if not model.feet:
            field = "contacts" if isinstance(self.supports[0], supports_.Contact) else "steps"
            raise InputError(f"{self.source}: {field}: model {model.name!r} declares no [[feet]]: "
                             "a walk needs a model with two feet")
        try:
            contacts = supports_.expand(self.supports, [f.name for f in model.feet], self.duration)
        except InputError as e:
            raise InputError(f"{self.source}: {e}") from None
        supports_.check(contacts, model, self.duration, self.source,
                        supports_.reach(model, rooting.foot_rows(model)))
        return contacts


def _check_snapshots(pr: Problems, snaps, model) -> None:
    """Each snapshot (index in the file, Snapshot) names every joint of ``model``, inside its limits."""
    joints = model.joints
    lim = dict(zip(joints, model.limits))
    for i, s in snaps:
        w = f"snapshots[{i}].angles"
        for k, v in s.angles.items():
            if k not in lim:
                pr.add(f"{w}.{k}", f"unknown joint: model {model.name!r} has no joint {k!r}"
                       f"{did_you_mean(k, joints)}")
            else:
                lo, hi = lim[k]
                if not lo - 1e-12 <= v <= hi + 1e-12:
                    pr.add(f"{w}.{k}", f"{math.degrees(v):g} deg is outside the joint limits "
                           f"[{math.degrees(lo):g}, {math.degrees(hi):g}] of model {model.name!r}")
        # a foot's own ankle joint may be left out: it then keeps that sole flat (problem.py)
        missing = [j for j in model.link_joints if j not in s.angles]
        if missing:
            pr.add(w, f"missing joint{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                   f"(every snapshot gives every joint of model {model.name!r})")


def load_motion(name_or_path: str | Path) -> Motion:
    """Load a bundled motion by name (``"walk"``) or a motion TOML file."""
    if isinstance(name_or_path, Motion):
        return name_or_path
    path = resolve(name_or_path, "motions")
    return motion_from_dict(read_toml(path), source=str(path))


def motion_from_dict(data: dict, source: str = "<dict>", model=None) -> Motion:
    """Validate a parsed motion table; raise InputError listing every problem.

    With ``model`` (a Model), the snapshots are also checked against its joints and limits
    (as ``Motion.check_against`` does), so that one error lists every problem.
    """
    pr = Problems(source)
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a table at top level, got {kind(data)}")
    if "snapshots" not in data and ("links" in data or "masses" in data):
        raise InputError(f"{source}: this looks like a model file (it has links/masses), "
                         "not a motion file")
    pr.unknown_keys(data, _MOTION_KEYS, "")
    name = pr.string(data, "name", "")
    description = pr.string(data, "description", "", required=False)
    model_name = pr.string(data, "model", "", required=False)
    duration = pr.number(data, "duration", "", positive=True)
    dt = pr.number(data, "sample_time", "", required=False, default=0.01, positive=True)
    if dt is not None and duration is not None:
        if dt > duration:
            pr.add("sample_time", f"{dt:g} s is larger than the duration {duration:g} s")
        elif round(duration / dt) < 2:
            pr.add("sample_time", f"{dt:g} s gives fewer than 2 intervals over the duration {duration:g} s "
                   f"(the criteria need an interior sample); use at most {duration / 2:g} s")
        elif duration / dt > MAX_SAMPLES:
            pr.add("sample_time", f"{dt:g} s over {duration:g} s gives {duration / dt:.3g} samples; "
                   f"at most {MAX_SAMPLES} are allowed")
    V = pr.number(data, "V", "", required=False, default=0.0, nonneg=True)
    interp = pr.string(data, "interpolation", "", required=False, default="cubic", choices=INTERPOLATIONS)
    height = pr.string(data, "height", "", required=False, default="stature", choices=HEIGHTS)
    if "band" in data and "band_absolute" in data:
        pr.add("band", "give either band (normalised) or band_absolute (kg m^2/s), not both")
    if "band_absolute" in data:
        band, kind_ = pr.number(data, "band_absolute", "", positive=True), "absolute"
    else:
        band, kind_ = pr.number(data, "band", "", required=False, default=0.02, positive=True), "normalized"
        if V is not None and V <= 0:
            pr.add("V", ("missing: " if "V" not in data else "") +
                   "a normalised band needs a walking speed V > 0 (h_n = h_C/(M*H*V)); "
                   "give V in m/s, or band_absolute in kg m^2/s")
    snaps: list[tuple[int, Snapshot]] = []
    raw_snaps = pr.tables(data, "snapshots")
    if isinstance(data.get("snapshots"), (list, tuple)) and len(data["snapshots"]) < 2:
        pr.add("snapshots", f"need at least 2 snapshots, got {len(data['snapshots'])}")
    prev = None
    times_ok = bool(raw_snaps) and duration is not None
    for i, s in raw_snaps:
        w = f"snapshots[{i}]"
        pr.unknown_keys(s, _SNAP_KEYS, w)
        t = pr.number(s, "t", w)
        if t is None:
            times_ok = False
        else:
            if duration is not None and not 0.0 <= t <= duration + 1e-12:
                pr.add(f"{w}.t", f"{t:g} s lies outside [0, duration = {duration:g} s]")
                times_ok = False
            if prev is not None and t <= prev:
                pr.add(f"{w}.t", f"times must be strictly increasing ({t:g} s after {prev:g} s)")
                times_ok = False
            prev = t
        ang = pr.table(s, "angles", w, what="[snapshots.angles] of joint angles in degrees")
        if ang is None:
            continue
        angles, degrees = {}, {}
        for k in ang:
            v = pr.number(ang, k, f"{w}.angles")
            if v is not None:
                angles[k] = math.radians(v)
                degrees[k] = v
        if t is not None and len(angles) == len(ang):
            snaps.append((i, Snapshot(t, angles, degrees)))
    if times_ok and len(raw_snaps) >= 2:
        ts = [s[1].get("t") for s in raw_snaps]
        if abs(ts[0]) > 1e-9 or abs(ts[-1] - duration) > 1e-9:
            pr.add("snapshots", f"the first snapshot must be at t = 0 and the last at t = duration "
                   f"({duration:g} s); got {ts[0]:g} s and {ts[-1]:g} s")
    sup = supports_.parse(pr, data, duration) or ()
    if model is not None:
        _check_snapshots(pr, snaps, model)
    pr.raise_if_any()
    return Motion(name=name, duration=duration, snapshots=tuple(s for _, s in snaps), sample_time=dt,
                  V=V, band=band, band_kind=kind_, height=height, interpolation=interp,
                  model=model_name, description=description, supports=tuple(sup), source=source, raw=data)
