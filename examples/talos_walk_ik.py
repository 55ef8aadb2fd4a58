"""Snapshots of the bundled `talos_walk` motion, by inverse kinematics on the `talos` model.

One single-support step on the left foot: the hip moves from 9.5 cm behind to 9.5 cm ahead
of the stance ankle at a constant height (0.68 m), pelvis, torso and swing foot level, elbows
bent 20 deg; the swing ankle goes from 22 cm behind to 22 cm ahead, 5 mm above its ground
height at both ends and 6 cm at mid-step, so the swing sole stays above the floor.  The
swing foot speeds up through the step (x = s - 0.5 s (1 - s) of the way at time fraction s),
which keeps the reference's h_C near zero; its ZMP leaves the foot by 15 mm.  Every target is met by a
least-squares solve (scipy) on snapopt's planar forward kinematics of the model.

    python examples/talos_walk_ik.py [OUT_DIR]   # default ./talos-out

writes OUT_DIR/talos_walk.toml (the bundled motion is this file), solves it with the
iterative scheme and writes the solution and its figures there.
"""
import math
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

import snapopt
from snapopt import physics

DURATION, SAMPLE_TIME = 0.8, 0.008
HIP_Z, HIP_X = 0.68, 0.095          # m above the stance ankle; +-m about it
STEP, LIFT, END_LIFT = 0.22, 0.06, 0.005
WARP = 0.5
FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)
SOLVED = ("leg_left_5_joint", "leg_left_4_joint", "leg_left_3_joint", "torso_2_joint",
          "leg_right_3_joint", "leg_right_4_joint", "leg_right_5_joint")
FIXED = {"arm_left_4_joint": -20.0, "arm_right_4_joint": -20.0, "head_1_joint": 0.0,
         "arm_left_7_joint": 0.0, "arm_right_7_joint": 0.0}   # deg


def targets(s):
    smooth = s - WARP * s * (1 - s)   # the swing foot speeds up: keeps h_C near 0
    return {"hip": (-HIP_X + 2 * HIP_X * s, HIP_Z),
            "ankle": (-STEP + 2 * STEP * smooth, END_LIFT + (LIFT - END_LIFT) * math.sin(math.pi * s))}


def solve_posture(model, s, guess):
    kin = model.kinematics()
    names = [l.name for l in model.links]
    idx = {j: i for i, j in enumerate(model.joints)}
    zero = physics.link_directions(kin, np.zeros((1, model.n_joints)))[0]
    level = [names.index(n) for n in ("base_link", "torso_2_link", "leg_right_5_link")]
    hip, sw = names.index("leg_right_3_link"), names.index(model.swing_ankle)
    tg = targets(s)

    def full(u):
        q = np.zeros(model.n_joints)
        for j, v in FIXED.items():
            q[idx[j]] = math.radians(v)
        for j, v in zip(SOLVED, u):
            q[idx[j]] = v
        return q

    def residual(u):
        q = full(u)[None, :]
        px, pz = physics.points(kin, q, kin.prox)
        ex, ez = physics.points(kin, q, kin.dist)
        phi = physics.link_directions(kin, q)[0]
        return np.r_[px[0, hip] - tg["hip"][0], pz[0, hip] - tg["hip"][1],
                     ex[0, sw] - tg["ankle"][0], ez[0, sw] - tg["ankle"][1], phi[level] - zero[level]]

    lim = model.limits[[idx[j] for j in SOLVED]]
    r = least_squares(residual, guess, bounds=(lim[:, 0], lim[:, 1]), xtol=1e-14, ftol=1e-14, gtol=1e-14)
    if np.max(np.abs(r.fun)) > 1e-9:
        raise SystemExit(f"IK did not meet the targets at s = {s}: residual {np.max(np.abs(r.fun)):.3g}")
    return full(r.x), r.x


def motion_text() -> str:
    """The talos_walk motion file."""
    model = snapopt.load_model("talos")
    guess = np.radians([10.0, -30.0, 20.0, 0.0, -20.0, 30.0, -10.0])
    lines = ["# One single-support step of the talos model (left foot down), snapshots by inverse",
             "# kinematics: written by examples/talos_walk_ik.py (angles in degrees).",
             'name = "talos_walk"', 'model = "talos"', f"duration = {DURATION}  # s",
             f"sample_time = {SAMPLE_TIME}  # s (K = 100)",
             f"V = {2 * HIP_X / DURATION:g}  # m/s, the hip's mean speed", "band = 0.02", 'height = "stature"',
             'interpolation = "cubic"']
    for s in FRACTIONS:
        q, guess = solve_posture(model, s, guess)
        lines += ["", "[[snapshots]]", f"t = {s * DURATION:g}", "[snapshots.angles]"]
        lines += [f"{j} = {math.degrees(v):.6f}" for j, v in zip(model.joints, q)]
    return "\n".join(lines) + "\n"


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "talos-out")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "talos_walk.toml"
    path.write_text(motion_text(), encoding="utf-8")
    sol = snapopt.solve(snapopt.Problem("talos", path), solver="iterative")
    print(f"{path}: {sol.status}, feasible={sol.feasible}, {sol.iterations} iterations")
    sol.save(out)
    snapopt.plot.report(sol, out)


if __name__ == "__main__":
    main()
