"""Walks: two feet, re-rooting, supports as data, per-sample bounds and foot tasks.

The physics checks here are built from the model table (the TOML file's links, offsets and
feet), not from snapopt's kinematics: ``table_posture`` walks the link tree by the rule of
docs/formats.md (direction = parent's + offset + joint angle) from the model's root foot,
then turns and moves the body so that the stance foot's sole is flat at its footprint.
"""
import copy
import json
import math

import numpy as np
import pytest

import snapopt
from snapopt import InputError, rooting, supports
from snapopt.cli import main
from snapopt.motion import motion_from_dict
from snapopt.tomlio import read_toml, resolve

from test_golden import JOINTS


def table_posture(model_name: str, q: dict, stance: str, footprint=(0.0, 0.0)):
    """Link ends {name: (x0, z0, x1, z1)} and feet {name: (ankle x, ankle z, pitch)} from the
    model's TOML table, for angles ``q`` (rad by joint name), with foot ``stance`` flat at
    ``footprint`` (its ankle's world x, z)."""
    d = read_toml(resolve(model_name, "models"))
    links = {l["name"]: l for l in d["links"]}
    direction, prox, dist = {}, {}, {}
    for l in d["links"]:                        # listed parent first
        parent = l["parent"]
        off = math.radians(l.get("offset", 0.0))
        j = q[l["joint"]] if "joint" in l else 0.0
        if parent == "ground":
            direction[l["name"]] = off + j
            prox[l["name"]] = np.zeros(2)
        else:
            direction[l["name"]] = direction[parent] + off + j
            at = l.get("attach", "distal")
            a = {"distal": 1.0, "proximal": 0.0}.get(at, at) if isinstance(at, str) else at
            prox[l["name"]] = prox[parent] + a * (dist[parent] - prox[parent])
        phi = direction[l["name"]]
        dist[l["name"]] = prox[l["name"]] + l["length"] * np.array([math.sin(phi), math.cos(phi)])
    feet = {}
    for f in d["feet"]:
        link = links[f["link"]]
        if link["parent"] == "ground":
            feet[f["name"]] = (prox[f["link"]], 0.0)                 # its sole is "up" = 0
        else:
            feet[f["name"]] = (dist[f["link"]], direction[f["link"]] - math.pi - q[f["joint"]])
    # turn the body about the stance ankle so that its sole is flat, then move it there
    a0, p0 = feet[stance]
    c, s = math.cos(-p0), math.sin(-p0)

    def place(p):   # a rotation by -p0 of vectors (sin phi, cos phi): phi -> phi - p0
        v = p - a0
        return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1]]) + np.asarray(footprint)

    ends = {n: (*place(prox[n]), *place(dist[n])) for n in links}
    return ends, {n: (*place(a), p - p0) for n, (a, p) in feet.items()}


def angles(problem, q_row):
    return dict(zip(problem.joints, q_row))


# ---------------------------------------------------------------- model and rooting

def test_bundled_models_have_two_feet():
    for name in ("paper", "kid"):
        m = snapopt.load_model(name)
        assert [f.name for f in m.feet] == ["right", "left"]
        assert [f.root for f in m.feet] == [True, False]
        assert m.joints[-1] == "ankle_sw" and m.feet[0].joint == "ankle_st"


