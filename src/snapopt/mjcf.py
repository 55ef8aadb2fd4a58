"""A MuJoCo model (MJCF text) of a snapopt model table, built from the table alone.

The multibody is made from the ``model`` table of a solution.json (links with parent,
attach, offset and length; masses with link, at and mass; the foot's heel and toe), not
from snapopt's kinematics code, so that MuJoCo's answers check snapopt's physics:

- every link is a massless body whose frame sits at its proximal end, the link running
  along its local +z; a child hangs ``attach`` x the parent's length up the parent's +z
  axis, turned by ``offset`` about +y; a jointed link has a hinge about +y there
  (docs/formats.md: directions from straight up, positive forward = a positive rotation
  about +y, so a link at direction phi points along (sin phi, 0, cos phi));
- every point mass is a body welded ``at`` x length along its link, with the mass and a
  tiny inertia (``POINT_INERTIA``; a true point mass has none);
- the root link hangs from a base body at frame O (the stance ankle, the origin). For
  inverse dynamics the base is planar (slide x, slide z, hinge y at O) so that
  ``mj_inverse`` gives the ground's wrench on the robot in its three dofs. For forward
  simulation the base is the stance foot: a box sole from -heel to toe whose bottom face
  is the ground plane z = 0 at O's height (the plane on which snapopt's ZMP lies), with
  the same planar dofs, standing on a floor plane with real contact.
"""
from __future__ import annotations

import math
from xml.sax.saxutils import quoteattr

POINT_INERTIA = 1e-9  # kg m^2, each principal axis of a point-mass body
BASE_JOINTS = ("base_x", "base_z", "base_pitch")   # slide x, slide z, hinge y at O
BASE_MASS = 1e-9      # kg at O: MuJoCo needs a mass on a moving body; its weight is removed
SOLE_THICKNESS = 0.02   # m, the simulated sole box, above the ground plane z = 0
SOLE_WIDTH = 0.10       # m, in y (the model is planar; contact needs an area)
# sole-floor contact: friction 1, and a stiff contact (time constant 2 ms; MuJoCo's default of
# 20 ms lets the sole sink 2 mm and tilt 0.3 deg under the robot's weight alone)
CONTACT = 'friction="1 0.005 0.0001" condim="3" solref="0.0005 1"'


def _f(v: float) -> str:
    return repr(float(v))


def _quat_y(angle: float) -> str:
    """Rotation by ``angle`` rad about +y as a MuJoCo quaternion (w x y z)."""
    return f"{_f(math.cos(angle / 2))} 0 {_f(math.sin(angle / 2))} 0"


def _base_joints(indent: str, armature: float = 0.0) -> list[str]:
    arm = f' armature="{_f(armature)}"' if armature else ""
    return [f'{indent}<joint name="base_x" type="slide" axis="1 0 0" pos="0 0 0"{arm}/>',
            f'{indent}<joint name="base_z" type="slide" axis="0 0 1" pos="0 0 0"{arm}/>',
            f'{indent}<joint name="base_pitch" type="hinge" axis="0 1 0" pos="0 0 0"{arm}/>']


