"""The URDF importer and the cross-check against Pinocchio (needs the `urdf` extra, in `test`).

The small robots in tests/data/urdf/ are a planar biped (pelvis at the URDF origin, hips
0.1 m to each side, thigh and shank 0.4 m, ankle-to-sole 0.08 m, foot box 0.2 x 0.1 x
0.05 m from x = -0.07 to 0.13) and three variants: a knee axis tilted 0.01 deg, a battery
on a fixed joint, a thigh centre 5 cm off the sagittal plane.  Expected values below are
worked out by hand from those files.
"""
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import snapopt  # noqa: E402
from snapopt import physics  # noqa: E402
from snapopt.errors import InputError  # noqa: E402
from snapopt.model import model_from_dict  # noqa: E402
from snapopt.urdf import ImportOptions, import_urdf  # noqa: E402
from snapopt.urdf_check import PinSide, compare  # noqa: E402

DATA = Path(__file__).parent / "data" / "urdf"
OPTS = dict(stance_sole="l_sole", swing_sole="r_sole")


def imported(name, **kw):
    text, table = import_urdf(DATA / name, ImportOptions(**{**OPTS, **kw}))
    return text, model_from_dict(table, source=name)


def mass_xz(model, q=None):
    q = np.zeros((1, model.n_joints)) if q is None else np.asarray(q, float)[None, :]
    x, z = physics.mass_positions(model.kinematics(), q)
    return {n: (x[0, i], z[0, i]) for i, n in enumerate(model.mass_names)}


def test_planar_biped_joints_masses_lengths_and_inertias():
    _, m = imported("planar_biped.urdf")
    assert m.joints == ["l_ankle", "l_knee", "l_hip", "r_hip", "torso_pitch", "r_knee", "r_ankle"]
    # the stance leg is walked from the foot up, against its URDF direction: sign -1
    assert m.urdf["signs"] == {"l_ankle": -1, "l_knee": -1, "l_hip": -1, "r_hip": 1, "torso_pitch": 1,
                               "r_knee": 1, "r_ankle": 1}
    assert m.urdf["locked"] == {}
    assert m.total_mass == pytest.approx(48.0, abs=1e-12)
    assert (m.heel, m.toe, m.ankle_height) == pytest.approx((0.07, 0.13, 0.08), abs=1e-12)
    assert m.H == pytest.approx(1.2 + 0.08, abs=1e-12)       # the torso's centre, above the sole
    assert m.swing_ankle == "r_shank"
    # frame O at the left ankle (0, 0.1, -0.8) of the URDF: centres in (x, z)
    want = {"l_foot": (0.03, -0.04), "l_shank": (0, 0.2), "l_thigh": (0, 0.6), "pelvis": (0, 0.85),
            "torso": (0, 1.2), "r_thigh": (0, 0.6), "r_shank": (0, 0.2), "r_foot": (0.03, -0.04)}
    masses = {"l_foot": 1, "l_shank": 3, "l_thigh": 5, "pelvis": 10, "torso": 20, "r_thigh": 5, "r_shank": 3,
              "r_foot": 1}
    inertia = {"l_foot": 0.004, "l_shank": 0.03, "l_thigh": 0.05, "pelvis": 0.1, "torso": 0.5, "r_thigh": 0.05,
               "r_shank": 0.03, "r_foot": 0.004}
    got = mass_xz(m)
    assert set(got) == set(want)
    for pm in m.masses:
        np.testing.assert_allclose(got[pm.name], want[pm.name], atol=1e-12)
        assert pm.mass == pytest.approx(masses[pm.name], abs=1e-12)
        assert pm.inertia == pytest.approx(inertia[pm.name], abs=1e-12)
    length = {l.name: l.length for l in m.links}
    assert length["l_shank"] == pytest.approx(0.4) and length["l_thigh"] == pytest.approx(0.4)
    assert length["r_thigh"] == pytest.approx(0.4) and length["r_shank"] == pytest.approx(0.4)
    # bend the stance knee by +0.3 rad in the URDF: the thigh turns -0.3 rad about +y on the shank
    q = np.zeros(m.n_joints)
    q[m.joints.index("l_knee")] = -1 * 0.3
    kin = m.kinematics()
    px, pz = physics.points(kin, q[None], kin.prox)
    hip = [l.name for l in m.links].index("pelvis")
    np.testing.assert_allclose((px[0, hip], pz[0, hip]), (0.4 * math.sin(-0.3), 0.4 + 0.4 * math.cos(0.3)),
                               atol=1e-12)
    lim = dict(zip(m.joints, np.degrees(m.limits)))
    np.testing.assert_allclose(lim["l_knee"], np.degrees([-2.5, 0.0]), atol=1e-9)   # URDF [0, 2.5], sign -1
    np.testing.assert_allclose(lim["r_knee"], np.degrees([0.0, 2.5]), atol=1e-9)