@pytest.mark.parametrize("model_name", ["paper", "kid"])
def test_rooting_at_either_foot_gives_the_same_world_posture(model_name):
    """Same q rooted at either foot: the same world posture (rigid links, same directions),
    once each is placed where the other puts its footprint; compared with the table's own
    forward kinematics."""
    p = snapopt.Problem(model_name, {"paper": "walk3", "kid": "kid_walk3"}[model_name])
    m = p.model
    rng = np.random.default_rng(3)
    lim = m.limits
    qs = rng.uniform(lim[:, 0] * 0.5, lim[:, 1] * 0.5, size=(5, m.n_joints))
    names = [l.name for l in m.links]
    lengths = {l.name: l.length for l in m.links}
    for q in qs:
        qa = angles(p, q)
        ends_r, feet_r = table_posture(model_name, qa, "right")
        # the left foot's ankle and pitch with the right foot flat at the origin
        lx, lz, lp = feet_r["left"]
        # rooted at the left foot, placed at that footprint, and turned by its pitch: rooting
        # puts the left sole flat, so compare with the table posture turned the same way
        ends_l, feet_l = table_posture(model_name, qa, "left", (lx, lz))
        kin_l = rooting.rooted(m, 1)
        from snapopt import physics
        x0, z0 = physics.points(kin_l, q[None], kin_l.prox)
        x1, z1 = physics.points(kin_l, q[None], kin_l.dist)
        for i, n in enumerate(names):
            got = np.array([x0[0, i], z0[0, i], x1[0, i], z1[0, i]]) + [lx, lz, lx, lz]
            np.testing.assert_allclose(got, ends_l[n], atol=1e-12, err_msg=n)
            # rigid links
            assert math.hypot(got[2] - got[0], got[3] - got[1]) == pytest.approx(lengths[n], abs=1e-12)
        # the two rootings differ by the whole-body turn lp about the left ankle: every link
        # direction differs by exactly lp, the relative directions (joint angles) not at all
        kin_r = rooting.rooted(m, 0)
        phi_r = physics.link_directions(kin_r, q[None])[0]
        phi_l = physics.link_directions(kin_l, q[None])[0]
        np.testing.assert_allclose(phi_r - phi_l, lp, atol=1e-12)
        assert rooting.pitch(m, q, 1, 0) == pytest.approx(lp, abs=1e-12)
        assert rooting.pitch(m, q, 0, 1) == pytest.approx(-lp, abs=1e-12)
        # with the left sole flat (its ankle angle set by flat_angle), both rootings are one
        # and the same world posture, link for link
        q2 = q.copy()
        q2[m.joints.index("ankle_sw")] = rooting.flat_angle(m, q, 1)
        e_r, f_r = table_posture(model_name, angles(p, q2), "right")
        assert f_r["left"][2] == pytest.approx(0.0, abs=1e-12)
        e_l, _ = table_posture(model_name, angles(p, q2), "left", f_r["left"][:2])
        for n in names:
            np.testing.assert_allclose(e_r[n], e_l[n], atol=1e-12, err_msg=n)


def test_world_positions_follow_the_stance_footprint():
    """Problem.positions at a sample rooted at the left foot equals the table's posture with
    the left foot flat at its footprint (walk3 at t = 1.8 s: left on the ground at 0.27 m)."""
    p = snapopt.Problem("paper", "walk3")
    k = int(round(1.8 / p.dt))
    assert p.root[k] == 1 and p.origin[k, 0] == pytest.approx(0.27)
    x, z = p.positions(p.q_ref[k:k + 1].repeat(p.K + 1, 0))
    ends, feet = table_posture("paper", angles(p, p.q_ref[k]), "left", (0.27, 0.0))
    d = read_toml(resolve("paper", "models"))
    links = {l["name"]: l for l in d["links"]}
    for i, mass in enumerate(d["masses"]):
        x0, z0, x1, z1 = ends[mass["link"]]
        at = mass.get("at", 0.5)
        assert x[k, i] == pytest.approx(x0 + at * (x1 - x0), abs=1e-12)
        assert z[k, i] == pytest.approx(z0 + at * (z1 - z0), abs=1e-12)
    assert links  # the table was read


# ---------------------------------------------------------------- supports

