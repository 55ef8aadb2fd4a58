"""Supports as data: which foot is on the ground where and when (docs/formats.md, "Walks").

A motion file may give a contact list, ``[[contacts]]`` (foot, the world x of the
footprint's ankle, closed interval [from, to] in s; two feet in contact at once is double
support), or the short form ``[steps]`` (first foot, step lengths, single- and
double-support durations), which expands into the same list. ``parse`` reads either
(without the model); ``check`` validates a list against a model and the duration;
``Plan`` turns it into per-sample arrays on a time grid.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError, Problems, did_you_mean

_CONTACT_KEYS = ("foot", "x", "from", "to")
_STEP_KEYS = ("first", "lengths", "single", "double", "start", "x")
T_EPS = 1e-9  # s: a sample at an interval's end belongs to it (closed intervals)


@dataclass(frozen=True)
class Contact:
    """Foot ``foot`` flat on the floor with its ankle at world x = ``x`` (m) for t in [t_from, t_to] s."""

    foot: str
    x: float
    t_from: float
    t_to: float
    field: str = "contacts"   # where it came from in the motion file, for error messages

    def to_dict(self, ankle_height: float = 0.0) -> dict:
        return {"foot": self.foot, "x": self.x, "z": ankle_height, "from": self.t_from, "to": self.t_to}


def parse(pr: Problems, data: dict, duration) -> tuple[Contact, ...] | None:
    """The contact list of a motion table (None when it gives neither form)."""
    if "contacts" in data and "steps" in data:
        pr.add("steps", "give either [[contacts]] or [steps], not both")
        return None
    if "contacts" in data:
        return _contacts(pr, data)
    if "steps" in data:
        return _steps(pr, data, duration)
    return None


def _contacts(pr: Problems, data: dict) -> tuple[Contact, ...] | None:
    raw = pr.tables(data, "contacts")
    if isinstance(data.get("contacts"), (list, tuple)) and not data["contacts"]:
        pr.add("contacts", "need at least one contact")
    out, ok = [], True
    for i, t in raw:
        w = f"contacts[{i}]"
        pr.unknown_keys(t, _CONTACT_KEYS, w)
        foot = pr.string(t, "foot", w)
        x = pr.number(t, "x", w)
        a = pr.number(t, "from", w, nonneg=True)
        b = pr.number(t, "to", w, nonneg=True)
        if a is not None and b is not None and b < a:
            pr.add(f"{w}.to", f"{b:g} s is before from = {a:g} s (write the interval as [from, to])")
            b = None
        if None in (foot, x, a, b):
            ok = False
            continue
        out.append(Contact(foot, x, a, b, w))
    return tuple(out) if ok and out else None


def _steps(pr: Problems, data: dict, duration) -> tuple[Contact, ...] | None:
    """[steps]: both feet side by side at ``x`` (default 0) standing for ``start`` s (default
    ``double``), then step i: the stepping foot (``first``, then the two alternate) swings for
    ``single`` s and lands ``lengths[i]`` m ahead of the other foot's ankle, then ``double`` s of
    double support; after the last landing both stand until the end of the motion."""
    st = pr.table(data, "steps", "", what="[steps] with first, lengths, single, double")
    if st is None:
        return None
    pr.unknown_keys(st, _STEP_KEYS, "steps")
    first = pr.string(st, "first", "steps")
    single = pr.number(st, "single", "steps", positive=True)
    double = pr.number(st, "double", "steps", nonneg=True)
    start = pr.number(st, "start", "steps", required=False, default=double, nonneg=True)
    x0 = pr.number(st, "x", "steps", required=False, default=0.0)
    lengths = None
    if "lengths" not in st:
        pr.add("steps.lengths", "missing required field (a list of step lengths in m)")
    elif not isinstance(st["lengths"], (list, tuple)) or not st["lengths"]:
        pr.add("steps.lengths", f"expected a non-empty list of step lengths in m, got {st['lengths']!r}")
    else:
        lengths = [pr.value_number(v, f"steps.lengths[{i}]") for i, v in enumerate(st["lengths"])]
        if None in lengths:
            lengths = None
    if None in (first, single, double, start, x0, lengths, duration):
        return None
    end_of_steps = start + len(lengths) * single + (len(lengths) - 1) * double
    if end_of_steps > duration + T_EPS:
        pr.add("steps", f"the steps take {end_of_steps:g} s (start {start:g} + {len(lengths)} x single "
               f"{single:g} + {len(lengths) - 1} x double {double:g}), longer than the duration {duration:g} s")
        return None
    # the other foot's name is not known without the model: "<other>" until expand()
    return (_StepsPlan(first, tuple(lengths), single, double, start, x0),)


@dataclass(frozen=True)
class _StepsPlan:
    """The short form, kept until the model names the second foot (see ``expand``)."""

    first: str
    lengths: tuple
    single: float
    double: float
    start: float
    x: float


def expand(supports, feet: list[str], duration: float) -> tuple[Contact, ...]:
    """The contact list of ``supports`` (a parsed list, or the short form) for a model whose
    feet are ``feet``. InputError when the short form's first foot is not one of them."""
    if not supports or not isinstance(supports[0], _StepsPlan):
        return tuple(supports or ())
    s = supports[0]
    if s.first not in feet:
        raise InputError(f"steps.first: unknown foot {s.first!r}: the model's feet are "
                         f"{', '.join(feet)}{did_you_mean(s.first, feet)}")
    other = next(f for f in feet if f != s.first)
    pos = {s.first: s.x, other: s.x}
    since = {s.first: 0.0, other: 0.0}
    field = {s.first: "steps", other: "steps"}
    out = []
    t = s.start
    mover, stander = s.first, other
    for i, length in enumerate(s.lengths):
        out.append(Contact(mover, pos[mover], since[mover], t, field[mover]))   # lifts off at t
        land = t + s.single
        pos[mover] = pos[stander] + length
        since[mover] = land
        field[mover] = f"steps.lengths[{i}]"
        t = land + s.double
        mover, stander = stander, mover
    for f in (s.first, other):        # both stand from the last landing to the end
        out.append(Contact(f, pos[f], since[f], duration, field[f]))
    return tuple(sorted(out, key=lambda c: (c.t_from, c.foot)))