def test_fixed_joint_is_lumped_with_its_parent():
    _, m = imported("fixed_battery.urdf")
    assert "battery" not in m.mass_names and m.total_mass == pytest.approx(50.0)
    torso = next(pm for pm in m.masses if pm.name == "torso")
    # torso 20 kg at (0, 0.3) and battery 2 kg at (0.1, 0.2) from the torso joint, (0, 0.9) in O
    c = (20 * np.array([0, 0.3]) + 2 * np.array([0.1, 0.2])) / 22
    inertia = 0.5 + 0.01 + 20 * np.sum((np.array([0, 0.3]) - c) ** 2) + 2 * np.sum((np.array([0.1, 0.2]) - c) ** 2)
    assert torso.mass == pytest.approx(22.0, abs=1e-12)
    assert torso.inertia == pytest.approx(inertia, abs=1e-12)
    np.testing.assert_allclose(mass_xz(m)["torso"], c + [0, 0.9], atol=1e-12)


def test_tilted_axis_is_kept_within_the_tolerance_and_locked_outside():
    _, m = imported("tilted_knee.urdf")                        # 0.01 deg < the default 0.05 deg
    assert "l_knee" in m.joints and m.urdf["signs"]["l_knee"] == -1
    _, m2 = imported("tilted_knee.urdf", axis_tol_deg=0.005)
    assert "l_knee" not in m2.joints and m2.urdf["locked"] == {"l_knee": 0.0}
    # shank (3 kg at 0.2 m) and thigh (5 kg at 0.6 m) are now one rigid leg
    leg = [pm for pm in m2.masses if pm.mass == pytest.approx(8.0)]
    assert len(leg) == 1
    np.testing.assert_allclose(mass_xz(m2)[leg[0].name], (0, 0.45), atol=1e-12)
    assert leg[0].inertia == pytest.approx(0.03 + 0.05 + 3 * 0.25**2 + 5 * 0.15**2, abs=1e-12)


def test_off_plane_offset_drops_out():
    _, flat = imported("planar_biped.urdf")
    _, off = imported("offplane_thigh.urdf")
    a, b = mass_xz(flat), mass_xz(off)
    for pm, pf in zip(off.masses, flat.masses):
        np.testing.assert_allclose(b[pm.name], a[pf.name], atol=1e-12)
        assert pm.inertia == pytest.approx(pf.inertia, abs=1e-12)
    # and the planar model is still exact for h_y
    assert all(r["ok"] for r in compare(off, DATA / "offplane_thigh.urdf", postures=5))


def _exact_triples(model, th, thd, thdd):
    """Positions at k-1, k, k+1 whose central difference (dt = 1) is the exact acceleration of
    snapopt's kinematics (CasADi AD of physics' forward kinematics), and the same for q."""
    import casadi as ca
    fk = physics.casadi_functions(model)["fk"]
    n = model.n_joints
    q, v, a = (ca.SX.sym(s, n) for s in "qva")
    out = []
    for p in fk(q)[:2]:
        pd = ca.jtimes(p, q, v)
        pdd = ca.jtimes(pd, q, v) + ca.jtimes(p, q, a)
        f = ca.Function("f", [q, v, a], [p, pd, pdd])
        p0, p1, p2 = (np.array(e).ravel() for e in f(th, thd, thdd))
        out.append((p0 - p1 + p2 / 2, p0, p0 + p1 + p2 / 2))
    qs = (th - thd + thdd / 2, th, th + thd + thdd / 2)
    return out[0], out[1], qs


@pytest.mark.parametrize("name", ["planar_biped.urdf", "fixed_battery.urdf", "offplane_thigh.urdf"])
def test_imported_model_matches_pinocchio(name):
    """FK, total mass, CM, h (computeCentroidalMomentum) and F_z, -M_y and the ZMP on the
    ground (RNEA's root wrench) against the shared physics, to 1e-9."""
    _, m = imported(name)
    assert all(r["ok"] for r in compare(m, DATA / name, postures=10, seed=3))
    ps = PinSide(m, DATA / name)
    rng = np.random.default_rng(7)
    spin = physics.spin_weights(m.kinematics(), m.inertia_vector)
    lo, hi = m.limits.T
    for _ in range(5):
        th = rng.uniform(lo, hi)
        thd, thdd = rng.uniform(-2, 2, m.n_joints), rng.uniform(-5, 5, m.n_joints)
        ref = ps.figures(th, thd, thdd)
        (xm, x, xp), (zm, z, zp), (qm, q, qp) = _exact_triples(m, th, thd, thdd)
        Fz, mMy = physics.zmp_moment(xm[None], x[None], xp[None], zm[None], z[None], zp[None], m.mass_vector, 1.0,
                                     physics.G, m.ankle_height, spin, qm[None], q[None], qp[None])
        assert abs(Fz[0, 0] - ref["Fz"]) < 1e-9
        assert abs(mMy[0, 0] - ref["minus_My"]) < 1e-9
        assert abs(mMy[0, 0] / Fz[0, 0] - ref["minus_My"] / ref["Fz"]) < 1e-9
        # and the figures are not trivially equal: the inertia and the ankle height both count
        no_spin = physics.zmp_moment(xm[None], x[None], xp[None], zm[None], z[None], zp[None], m.mass_vector, 1.0)[1]
        assert abs(no_spin[0, 0] - ref["minus_My"]) > 1e-4


