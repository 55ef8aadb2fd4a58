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

from .errors import InputError, Problems, did_you_mean, kind
from .tomlio import as_written_degrees, bundled_names, read_toml, resolve

_MODEL_KEYS = ("name", "H", "foot", "feet", "links", "masses", "swing_ankle", "default_motion", "description",
               "urdf")
_FOOT_KEYS = ("heel", "toe", "ankle_height")
_FEET_KEYS = ("name", "link", "joint", "heel", "toe", "ankle_height", "limits")
_LINK_KEYS = ("name", "parent", "joint", "length", "attach", "offset", "limits")
_MASS_KEYS = ("name", "link", "at", "mass", "inertia")
# the [urdf] table: where an imported model came from and how its joints map onto the URDF's
# (read by `snapopt check --against`; docs/formats.md)
_URDF_KEYS = ("file", "sha256", "stance_sole", "swing_sole", "up", "forward", "axis_tol_deg", "reference",
              "signs", "locked")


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
    # the file's numbers in degrees ("offset", "limits"), kept so that a saved model holds
    # them as written (-120, not the radians round trip -119.99999999999999)
    written: dict | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class PointMass:
    """A mass element of ``mass`` kg on ``link``, ``at`` a fraction of its length from the proximal end.

    inertia: kg m^2, its rotational inertia about the y axis through its own centre (0: a point mass);
    it turns with ``link``.
    """

    name: str
    link: str
    at: float
    mass: float
    inertia: float = 0.0


@dataclass(frozen=True)
class Foot:
    """One foot: the end of the leg whose last link is ``link``.

    On the root link (parent "ground") the ankle is the link's proximal end and ``joint`` is
    that link's own joint; on any other link the ankle is its distal end and ``joint`` is the
    foot's own ankle joint (a massless sole, declared in ``[[feet]]``, not carried by a link).
    The ankle angle is physical: the direction of the shank from ankle to knee relative to
    the sole's normal, whichever foot is on the ground. heel, toe: m from the ankle along
    the sole; ankle_height: m from the sole up to the ankle; limits: rad.
    """

    name: str
    link: str
    joint: str
    heel: float
    toe: float
    ankle_height: float = 0.0
    limits: tuple[float, float] = (-math.pi, math.pi)
    root: bool = False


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
    E: np.ndarray        # [N, L] 1 where mass i sits on link l (its direction carries the mass's spin)