def test_short_form_expands_to_the_hand_written_contact_list():
    p = snapopt.Problem("paper", "walk3")
    got = [(c.foot, c.x, round(c.t_from, 9), round(c.t_to, 9)) for c in p.contacts]
    # standing 0.4 s, then three steps of 0.8 s single support with 0.2 s double support
    # between them; left lands 0.27 ahead of right, right 0.27 ahead of left, left beside right
    assert got == [("left", 0.0, 0.0, 0.4), ("right", 0.0, 0.0, 1.4), ("left", 0.27, 1.2, 2.4),
                   ("right", 0.54, 2.2, 3.6), ("left", 0.54, 3.2, 3.6)]


def test_zmp_bounds_from_contacts_match_hand_computed_values():
    """paper foot: heel 0.07, toe 0.14 m. Single support on the right foot at x = 0 (t = 0.8 s):
    [-0.07, 0.14]; double support, right at 0 and left at 0.27 (t = 1.3 s): rear heel -0.07 to
    front toe 0.41; single support on the left foot (t = 2.0 s): [0.20, 0.41]."""
    p = snapopt.Problem("paper", "walk3")
    for t, lo, hi, root in ((0.8, -0.07, 0.14, 0), (1.3, -0.07, 0.41, 1), (2.0, 0.20, 0.41, 1),
                            (0.2, -0.07, 0.14, 0), (3.4, 0.47, 0.68, 0)):
        k = int(round(t / p.dt))
        assert (p.zmp_lower[k], p.zmp_upper[k]) == pytest.approx((lo, hi), abs=1e-12), t
        assert p.root[k] == root, t


def test_contact_foot_task_is_its_footprint_and_flat():
    p = snapopt.Problem("paper", "walk3")
    k = int(round(1.3 / p.dt))          # double support: the task foot (right, not the root) is down
    assert p.root[k] == 1
    np.testing.assert_allclose(p.ankle_ref[k], [0.0, 0.0], atol=1e-15)
    assert p.pitch_ref[k] == 0.0
    # the swing path leaves and lands on the footprints: right swings 1.4 .. 2.2 s, 0 -> 0.54 m
    k0, k1 = int(round(1.41 / p.dt)), int(round(2.19 / p.dt))
    assert p.ankle_ref[k0, 0] == pytest.approx(0.0, abs=0.01)
    assert p.ankle_ref[k1, 0] == pytest.approx(0.54, abs=0.01)


def _walk3_with(**changes):
    d = copy.deepcopy(snapopt.load_motion("walk3").raw)
    d.pop("steps")
    d.update(changes)
    return d


GOOD = [{"foot": "right", "x": 0.0, "from": 0.0, "to": 1.4}, {"foot": "left", "x": 0.0, "from": 0.0, "to": 0.4},
        {"foot": "left", "x": 0.27, "from": 1.2, "to": 2.4}, {"foot": "right", "x": 0.54, "from": 2.2, "to": 3.6},
        {"foot": "left", "x": 0.54, "from": 3.2, "to": 3.6}]


def test_long_form_equals_the_short_form():
    a = snapopt.Problem("paper", "walk3")
    b = snapopt.Problem("paper", motion_from_dict(_walk3_with(contacts=GOOD), source="long.toml"))
    np.testing.assert_array_equal(a.root, b.root)
    np.testing.assert_allclose(a.zmp_lower, b.zmp_lower, atol=1e-12)
    np.testing.assert_allclose(a.zmp_upper, b.zmp_upper, atol=1e-12)
    np.testing.assert_allclose(a.ankle_ref, b.ankle_ref, atol=1e-9)


def _bad(i, **c):
    cs = copy.deepcopy(GOOD)
    cs[i].update(c)
    return cs


BAD_CONTACTS = {
    "overlap": (_bad(2, **{"from": 0.3, "to": 2.4}), "contacts[2]", "overlaps contacts[1]"),
    "gap": (_bad(2, **{"from": 1.5}), "contacts", "no foot is on the ground from 1.4 s to 1.5 s"),
    "moves": (GOOD[:2] + [{"foot": "left", "x": 0.1, "from": 0.4, "to": 0.5},
                          {"foot": "left", "x": 0.27, "from": 1.2, "to": 2.4}] + GOOD[3:],
              "contacts[2].x", "moves during its contact"),
    "too long": (_bad(2, x=1.6), "contacts[2].x", "longer than the legs reach"),
    "unknown foot": (_bad(2, foot="lfet"), "contacts[2].foot", "did you mean 'left'?"),
}


