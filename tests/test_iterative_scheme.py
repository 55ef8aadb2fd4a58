"""The iterative scheme's numerics: the impulse invariant, the linearisations, convergence on
every grid against the NLP, the paper's step with a singular A_i, the ill-posed warning."""
import dataclasses
import tomllib
import warnings
from importlib.resources import files

import numpy as np
import pytest

import snapopt
from snapopt import physics
from snapopt.model import model_from_dict
from snapopt.problem import ImpulseWarning
from snapopt.solvers import iterative, joint_step


def _h_all(p, x, z):
    """h_C,y^k for k = 0..K-1 (forward differences), [K]."""
    return physics.cm_momentum(x[:-1], x[1:], z[:-1], z[1:], p.w, p.dt)[:, 0]


def _max_acc(p, q):
    return float(np.max(np.abs((q[2:] - 2 * q[1:-1] + q[:-2]) / p.dt**2)))


@pytest.fixture(scope="module")
def kid_problem():
    return snapopt.Problem("kid", "kid_walk")


@pytest.mark.parametrize("model, motion", [("paper", "walk"), ("kid", "kid_walk")])
def test_impulse_invariant_on_a_random_dx(model, motion):
    """sum_k delta h^k dt = -sum_i m_i sum_k dx_i^k (zeta_i^{k+1} - zeta_i^{k-1}), z held, ends fixed."""
    p = snapopt.Problem(model, motion)
    x, z = physics.mass_positions(p.kin, p.q_ref)
    dx = np.zeros_like(x)
    dx[1:-1] = np.random.default_rng(7).normal(scale=0.01, size=(p.K - 1, len(p.w)))
    change = np.sum(_h_all(p, x + dx, z) - _h_all(p, x, z)) * p.dt
    zeta = z - (z @ p.w)[:, None] / p.w.sum()
    predicted = -np.sum(p.w * dx[1:-1] * (zeta[2:] - zeta[:-2]))
    assert change == pytest.approx(predicted, rel=1e-9, abs=1e-15)
    # and it is small: the same dx moves single samples by far more than the impulse
    assert abs(change) < 0.05 * np.sum(np.abs(_h_all(p, x + dx, z) - _h_all(p, x, z))) * p.dt


def test_momentum_rows_are_the_exact_linearisation(walk_problem):
    """h^k is linear in x (z held): C and D reproduce the change for any dx."""
    p = walk_problem
    x, z = physics.mass_positions(p.kin, p.q_ref)
    C, D = iterative._momentum_rows(p, x, z)
    dx = np.random.default_rng(1).normal(scale=0.01, size=x.shape)
    want = _h_all(p, x + dx, z) - _h_all(p, x, z)
    got = np.sum(C * dx[:-1] + D * dx[1:], axis=1)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("which", ["-M_y", "F_z", "h"])
@pytest.mark.parametrize("model, motion", [("paper", "walk"), ("talos", "talos_walk")])
def test_joint_step_linearisations_match_finite_differences(model, motion, which):
    """The joint step's linearised -M_y, F_z (k = 1..K-1) and h_C,y (k = 0..K-1) against
    central differences of the physics along a random joint direction; talos has an ankle
    height and link inertia, whose terms the linearisation carries too."""
    p = snapopt.Problem(model, motion)
    q = p.q_ref
    x, z = physics.mass_positions(p.kin, q)
    Jx, Jz = physics.jacobians(p.kin, q, p.kin.B)
    d = np.random.default_rng(3).normal(size=q.shape)
    d[[0, -1]] = 0.0
    if which == "h":
        B = joint_step.momentum_linearisation(p, x, z, Jx, Jz, q)[1]
    else:
        B = joint_step.zmp_linearisation(p, x, z, Jx, Jz, q)[2 if which == "-M_y" else 3]
    lin = joint_step._apply(B, d, 0)

    def value(qq):
        xx, zz = physics.mass_positions(p.kin, qq)
        if which == "h":
            qs = (None, None) if p.spin is None else (qq[:-1], qq[1:])
            return physics.cm_momentum(xx[:-1], xx[1:], zz[:-1], zz[1:], p.w, p.dt, p.spin, *qs)[:, 0]
        qs = (None, None, None) if p.spin is None else (qq[:-2], qq[1:-1], qq[2:])
        Fz, mMy = physics.zmp_moment(xx[:-2], xx[1:-1], xx[2:], zz[:-2], zz[1:-1], zz[2:], p.w, p.dt,
                                     physics.G, p.ankle_height, p.spin, *qs)
        return (mMy if which == "-M_y" else Fz)[:, 0]

    eps = 1e-6
    fd = (value(q + eps * d) - value(q - eps * d)) / (2 * eps)
    assert np.max(np.abs(fd)) > 0
    np.testing.assert_allclose(lin, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))


def test_default_is_the_joint_step_and_mass_options_choose_the_mass_step(walk_problem):
    from snapopt.solvers.base import options_dict, validate_options

    def chosen(**given):
        return iterative._choose_step(options_dict(validate_options(iterative.BACKEND, given)))["step"]
    assert chosen() == "joint"
    assert chosen(paper_exact=True) == "mass"
    assert chosen(momentum_step="paper") == "mass"
    assert snapopt.solve(walk_problem).options["step"] == "joint"
    with pytest.raises(snapopt.InputError, match="applies to step='mass'"):
        snapopt.solve(walk_problem, step="joint", momentum_step="paper")
    with pytest.raises(snapopt.InputError, match="option step: expected one of 'joint', 'mass'"):
        snapopt.solve(walk_problem, step="both")