def reach(model, rows) -> float:
    """The longest ankle-to-ankle distance the legs allow, m: the sum of the link lengths the
    chain from one ankle to the other runs along (|row_l| length_l; rows from rooting)."""
    kin = model.kinematics()
    other = next(r for r in rows if np.any(r.row))
    return float(np.sum(np.abs(other.row) * kin.lengths))


def check(contacts: tuple[Contact, ...], model, duration: float, source: str, max_reach: float) -> None:
    """Validate a contact list: every foot a model foot, intervals in [0, duration], no two
    contacts of one foot overlapping, no footprint moving while on the ground, some foot
    on the ground at every time, and two footprints on the ground at once no farther apart
    than ``max_reach``. InputError (one line per problem, naming the field) otherwise."""
    pr = Problems(source)
    names = [f.name for f in model.feet]
    for c in contacts:
        if c.foot not in names:
            pr.add(f"{c.field}.foot", f"unknown foot {c.foot!r}: model {model.name!r} has feet "
                   f"{', '.join(names) or '(none: give the model [[feet]])'}{did_you_mean(c.foot, names)}")
        if c.t_to > duration + T_EPS:
            pr.add(f"{c.field}.to", f"{c.t_to:g} s is after the end of the motion ({duration:g} s)")
    pr.raise_if_any()
    for f in names:
        own = sorted((c for c in contacts if c.foot == f), key=lambda c: c.t_from)
        for a, b in zip(own, own[1:]):
            if b.t_from < a.t_to - T_EPS:
                pr.add(b.field, f"overlaps {a.field}, another contact of foot {f!r} "
                       f"([{a.t_from:g}, {a.t_to:g}] s and [{b.t_from:g}, {b.t_to:g}] s)")
            elif b.t_from <= a.t_to + T_EPS and abs(b.x - a.x) > 1e-12:
                pr.add(f"{b.field}.x", f"the footprint of foot {f!r} moves during its contact: from x = {a.x:g} m "
                       f"to {b.x:g} m at t = {b.t_from:g} s without lifting off (leave time to swing)")
    pr.raise_if_any()
    # coverage: the union of the closed intervals must be [0, duration]
    iv = sorted((c.t_from, c.t_to) for c in contacts)
    t = 0.0
    for a, b in iv:
        if a > t + T_EPS:
            break
        t = max(t, b)
    else:
        a = None
    if t < duration - T_EPS:
        gap_end = a if a is not None and a > t else duration
        pr.add("contacts" if contacts[0].field.startswith("contacts") else "steps",
               f"no foot is on the ground from {t:g} s to {gap_end:g} s (every time needs a contact)")
    for i, a in enumerate(contacts):
        for b in contacts[i + 1:]:
            if a.foot != b.foot and a.t_from <= b.t_to + T_EPS and b.t_from <= a.t_to + T_EPS \
                    and abs(a.x - b.x) > max_reach:
                late = b if b.t_from >= a.t_from else a
                early = a if late is b else b
                pr.add(f"{late.field}.x" if late.field.startswith("contacts") else late.field,
                       f"a step longer than the legs reach: foot {late.foot!r} at x = {late.x:g} m and "
                       f"foot {early.foot!r} at x = {early.x:g} m are {abs(a.x - b.x):.3g} m apart while "
                       f"both are on the ground; the legs reach {max_reach:.3g} m")
    pr.raise_if_any()