@dataclass(frozen=True)
class Model:
    """A planar humanoid rooted at the stance ankle (frame O at the origin, x forward, z up).

    H: height in m used for normalisation. heel (L1) and toe (L2): m from the ankle.
    ankle_height: m from the ground (the sole plane) up to O; the ZMP is taken on the ground.
    urdf: the [urdf] table of an imported model (provenance and joint map), else None.
    """

    name: str
    H: float
    heel: float
    toe: float
    links: tuple[Link, ...]
    masses: tuple[PointMass, ...]
    swing_ankle: str
    default_motion: str | None = None
    description: str | None = None
    ankle_height: float = 0.0
    urdf: dict | None = None
    feet: tuple[Foot, ...] = ()
    source: str = "<dict>"
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    # ---- derived data ----
    @property
    def link_joints(self) -> list[str]:
        return [l.joint for l in self.links if l.joint]

    @property
    def foot_joints(self) -> list[str]:
        """The ankle joints of the feet that are not the root link's (massless soles), in [[feet]] order."""
        return [f.joint for f in self.feet if not f.root]

    @property
    def joints(self) -> list[str]:
        """Every joint: the links' in file order, then the feet's own ankle joints."""
        return self.link_joints + self.foot_joints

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
    def inertia_vector(self) -> np.ndarray:
        """Each mass element's rotational inertia about y through its centre, kg m^2 [N]."""
        return np.array([m.inertia for m in self.masses], dtype=float)

    @property
    def total_mass(self) -> float:
        return float(self.mass_vector.sum())

    @property
    def limits(self) -> np.ndarray:
        """[n, 2] joint limits in rad."""
        return np.array([l.limits for l in self.links if l.joint] + [f.limits for f in self.feet if not f.root],
                        dtype=float)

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
        E = np.array([np.eye(L)[idx[m.link]] for m in self.masses])
        return Kinematics(C=C, phi0=phi0, lengths=np.array([l.length for l in self.links]),
                          B=B, ankle=dist[idx[self.swing_ankle]], prox=prox, dist=dist, E=E)

    def to_dict(self) -> dict:
        """The model as loaded, in file units (degrees), so a reader can redo the kinematics."""
        links = []
        for l in self.links:
            w = l.written or {}
            lim = w.get("limits") or (None, None)
            d = {"name": l.name, "parent": l.parent, "length": l.length, "attach": l.attach,
                 "offset": as_written_degrees(l.offset, w.get("offset"))}
            if l.joint:
                d["joint"] = l.joint
                d["limits"] = [as_written_degrees(l.limits[0], lim[0]), as_written_degrees(l.limits[1], lim[1])]
            links.append(d)
        foot = {"heel": self.heel, "toe": self.toe}
        if self.ankle_height:
            foot["ankle_height"] = self.ankle_height
        masses = []
        for m in self.masses:
            masses.append({"name": m.name, "link": m.link, "at": m.at, "mass": m.mass})
            if m.inertia:
                masses[-1]["inertia"] = m.inertia
        d = {"name": self.name}
        if self.description:
            d["description"] = self.description
        d.update({"H": self.H, "foot": foot, "swing_ankle": self.swing_ankle, "links": links,
                  "masses": masses})
        if self.default_motion:
            d["default_motion"] = self.resolved_default_motion()
        if self.urdf is not None:
            d["urdf"] = self.urdf
        if self.feet:
            d["feet"] = []
            for f in self.feet:
                e = {"name": f.name, "link": f.link, "joint": f.joint, "ankle_height": f.ankle_height}
                if (f.heel, f.toe) != (self.heel, self.toe):   # else [foot]'s, the default
                    e.update(heel=f.heel, toe=f.toe)
                if not f.root:
                    e["limits"] = [math.degrees(f.limits[0]), math.degrees(f.limits[1])]
                d["feet"].append(e)
        return d

    def resolved_default_motion(self) -> str | None:
        """``default_motion`` as a reader of a saved model can use it: a bundled motion's name as
        it is, a file path made absolute (a relative one is relative to the model file)."""
        ref = self.default_motion
        if not ref or ref in bundled_names("motions"):
            return ref
        path = Path(ref)
        if not path.is_absolute() and not self.source.startswith("<"):
            beside = Path(self.source).parent / path
            if beside.is_file():
                path = beside
        return str(path.resolve())


def load_model(name_or_path: str | Path) -> Model:
    """Load a bundled model by name (``"paper"``, ``"kid"``) or a model TOML file."""
    if isinstance(name_or_path, Model):
        return name_or_path
    path = resolve(name_or_path, "models")
    return model_from_dict(read_toml(path), source=str(path))