@pytest.mark.slow
def test_check_against_exit_codes(tmp_path):
    out = tmp_path / "biped.toml"
    run = [sys.executable, "-m", "snapopt"]
    r = subprocess.run(run + ["import-urdf", str(DATA / "planar_biped.urdf"), "--out", str(out),
                              "--stance-sole", "l_sole", "--swing-sole", "r_sole"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "7 joints kept" in r.stdout and out.is_file()
    assert "# snapopt model imported from the URDF" in out.read_text()
    r = subprocess.run(run + ["check", str(out), "--against", str(DATA / "planar_biped.urdf")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count(" ok") == 4 and "note:" not in r.stdout
    edited = tmp_path / "edited.urdf"            # same robot, another file: still agrees, with a note
    edited.write_text((DATA / "planar_biped.urdf").read_text() + "<!-- edited -->\n")
    r = subprocess.run(run + ["check", str(out), "--against", str(edited)], capture_output=True, text=True)
    assert r.returncode == 0 and "its sha256 differs from urdf.sha256" in r.stdout
    # a model whose knee is taken as exactly +-y while the URDF's is tilted differs by more than 1e-9
    tilted = tmp_path / "tilted.toml"
    subprocess.run(run + ["import-urdf", str(DATA / "tilted_knee.urdf"), "--out", str(tilted),
                          "--stance-sole", "l_sole", "--swing-sole", "r_sole"], check=True, capture_output=True)
    r = subprocess.run(run + ["check", str(tilted), "--against", str(DATA / "tilted_knee.urdf")],
                       capture_output=True, text=True)
    assert r.returncode == 3 and "DIFFERS" in r.stdout
    # the imported model solves like any other
    m = snapopt.load_model(out)
    assert m.urdf["file"].endswith("planar_biped.urdf")


@pytest.mark.parametrize("args, needle", [
    (["--stance-sole", "l_sol", "--swing-sole", "r_sole"], "--stance-sole: no frame 'l_sol' in the URDF (did you mean 'l_sole'?)"),
    (["--stance-sole", "l_sole", "--swing-sole", "l_sole"], "are on one rigid body"),
    (["--stance-sole", "l_sole", "--swing-sole", "r_sole", "--up", "+x"], "must be perpendicular"),
    (["--stance-sole", "l_sole", "--swing-sole", "r_sole", "--forward", "+y"], "no revolute joint turns about"),
    (["--stance-sole", "l_sole", "--swing-sole", "r_sole", "--foot-length", "0.1"], "expected HEEL,TOE"),
])
@pytest.mark.slow
def test_unmappable_is_one_line_exit_2_and_writes_nothing(tmp_path, args, needle):
    out = tmp_path / "m.toml"
    r = subprocess.run([sys.executable, "-m", "snapopt", "import-urdf", str(DATA / "planar_biped.urdf"),
                        "--out", str(out), *args], capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and needle in r.stderr, r.stderr
    assert not out.exists()


@pytest.mark.slow
def test_not_a_urdf_is_exit_2(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'><joint></robot>")
    r = subprocess.run([sys.executable, "-m", "snapopt", "import-urdf", str(bad), "--out", str(tmp_path / "m.toml")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "bad.urdf: not a URDF that Pinocchio can read" in r.stderr


def test_missing_pinocchio_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pinocchio", None)        # import pinocchio -> ImportError
    with pytest.raises(InputError, match=r"pip install 'snapopt\[urdf\]'"):
        import_urdf(DATA / "planar_biped.urdf", ImportOptions(**OPTS))
    # the bundled talos model solves without it
    sol = snapopt.solve(snapopt.Problem("talos", "talos_walk"), solver="iterative")
    assert sol.feasible


def test_foot_length_and_height_overrides():
    _, m = imported("planar_biped.urdf", foot_length=(0.05, 0.1), height=1.5)
    assert (m.heel, m.toe, m.H) == (0.05, 0.1, 1.5)


def test_srdf_state_sets_the_locked_joints_only():
    _, m = imported("tilted_knee.urdf", axis_tol_deg=0.005, srdf=str(DATA / "tilted_knee.srdf"), state="bent")
    assert m.urdf["locked"] == {"l_knee": pytest.approx(0.3, abs=1e-15)}
    assert m.urdf["reference"] == "srdf:tilted_knee.srdf:bent"
    assert "torso_pitch" in m.joints                    # kept: at the URDF zero, not the state's 0.2
    # the knee held bent: everything above it leans back 0.3 rad (about +y) on the shank
    hip = np.array([0.4 * math.sin(-0.3), 0.4 + 0.4 * math.cos(0.3)])
    np.testing.assert_allclose(mass_xz(m)["pelvis"], hip + 0.05 * np.array([math.sin(-0.3), math.cos(0.3)]),
                               atol=1e-5)             # the knee axis is 0.01 deg off y: 5e-6 m here
    with pytest.raises(InputError, match=r"no state 'bend' \(did you mean 'bent'\?\)"):
        imported("tilted_knee.urdf", srdf=str(DATA / "tilted_knee.srdf"), state="bend")
