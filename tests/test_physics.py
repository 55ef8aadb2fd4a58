"""Closed-form checks of the one physics module (numpy and CasADi evaluations)."""
import numpy as np
import pytest
from scipy.differentiate import jacobian as fd_jacobian

import snapopt
from snapopt import physics


@pytest.fixture(params=["paper", "kid"])
def model(request):
    return snapopt.load_model(request.param)


def random_q(model, rng, k=5):
    lo, hi = model.limits.T
    return rng.uniform(lo, hi, size=(k, model.n_joints))


def test_fk_keeps_link_lengths_and_stance_ankle_at_origin(model):
    rng = np.random.default_rng(1)
    kin = model.kinematics()
    q = random_q(model, rng)
    px, pz = physics.points(kin, q, kin.prox)
    ex, ez = physics.points(kin, q, kin.dist)
    lengths = np.hypot(ex - px, ez - pz)
    np.testing.assert_allclose(lengths, np.broadcast_to(kin.lengths, lengths.shape), atol=1e-12)
    root = [i for i, l in enumerate(model.links) if l.parent == "ground"][0]
    np.testing.assert_allclose(px[:, root], 0, atol=1e-15)
    np.testing.assert_allclose(pz[:, root], 0, atol=1e-15)


def test_rigid_link_keeps_its_angle_to_parent():
    model = snapopt.load_model("paper")
    kin = model.kinematics()
    q = random_q(model, np.random.default_rng(2), 20)
    phi = physics.link_directions(kin, q)
    names = [l.name for l in model.links]
    neck, trunk = names.index("neck"), names.index("trunk")
    np.testing.assert_allclose(phi[:, neck] - phi[:, trunk], 0.0, atol=1e-12)


def test_point_masses_lie_on_their_links(model):
    kin = model.kinematics()
    q = random_q(model, np.random.default_rng(3))
    x, z = physics.mass_positions(kin, q)
    px, pz = physics.points(kin, q, kin.prox)
    ex, ez = physics.points(kin, q, kin.dist)
    names = [l.name for l in model.links]
    for i, m in enumerate(model.masses):
        j = names.index(m.link)
        np.testing.assert_allclose(x[:, i], px[:, j] + m.at * (ex[:, j] - px[:, j]), atol=1e-12)
        np.testing.assert_allclose(z[:, i], pz[:, j] + m.at * (ez[:, j] - pz[:, j]), atol=1e-12)


def test_zero_posture_of_paper_model_is_upright():
    model = snapopt.load_model("paper")
    kin = model.kinematics()
    x, z = physics.mass_positions(kin, np.zeros((1, model.n_joints)))
    np.testing.assert_allclose(x, 0, atol=1e-12)
    # head centre = shank + thigh + trunk + neck, hip mass at the hip joint
    H = model.H
    names = model.mass_names
    assert z[0, names.index("head")] == pytest.approx((0.246 + 0.245 + 0.288 + 0.118) * H, abs=1e-3)
    assert z[0, names.index("hip")] == pytest.approx((0.246 + 0.245) * H, abs=1e-3)
    ax, az = physics.ankle_position(kin, np.zeros((1, model.n_joints)))
    assert abs(ax[0, 0]) < 1e-12 and abs(az[0, 0]) < 1e-12  # straight swing leg: ankle at O


def test_analytic_jacobians_match_finite_differences(model):
    kin = model.kinematics()
    q = random_q(model, np.random.default_rng(4), 1)[0]
    Jx = physics.mass_jacobian_x(kin, q[None])[0]
    Ja = physics.ankle_jacobian(kin, q[None])[0]

    def xs(qq):  # scipy passes the variable along axis 0 (vectorised): [n, ...] -> [N, ...]
        return np.moveaxis(physics.mass_positions(kin, np.moveaxis(qq, 0, -1))[0], -1, 0)

    def ank(qq):
        ax, az = physics.ankle_position(kin, np.moveaxis(qq, 0, -1))
        return np.moveaxis(np.concatenate([ax, az], axis=-1), -1, 0)

    fx = fd_jacobian(xs, q, initial_step=1e-2, tolerances=dict(atol=1e-10))
    fa = fd_jacobian(ank, q, initial_step=1e-2, tolerances=dict(atol=1e-10))
    assert np.all(fx.success) and np.all(fa.success)
    np.testing.assert_allclose(Jx, fx.df, atol=1e-8)
    np.testing.assert_allclose(Ja, fa.df, atol=1e-8)