DTS_FAST = [0.01, 0.005]
DTS_SLOW = [0.0025, 0.001, 0.0005]


def _check_against_nlp(model, motion, dt, step):
    p = snapopt.Problem(model, motion, sample_time=dt)
    s = snapopt.solve(p, solver="iterative", step=step)
    assert s.status == "converged" and s.feasible
    assert s.iterations <= 15
    ref = snapopt.solve(p, solver="nlp")
    assert ref.feasible
    # no start jolt: the largest joint acceleration at most twice the optimum's
    assert _max_acc(p, s.q) <= 2.0 * _max_acc(p, ref.q)
    return s, ref


@pytest.mark.parametrize("dt", DTS_FAST)
@pytest.mark.parametrize("model, motion", [("paper", "walk"), ("kid", "kid_walk")])
def test_converges_without_jolt(model, motion, dt):
    s, ref = _check_against_nlp(model, motion, dt, "joint")
    # the joint-space step stays close to the optimum (issue target: <= 2x on walk, <= 3x on every motion)
    assert s.metrics["objective"] <= (2.0 if motion == "walk" else 3.0) * ref.metrics["objective"]


@pytest.mark.slow
@pytest.mark.parametrize("dt", DTS_SLOW)
@pytest.mark.parametrize("model, motion", [("paper", "walk"), ("kid", "kid_walk")])
def test_converges_without_jolt_on_fine_grids(model, motion, dt):
    s, ref = _check_against_nlp(model, motion, dt, "joint")
    assert s.metrics["objective"] <= (2.0 if motion == "walk" else 3.0) * ref.metrics["objective"]


@pytest.mark.parametrize("dt", [0.01, 0.0025])
def test_mass_step_converges_on_fine_grids_too(dt):
    """The paper's per-mass step with the impulse-respecting momentum step: no failure at 2.5 ms."""
    p = snapopt.Problem("paper", "walk", sample_time=dt)
    s = snapopt.solve(p, step="mass")
    assert s.status == "converged" and s.feasible and s.iterations <= 15


def _kid_with_ankle_mass(mass):
    d = tomllib.loads((files("snapopt") / "data/models/kid.toml").read_text())
    d["masses"].append({"name": "ankle_motor", "link": "shank_st", "at": 0.0, "mass": mass})
    return model_from_dict(d, "kid+ankle")


def test_paper_step_with_a_mass_at_the_ankle_is_handled_and_reported():
    """The mass at the stance ankle has -z/dt = 0 on the diagonal of eq. (39): held, not a crash."""
    p = snapopt.Problem(_kid_with_ankle_mass(0.02), "kid_walk")
    x, z = physics.mass_positions(p.kin, p.q_ref)
    h = physics.momentum_trajectory(x, z, p.w, p.dt)
    dx, held = iterative._momentum_dx(p, x, z, h, 0.8, 0.05)
    assert held.tolist() == [name == "ankle_motor" for name in p.model.mass_names]
    assert np.all(np.isfinite(dx)) and np.all(dx[:, held] == 0.0) and np.any(dx[:, ~held] != 0.0)
    s = snapopt.solve(p, momentum_step="paper")
    assert s.options["step"] == "mass"
    assert s.info["held_masses"] == ["ankle_motor"]
    assert "singular for ankle_motor" in s.message
    assert s.status in ("converged", "max_iterations", "failed")
    assert s.feasible == (s.status == "converged" and s.feasible)
    assert np.all(np.isfinite(s.q))
    # the default step needs no such care
    d = snapopt.solve(p)
    assert d.status == "converged" and d.feasible and "held_masses" not in d.info


def test_ill_posed_impulse_warns_and_is_named():
    walk = snapopt.load_motion("walk")
    with warnings.catch_warnings():
        warnings.simplefilter("error", ImpulseWarning)
        ok = snapopt.Problem("paper", walk)                      # well posed: no warning
    assert not ok.ill_posed and abs(ok.impulse_n) < ok.band_n * walk.duration
    narrow = dataclasses.replace(walk, band=0.5 * abs(ok.impulse_n) / walk.duration)
    with pytest.warns(ImpulseWarning, match="exceeds band x duration"):
        p = snapopt.Problem("paper", narrow)
    assert p.ill_posed and any("ill-posed" in w for w in p.warnings)
    assert p.impulse_n == pytest.approx(ok.impulse_n, rel=1e-12)
    # the paper's x-only scheme cannot fit it, and says why
    s = snapopt.solve(p, step="mass", max_iter=30)
    assert s.status != "converged" and not s.feasible
    assert "ill-posed" in s.message


@pytest.mark.parametrize("step", ["joint", "mass"])
def test_a_quick_step_converges_at_5_ms(step):
    """A 0.6 s step of the paper model (the walk's snapshots in 0.6 s, V scaled to match),
    written from docs/formats.md, at dt = 5 ms: it used to fail there (the ZMP violation grew
    from 92 to 1022 mm at iteration 1); now feasible in a few iterations with either step."""
    import warnings
    from snapopt.motion import motion_from_dict
    d = snapopt.load_motion("walk").to_dict()
    d["duration"], d["V"] = 0.6, 0.27 / 0.6
    for s in d["snapshots"]:
        s["t"] *= 0.6
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = snapopt.Problem("paper", motion_from_dict(d, source="quick step"), sample_time=0.005)
    sol = snapopt.solve(p, step=step)
    assert sol.status == "converged" and sol.feasible
    assert sol.iterations <= 10