@pytest.mark.parametrize("case", sorted(BAD_CONTACTS))
def test_bad_contact_lists_are_exit_2_with_one_line(case, tmp_path, capsys):
    contacts, field, words = BAD_CONTACTS[case]
    d = _walk3_with(contacts=contacts)
    with pytest.raises(InputError) as e:
        snapopt.Problem("paper", motion_from_dict(d, source="bad.toml"))
    assert f"bad.toml: {field}: " in str(e.value) and words in str(e.value), str(e.value)
    path = tmp_path / "bad.toml"
    path.write_text(_toml(d))
    out = tmp_path / "out"
    code = main(["solve", "--motion", str(path), "--out", str(out), "--no-plots", "-q"])
    _, err = capsys.readouterr()
    lines = [l for l in err.splitlines() if l.strip()]
    assert code == 2 and len(lines) == 1 and f"{path}: {field}: " in lines[0] and words in lines[0], err
    assert not out.exists()


def test_short_form_step_too_long_names_the_step():
    d = copy.deepcopy(snapopt.load_motion("walk3").raw)
    d["steps"]["lengths"] = [0.27, 1.5, 0.0]
    with pytest.raises(InputError, match=r"^w\.toml: steps\.lengths\[1\]: a step longer than the legs reach"):
        snapopt.Problem("paper", motion_from_dict(d, source="w.toml"))


