import math

import numpy as np
import pytest

import snapopt
from snapopt.evaluate import evaluate


def test_walk_converges_within_40_iterations(walk_iterative):
    s = walk_iterative
    assert s.status == "converged"
    assert s.iterations <= 40
    assert s.feasible
    m = s.metrics
    assert m["max_zmp_violation_m"] <= 1e-4
    assert m["max_momentum_violation"] <= 1e-4
    assert m["max_swing_ankle_error_m"] <= 1e-3
    lo, hi = s.problem.limits.T
    assert np.all(s.q >= lo - 1e-12) and np.all(s.q <= hi + 1e-12)
    # end postures stay as the snapshots give them
    np.testing.assert_array_equal(s.q[0], s.problem.q_ref[0])
    np.testing.assert_array_equal(s.q[-1], s.problem.q_ref[-1])


def test_history_starts_at_reference_and_ends_inside(walk_iterative):
    h = walk_iterative.history
    assert h[0]["iteration"] == 0 and h[0]["max_zmp_violation_m"] > 0.03
    assert h[0]["max_momentum_violation"] > 0.005
    assert h[-1]["max_zmp_violation_m"] <= 1e-4 and h[-1]["max_momentum_violation"] <= 1e-4
    assert len(h) == walk_iterative.iterations + 1


def test_feasible_is_the_evaluators_verdict(walk_iterative):
    again = evaluate(walk_iterative.problem, walk_iterative.q)
    assert again["feasible"] == walk_iterative.feasible
    assert again["metrics"] == walk_iterative.metrics


def test_paper_exact_runs_and_is_reported_honestly(walk_problem, walk_iterative):
    s = snapopt.solve(walk_problem, solver="iterative", paper_exact=True)
    assert s.options["paper_exact"] is True
    assert s.status in ("converged", "max_iterations", "failed")
    assert s.feasible == evaluate(walk_problem, s.q)["feasible"]
    # the raw update drifts the swing foot off its path; the default keeps it
    assert s.metrics["max_swing_ankle_error_m"] > 10 * walk_iterative.metrics["max_swing_ankle_error_m"]
    if s.metrics["max_swing_ankle_error_m"] > 1e-3:
        assert not s.feasible


def test_max_iter_is_honest(walk_problem):
    s = snapopt.solve(walk_problem, solver="iterative", max_iter=2)
    assert s.status == "max_iterations" and s.iterations == 2 and not s.feasible


def test_kid_model_solves():
    s = snapopt.solve(snapopt.Problem("kid", "kid_walk"))
    assert s.status == "converged" and s.feasible


def test_unknown_option_is_input_error(walk_problem):
    with pytest.raises(snapopt.InputError, match="unknown option"):
        snapopt.solve(walk_problem, solver="iterative", alpah=0.3)


@pytest.mark.parametrize("key, value, words", [
    ("max_iter", 2.5, "iterative: option max_iter: expected an integer >= 0, got 2.5"),
    ("max_iter", True, "iterative: option max_iter: expected an integer >= 0, got True"),
    ("max_iter", -1, "iterative: option max_iter: expected an integer >= 0, got -1"),
    ("paper_exact", "yes", "iterative: option paper_exact: expected True or False, got 'yes'"),
    ("verbose", 1, "iterative: option verbose: expected True or False, got 1"),
    ("momentum_step", "fast", "iterative: option momentum_step: expected one of 'smooth', 'paper', got 'fast'")])
def test_option_types_are_checked(walk_problem, key, value, words):
    with pytest.raises(snapopt.InputError, match=words):
        snapopt.solve(walk_problem, solver="iterative", **{key: value})


def test_paper_exact_takes_the_raw_step(walk_problem, monkeypatch):
    """paper_exact does not cap the step at max_step_rad (only an explosion stops it)."""
    from snapopt.solvers import iterative
    seen = []
    orig = iterative._bounded

    def spy(step, limit, cap=True):
        seen.append(cap)
        return orig(step, limit, cap)
    monkeypatch.setattr(iterative, "_bounded", spy)
    snapopt.solve(walk_problem, paper_exact=True, max_iter=1)
    assert seen == [False, False]
    seen.clear()
    snapopt.solve(walk_problem, step="mass", max_iter=1)
    assert seen == [True, True]
    seen.clear()
    snapopt.solve(walk_problem, max_iter=1)       # the joint-space step: one capped step
    assert seen == [True]
    step = np.full((3, 2), 0.5)
    assert np.max(orig(step, 0.2)[0]) == pytest.approx(0.2)          # capped
    assert np.max(orig(step, 0.2, cap=False)[0]) == 0.5              # raw
    assert orig(step * 100, 0.2, cap=False)[1].startswith("max |delta theta|")   # exploded


def test_unknown_solver_lists_names(walk_problem):
    with pytest.raises(snapopt.InputError, match="available: iterative, nlp, qp"):
        snapopt.solve(walk_problem, solver="newton")


def test_deviation_stays_small(walk_iterative):
    """The adapted motion stays close to the snapshots (a few degrees at most)."""
    dev = np.degrees(np.abs(walk_iterative.q - walk_iterative.problem.q_ref)).max()
    assert walk_iterative.metrics["rms_deviation_deg"] < 3.0 and dev < 10.0
    assert math.isfinite(walk_iterative.metrics["objective"])
