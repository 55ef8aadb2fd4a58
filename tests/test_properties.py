"""Property-based tests (hypothesis) of the criteria in snapopt.physics.

Over random valid models (a random tree of links with random lengths, offsets, attach
points and joints, random point masses), random postures and random trajectories:
- forward kinematics keep every link length;
- the ZMP of a static posture is the CM's x;
- h_C,y does not change when every point gets the same extra velocity;
- the analytic Jacobians match finite differences (scipy.differentiate.jacobian) and
  CasADi's automatic differentiation of physics.casadi_functions.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.differentiate import jacobian as fd_jacobian

from snapopt import physics
from snapopt.model import model_from_dict

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def models(draw):
    """A random valid model, built through model_from_dict (so the validator accepts it)."""
    n_links = draw(st.integers(1, 7))
    links = []
    for i in range(n_links):
        link = {"name": f"l{i}", "parent": "ground" if i == 0 else f"l{draw(st.integers(0, i - 1))}",
                "length": draw(st.floats(0.02, 1.5, **finite)),
                "offset": draw(st.floats(-180, 180, **finite))}
        if i == 0 or draw(st.booleans()):
            link["joint"] = f"j{i}"
            link["limits"] = [-180, 180]
        attach = draw(st.one_of(st.sampled_from(["distal", "proximal"]), st.floats(0, 1, **finite)))
        if i > 0:
            link["attach"] = attach
        links.append(link)
    n_masses = draw(st.integers(1, 6))
    masses = [{"name": f"m{k}", "link": f"l{draw(st.integers(0, n_links - 1))}",
               "at": draw(st.floats(0, 1, **finite)), "mass": draw(st.floats(0.05, 20, **finite))}
              for k in range(n_masses)]
    data = {"name": "random", "H": 1.0, "foot": {"heel": 0.05, "toe": 0.1},
            "swing_ankle": f"l{draw(st.integers(0, n_links - 1))}", "links": links, "masses": masses}
    return model_from_dict(data, source="<hypothesis>")


def postures(n, rows=1):
    return st.lists(st.floats(-np.pi, np.pi, **finite), min_size=n * rows, max_size=n * rows).map(
        lambda v: np.array(v).reshape(rows, n))


@st.composite
def model_and_postures(draw, rows=1):
    m = draw(models())
    return m, draw(postures(m.n_joints, rows))


@SETTINGS
@given(model_and_postures(rows=3))
def test_forward_kinematics_keep_every_link_length(mq):
    model, q = mq
    kin = model.kinematics()
    px, pz = physics.points(kin, q, kin.prox)
    dx, dz = physics.points(kin, q, kin.dist)
    lengths = np.hypot(dx - px, dz - pz)
    np.testing.assert_allclose(lengths, np.broadcast_to(kin.lengths, lengths.shape), rtol=1e-12, atol=1e-12)
    # every child starts where the parent says it is attached
    idx = {l.name: i for i, l in enumerate(model.links)}
    for i, link in enumerate(model.links):
        if link.parent == "ground":
            np.testing.assert_allclose([px[:, i], pz[:, i]], 0.0, atol=1e-12)
        else:
            p = idx[link.parent]
            ex = px[:, p] + link.attach * (dx[:, p] - px[:, p])
            ez = pz[:, p] + link.attach * (dz[:, p] - pz[:, p])
            np.testing.assert_allclose([px[:, i], pz[:, i]], [ex, ez], atol=1e-12)


@SETTINGS
@given(model_and_postures(), st.floats(0.001, 0.2, **finite), st.integers(3, 8))
def test_zmp_of_a_static_posture_is_the_cm_x(mq, dt, samples):
    model, q = mq
    kin = model.kinematics()
    w = model.mass_vector
    traj = np.repeat(q, samples, axis=0)               # the same posture at every sample
    x, z = physics.mass_positions(kin, traj)
    zmp, Fz, _ = physics.zmp_trajectory(x, z, w, dt)
    xc, _ = physics.center_of_mass(x, z, w)
    np.testing.assert_allclose(Fz, physics.G * w.sum(), rtol=1e-12)
    np.testing.assert_allclose(zmp, xc[1:-1, 0], rtol=1e-9, atol=1e-12)


@SETTINGS
@given(st.tuples(st.integers(1, 6), st.integers(3, 8)).flatmap(lambda NK: st.tuples(
    st.lists(st.floats(0.05, 20, **finite), min_size=NK[0], max_size=NK[0]),
    st.lists(st.floats(-2, 2, **finite), min_size=2 * NK[1] * NK[0], max_size=2 * NK[1] * NK[0]),
    st.floats(0.001, 0.1, **finite),
    st.floats(-10, 10, **finite), st.floats(-10, 10, **finite))))
def test_momentum_is_unchanged_by_a_uniform_velocity(args):
    masses, pos, dt, vx, vz = args
    w = np.array(masses)
    N = len(w)
    x, z = np.array(pos).reshape(2, -1, N)               # a random trajectory of K+1 samples
    t = np.arange(x.shape[0])[:, None] * dt
    h = physics.momentum_trajectory(x, z, w, dt)
    h_moved = physics.momentum_trajectory(x + vx * t, z + vz * t, w, dt)
    scale = w.sum() * 4 * (4 / dt + abs(vx) + abs(vz))   # size of the terms that cancel
    np.testing.assert_allclose(h_moved, h, rtol=0, atol=1e-12 * scale)
    # the numeric and the CasADi definitions agree on the same trajectory
    hc = physics.casadi_functions(_point_model(w))["hc"]
    h_ca = float(hc(x[1], x[2], z[1], z[2], dt, 0, 0))   # no inertia: the angle inputs are unused
    np.testing.assert_allclose(h_ca, h[0], rtol=1e-9, atol=1e-12 * scale)


def _point_model(w):
    """A model with len(w) masses (the criteria only need the masses)."""
    return model_from_dict({"name": "pts", "H": 1.0, "foot": {"heel": 0.1, "toe": 0.1}, "swing_ankle": "a",
                            "links": [{"name": "a", "parent": "ground", "joint": "j", "length": 1.0}],
                            "masses": [{"name": f"m{i}", "link": "a", "mass": float(m)} for i, m in enumerate(w)]})


def _fd(f, q0):
    """Central finite differences by scipy.differentiate.jacobian (f vectorised over columns)."""
    res = fd_jacobian(f, q0, initial_step=0.05)
    return res.df


@SETTINGS
@given(model_and_postures())
def test_analytic_jacobians_match_finite_differences(mq):
    model, q = mq
    kin = model.kinematics()
    q0 = q[0]
    n, N = model.n_joints, len(model.masses)

    def fk(qs):  # qs [n, ...] -> [2N + 2, ...]
        flat = qs.reshape(n, -1).T
        x, z = physics.mass_positions(kin, flat)
        ax, az = physics.ankle_position(kin, flat)
        return np.concatenate([x, z, ax, az], axis=1).T.reshape((2 * N + 2,) + qs.shape[1:])

    Jx, Jz = physics.jacobians(kin, q, kin.B)
    Ja = physics.ankle_jacobian(kin, q)[0]
    analytic = np.vstack([Jx[0], Jz[0], Ja])
    np.testing.assert_allclose(physics.mass_jacobian_x(kin, q)[0], Jx[0], atol=0)
    np.testing.assert_allclose(analytic, _fd(fk, q0), atol=1e-7)


@SETTINGS
@given(model_and_postures())
def test_analytic_jacobians_match_casadi_ad(mq):
    model, q = mq
    kin = model.kinematics()
    fk = physics.casadi_functions(model)["fk"]
    qs = ca.SX.sym("q", model.n_joints)
    x, z, ankle = fk(qs)
    jac = ca.Function("fk_jacobians", [qs], [ca.jacobian(x, qs), ca.jacobian(z, qs), ca.jacobian(ankle, qs),
                                    x, z])
    cJx, cJz, cJa, cx, cz = (np.array(v) for v in jac(q[0]))
    Jx, Jz = physics.jacobians(kin, q, kin.B)
    np.testing.assert_allclose(cJx, Jx[0], atol=1e-10)
    np.testing.assert_allclose(cJz, Jz[0], atol=1e-10)
    np.testing.assert_allclose(cJa, physics.ankle_jacobian(kin, q)[0], atol=1e-10)
    nx, nz = physics.mass_positions(kin, q)
    np.testing.assert_allclose(cx[:, 0], nx[0], atol=1e-12)
    np.testing.assert_allclose(cz[:, 0], nz[0], atol=1e-12)


@pytest.mark.parametrize("name", ["paper", "kid"])
def test_bundled_models_jacobians_match_finite_differences(name):
    """The same check on the bundled models at their reference trajectories."""
    import snapopt
    p = snapopt.Problem(name, snapopt.load_model(name).default_motion)
    q = p.q_ref[::10]
    n = p.n
    Jx, Jz = physics.jacobians(p.kin, q, p.kin.B)
    for k in range(len(q)):
        def fx(qs):
            flat = qs.reshape(n, -1).T
            x, z = physics.mass_positions(p.kin, flat)
            return np.concatenate([x, z], axis=1).T.reshape((-1,) + qs.shape[1:])
        np.testing.assert_allclose(np.vstack([Jx[k], Jz[k]]), _fd(fx, q[k]), atol=1e-8)