def model_from_dict(data: dict, source: str = "<dict>") -> Model:
    """Validate a parsed model table; raise InputError listing every problem.

    Every problem names ``source``, the field (``links[3].length``; indices count from 0 in
    file order) and what is wrong. Validation goes on after a problem wherever the rest can
    still be checked, so ``err.problems`` holds every problem found.
    """
    pr = Problems(source)
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a table at top level, got {kind(data)}")
    if "links" not in data and ("snapshots" in data or "duration" in data):
        raise InputError(f"{source}: this looks like a motion file (it has snapshots/duration), "
                         "not a model file")
    pr.unknown_keys(data, _MODEL_KEYS, "")
    name = pr.string(data, "name", "")
    description = pr.string(data, "description", "", required=False)
    H = pr.number(data, "H", "", positive=True)
    default_motion = pr.string(data, "default_motion", "", required=False)
    foot = pr.table(data, "foot", "", required="feet" not in data,
                    what="[foot] with heel and toe (m from the ankle)")
    heel = toe = None
    ankle_height = 0.0
    if foot is not None:
        pr.unknown_keys(foot, _FOOT_KEYS, "foot")
        heel = pr.number(foot, "heel", "foot")
        toe = pr.number(foot, "toe", "foot")
        ankle_height = pr.number(foot, "ankle_height", "foot", required=False, default=0.0)
        if ankle_height is not None and ankle_height < 0:
            pr.add("foot.ankle_height", f"must be >= 0 (m from the ground up to the stance ankle), "
                   f"got {ankle_height:g}")
        if heel is not None and toe is not None and heel + toe <= 0:
            pr.add("foot", f"heel + toe must be > 0 (the foot has no length), got {heel:g} + {toe:g} "
                   f"= {heel + toe:g}")

    raw_links = pr.tables(data, "links")
    if isinstance(data.get("links"), (list, tuple)) and not data["links"]:
        pr.add("links", "need at least one link")
    # every link name in the file and its parent, for the order and cycle checks
    parent_of: dict = {}
    for _, t in raw_links:
        if isinstance(t.get("name"), str) and t["name"] not in parent_of:
            parent_of[t["name"]] = t.get("parent")
    links: list[Link] = []
    seen_links: set[str] = set()
    seen_joints: set[str] = set()
    cycles: set[frozenset] = set()
    for i, t in raw_links:
        w = f"links[{i}]"
        pr.unknown_keys(t, _LINK_KEYS, w)
        lname = pr.string(t, "name", w)
        parent = pr.string(t, "parent", w)
        joint = pr.string(t, "joint", w, required=False)
        length = pr.number(t, "length", w, positive=True)
        offset = pr.number(t, "offset", w, required=False, default=0.0)
        attach = _attach(pr, t, w)
        lim = _limits(pr, t, w, jointed="joint" in t)
        listed_before = set(seen_links)
        if lname is not None:
            if lname == "ground":
                pr.add(f"{w}.name", "\"ground\" is reserved (it is the root links' parent)")
            elif lname in seen_links:
                pr.add(f"{w}.name", f"duplicate link name {lname!r}")
            seen_links.add(lname)
        if joint is not None:
            if joint in seen_joints:
                pr.add(f"{w}.joint", f"duplicate joint name {joint!r}")
            seen_joints.add(joint)
        if parent is not None and parent != "ground" and parent not in listed_before:
            cycle = _cycle(lname, parent_of) if lname is not None else None
            if cycle is not None:
                if frozenset(cycle) not in cycles:
                    cycles.add(frozenset(cycle))
                    pr.add(f"{w}.parent", f"cycle in the link tree: {' -> '.join(cycle + [cycle[0]])} "
                           "(every chain of parents must end at \"ground\")")
            elif parent in parent_of:
                pr.add(f"{w}.parent", f"parent {parent!r} is listed after this link "
                       "(list every link after its parent)")
            else:
                pr.add(f"{w}.parent", f"undefined parent {parent!r}: no link has that name"
                       f"{did_you_mean(parent, sorted(set(parent_of) | {'ground'}))}")
        if None not in (lname, parent, length, offset, attach, lim):
            links.append(Link(lname, parent, joint, length, attach, math.radians(offset),
                              (math.radians(lim[0]), math.radians(lim[1])),
                              written={"offset": offset, "limits": lim}))
    # A root link without a joint and without children is fixed to the ground (e.g. the
    # stance foot's own mass); exactly one other root, the stance shank, carries the tree.
    parents = {t.get("parent") for _, t in raw_links if isinstance(t.get("parent"), str)}
    roots = [i for i, t in raw_links if t.get("parent") == "ground"
             and ("joint" in t or (isinstance(t.get("name"), str) and t["name"] in parents))]
    if raw_links and len(roots) != 1:
        pr.add("links", "exactly one link must have parent = \"ground\" (the stance shank), "
               f"found {len(roots)}" + (f" (links{roots})" if roots else ""))
    if raw_links and not seen_joints:
        pr.add("links", "no link has a joint: nothing to adapt")

    masses: list[PointMass] = []
    seen_masses: set[str] = set()
    raw_masses = pr.tables(data, "masses")
    if isinstance(data.get("masses"), (list, tuple)) and not data["masses"]:
        pr.add("masses", "need at least one point mass")
    for i, t in raw_masses:
        w = f"masses[{i}]"
        pr.unknown_keys(t, _MASS_KEYS, w)
        mname = pr.string(t, "name", w)
        link = pr.string(t, "link", w)
        at = pr.number(t, "at", w, required=False, default=0.5)
        mass = pr.number(t, "mass", w, positive=True)
        inertia = pr.number(t, "inertia", w, required=False, default=0.0)
        if inertia is not None and inertia < 0:
            pr.add(f"{w}.inertia", f"must be >= 0 (kg m^2 about the mass's own centre), got {inertia:g}")
            inertia = None
        if at is not None and not 0.0 <= at <= 1.0:
            pr.add(f"{w}.at", f"must lie in [0, 1] (a fraction of the link's length from its "
                   f"proximal end), got {at:g}")
            at = None
        if mname is not None:
            if mname in seen_masses:
                pr.add(f"{w}.name", f"duplicate mass name {mname!r}")
            seen_masses.add(mname)
        if link is not None and raw_links and link not in seen_links:
            pr.add(f"{w}.link", f"undefined link {link!r}: no link has that name"
                   f"{did_you_mean(link, sorted(seen_links))}")
        if None not in (mname, link, at, mass, inertia):
            masses.append(PointMass(mname, link, at, mass, inertia))

    feet = _feet(pr, data, links, seen_links, heel, toe, ankle_height or 0.0) if "feet" in data else ()
    swing = pr.string(data, "swing_ankle", "", required=not feet)
    if swing is None and feet:
        swing = next((f.link for f in feet if not f.root), None)
    if swing is not None and raw_links and swing not in seen_links:
        pr.add("swing_ankle", f"undefined link {swing!r}: no link has that name"
               f"{did_you_mean(swing, sorted(seen_links))}")
    urdf = _urdf_table(pr, data, set(seen_joints))
    pr.raise_if_any()
    if feet and foot is None:       # the single-support bounds are the root foot's
        heel, toe, ankle_height = next((f.heel, f.toe, f.ankle_height) for f in feet if f.root)
    return Model(name=name, H=H, heel=heel, toe=toe, links=tuple(links), masses=tuple(masses),
                 swing_ankle=swing, default_motion=default_motion, description=description,
                 ankle_height=ankle_height, urdf=urdf, feet=feet, source=source, raw=data)


