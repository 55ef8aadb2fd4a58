import math

import numpy as np
import pytest

import snapopt
from snapopt.evaluate import evaluate
from snapopt.motion import motion_from_dict


@pytest.mark.parametrize("interp", ["cubic", "pchip", "linear"])
def test_spline_passes_through_the_snapshots(interp):
    m = snapopt.load_motion("walk")
    d = m.to_dict()
    d["interpolation"] = interp
    p = snapopt.Problem("paper", motion_from_dict(d))
    for s in m.snapshots:
        k = int(round(s.t / p.dt))
        assert p.t[k] == pytest.approx(s.t)
        np.testing.assert_allclose(p.q_ref[k, :9], [s.angles[j] for j in p.joints[:9]], atol=1e-12)
        # ankle_sw is not in walk: the sole-flat angle. By the table (paper.toml), shank_sw
        # points along ankle_st + knee_st + hip_st + 180 + hip_sw + knee_sw; its ankle-to-knee
        # direction is that - 180, and a flat sole needs ankle_sw equal to it.
        a = s.angles
        assert p.q_ref[k, 9] == pytest.approx(a["ankle_st"] + a["knee_st"] + a["hip_st"] + a["hip_sw"]
                                              + a["knee_sw"], abs=1e-12)


def test_problem_arrays_and_band(walk_problem):
    p = walk_problem
    assert p.K == 100 and p.dt == pytest.approx(0.01)
    assert p.q_ref.shape == (101, 10) and p.joints[9] == "ankle_sw"
    np.testing.assert_allclose(p.zmp_lower, -0.07)
    np.testing.assert_allclose(p.zmp_upper, 0.14)
    # h_n = h_C / (M H V): M = 50 kg, H = 1.40 m, V = 0.27 m/s
    assert p.scale == pytest.approx(50 * 1.40 * 0.27)
    assert p.band == pytest.approx(0.02 * 50 * 1.40 * 0.27)
    np.testing.assert_allclose(p.q_start, p.q_ref[0])
    np.testing.assert_allclose(p.ankle_ref[[0, -1]], [[-0.27, 0.01], [0.27, 0.01]], atol=5e-3)


def test_sample_time_override_changes_k():
    p = snapopt.Problem("paper", "walk", sample_time=0.005)
    assert p.K == 200 and p.dt == pytest.approx(0.005)


def test_cm_height_normalisation_uses_mean_cm_height():
    d = snapopt.load_motion("walk").to_dict()
    d["height"] = "cm"
    p = snapopt.Problem("paper", motion_from_dict(d))
    e = evaluate(p, p.q_ref)
    assert p.height == pytest.approx(float(np.mean(e["cm"][:, 1])))
    assert 0.6 < p.height < 0.8


def test_absolute_band_for_motion_without_speed():
    d = snapopt.load_motion("walk").to_dict()
    d.pop("band")
    d["V"] = 0.0
    d["band_absolute"] = 0.5
    p = snapopt.Problem("paper", motion_from_dict(d))
    assert p.scale == 1.0 and p.band == 0.5 and p.band_n == 0.5


def test_walk_reference_violates_both_criteria(walk_problem):
    """Like the paper's Fig. 8: the interpolated trajectory is outside both bounds."""
    e = evaluate(walk_problem, walk_problem.q_ref)
    assert np.nanmin(e["zmp"]) < -0.07 - 0.02 and np.nanmax(e["zmp"]) > 0.14 + 0.01
    assert np.nanmax(np.abs(e["hn"])) > 0.025
    assert not e["feasible"]


def test_objective_is_zero_on_reference_deviation(walk_problem):
    p = walk_problem
    acc = (p.q_ref[2:] - 2 * p.q_ref[1:-1] + p.q_ref[:-2]) / p.dt**2
    assert p.objective(p.q_ref) == pytest.approx(p.smoothness * np.sum(acc**2))
    q = p.q_ref.copy()
    q[1:-1] += math.radians(1.0)
    dev = (p.K - 1) * p.n * math.radians(1.0) ** 2
    assert p.objective(q) > dev
