"""Design aid for the bundled walk3 / kid_walk3 snapshots (prints a motion file).

Each key posture is given in the world frame: the hip (x, z), both ankles (x, z), both
sole pitches, the trunk lean and, for the arms, shoulder and elbow angles. Two-link inverse
kinematics (knee forward) turns each leg into link directions, and the joint angles follow
from the model's rule (direction = parent's + offset + joint angle). Usage:

    python tools/walk3_snapshots.py paper > src/snapopt/data/motions/walk3.toml
    python tools/walk3_snapshots.py kid   > src/snapopt/data/motions/kid_walk3.toml
"""
import math
import sys


def leg(hip, ankle, thigh, shank):
    """Directions (rad, from up, + forward) of the thigh hip->knee and shank knee->ankle, knee forward."""
    dx, dz = ankle[0] - hip[0], ankle[1] - hip[1]
    d = math.hypot(dx, dz)
    if d > thigh + shank - 1e-6:
        raise SystemExit(f"out of reach: {d:.4f} > {thigh + shank:.4f}")
    # angle at the hip between hip->ankle and hip->knee (law of cosines)
    a = math.acos((thigh**2 + d**2 - shank**2) / (2 * thigh * d))
    base = math.atan2(dx, dz)           # direction of hip->ankle
    th = base - a                       # one of the two knee positions; the other below
    kx, kz = hip[0] + thigh * math.sin(th), hip[1] + thigh * math.cos(th)
    if kx < hip[0] + (ankle[0] - hip[0]) * (kz - hip[1]) / dz:   # knee must be ahead of the hip-ankle line
        th = base + a
        kx, kz = hip[0] + thigh * math.sin(th), hip[1] + thigh * math.cos(th)
    sh = math.atan2(ankle[0] - kx, ankle[1] - kz)
    return th, sh


MODELS = {
    "paper": dict(thigh=0.3430, shank=0.3444, heel=0.07, toe=0.14, V=0.27, dt=0.01,
                  name="walk3", upper=("trunk",), step=0.27, single=0.8, double=0.2, start=0.4, end=0.4,
                  hipz=0.66, clear=0.04, arms=True),
    "kid": dict(thigh=0.14, shank=0.14, heel=0.035, toe=0.065, V=0.11, dt=0.008,
                name="kid_walk3", upper=("pelvis", "torso", "head"), step=0.09, single=0.64,
                double=0.16, start=0.32, end=0.32, hipz=0.265, clear=0.015, arms=False),
}


def postures(c):
    """(t, hip x, right ankle (x, z), left ankle (x, z), which leg swings) of every key posture."""
    L, S, D, T0 = c["step"], c["single"], c["double"], c["start"]
    cl = c["clear"]
    fr = {0: 0.0, 1: L, 2: 2 * L}  # footprint x: right at 0 then 2L; left at 0, L, 2L
    out = []
    t = 0.0
    out.append((t, 0.02 * L / 0.27 * 0.6, (0, 0), (0, 0)))
    t = T0
    out.append((t, 0.15 * L, (0, 0), (0, 0)))                       # left lifts off
    out.append((t + S / 2, 0.3 * L, (0, 0), (0.45 * L, cl)))         # mid swing 1
    t += S
    out.append((t, 0.55 * L, (0, 0), (L, 0)))                         # left lands at L
    t += D
    out.append((t, 0.65 * L, (0, 0), (L, 0)))                         # right lifts off
    out.append((t + S / 2, 1.05 * L, (1.0 * L, cl), (L, 0)))          # mid swing 2
    t += S
    out.append((t, 1.45 * L, (2 * L, 0), (L, 0)))                     # right lands at 2L
    t += D
    out.append((t, 1.65 * L, (2 * L, 0), (L, 0)))                     # left lifts off
    out.append((t + S / 2, 1.92 * L, (2 * L, 0), (1.55 * L, cl)))     # mid swing 3
    t += S
    out.append((t, 2.02 * L, (2 * L, 0), (2 * L, 0)))                 # left lands beside right
    t += c["end"]
    out.append((t, 2.03 * L, (2 * L, 0), (2 * L, 0)))                 # standing
    # a posture halfway through every double-support phase (both feet down, the hip halfway),
    # so that the spline keeps both feet near their footprints
    mids = []
    for a, b in zip(out, out[1:]):
        if a[2][1] == 0 and a[3][1] == 0 and a[2] == b[2] and a[3] == b[3]:
            mids.append(((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, a[2], a[3]))
    return sorted(out + mids)


def main(which):
    c = MODELS[which]
    th_l, sh_l = c["thigh"], c["shank"]
    rows = []
    for i, (t, hx, ra, la) in enumerate(postures(c)):
        hip = (hx, c["hipz"])
        # right leg (the root chain ankle -> knee -> hip): shank up-direction = knee - ankle
        tr, sr = leg(hip, ra, th_l, sh_l)
        shank_st = sr + math.pi            # ankle -> knee
        thigh_st = tr + math.pi            # knee -> hip
        tl, sl = leg(hip, la, th_l, sh_l)  # thigh_sw hip -> knee, shank_sw knee -> ankle
        lean = 0.03
        a = {"ankle_st": shank_st, "knee_st": thigh_st - shank_st}   # right sole flat
        phase = math.sin(2 * math.pi * t / (c["single"] + c["double"]) / 2)
        if which == "paper":
            a["hip_st"] = lean - thigh_st
            a["hip_sw"] = tl - lean - math.pi
            a["knee_sw"] = sl - tl
            a["shoulder_1"] = math.radians(10) * phase
            a["elbow_1"] = math.radians(-20)
            a["shoulder_2"] = -math.radians(10) * phase
            a["elbow_2"] = math.radians(-20)
        else:
            a["hip_st"] = lean - thigh_st      # pelvis direction = lean
            a["waist"] = 0.0
            a["neck"] = 0.0
            a["hip_sw"] = tl - lean - math.pi
            a["knee_sw"] = sl - tl
        a["ankle_sw"] = sl - math.pi           # left sole flat: its ankle->knee direction
        # wrapped to (-180, 180] deg
        a = {k: (v + math.pi) % (2 * math.pi) - math.pi for k, v in a.items()}
        rows.append((t, a))
    total = rows[-1][0]
    L = c["step"]
    print(f"""# {c['name']}: from standing, three steps of the {which!r} model and back to standing, with
# double-support phases (docs/formats.md, "Walks"). Feet: right stays at x = 0 until its
# step to {2 * L:g} m; left steps to {L:g} m, then beside the right foot. The snapshots are key
# postures designed in the world frame (hip, both ankles, flat soles) with
# tools/walk3_snapshots.py, which prints this file.
name = "{c['name']}"
model = "{which}"
duration = {total:g}          # s
sample_time = {c['dt']:g}      # s
V = {c['V']:g}                 # m/s
band = 0.02
height = "stature"
interpolation = "cubic"

[steps]
first = "left"            # the left foot (the shank_sw leg) steps first
lengths = [{L:g}, {L:g}, 0.0]   # m, each landing ahead of the other foot's ankle
single = {c['single']:g}           # s of single support per step
double = {c['double']:g}           # s of double support between steps
start = {c['start']:g}            # s standing before the first step
""")
    for t, a in rows:
        print(f"[[snapshots]]\nt = {t:.6g}\n[snapshots.angles]")
        for k, v in a.items():
            print(f"{k} = {math.degrees(v):.3f}")
        print()


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "paper")