def test_casadi_functions_agree_with_numpy_and_ad_jacobian(model):
    import casadi as ca
    kin = model.kinematics()
    fns = physics.casadi_functions(model)
    q = random_q(model, np.random.default_rng(5), 1)[0]
    x, z, a = (np.array(v).ravel() for v in fns["fk"](q))
    xn, zn = physics.mass_positions(kin, q[None])
    np.testing.assert_allclose(x, xn[0], atol=1e-12)
    np.testing.assert_allclose(z, zn[0], atol=1e-12)
    qs = ca.SX.sym("q", model.n_joints)
    jx = ca.Function("jx", [qs], [ca.jacobian(fns["fk"](qs)[0], qs)])
    np.testing.assert_allclose(np.array(jx(q)), physics.mass_jacobian_x(kin, q[None])[0], atol=1e-12)


def test_zmp_of_static_posture_is_cm_x(model):
    kin = model.kinematics()
    w = model.mass_vector
    q = np.repeat(random_q(model, np.random.default_rng(6), 1), 7, axis=0)
    x, z = physics.mass_positions(kin, q)
    zmp, Fz, _ = physics.zmp_trajectory(x, z, w, 0.01)
    xc, _ = physics.center_of_mass(x, z, w)
    np.testing.assert_allclose(zmp, xc[1:-1, 0], atol=1e-12)
    np.testing.assert_allclose(Fz, w.sum() * physics.G, rtol=1e-12)


def test_zmp_under_constant_horizontal_acceleration():
    # a rigid body translating with x(t) = x0 + v t + a t^2 / 2: ZMP = x_C - z_C a / g
    rng = np.random.default_rng(7)
    w = rng.uniform(0.5, 5, 6)
    x0, z0 = rng.uniform(-0.2, 0.2, 6), rng.uniform(0.1, 1.2, 6)
    a, v, dt = 1.7, 0.4, 0.01
    t = np.arange(0, 0.2, dt)[:, None]
    x = x0 + v * t + 0.5 * a * t**2
    z = np.broadcast_to(z0, x.shape)
    zmp, _, _ = physics.zmp_trajectory(x, z, w, dt)
    xc, zc = physics.center_of_mass(x, z, w)
    np.testing.assert_allclose(zmp, xc[1:-1, 0] - zc[1:-1, 0] * a / physics.G, atol=1e-10)


def test_pure_translation_has_no_cm_momentum():
    rng = np.random.default_rng(8)
    w = rng.uniform(0.5, 5, 5)
    t = np.arange(0, 0.1, 0.01)[:, None]
    x = rng.uniform(-0.3, 0.3, 5) + 0.8 * t
    z = rng.uniform(0.1, 1.0, 5) - 0.3 * t
    np.testing.assert_allclose(physics.momentum_trajectory(x, z, w, 0.01), 0, atol=1e-12)


def test_rigid_rotation_about_cm_gives_inertia_times_omega():
    rng = np.random.default_rng(9)
    w = rng.uniform(0.5, 5, 7)
    r = rng.uniform(-0.4, 0.4, (7, 2))
    r -= (w[:, None] * r).sum(0) / w.sum()          # CM at the origin
    c = np.array([0.05, 0.8])                       # then moved to c
    omega, dt = 1.3, 1e-5
    t = np.arange(0, 10 * dt, dt)[:, None]
    ang = omega * t                                  # positive rotation about +y: z towards x
    x = c[0] + r[:, 0] * np.cos(ang) + r[:, 1] * np.sin(ang)
    z = c[1] - r[:, 0] * np.sin(ang) + r[:, 1] * np.cos(ang)
    inertia = np.sum(w * (r**2).sum(1))
    np.testing.assert_allclose(physics.momentum_trajectory(x, z, w, dt), inertia * omega, rtol=1e-4)


def test_momentum_is_h_o_minus_r_c_cross_p_c():
    rng = np.random.default_rng(10)
    w = rng.uniform(0.5, 5, 5)
    x, z, dt = rng.uniform(-1, 1, (6, 5)), rng.uniform(0, 1, (6, 5)), 0.01
    xd, zd = (x[2:] - x[1:-1]) / dt, (z[2:] - z[1:-1]) / dt
    hO = ((z[1:-1] * xd - x[1:-1] * zd) * w).sum(1)                   # eq. (27)
    M = w.sum()
    xc, zc = (x[1:-1] * w).sum(1) / M, (z[1:-1] * w).sum(1) / M
    rcpc = M * (zc * (xd * w).sum(1) / M - xc * (zd * w).sum(1) / M)  # [r_C x p_C]_y
    np.testing.assert_allclose(physics.momentum_trajectory(x, z, w, dt), hO - rcpc, atol=1e-12)