def _urdf_table(pr: Problems, data: dict, joints: set):
    """The optional [urdf] table of an imported model (docs/formats.md), checked; None if absent."""
    if "urdf" not in data:
        return None
    t = pr.table(data, "urdf", "", what="[urdf] (written by snapopt import-urdf)")
    if t is None:
        return None
    pr.unknown_keys(t, _URDF_KEYS, "urdf")
    for k in ("file", "sha256", "stance_sole", "swing_sole", "reference"):
        pr.string(t, k, "urdf")
    for k in ("up", "forward"):
        pr.string(t, k, "urdf", choices=("+x", "-x", "+y", "-y", "+z", "-z"))
    pr.number(t, "axis_tol_deg", "urdf", required=False, default=0.0)
    signs = pr.table(t, "signs", "urdf", what="[urdf.signs], joint = +1 or -1")
    if signs is not None:
        for j, v in signs.items():
            if v not in (1, -1) or isinstance(v, bool):
                pr.add(f"urdf.signs.{j}", f"expected 1 or -1, got {v!r}")
        missing = sorted(joints - set(signs))
        if missing:
            pr.add("urdf.signs", f"no sign for joint(s) {', '.join(missing)}")
    locked = pr.table(t, "locked", "urdf", what="[urdf.locked], joint = value in rad (or m)")
    if locked is not None:
        for j, v in locked.items():
            pr.value_number(v, f"urdf.locked.{j}")
    return t