def smoothstep(s):
    """0 -> 1 with zero velocity and acceleration at both ends (quintic)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


@dataclass(frozen=True)
class Plan:
    """Per-sample support arrays on the time grid ``t`` [K+1] (foot index f in model.feet order).

    contact [K+1, F] bool; footprint [K+1, F] m (ankle x of the current contact, NaN while
    swinging); root [K+1] int, the foot the kinematics are rooted at (of the feet on the
    ground, the one whose contact lasts longest, ties to the earlier contact); zmp_lower,
    zmp_upper [K+1] m in the world frame (the stance foot in single support, the hull from
    the rear heel to the front toe in double support).
    """

    contacts: tuple[Contact, ...]
    contact: np.ndarray
    footprint: np.ndarray
    root: np.ndarray
    zmp_lower: np.ndarray
    zmp_upper: np.ndarray

    @staticmethod
    def build(contacts, model, t) -> "Plan":
        feet = list(model.feet)
        names = [f.name for f in feet]
        K1, F = len(t), len(feet)
        contact = np.zeros((K1, F), bool)
        fp = np.full((K1, F), np.nan)
        ends = np.full((K1, F), -np.inf)
        starts = np.full((K1, F), np.inf)
        for c in contacts:
            f = names.index(c.foot)
            on = (t >= c.t_from - T_EPS) & (t <= c.t_to + T_EPS)
            contact[on, f] = True
            fp[on, f] = c.x
            ends[on, f] = c.t_to
            starts[on, f] = c.t_from
        # root: the foot on the ground whose contact ends last; ties: the one that began first
        key = np.where(contact, ends * 1e6 - starts, -np.inf)
        root = np.argmax(key, axis=1)
        heel = np.array([f.heel for f in feet])
        toe = np.array([f.toe for f in feet])
        lo = np.where(contact, fp - heel, np.inf).min(axis=1)
        hi = np.where(contact, fp + toe, -np.inf).max(axis=1)
        return Plan(tuple(contacts), contact, fp, root, lo, hi)


def swing_blend(t, contacts, foot: str, ref, target_of):
    """A swinging foot's path: its reference ``ref`` [K+1, d] moved so that it leaves its last
    footprint and lands on its next one: ref + (1 - s)(prev - ref(t_lift)) + s (next - ref(t_land)),
    s the quintic smoothstep over the swing. ``target_of(contact)`` is the [d] target of a
    contact. Samples in contact are left as they are (the caller sets them)."""
    out = ref.copy()
    own = sorted((c for c in contacts if c.foot == foot), key=lambda c: c.t_from)
    for prev, nxt in zip([None] + own, own + [None]):
        t_lift = prev.t_to if prev is not None else -math.inf
        t_land = nxt.t_from if nxt is not None else math.inf
        sw = (t > t_lift + T_EPS) & (t < t_land - T_EPS)
        if not np.any(sw):
            continue
        ts = t[sw]
        if prev is not None and nxt is not None:
            s = smoothstep((ts - t_lift) / (t_land - t_lift))[:, None]
        else:
            s = np.full((len(ts), 1), 0.0 if prev is not None else 1.0)
        corr = np.zeros((len(ts), ref.shape[1]))
        at = lambda tt: np.array([np.interp(tt, t, ref[:, j]) for j in range(ref.shape[1])])
        if prev is not None:
            corr += (1 - s) * (target_of(prev) - at(t_lift))
        if nxt is not None:
            corr += s * (target_of(nxt) - at(t_land))
        out[sw] = ref[sw] + corr
    return out
