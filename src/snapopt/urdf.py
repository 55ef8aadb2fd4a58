"""Import a URDF robot as a planar snapopt model (Pinocchio: the optional extra ``urdf``).

The robot is read with a free-flyer root (so every body's mass counts) and posed at a
reference posture: the locked joints at neutral or at a named SRDF state, the kept joints
at the URDF's zero.  Frame O (docs/formats.md) sits at the origin of the stance ankle
joint, with x and z the stance sole frame's forward and up axes and y = z x x.

- Kept joints: 1-dof revolute joints whose axis, at the reference posture, is +y or -y
  of frame O within ``axis_tol_deg``.  A kept joint's snapopt angle is ``sign`` times its
  URDF angle, where ``sign`` makes a positive angle a positive rotation about +y of the
  snapopt child (the side away from the stance foot): +-1 by the axis direction, and
  negated for joints between the stance foot and the URDF root, which snapopt walks
  backwards (it roots the tree at the stance foot).
- Every other joint is locked at the reference posture; the bodies that locked joints hold
  together are one rigid group: one snapopt link (plus rigid helper links to its children
  and its centre of mass, which need not lie on one line), one mass element with the
  group's mass, centre and rotational inertia about the y axis through that centre (the
  parallel-axis sum of the bodies' inertias).  Lateral (y) offsets drop out: the planar
  model keeps x and z, which is exact for F_x, F_z, M_y and h_y while every kept joint
  turns about y.
- The stance foot's own group is fixed to the ground: a rigid root link carries its mass.
- The foot: ``ankle_height`` is the height of O above the stance sole frame; heel and toe
  are the extent along x of the stance foot's collision geometry within ``SOLE_BAND`` of
  its lowest point (the contact patch), unless given.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError, did_you_mean, one_line

INSTALL = "pip install 'snapopt[urdf]'"
SOLE_BAND = 0.01   # m: collision vertices this close to the lowest one make the contact patch
EPS = 1e-9         # m: points closer than this coincide
AXES = {f"{s}{a}": v for a, base in zip("xyz", np.eye(3)) for s, v in (("+", base), ("-", -base))}


def pinocchio():
    """The pinocchio module, or a one-line InputError saying how to install it."""
    try:
        import pinocchio as pin
    except ImportError:
        raise InputError(f"the URDF tools need Pinocchio, which is not installed: {INSTALL}") from None
    return pin


@dataclass
class ImportOptions:
    """What ``import-urdf`` takes from its flags (docs/formats.md, "Importing a URDF")."""

    stance_sole: str = "left_sole_link"
    swing_sole: str = "right_sole_link"
    up: str = "+z"
    forward: str = "+x"
    axis_tol_deg: float = 0.05
    srdf: str | None = None
    state: str | None = None
    foot_length: tuple[float, float] | None = None   # (heel, toe) m from the ankle
    height: float | None = None                      # H, m
    name: str | None = None
    default_motion: str | None = None
    package_dirs: tuple[str, ...] = ()


def load_robot(path):
    """(pinocchio Model with a free-flyer root, path); bad files are one-line InputErrors."""
    pin = pinocchio()
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a URDF file")
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        robot = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    except (RuntimeError, ValueError) as e:
        raise InputError(f"{path}: not a URDF that Pinocchio can read: {one_line(e)}") from None
    return robot, path


def frame_id(robot, name: str, path, flag: str) -> int:
    """The id of frame ``name``, or an InputError naming the flag that gave it."""
    fid = robot.getFrameId(name)
    if fid >= robot.nframes:
        import pinocchio as pin
        names = [f.name for f in robot.frames if f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME)]
        hint = [n for n in names if "sole" in n or "foot" in n]
        raise InputError(f"{path}: {flag}: no frame {name!r} in the URDF{did_you_mean(name, names)}"
                         + (f" (frames that look like soles or feet: {', '.join(hint[:8])})" if hint else ""))
    return fid


def axis(name: str, flag: str) -> np.ndarray:
    if name not in AXES:
        raise InputError(f"{flag}: expected one of {', '.join(AXES)}, got {name!r}")
    return AXES[name]


def frame_O(robot, data, stance_fid: int, ankle_joint: int, up, forward):
    """(origin o [3], R [3, 3] whose columns are x_O, y_O, z_O in world axes) at the current pose."""
    Rs = data.oMf[stance_fid].rotation
    x, z = Rs @ forward, Rs @ up
    R = np.column_stack([x, np.cross(z, x), z])
    return data.oMi[ankle_joint].translation.copy(), R


def revolute_axis(robot, data, j: int):
    """World axis of a 1-dof revolute joint j at the pose of ``data`` (after computeJointJacobians), else None."""
    import pinocchio as pin
    jm = robot.joints[j]
    if jm.nv != 1 or jm.nq not in (1, 2):
        return None
    col = pin.getJointJacobian(robot, data, j, pin.ReferenceFrame.WORLD)[:, jm.idx_v]
    w = col[3:]
    if np.linalg.norm(w) < 0.5:      # prismatic (or helical with a tiny pitch part: not ours)
        return None
    return w / np.linalg.norm(w)


def _angle(v) -> float:
    """Direction of an (x, z) vector in rad: from up, positive forward."""
    return math.atan2(v[0], v[1])


def _wrap_deg(a: float) -> float:
    a = math.degrees(a)
    return (a + 180.0) % 360.0 - 180.0 if abs(a) > 180.0 else a


class _Groups:
    def __init__(self, n):
        self.p = list(range(n))

    def find(self, i):
        while self.p[i] != i:
            self.p[i] = self.p[self.p[i]]
            i = self.p[i]
        return i

    def union(self, a, b):
        self.p[self.find(a)] = self.find(b)


def reference_configuration(robot, path, opts: ImportOptions):
    """The posture the locked joints keep: neutral, or the SRDF state ``opts.state``."""
    pin = pinocchio()
    q = pin.neutral(robot)
    if opts.state and not opts.srdf:
        raise InputError("--state: give the SRDF file that defines it with --srdf")
    if opts.srdf:
        srdf = Path(opts.srdf)
        if not srdf.is_file():
            raise InputError(f"{srdf}: file not found")
        try:
            pin.loadReferenceConfigurations(robot, str(srdf), False)
        except (RuntimeError, ValueError) as e:
            raise InputError(f"{srdf}: not an SRDF that Pinocchio can read: {one_line(e)}") from None
        names = [e.key() for e in robot.referenceConfigurations]
        state = opts.state or (names[0] if len(names) == 1 else None)
        if state is None or state not in names:
            raise InputError(f"{srdf}: --state: " + (f"no state {state!r}{did_you_mean(state, names)}" if state
                             else "several states, name one") + f" (states: {', '.join(names) or 'none'})")
        q = robot.referenceConfigurations[state].copy()
        q[:7] = pin.neutral(robot)[:7]          # the root stays at the origin
        opts.state = state
    return q


def analyse(robot, path, opts: ImportOptions) -> dict:
    """Kept joints, groups, frame O and every point of the reference posture (everything the
    TOML needs), as plain data."""
    pin = pinocchio()
    data = robot.createData()
    up, fwd = axis(opts.up, "--up"), axis(opts.forward, "--forward")
    if abs(up @ fwd) > 1e-12:
        raise InputError(f"--up {opts.up} and --forward {opts.forward} must be perpendicular")
    stance_fid = frame_id(robot, opts.stance_sole, path, "--stance-sole")
    swing_fid = frame_id(robot, opts.swing_sole, path, "--swing-sole")
    q_ref = reference_configuration(robot, path, opts)
    cos_tol = math.cos(math.radians(opts.axis_tol_deg))
    q = q_ref.copy()
    kept: dict[int, float] = {}
    for _ in range(4):     # kept joints go to their URDF zero; that may tilt later axes: repeat
        pin.forwardKinematics(robot, data, q)
        pin.updateFramePlacements(robot, data)
        pin.computeJointJacobians(robot, data, q)
        y = np.cross(data.oMf[stance_fid].rotation @ up, data.oMf[stance_fid].rotation @ fwd)
        new = {}
        for j in range(2, robot.njoints):
            a = revolute_axis(robot, data, j)
            if a is not None and abs(a @ y) >= cos_tol:
                new[j] = float(np.sign(a @ y))
        q2 = q_ref.copy()
        for j in new:
            jm = robot.joints[j]
            if jm.nq == 1:
                q2[jm.idx_q] = 0.0
            else:
                q2[jm.idx_q:jm.idx_q + 2] = (1.0, 0.0)
        if new == kept and np.array_equal(q2, q):
            break
        kept, q = new, q2
    else:
        raise InputError(f"{path}: the kept joints change with the posture (axes near the tolerance "
                         f"{opts.axis_tol_deg:g} deg); change --axis-tol")
    if not kept:
        raise InputError(f"{path}: no revolute joint turns about the sagittal normal (+-y of the stance sole "
                         f"with --up {opts.up} --forward {opts.forward}, within {opts.axis_tol_deg:g} deg): "
                         "check --up/--forward or widen --axis-tol")
    groups = _Groups(robot.njoints)
    for j in range(1, robot.njoints):
        if j not in kept:
            groups.union(j, robot.parents[j])
    g_st = groups.find(robot.frames[stance_fid].parentJoint)
    g_sw = groups.find(robot.frames[swing_fid].parentJoint)
    if g_st == g_sw:
        raise InputError(f"{path}: --stance-sole {opts.stance_sole} and --swing-sole {opts.swing_sole} are on one "
                         "rigid body (no kept joint between them): name the two soles")
    edges = [(groups.find(robot.parents[j]), groups.find(j), j) for j in kept]
    ankle0 = [j for a, b, j in edges if g_st in (a, b)]
    if len(ankle0) != 1:
        names = ", ".join(robot.names[j] for j in ankle0) or "none"
        raise InputError(f"{path}: the stance foot ({opts.stance_sole}) must hang on exactly one kept joint, "
                         f"the stance ankle; found {len(ankle0)} ({names}): lock the others with a smaller "
                         "--axis-tol or name another --stance-sole")
    o, R = frame_O(robot, data, stance_fid, ankle0[0], up, fwd)

    def to_O(p):
        d = R.T @ (np.asarray(p) - o)
        return np.array([d[0], d[2]]), float(d[1])

    # walk the group tree from the stance foot
    order, entry, children = [g_st], {g_st: None}, {g_st: []}
    i = 0
    while i < len(order):
        g = order[i]
        i += 1
        for a, b, j in sorted(edges, key=lambda e: e[2]):
            for here, there, reverse in ((a, b, False), (b, a, True)):
                if here == g and there not in entry:
                    entry[there] = (j, -kept[j] if reverse else kept[j], reverse)
                    children[g].append(there)
                    children[there] = []
                    order.append(there)
    members: dict[int, list[int]] = {}
    for j in range(1, robot.njoints):
        members.setdefault(groups.find(j), []).append(j)
    info = {}
    for g in order:
        inertia = pin.Inertia.Zero()
        for j in members[g]:
            inertia += data.oMi[j].act(robot.inertias[j])
        c, off = to_O(inertia.lever)
        yy = float(R[:, 1] @ inertia.inertia @ R[:, 1])
        body_joint = min(members[g])          # the group's top-most joint (parents come first)
        name = next(f.name for f in robot.frames if f.parentJoint == body_joint and f.type == pin.FrameType.BODY)
        info[g] = {"name": name, "mass": float(inertia.mass), "cm": c, "cm_y": off, "inertia": yy,
                   "members": [robot.names[j] for j in members[g]]}
        if g != g_st:
            j, s, reverse = entry[g]
            info[g].update(joint=robot.names[j], pin_joint=j, sign=int(s), point=to_O(data.oMi[j].translation)[0],
                           limits=(robot.lowerPositionLimit[robot.joints[j].idx_q],
                                   robot.upperPositionLimit[robot.joints[j].idx_q]))
    locked = {}
    for j in range(2, robot.njoints):
        if j not in kept and robot.joints[j].nq in (1, 2):
            jm = robot.joints[j]
            locked[robot.names[j]] = (float(q[jm.idx_q]) if jm.nq == 1
                                      else math.atan2(q[jm.idx_q + 1], q[jm.idx_q]))
        elif j not in kept:
            raise InputError(f"{path}: joint {robot.names[j]!r} has {robot.joints[j].nq} coordinates; only "
                             "1-dof and continuous joints can be locked")
    sole = to_O(data.oMf[stance_fid].translation)[0]
    return {"data": data, "q": q, "o": o, "R": R, "to_O": to_O, "order": order, "entry": entry,
            "children": children, "info": info, "stance": g_st, "swing": g_sw, "locked": locked,
            "ankle_height": float(-sole[1]), "stance_fid": stance_fid, "members": members}


def _geometry_points(robot, path, a, opts: ImportOptions, groups_wanted):
    """Collision-geometry points in frame O (x, z), per group, or None if there is no geometry."""
    pin = pinocchio()
    dirs = list(opts.package_dirs) + [str(p) for p in Path(path).resolve().parents]
    try:
        geom = pin.buildGeomFromUrdf(robot, str(path), pin.GeometryType.COLLISION, package_dirs=dirs)
    except (RuntimeError, ValueError, OSError) as e:
        raise InputError(f"{path}: cannot load the collision geometry ({one_line(e)}): give --package-dir DIR "
                         "where its package:// meshes are, or --foot-length HEEL,TOE and --height H") from None
    gdata = pin.GeometryData(geom)
    pin.updateGeometryPlacements(robot, a["data"], geom, gdata)
    import coal
    out: dict[int, list] = {}
    gof = {j: g for g, js in a["members"].items() for j in js}
    for k, go in enumerate(geom.geometryObjects):
        g = gof.get(go.parentJoint)
        if groups_wanted is not None and g not in groups_wanted:
            continue
        M = gdata.oMg[k]
        sh = go.geometry
        if isinstance(sh, coal.Box):
            local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * sh.halfSide
        elif isinstance(sh, (coal.Cylinder, coal.Capsule)):
            t = np.linspace(0, 2 * np.pi, 73)[:-1]
            ring = np.column_stack([np.cos(t), np.sin(t), np.zeros_like(t)]) * sh.radius
            ends = [ring + [0, 0, s * sh.halfLength] for s in (-1, 1)]
            local = np.vstack(ends)
            if isinstance(sh, coal.Capsule):
                local = np.vstack([local, [[0, 0, sh.halfLength + sh.radius]], [[0, 0, -sh.halfLength - sh.radius]]])
        elif isinstance(sh, coal.Sphere):
            local = np.vstack([np.eye(3), -np.eye(3)]) * sh.radius
        elif hasattr(sh, "vertices"):
            local = np.asarray(sh.vertices(), float)
        else:
            continue
        world = (M.rotation @ local.T).T + M.translation
        out.setdefault(g, []).extend(a["to_O"](p)[0] for p in world)
    return {g: np.array(v) for g, v in out.items()}


def foot_and_height(robot, path, a, opts: ImportOptions):
    """(heel, toe, H) from the stance foot's collision geometry and the whole robot's, or the overrides."""
    heel = toe = H = None
    if opts.foot_length is not None:
        heel, toe = opts.foot_length
    if opts.height is not None:
        H = opts.height
    if heel is None or H is None:
        pts = _geometry_points(robot, path, a, opts, None)
        if heel is None:
            foot = pts.get(a["stance"])
            if foot is None or not len(foot):
                raise InputError(f"{path}: the stance foot ({opts.stance_sole}) has no collision geometry to "
                                 "measure: give --foot-length HEEL,TOE (m from the ankle)")
            patch = foot[foot[:, 1] <= foot[:, 1].min() + SOLE_BAND]
            heel, toe = float(-patch[:, 0].min()), float(patch[:, 0].max())
        if H is None:
            # the highest of the collision geometry, the joints and the centres of mass
            tops = [float(v[:, 1].max()) for v in pts.values() if len(v)]
            tops += [float(i["cm"][1]) for i in a["info"].values()]
            tops += [float(i["point"][1]) for i in a["info"].values() if "point" in i]
            H = max(tops) + a["ankle_height"]
    if heel + toe <= 0:
        raise InputError(f"{path}: the stance foot measures heel {heel:g} m + toe {toe:g} m <= 0 from the ankle: "
                         "give --foot-length HEEL,TOE")
    return heel, toe, H


def build_model_dict(robot, path, opts: ImportOptions) -> tuple[dict, dict]:
    """The model table (as model_from_dict reads it) and the analysis it came from."""
    a = analyse(robot, path, opts)
    info, children, st = a["info"], a["children"], a["stance"]
    links, masses = [], []
    absdir: dict[str, float] = {"ground": 0.0}
    # where each group's entry joint sits: (parent link name, attach fraction)
    hang: dict[int, tuple[str, float]] = {}
    swing_ankle = None

    def add_link(name, parent, vec, joint=None, attach=1.0, limits=None):
        length = float(math.hypot(*vec))
        d = _angle(vec) if length > EPS else absdir[parent]
        link = {"name": name, "parent": parent}
        if joint:
            link["joint"] = joint
        link.update(length=length if length > EPS else 1.0, attach=attach,
                    offset=_wrap_deg(d - absdir[parent]))
        if limits is not None:
            link["limits"] = limits
        absdir[name] = d
        links.append(link)
        return name

    def add_mass(name, link, at, g):
        m = {"name": name, "link": link, "at": at, "mass": info[g]["mass"]}
        if info[g]["inertia"] > 0:
            m["inertia"] = info[g]["inertia"]
        masses.append(m)

    # the stance foot: fixed to the ground; its mass on a rigid root link from O (or at O)
    foot_cm = info[st]["cm"]
    (first,) = children[st]
    hang[first] = ("ground", 1.0)
    foot_mass_link = None
    if math.hypot(*foot_cm) > EPS and info[st]["mass"] > 0:
        foot_mass_link = add_link(f"{info[st]['name']}_cm", "ground", foot_cm)
        add_mass(info[st]["name"], foot_mass_link, 1.0, st)
    for g in a["order"][1:]:
        gi = info[g]
        P = gi["point"]
        parent, attach = hang[g]
        lo, hi = sorted((gi["sign"] * gi["limits"][0], gi["sign"] * gi["limits"][1]))
        limits = [max(math.degrees(lo), -180.0), min(math.degrees(hi), 180.0)]
        targets = [("child", c, info[c]["point"]) for c in children[g]] + [("cm", g, gi["cm"])]
        main = next((t for t in targets if math.hypot(*(t[2] - P)) > EPS), None)
        vec = (main[2] - P) if main is not None else np.array([0.0, 1.0])
        name = add_link(gi["name"], parent, vec, joint=gi["joint"], attach=attach, limits=limits)
        if parent == "ground":
            del links[-1]["attach"]
        length = math.hypot(*vec)
        for kind, ref, pt in targets:
            rel = pt - P
            along = float(rel @ vec) / length**2                 # fraction of the main link
            across = abs(rel[0] * vec[1] - rel[1] * vec[0]) / length
            if main is not None and (kind, ref) == main[:2]:
                where = (name, 1.0)
            elif math.hypot(*rel) <= EPS:
                where = (name, 0.0)
            elif main is not None and across <= EPS and 0.0 <= along <= 1.0:
                where = (name, along)                            # on the main link itself
            else:
                helper = add_link(f"{gi['name']}_to_{info[ref]['name'] if kind == 'child' else 'cm'}", name, rel,
                                  attach=0.0)
                where = (helper, 1.0)
            if kind == "child":
                hang[ref] = where
                if ref == a["swing"]:
                    if where[1] != 1.0:
                        raise InputError(f"{path}: the swing ankle joint {info[ref]['joint']} coincides with the "
                                         f"joint before it ({gi['joint']}): cannot place it")
                    swing_ankle = where[0]
            elif gi["mass"] > 0:
                add_mass(gi["name"], *where, g)
    if a["swing"] not in info:
        raise InputError(f"{path}: --swing-sole {opts.swing_sole} is not reached through kept joints")
    if swing_ankle is None:
        raise InputError(f"{path}: --swing-sole {opts.swing_sole} is on the stance foot's side of every kept joint")
    if foot_mass_link is None and info[st]["mass"] > 0:        # the foot's centre at O: on the root link's base
        root = next(l["name"] for l in links if l["parent"] == "ground")
        add_mass(info[st]["name"], root, 0.0, st)
    heel, toe, H = foot_and_height(robot, path, a, opts)
    model = {"name": opts.name or Path(path).stem, "H": H,
             "foot": {"heel": heel, "toe": toe, "ankle_height": a["ankle_height"]},
             "swing_ankle": swing_ankle, "links": links, "masses": masses}
    if opts.default_motion:
        model["default_motion"] = opts.default_motion
    model["urdf"] = {"file": str(path), "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest(),
                     "stance_sole": opts.stance_sole, "swing_sole": opts.swing_sole, "up": opts.up,
                     "forward": opts.forward, "axis_tol_deg": opts.axis_tol_deg,
                     "reference": f"srdf:{Path(opts.srdf).name}:{opts.state}" if opts.srdf else "neutral",
                     "signs": {info[g]["joint"]: info[g]["sign"] for g in a["order"][1:]},
                     "locked": a["locked"]}
    return model, a


# ---- writing the commented TOML ----

def _v(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return repr(0.0 if x == 0 else x)
    if isinstance(x, str):
        return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_v(i) for i in x) + "]"
    raise TypeError(type(x))


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else _v(k)


def to_toml(model: dict, a: dict, source, opts: ImportOptions) -> str:
    """A TOML text of ``model`` with comments a person can follow and edit."""
    import pinocchio as pin
    info = a["info"]
    total = sum(m["mass"] for m in model["masses"])
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d")
    u = model["urdf"]
    L = [f"# snapopt model imported from the URDF {u['file']} by `snapopt import-urdf` on {now}",
         f"# (Pinocchio {pin.__version__}; sha256 of the URDF {u['sha256']}).",
         f"# Options: --stance-sole {opts.stance_sole} --swing-sole {opts.swing_sole} --up {opts.up} "
         f"--forward {opts.forward} --axis-tol {opts.axis_tol_deg:g}"
         + (f" --srdf {Path(opts.srdf).name} --state {opts.state}" if opts.srdf else ""),
         "# Frame O: the stance ankle joint's origin; x forward and z up along the stance sole's axes.",
         f"# Kept joints ({len(u['signs'])}): revolute about +-y; angle = sign * URDF angle (see [urdf.signs]).",
         f"# Locked joints ({len(u['locked'])}): held at the reference posture ({u['reference']}), values in",
         "# [urdf.locked]; each rigid group of bodies is one link and one mass element (mass, centre,",
         "# inertia about y through its centre). Lateral offsets are dropped (planar model).",
         f"# Total mass {total:.6g} kg, {len(model['masses'])} mass elements. Edit freely; "
         "`snapopt check FILE --against URDF` compares it with Pinocchio.", ""]
    L.append(f"name = {_v(model['name'])}")
    L.append(f"H = {_v(model['H'])}  # m, stature: top of the collision geometry (or of a joint or centre) above the sole")
    if "default_motion" in model:
        L.append(f"default_motion = {_v(model['default_motion'])}")
    L.append(f"swing_ankle = {_v(model['swing_ankle'])}  # distal end = the swing ankle joint")
    f = model["foot"]
    L += ["", "[foot]",
          f"heel = {_v(f['heel'])}  # m behind the ankle" + ("" if opts.foot_length else
                                                            " (stance foot collision geometry, contact patch)"),
          f"toe = {_v(f['toe'])}  # m ahead of the ankle",
          f"ankle_height = {_v(f['ankle_height'])}  # m, O above the sole frame {opts.stance_sole}"]
    by_joint = {info[g]["joint"]: g for g in a["order"][1:]}
    for link in model["links"]:
        L.append("")
        if "joint" in link:
            g = by_joint[link["joint"]]
            rev = a["entry"][g][2]
            L.append(f"# group {info[g]['name']}: bodies of " + ", ".join(info[g]["members"])
                     + (" (joint walked backwards: its URDF parent is this link)" if rev else ""))
        L.append("[[links]]")
        for k, v in link.items():
            unit = {"length": "  # m", "offset": "  # deg", "limits": "  # deg, in snapopt's sign",
                    "attach": "  # fraction of the parent's length"}.get(k, "")
            L.append(f"{k} = {_v(v)}{unit}")
    for m in model["masses"]:
        L += ["", "[[masses]]"]
        for k, v in m.items():
            unit = {"mass": "  # kg", "inertia": "  # kg m^2 about y through the centre"}.get(k, "")
            L.append(f"{k} = {_v(v)}{unit}")
    L += ["", "# Provenance and joint map, read by `snapopt check --against`.", "[urdf]"]
    for k in ("file", "sha256", "stance_sole", "swing_sole", "up", "forward", "axis_tol_deg", "reference"):
        L.append(f"{k} = {_v(u[k])}")
    L += ["", "[urdf.signs]  # snapopt angle = sign * URDF angle"]
    L += [f"{_key(j)} = {s}" for j, s in u["signs"].items()]
    L += ["", "[urdf.locked]  # URDF value held (rad; m for a prismatic joint)"]
    L += [f"{_key(j)} = {_v(v)}" for j, v in u["locked"].items()]
    return "\n".join(L) + "\n"


def import_urdf(path, opts: ImportOptions | None = None) -> tuple[str, dict]:
    """(TOML text, model table) of the URDF at ``path``; the table is validated by the model loader."""
    from .model import model_from_dict
    opts = opts or ImportOptions()
    robot, path = load_robot(path)
    model, a = build_model_dict(robot, path, opts)
    text = to_toml(model, a, path, opts)
    model_from_dict(model, source=f"{path} (imported)")
    return text, model
