"""Closed forms of the two optional physics terms: ankle height and link rotational inertia.

Plus the bundled talos model, which uses both, solved by every backend.
"""
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import snapopt
from support import check_recomputation
from snapopt import physics
from snapopt.evaluate import criteria
from snapopt.model import model_from_dict
from snapopt.motion import motion_from_dict


def spinning_link(inertia=0.7, mass=2.0, d=0.0):
    """One jointed link whose only mass sits at its proximal end, O: turning the joint spins
    the mass about its own centre, which never moves."""
    return model_from_dict({"name": "spin", "H": 1.0, "foot": {"heel": 0.1, "toe": 0.1, "ankle_height": d},
                            "swing_ankle": "a",
                            "links": [{"name": "a", "parent": "ground", "joint": "j", "length": 1.0}],
                            "masses": [{"name": "m", "link": "a", "at": 0.0, "mass": mass, "inertia": inertia}]})


def test_rigid_link_spinning_about_its_centre():
    """ZMP moment -I phi_ddot and h = I phi_dot, with the same differences as the positions."""
    I, dt = 0.7, 0.01
    m = spinning_link(I)
    kin = m.kinematics()
    spin = physics.spin_weights(kin, m.inertia_vector)
    assert spin.tolist() == [I]
    t = np.arange(7) * dt
    q = (0.3 * t + 4.0 * t**2 - 20.0 * t**3)[:, None]           # phi = q (root link, offset 0)
    x, z = physics.mass_positions(kin, q)
    assert np.all(x == 0.0) and np.all(z == 0.0)
    zmp, Fz, mMy = physics.zmp_trajectory(x, z, m.mass_vector, dt, physics.G, 0.0, spin, q)
    phi_dd = (q[2:, 0] - 2 * q[1:-1, 0] + q[:-2, 0]) / dt**2
    np.testing.assert_allclose(Fz, 2.0 * physics.G, rtol=1e-15)
    np.testing.assert_allclose(mMy, -I * phi_dd, rtol=1e-12)
    np.testing.assert_allclose(mMy, -I * (8.0 - 120.0 * t[1:-1]), rtol=1e-9)   # the cubic's exact phi_ddot
    h = physics.momentum_trajectory(x, z, m.mass_vector, dt, spin, q)
    np.testing.assert_allclose(h, I * (q[2:, 0] - q[1:-1, 0]) / dt, rtol=1e-12)
    # the CasADi Functions of the same definitions agree
    fns = physics.casadi_functions(m)
    k = 3
    Fz_c, mMy_c = fns["zmp"](x[k - 1], x[k], x[k + 1], z[k - 1], z[k], z[k + 1], dt, q[k - 1], q[k], q[k + 1])
    assert float(mMy_c) == pytest.approx(mMy[k - 1], rel=1e-12)
    assert float(fns["hc"](x[k], x[k + 1], z[k], z[k + 1], dt, q[k], q[k + 1])) == pytest.approx(h[k - 1], rel=1e-12)
    # and the evaluator uses them (it needs q when the model has inertia)
    mo = motion_from_dict({"name": "turn", "duration": 0.06, "sample_time": 0.01, "V": 0.0, "band_absolute": 1.0,
                           "snapshots": [{"t": 0.0, "angles": {"j": 0.0}}, {"t": 0.03, "angles": {"j": 2.0}},
                                         {"t": 0.06, "angles": {"j": 10.0}}]})
    p = snapopt.Problem(m, mo)
    c = criteria(p, *physics.mass_positions(p.kin, p.q_ref), q=p.q_ref)
    qr = p.q_ref[:, 0]
    np.testing.assert_allclose(c["minus_My"], -I * (qr[2:] - 2 * qr[1:-1] + qr[:-2]) / p.dt**2, rtol=1e-9)
    np.testing.assert_allclose(c["h"], I * (qr[2:] - qr[1:-1]) / p.dt, rtol=1e-9)
    assert np.all(np.abs(c["minus_My"]) > 0)
    with pytest.raises(ValueError, match="pass the joint angles"):
        criteria(p, *physics.mass_positions(p.kin, p.q_ref))


