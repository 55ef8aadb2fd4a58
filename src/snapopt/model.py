"""The humanoid model: a planar tree of rigid links with point masses (units: m, kg, rad).

Angle convention (see docs/formats.md): every direction is measured from straight up,
positive towards +x (forward), i.e. a positive rotation about +y.  A link's absolute
direction is its parent's direction + ``offset`` + its joint angle; the root's parent
direction is straight up (0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError, Problems, did_you_mean
from .tomlio import read_toml, resolve

_MODEL_KEYS = ("name", "H", "foot", "links", "masses", "swing_ankle", "default_motion", "description")
_FOOT_KEYS = ("heel", "toe")
_LINK_KEYS = ("name", "parent", "joint", "length", "attach", "offset", "limits")
_MASS_KEYS = ("name", "link", "at", "mass")


@dataclass(frozen=True)
class Link:
    """One rigid link.

    length: m. attach: fraction of the parent's length from its proximal end where this
    link's proximal end sits (1 = distal end). offset: rad, direction at zero joint angle
    relative to the parent. limits: (lo, hi) in rad, for a jointed link.
    """

    name: str
    parent: str
    joint: str | None
    length: float
    attach: float = 1.0
    offset: float = 0.0
    limits: tuple[float, float] = (-math.pi, math.pi)


@dataclass(frozen=True)
class PointMass:
    """A point mass of ``mass`` kg on ``link``, ``at`` a fraction of its length from the proximal end."""

    name: str
    link: str
    at: float
    mass: float


@dataclass(frozen=True)
class Kinematics:
    """Constant matrices that make forward kinematics linear in sin/cos of link directions.

    phi = q @ C.T + phi0 (absolute link directions, rad, [K+1, L]);
    x = (length*sin phi) @ B.T, z = (length*cos phi) @ B.T for the point masses;
    the swing ankle uses the row ``ankle``; link end points use ``prox`` and ``dist``.
    """

    C: np.ndarray        # [L, n] 1 where joint j moves link l
    phi0: np.ndarray     # [L] rad
    lengths: np.ndarray  # [L] m
    B: np.ndarray        # [N, L]
    ankle: np.ndarray    # [L]
    prox: np.ndarray     # [L, L]
    dist: np.ndarray     # [L, L]


@dataclass(frozen=True)
class Model:
    """A planar humanoid rooted at the stance ankle (frame O at the origin, x forward, z up).

    H: height in m used for normalisation. heel (L1) and toe (L2): m from the ankle.
    """

    name: str
    H: float
    heel: float
    toe: float
    links: tuple[Link, ...]
    masses: tuple[PointMass, ...]
    swing_ankle: str
    default_motion: str | None = None
    source: str = "<dict>"
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    # ---- derived data ----
    @property
    def joints(self) -> list[str]:
        return [l.joint for l in self.links if l.joint]

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def mass_names(self) -> list[str]:
        return [m.name for m in self.masses]

    @property
    def mass_vector(self) -> np.ndarray:
        """w of eq. (13), kg."""
        return np.array([m.mass for m in self.masses], dtype=float)

    @property
    def total_mass(self) -> float:
        return float(self.mass_vector.sum())

    @property
    def limits(self) -> np.ndarray:
        """[n, 2] joint limits in rad."""
        return np.array([l.limits for l in self.links if l.joint], dtype=float)

    def kinematics(self) -> Kinematics:
        names = [l.name for l in self.links]
        idx = {n: i for i, n in enumerate(names)}
        L, n = len(self.links), self.n_joints
        C = np.zeros((L, n))
        phi0 = np.zeros(L)
        prox = np.zeros((L, L))
        j = 0
        for i, link in enumerate(self.links):
            if link.parent != "ground":
                p = idx[link.parent]
                C[i] = C[p]
                phi0[i] = phi0[p]
                prox[i] = prox[p]
                prox[i, p] += link.attach
            phi0[i] += link.offset
            if link.joint:
                C[i, j] = 1.0
                j += 1
        dist = prox + np.eye(L)
        B = np.array([prox[idx[m.link]] + m.at * np.eye(L)[idx[m.link]] for m in self.masses])
        return Kinematics(C=C, phi0=phi0, lengths=np.array([l.length for l in self.links]),
                          B=B, ankle=dist[idx[self.swing_ankle]], prox=prox, dist=dist)

    def to_dict(self) -> dict:
        """The model as loaded, in file units (degrees), so a reader can redo the kinematics."""
        links = []
        for l in self.links:
            d = {"name": l.name, "parent": l.parent, "length": l.length, "attach": l.attach,
                 "offset": math.degrees(l.offset)}
            if l.joint:
                d["joint"] = l.joint
                d["limits"] = [math.degrees(l.limits[0]), math.degrees(l.limits[1])]
            links.append(d)
        d = {"name": self.name, "H": self.H, "foot": {"heel": self.heel, "toe": self.toe},
             "swing_ankle": self.swing_ankle, "links": links,
             "masses": [{"name": m.name, "link": m.link, "at": m.at, "mass": m.mass} for m in self.masses]}
        if self.default_motion:
            d["default_motion"] = self.default_motion
        return d


def load_model(name_or_path: str | Path) -> Model:
    """Load a bundled model by name (``"paper"``, ``"kid"``) or a model TOML file."""
    if isinstance(name_or_path, Model):
        return name_or_path
    path = resolve(name_or_path, "models")
    return model_from_dict(read_toml(path), source=str(path))


def model_from_dict(data: dict, source: str = "<dict>") -> Model:
    """Validate a parsed model table; raise InputError listing every problem."""
    pr = Problems(source)
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a table at top level")
    pr.unknown_keys(data, _MODEL_KEYS, "")
    name = pr.string(data, "name", "")
    H = pr.number(data, "H", "", positive=True)
    default_motion = pr.string(data, "default_motion", "", required=False)
    foot = data.get("foot")
    heel = toe = None
    if not isinstance(foot, dict):
        pr.add("foot", "missing required table [foot] with heel and toe" if foot is None
               else f"expected a table, got {type(foot).__name__}")
    else:
        pr.unknown_keys(foot, _FOOT_KEYS, "foot")
        heel = pr.number(foot, "heel", "foot")
        toe = pr.number(foot, "toe", "foot")
        if heel is not None and toe is not None and heel + toe <= 0:
            pr.add("foot", f"heel + toe must be > 0 (the foot has no length), got {heel + toe:g}")

    links: list[Link] = []
    seen_links: set[str] = set()
    seen_joints: set[str] = set()
    for i, t in enumerate(pr.table_list(data, "links")):
        w = f"links[{i}]"
        pr.unknown_keys(t, _LINK_KEYS, w)
        lname = pr.string(t, "name", w)
        parent = pr.string(t, "parent", w)
        joint = pr.string(t, "joint", w, required=False)
        length = pr.number(t, "length", w, positive=True)
        offset = pr.number(t, "offset", w, required=False, default=0.0)
        attach = _attach(pr, t, w)
        lim = (-180.0, 180.0)
        if "limits" in t:
            if joint is None and "joint" not in t:
                pr.add(f"{w}.limits", "limits given for a link without a joint")
            v = t["limits"]
            if (not isinstance(v, list) or len(v) != 2
                    or any(isinstance(a, bool) or not isinstance(a, (int, float)) for a in v)):
                pr.add(f"{w}.limits", f"expected [lo, hi] in degrees, got {v!r}")
                lim = None
            elif not all(math.isfinite(a) for a in v):
                pr.add(f"{w}.limits", f"must be finite, got {v!r}")
                lim = None
            elif v[0] > v[1]:
                pr.add(f"{w}.limits", f"lo > hi ({v[0]:g} > {v[1]:g})")
                lim = None
            else:
                lim = (float(v[0]), float(v[1]))
        if lname is not None:
            if lname in seen_links:
                pr.add(f"{w}.name", f"duplicate link name {lname!r}")
            seen_links.add(lname)
        if joint is not None:
            if joint in seen_joints:
                pr.add(f"{w}.joint", f"duplicate joint name {joint!r}")
            seen_joints.add(joint)
        if parent is not None and parent != "ground" and parent not in seen_links:
            later = [x.get("name") for x in data["links"][i + 1:] if isinstance(x, dict)]
            if parent == lname or parent in later:
                pr.add(f"{w}.parent", f"parent {parent!r} is not listed before this link "
                       "(list parents first; a cycle is not allowed)")
            else:
                pr.add(f"{w}.parent", f"undefined parent {parent!r}"
                       f"{did_you_mean(parent, sorted(seen_links | {'ground'}))}")
        if None not in (lname, parent, length, offset, attach, lim):
            links.append(Link(lname, parent, joint, length, attach, math.radians(offset),
                              (math.radians(lim[0]), math.radians(lim[1]))))
    roots = [l for l in links if l.parent == "ground"]
    if links and len(roots) != 1:
        pr.add("links", f"exactly one link must have parent = \"ground\" (the stance shank), found {len(roots)}")

    masses: list[PointMass] = []
    seen_masses: set[str] = set()
    for i, t in enumerate(pr.table_list(data, "masses")):
        w = f"masses[{i}]"
        pr.unknown_keys(t, _MASS_KEYS, w)
        mname = pr.string(t, "name", w)
        link = pr.string(t, "link", w)
        at = pr.number(t, "at", w, required=False, default=0.5)
        mass = pr.number(t, "mass", w, positive=True)
        if at is not None and not 0.0 <= at <= 1.0:
            pr.add(f"{w}.at", f"must lie in [0, 1] (a fraction of the link's length), got {at:g}")
            at = None
        if mname is not None:
            if mname in seen_masses:
                pr.add(f"{w}.name", f"duplicate mass name {mname!r}")
            seen_masses.add(mname)
        if link is not None and link not in seen_links:
            pr.add(f"{w}.link", f"undefined link {link!r}{did_you_mean(link, sorted(seen_links))}")
        if None not in (mname, link, at, mass):
            masses.append(PointMass(mname, link, at, mass))

    swing = pr.string(data, "swing_ankle", "")
    if swing is not None and seen_links and swing not in seen_links:
        pr.add("swing_ankle", f"undefined link {swing!r}{did_you_mean(swing, sorted(seen_links))}")
    if not seen_joints and "links" in data:
        pr.add("links", "no link has a joint: nothing to adapt")
    pr.raise_if_any()
    return Model(name=name, H=H, heel=heel, toe=toe, links=tuple(links), masses=tuple(masses),
                 swing_ankle=swing, default_motion=default_motion, source=source, raw=data)


def _attach(pr: Problems, t: dict, w: str):
    v = t.get("attach", "distal")
    if isinstance(v, str):
        if v in ("distal", "proximal"):
            return 1.0 if v == "distal" else 0.0
        pr.add(f"{w}.attach", f"expected \"distal\", \"proximal\" or a fraction in [0, 1], got {v!r}")
        return None
    a = pr.number(t, "attach", w)
    if a is not None and not 0.0 <= a <= 1.0:
        pr.add(f"{w}.attach", f"fraction must lie in [0, 1], got {a:g}")
        return None
    return a