def mjcf(model, gravity: float, *, foot_mass: float | None = None, timestep: float = 0.0005,
         joint_damping: float = 0.0) -> str:
    """MJCF text of ``model`` (a parsed model table: snapopt.model.Model).

    ``foot_mass`` None: the inverse-dynamics model (planar base at O, no contact).
    A number: the simulation model, whose base is a box sole of that mass on a floor.
    Body names: ``link:<name>``, ``mass:<name>``; joints carry the model's joint names.
    """
    children: dict[str, list] = {}
    for link in model.links:
        children.setdefault(link.parent, []).append(link)
    masses: dict[str, list] = {}
    for pm in model.masses:
        masses.setdefault(pm.link, []).append(pm)
    length = {l.name: l.length for l in model.links}

    def body(link, indent: str) -> list[str]:
        z0 = 0.0 if link.parent == "ground" else link.attach * length[link.parent]
        out = [f'{indent}<body name={quoteattr("link:" + link.name)} pos="0 0 {_f(z0)}" '
               f'quat="{_quat_y(link.offset)}">']
        if link.joint:
            out.append(f'{indent}  <joint name={quoteattr(link.joint)} type="hinge" axis="0 1 0" '
                       f'pos="0 0 0" limited="false" damping="{_f(joint_damping)}"/>')
        # the link's own frame at its proximal end: a site at each end for drawing
        out.append(f'{indent}  <site name={quoteattr("prox:" + link.name)} pos="0 0 0" size="0.005"/>')
        out.append(f'{indent}  <site name={quoteattr("dist:" + link.name)} pos="0 0 {_f(link.length)}" '
                   f'size="0.005"/>')
        for pm in masses.get(link.name, []):
            out.append(f'{indent}  <body name={quoteattr("mass:" + pm.name)} pos="0 0 {_f(pm.at * link.length)}">')
            out.append(f'{indent}    <inertial pos="0 0 0" mass="{_f(pm.mass)}" '
                       f'diaginertia="{_f(POINT_INERTIA)} {_f(POINT_INERTIA)} {_f(POINT_INERTIA)}"/>')
            out.append(f'{indent}  </body>')
        for child in children.get(link.name, []):
            out += body(child, indent + "  ")
        out.append(f"{indent}</body>")
        return out

    lines = ['<mujoco model="snapopt">',
             '  <compiler angle="radian" inertiafromgeom="false" boundmass="0" boundinertia="0"/>',
             f'  <option gravity="0 0 {_f(-gravity)}" timestep="{_f(timestep)}" integrator="implicitfast"/>',
             "  <worldbody>"]
    if foot_mass is None:
        lines.append('    <body name="base" pos="0 0 0">')
        lines += _base_joints("      ")
        lines.append(f'      <inertial pos="0 0 0" mass="{_f(BASE_MASS)}" '
                     f'diaginertia="{_f(POINT_INERTIA)} {_f(POINT_INERTIA)} {_f(POINT_INERTIA)}"/>')
    else:
        heel, toe = model.heel, model.toe

        def box(a, b):   # a solid box's moment of inertia about the axis normal to sides a, b
            return foot_mass * (a * a + b * b) / 12
        lines.append(f'    <geom name="floor" type="plane" size="5 5 0.1" pos="0 0 0" {CONTACT}/>')
        lines.append('    <body name="base" pos="0 0 0">')
        lines += _base_joints("      ")
        lines.append(f'      <geom name="sole" type="box" size="{_f((heel + toe) / 2)} {_f(SOLE_WIDTH / 2)} '
                     f'{_f(SOLE_THICKNESS / 2)}" pos="{_f((toe - heel) / 2)} 0 {_f(SOLE_THICKNESS / 2)}" '
                     f'{CONTACT}/>')
        lines.append(f'      <inertial pos="{_f((toe - heel) / 2)} 0 {_f(SOLE_THICKNESS / 2)}" mass="{_f(foot_mass)}" '
                     f'diaginertia="{_f(box(SOLE_WIDTH, SOLE_THICKNESS))} {_f(box(heel + toe, SOLE_THICKNESS))} '
                     f'{_f(box(heel + toe, SOLE_WIDTH))}"/>')
    for root in children.get("ground", []):
        lines += body(root, "      ")
    lines += ["    </body>", "  </worldbody>"]
    if foot_mass is not None:
        # the sole is the only geometry, so only sole-floor contact exists; per joint a torque
        # motor and a rate servo
        lines.append("  <actuator>")
        for link in model.links:
            if link.joint:
                lines.append(f'    <motor name={quoteattr(link.joint)} joint={quoteattr(link.joint)} '
                             'ctrllimited="false"/>')
                # damping towards a reference rate, integrated implicitly by implicitfast
                # (its gain kv is set per joint after compiling)
                lines.append(f'    <velocity name={quoteattr("rate:" + link.joint)} joint={quoteattr(link.joint)} '
                             'kv="1" ctrllimited="false"/>')
        lines.append("  </actuator>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def load(model, gravity: float, **kw):
    """Compile ``mjcf(model, gravity, **kw)``: (mujoco module, MjModel)."""
    import mujoco
    return mujoco, mujoco.MjModel.from_xml_string(mjcf(model, gravity, **kw))