def test_ankle_height_hand_computed():
    """One point mass m at (x0, z0) accelerating forward at a: the ground pushes F_x = m a
    at the sole, d below O, so x_ZMP = x0 - a (z0 + d)/g (moment about the ground point
    under O: M_O,y + d F_x)."""
    mass, x0, z0, a, d, dt = 3.0, 0.02, 0.9, 1.5, 0.1, 0.01
    t = np.arange(5) * dt
    x = (x0 + 0.5 * a * (t - t[2]) ** 2)[:, None]
    z = np.full_like(x, z0)
    w = np.array([mass])
    zmp, Fz, mMy = physics.zmp_trajectory(x, z, w, dt, physics.G, d)
    xk = x[1:-1, 0]
    np.testing.assert_allclose(Fz, mass * physics.G, rtol=1e-14)
    np.testing.assert_allclose(zmp, xk - a * (z0 + d) / physics.G, rtol=1e-10)
    np.testing.assert_allclose(zmp[1], x0 - a * (z0 + d) / physics.G, rtol=1e-10)
    zmp0, _, _ = physics.zmp_trajectory(x, z, w, dt)            # d = 0: the ankle plane
    np.testing.assert_allclose(zmp0 - zmp, a * d / physics.G, rtol=1e-9)
    # CasADi: the model's ankle height is a constant of its Functions
    m = model_from_dict({"name": "pt", "H": 1.0, "foot": {"heel": 0.1, "toe": 0.1, "ankle_height": d},
                         "swing_ankle": "a", "links": [{"name": "a", "parent": "ground", "joint": "j", "length": 1.0}],
                         "masses": [{"name": "m", "link": "a", "at": 1.0, "mass": mass}]})
    Fz_c, mMy_c = physics.casadi_functions(m)["zmp"](x[1], x[2], x[3], z[1], z[2], z[3], dt, 0, 0, 0)
    assert float(mMy_c) / float(Fz_c) == pytest.approx(zmp[1], rel=1e-12)


def test_defaults_change_nothing():
    """ankle_height = 0 and no inertia: the same numbers as the point-mass formulas, bit for bit."""
    p = snapopt.Problem("paper", "walk")
    assert p.spin is None and p.ankle_height == 0.0
    x, z = physics.mass_positions(p.kin, p.q_ref)
    c = criteria(p, x, z, p.q_ref)
    w, dt = p.w, p.dt
    az = (z[2:] - 2 * z[1:-1] + z[:-2]) / dt**2
    ax = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt**2
    mMy = ((az + physics.G) * x[1:-1] - ax * z[1:-1]) @ w[:, None]
    assert np.array_equal(c["minus_My"], mMy[:, 0])


@pytest.fixture(scope="module")
def talos_problem():
    return snapopt.Problem("talos", "talos_walk")


def test_talos_uses_sole_plane_and_inertia(talos_problem):
    p = talos_problem
    assert p.ankle_height == pytest.approx(0.107, abs=1e-12)
    assert p.spin is not None and np.all(p.spin >= 0) and np.any(p.spin > 0)
    assert p.model.total_mass == pytest.approx(90.272192, abs=1e-6)
    # the reference keeps the swing sole above the floor: ankle at or above its ground height,
    # and both sole corners of the swing foot (heel/toe, ankle_height below the ankle, turned
    # with the swing foot) at or above the ground plane z = -ankle_height
    kin, d = p.kin, p.ankle_height
    ax, az = physics.ankle_position(kin, p.q_ref)
    assert az.min() >= 0.0 and not p.warnings
    phi = physics.link_directions(kin, p.q_ref)
    names = [l.name for l in p.model.links]
    foot = phi[:, names.index("leg_right_5_link")] - phi[0, names.index("leg_right_5_link")]
    for dx in (-p.model.heel, p.model.toe):
        corner_z = az[:, 0] + dx * -np.sin(foot) - d * np.cos(foot)   # (dx, -d) turned by foot about +y
        assert corner_z.min() >= -d - 1e-9


def test_bundled_talos_walk_is_the_ik_scripts_output():
    import importlib.util
    from importlib import resources
    path = Path(__file__).parent.parent / "examples" / "talos_walk_ik.py"
    spec = importlib.util.spec_from_file_location("talos_walk_ik", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    bundled = (resources.files("snapopt") / "data" / "motions" / "talos_walk.toml").read_text(encoding="utf-8")
    assert mod.motion_text() == bundled


@pytest.mark.parametrize("solver", ["iterative", "nlp", "qp"])
@pytest.mark.slow
def test_talos_walk_is_feasible_with_every_backend(talos_problem, solver):
    sol = snapopt.solve(talos_problem, solver=solver)
    assert sol.status == "converged" and sol.feasible, sol.message
    # the evaluator's ZMP is the ground-plane one with the inertia terms: recompute by hand
    p, q = talos_problem, sol.q
    x, z = physics.mass_positions(p.kin, q)
    w, dt, d = p.w, p.dt, p.ankle_height
    ax = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt**2
    az = (z[2:] - 2 * z[1:-1] + z[:-2]) / dt**2
    phi = physics.link_directions(p.kin, q) @ p.kin.E.T           # each mass's carrying link
    spin_acc = ((phi[2:] - 2 * phi[1:-1] + phi[:-2]) / dt**2) @ p.model.inertia_vector
    Fz = (az + physics.G) @ w
    mMy = ((az + physics.G) * x[1:-1] - ax * z[1:-1]) @ w - d * (ax @ w) - spin_acc
    np.testing.assert_allclose(sol.zmp[1:-1], mMy / Fz, rtol=1e-9, atol=1e-12)
    assert np.all(mMy / Fz >= -p.model.heel - p.zmp_tol) and np.all(mMy / Fz <= p.model.toe + p.zmp_tol)
    if solver == "nlp":     # solution.json holds what an independent recomputation needs
        check_recomputation(sol.to_json_dict())