def _feet(pr: Problems, data: dict, links: list[Link], names_in_file: set, heel, toe,
          ankle_height: float = 0.0) -> tuple[Foot, ...]:
    """The [[feet]] array: exactly two feet, one on the root link and one at the distal end
    of another link; heel, toe and ankle_height default to [foot]'s."""
    raw = pr.tables(data, "feet")
    if isinstance(data.get("feet"), (list, tuple)) and len(data["feet"]) != 2:
        pr.add("feet", f"need exactly two feet (one on the root link, one at the end of the other leg), "
               f"got {len(data['feet'])}")
    by_name = {l.name: l for l in links}
    link_joints = {l.joint for l in links if l.joint}
    out, names, on_root = [], set(), 0
    for i, t in raw:
        w = f"feet[{i}]"
        pr.unknown_keys(t, _FEET_KEYS, w)
        fname = pr.string(t, "name", w)
        lname = pr.string(t, "link", w)
        joint = pr.string(t, "joint", w, required=False)
        # [foot]'s heel and toe are the default (a problem there is reported there once)
        fh = pr.number(t, "heel", w, required="foot" not in data, default=heel)
        ft = pr.number(t, "toe", w, required="foot" not in data, default=toe)
        ah = pr.number(t, "ankle_height", w, required=False, default=ankle_height, nonneg=True)
        if fh is not None and ft is not None and fh + ft <= 0:
            pr.add(w, f"heel + toe must be > 0 (the foot has no length), got {fh:g} + {ft:g}")
            fh = None
        if fname is not None:
            if fname in names:
                pr.add(f"{w}.name", f"duplicate foot name {fname!r}")
            names.add(fname)
        link = by_name.get(lname) if lname is not None else None
        if lname is not None and lname not in names_in_file and names_in_file:
            pr.add(f"{w}.link", f"undefined link {lname!r}: no link has that name"
                   f"{did_you_mean(lname, sorted(names_in_file))}")
        root = link is not None and link.parent == "ground"
        lim = (-180.0, 180.0)
        if link is not None and root:
            on_root += 1
            if "limits" in t:
                pr.add(f"{w}.limits", f"the root link's foot uses the limits of joint {link.joint!r} "
                       f"(links[].limits); leave limits out here")
            if link.joint is None:
                pr.add(f"{w}.link", f"root link {lname!r} has no joint: its foot needs an ankle joint")
            elif joint is not None and joint != link.joint:
                pr.add(f"{w}.joint", f"the foot on the root link {lname!r} uses its joint {link.joint!r}, "
                       f"got {joint!r}")
            joint = link.joint
        elif link is not None:
            if joint is None:
                pr.add(f"{w}.joint", "missing required field (the foot's ankle joint, a new joint name)")
            elif joint in link_joints:
                pr.add(f"{w}.joint", f"joint {joint!r} already belongs to a link: name the foot's own ankle joint")
            lim = _limits(pr, t, w, jointed=True)
        if None not in (fname, link, joint, fh, ft, ah, lim):
            out.append(Foot(fname, lname, joint, fh, ft, ah, (math.radians(lim[0]), math.radians(lim[1])), root))
    if len(raw) == 2 and on_root != 1 and len(out) == 2:
        pr.add("feet", f"exactly one foot must be on the root link (parent = \"ground\"), found {on_root}")
    return tuple(out) if len(out) == 2 else ()


def _cycle(start: str, parent_of: dict) -> list[str] | None:
    """The cycle through ``start`` when following parents leads back to it, else None."""
    chain, seen = [start], {start}
    cur = parent_of.get(start)
    while isinstance(cur, str) and cur in parent_of:
        if cur == start:
            return chain
        if cur in seen:   # a cycle further up that does not pass through start
            return None
        chain.append(cur)
        seen.add(cur)
        cur = parent_of[cur]
    return None


def _limits(pr: Problems, t: dict, w: str, jointed: bool):
    """Joint limits [lo, hi] in degrees (default [-180, 180]); None after a problem."""
    if "limits" not in t:
        return (-180.0, 180.0)
    if not jointed:
        pr.add(f"{w}.limits", "limits given for a link without a joint (add joint = \"NAME\")")
    v = t["limits"]
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        pr.add(f"{w}.limits", f"expected [lo, hi] in degrees, got {kind(v)} {v!r}")
        return None
    lo = pr.value_number(v[0], f"{w}.limits[0]")
    hi = pr.value_number(v[1], f"{w}.limits[1]")
    if lo is None or hi is None:
        return None
    if lo > hi:
        pr.add(f"{w}.limits", f"lo > hi ({lo:g} > {hi:g}): write [lo, hi] with lo <= hi")
        return None
    return (lo, hi)


def _attach(pr: Problems, t: dict, w: str):
    v = t.get("attach", "distal")
    if isinstance(v, str):
        if v in ("distal", "proximal"):
            return 1.0 if v == "distal" else 0.0
        pr.add(f"{w}.attach", f"expected \"distal\", \"proximal\" or a fraction in [0, 1], got {v!r}"
               f"{did_you_mean(v, ('distal', 'proximal'))}")
        return None
    a = pr.number(t, "attach", w)
    if a is not None and not 0.0 <= a <= 1.0:
        pr.add(f"{w}.attach", f"fraction must lie in [0, 1] (0 = the parent's proximal end, "
               f"1 = its distal end), got {a:g}")
        return None
    return a