def _toml(d) -> str:
    lines = []
    for k, v in d.items():
        if not isinstance(v, (list, dict)):
            lines.append(f"{k} = {json.dumps(v)}")
    for key in ("contacts", "snapshots"):
        for item in d.get(key, []):
            lines.append(f"[[{key}]]")
            for k, v in item.items():
                if not isinstance(v, dict):
                    lines.append(f"{k} = {json.dumps(v)}")
            for k, v in item.items():
                if isinstance(v, dict):
                    lines.append(f"[{key}.{k}]")
                    lines += [f"{kk} = {json.dumps(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- plausibility

def sole_corners(p, foot_index, x, z, pitch):
    """Heel and toe (x, z) of a sole whose ankle is at (x, z) with pitch (+ toe down)."""
    f = p.model.feet[foot_index]
    fwd = np.stack([np.cos(pitch), -np.sin(pitch)], -1)
    down = -f.ankle_height * np.stack([np.sin(pitch), np.cos(pitch)], -1)
    a = np.stack([x, z], -1)
    return a - f.heel * fwd + down, a + f.toe * fwd + down


@pytest.mark.parametrize("model_name, motion", [("paper", "walk3"), ("kid", "kid_walk3")])
def test_snapshots_keep_both_feet_above_the_floor(model_name, motion):
    """At every snapshot, rooted at the foot on the ground then, neither sole goes through
    the floor (z = 0) by more than 1 mm, and the feet on the ground are at their footprints."""
    p = snapopt.Problem(model_name, motion)
    for s in p.motion.snapshots:
        k = int(round(s.t / p.dt))
        q = p.q_ref[k]
        stance = p.model.feet[p.root[k]].name
        _, feet = table_posture(model_name, angles(p, q), stance, tuple(p.origin[k]))
        for g, f in enumerate(p.model.feet):
            x, z, pitch = feet[f.name]
            for cx, cz in sole_corners(p, g, np.array(x), np.array(z), np.array(pitch)):
                assert cz >= -1e-3, (s.t, f.name, cz)
            if p.plan.contact[k, g]:
                assert (x, z) == pytest.approx((p.plan.footprint[k, g], f.ankle_height), abs=1e-3), (s.t, f.name)
                assert abs(pitch) <= 1e-3


# ---------------------------------------------------------------- solving

def test_single_support_contact_list_reproduces_the_walk_golden():
    """walk with an explicit contact list (the right foot at x = 0 throughout, the left
    swinging) is today's single-support problem: the same answer as the golden file."""
    d = copy.deepcopy(snapopt.load_motion("walk").raw)
    d["contacts"] = [{"foot": "right", "x": 0.0, "from": 0.0, "to": 1.0}]
    p = snapopt.Problem("paper", motion_from_dict(d, source="walk_ss.toml"))
    legacy = snapopt.Problem("paper", "walk")
    np.testing.assert_array_equal(p.zmp_lower, legacy.zmp_lower)
    np.testing.assert_array_equal(p.zmp_upper, legacy.zmp_upper)
    np.testing.assert_allclose(p.ankle_ref, legacy.ankle_ref, atol=1e-15)
    # The paper's mass step: its joint update holds the left sole's pitch with ankle_sw alone
    # (a massless joint), so the answer is the single-support one. (The joint step, the
    # default, minimises the objective with the pitch held, which moves the other joints
    # too: a walk's own problem. The golden file holds the single-support joint step.)
    sol = snapopt.solve(p, solver="iterative", step="mass")
    want = snapopt.solve(legacy, solver="iterative", step="mass")
    cols = [p.joints.index(j) for j in JOINTS]
    assert sol.status == want.status == "converged" and sol.iterations == want.iterations
    np.testing.assert_allclose(sol.q[:, cols], want.q[:, cols], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(sol.zmp, want.zmp, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(sol.hn, want.hn, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("model_name, motion", [("paper", "walk3"), ("kid", "kid_walk3")])
def test_walk3_iterative_is_feasible_and_contact_feet_stay_flat(model_name, motion):
    p = snapopt.Problem(model_name, motion)
    sol = snapopt.solve(p, solver="iterative")
    assert sol.feasible and sol.status == "converged", sol.message
    # the reference broke the bounds: there was work to do
    assert sol.initial["metrics"]["max_zmp_violation_m"] > 0.01
    check_walk(p, sol, model_name)


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["nlp", "qp"])
@pytest.mark.parametrize("model_name, motion", [("paper", "walk3"), ("kid", "kid_walk3")])
def test_walk3_nlp_and_qp_are_feasible_and_contact_feet_stay_flat(model_name, motion, solver):
    p = snapopt.Problem(model_name, motion)
    sol = snapopt.solve(p, solver=solver)
    assert sol.feasible and sol.status == "converged", sol.message
    check_walk(p, sol, model_name)


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["iterative", "nlp", "qp"])
def test_cli_solve_walk3_exits_0(solver, tmp_path, capsys):
    out = tmp_path / solver
    assert main(["solve", "--motion", "walk3", "--solver", solver, "--out", str(out), "--no-plots", "-q"]) == 0
    d = json.loads((out / "solution.json").read_text())
    assert d["feasible"] is True and d["schema"] == "snapopt.solution/2"


def check_walk(p, sol, model_name):
    """Every contact foot flat at its footprint within 1 mm (by the table's own kinematics),
    no sole through the floor, and the ZMP recomputed from the positions inside the bounds."""
    for k in range(0, p.K + 1, 3):
        stance = p.model.feet[p.root[k]].name
        _, feet = table_posture(model_name, angles(p, sol.q[k]), stance, tuple(p.origin[k]))
        for g, f in enumerate(p.model.feet):
            if p.plan.contact[k, g]:
                x, z, pitch = feet[f.name]
                assert math.hypot(x - p.plan.footprint[k, g], z - f.ankle_height) <= 1e-3, (k, f.name)
                assert abs(pitch) <= 1e-3, (k, f.name)
            x, z, pitch = feet[f.name]
            for cx, cz in sole_corners(p, g, np.array(x), np.array(z), np.array(pitch)):
                assert cz >= -1e-3, (k, f.name, cz)
    # the ZMP inside the stepping support region, recomputed from the world positions
    x, z = p.positions(sol.q)
    w, dt = p.w, p.dt
    ax = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt**2
    az = (z[2:] - 2 * z[1:-1] + z[:-2]) / dt**2
    zmp = ((az + 9.81) * x[1:-1] - ax * z[1:-1]) @ w / ((az + 9.81) @ w)
    assert np.all(zmp >= p.zmp_lower[1:-1] - p.zmp_tol) and np.all(zmp <= p.zmp_upper[1:-1] + p.zmp_tol)


def test_an_end_posture_off_its_footprint_is_a_warning():
    """The first snapshot with the left knee bent 10 deg more lifts the left foot, which the
    contacts put on the ground at t = 0: a FootprintWarning, and the task there is the fixed
    posture's own (the end samples are not adapted)."""
    from snapopt.problem import FootprintWarning
    d = copy.deepcopy(snapopt.load_motion("walk3").raw)
    d["snapshots"][0]["angles"]["knee_sw"] += 10.0
    with pytest.warns(FootprintWarning, match=r"first snapshot holds foot 'left' \d+\.\d mm from its footprint"):
        p = snapopt.Problem("paper", motion_from_dict(d, source="lifted.toml"))
    ax, az = p.task_ankle(p.q_ref)
    assert (ax[0, 0], az[0, 0]) == pytest.approx(tuple(p.ankle_ref[0]), abs=1e-15)
    assert az[0, 0] > 0.01


def test_check_describes_a_walk(capsys):
    path = resolve("walk3", "motions")
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    # 0.4 s standing + 2 x 0.2 s double support + 0.4 s at the end, at 10 ms (closed intervals)
    assert "a walk of 5 contacts, footprints from 0 to 0.54 m, double support at 124 of 361 samples" in out


def _paper_dict():
    return copy.deepcopy(read_toml(resolve("paper", "models")))


def test_feet_without_foot_table_or_swing_ankle():
    from snapopt.model import model_from_dict
    d = _paper_dict()
    d.pop("foot")
    d.pop("swing_ankle")
    d["feet"][0].update(heel=0.05, toe=0.12)
    d["feet"][1].update(heel=0.06, toe=0.13, ankle_height=0.02)
    m = model_from_dict(d, source="m.toml")
    assert (m.heel, m.toe) == (0.05, 0.12) and m.swing_ankle == "shank_sw"
    assert m.feet[1].ankle_height == 0.02
    d["feet"][1].pop("heel")
    with pytest.raises(InputError, match=r"^m\.toml: feet\[1\]\.heel: missing required field"):
        model_from_dict(d, source="m.toml")


@pytest.mark.parametrize("change, field, words", [
    (lambda d: d["feet"].pop(), "feet", "need exactly two feet"),
    (lambda d: d["feet"].__setitem__(1, {"name": "left", "link": "shank_st"}), "feet",
     "exactly one foot must be on the root link"),
    (lambda d: d["feet"][1].update(joint="knee_sw"), "feet[1].joint", "already belongs to a link"),
    (lambda d: d["feet"][1].update(link="shin_sw"), "feet[1].link", "did you mean 'shank_sw'?"),
    (lambda d: d["feet"][0].update(joint="ankle_x"), "feet[0].joint", "uses its joint 'ankle_st'"),
    (lambda d: d["feet"][1].update(name="right"), "feet[1].name", "duplicate foot name 'right'"),
])
def test_bad_feet_are_one_line_errors(change, field, words):
    from snapopt.model import model_from_dict
    d = _paper_dict()
    change(d)
    with pytest.raises(InputError) as e:
        model_from_dict(d, source="m.toml")
    assert str(e.value).startswith(f"m.toml: {field}: ") and words in str(e.value), str(e.value)
