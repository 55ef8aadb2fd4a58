"""solution.json: schema, round trip, and recomputation of ZMP and h_n from points and time alone."""
import json

import numpy as np
import pytest

import snapopt
from support import check_recomputation


@pytest.fixture(scope="module")
def saved(walk_iterative, tmp_path_factory):
    out = tmp_path_factory.mktemp("sol")
    walk_iterative.save(out)
    return out, json.loads((out / "solution.json").read_text(), parse_constant=_reject)


def _reject(name):
    raise ValueError(f"non-standard JSON constant {name}")


REQUIRED = ["schema", "solver", "status", "feasible", "iterations", "solve_time_s", "sample_time",
            "gravity", "time", "joints", "q", "units", "model", "motion", "points", "swing_ankle", "zmp",
            "momentum", "initial", "history", "metrics"]


def test_schema_keys(saved):
    _, d = saved
    for key in REQUIRED:
        assert key in d, key
    assert d["schema"] == "snapopt.solution/2"
    K1, n = len(d["time"]), len(d["joints"])
    assert np.array(d["q"]).shape == (K1, n)
    assert np.array(d["points"]["x"]).shape == (K1, len(d["points"]["names"]))
    assert d["zmp"]["x"][0] is None and d["zmp"]["x"][-1] is None
    assert d["momentum"]["normalized"][0] is None
    assert d["motion"]["band"] == 0.02 and d["motion"]["V"] == 0.27
    assert d["momentum"]["scale"] == pytest.approx(50 * 1.4 * 0.27)
    for key in ("max_zmp_violation_m", "max_momentum_violation", "rms_deviation_deg",
                "max_swing_ankle_error_m", "objective"):
        assert isinstance(d["metrics"][key], float)


def test_zmp_and_momentum_recomputed_from_points_and_time(saved):
    """Independent of snapopt: eq. (7) with central differences, h_C with forward differences."""
    _, d = saved
    check_recomputation(d)


def test_load_solution_round_trip(saved, walk_iterative):
    out, _ = saved
    back = snapopt.load_solution(out / "solution.json")
    np.testing.assert_allclose(back.q, walk_iterative.q, rtol=0, atol=0)
    assert back.status == walk_iterative.status and back.feasible == walk_iterative.feasible
    assert back.metrics == pytest.approx(walk_iterative.metrics)
    np.testing.assert_allclose(back.zmp, walk_iterative.zmp, equal_nan=True)
    assert back.history == walk_iterative.history
    assert snapopt.load_solution(out).solver == "iterative"   # a folder works too


def test_trajectory_csv(saved, walk_iterative):
    out, _ = saved
    rows = (out / "trajectory.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert header[0] == "t_s" and header[1] == "ankle_st_rad" and "zmp_x_m" in header
    assert len(rows) == walk_iterative.problem.K + 2
    first = rows[1].split(",")
    assert first[header.index("zmp_x_m")] == ""          # undefined at k = 0: empty, not NaN
    mid = rows[51].split(",")
    assert float(mid[header.index("zmp_x_m")]) == pytest.approx(walk_iterative.zmp[50])
    assert "nan" not in (out / "trajectory.csv").read_text().lower()


def test_weights_and_smoothness_survive_a_round_trip(tmp_path):
    p = snapopt.Problem("paper", "walk", weights=[3.0] * 10, smoothness=1e-4)
    sol = snapopt.solve(p)
    sol.save(tmp_path)
    back = snapopt.load_solution(tmp_path)
    np.testing.assert_array_equal(back.problem.weights, 3.0)
    assert back.problem.smoothness == 1e-4
    assert back.metrics["objective"] == pytest.approx(sol.metrics["objective"], rel=1e-12)


def test_malformed_solution_is_input_error(saved, tmp_path):
    from snapopt.cli import main
    _, d = saved
    broken = dict(d)
    del broken["model"]
    (tmp_path / "solution.json").write_text(json.dumps(broken))
    with pytest.raises(snapopt.InputError, match="missing required field 'model'"):
        snapopt.load_solution(tmp_path)
    assert main(["plot", str(tmp_path / "solution.json"), "--out", str(tmp_path / "figs")]) == 2


def test_tolerances_shrink_with_a_small_foot_or_band():
    from snapopt.model import model_from_dict
    from snapopt.motion import motion_from_dict
    md = snapopt.load_model("paper").to_dict()
    md["foot"] = {"heel": 0.002, "toe": 0.003}
    mo = snapopt.load_motion("walk").to_dict()
    mo["band"] = 1e-3
    p = snapopt.Problem(model_from_dict(md), motion_from_dict(mo))
    assert p.zmp_tol == pytest.approx(5e-5) and p.momentum_tol == pytest.approx(1e-5)
    assert snapopt.Problem("paper", "walk").zmp_tol == 1e-4


def test_converged_but_not_feasible_says_why(walk_problem):
    s = snapopt.solve(walk_problem, paper_exact=True)   # drifts the swing ankle 4.4 mm
    assert s.status == "converged" and not s.feasible
    assert "evaluator finds the trajectory not feasible" in s.message and "swing ankle" in s.message


def test_the_explanation_is_not_repeated_by_a_round_trip(walk_problem, tmp_path):
    s = snapopt.solve(walk_problem, paper_exact=True)
    s.save(tmp_path / "a")
    back = snapopt.load_solution(tmp_path / "a")
    assert back.message == s.message and back.message.count("evaluator finds") == 1
    back.save(tmp_path / "b")
    assert json.loads((tmp_path / "b" / "solution.json").read_text())["message"] == s.message


def test_views_of_points_ankle_and_bounds(walk_iterative):
    s, p = walk_iterative, walk_iterative.problem
    x, z = s.points
    assert x.shape == z.shape == (p.K + 1, len(p.w))
    lo, hi = s.zmp_bounds
    np.testing.assert_array_equal(lo, -p.model.heel * np.ones(p.K + 1))
    np.testing.assert_array_equal(hi, p.model.toe * np.ones(p.K + 1))
    np.testing.assert_allclose(s.swing_ankle, p.ankle_ref, atol=1e-3)   # the path is kept
    # the CM from the points is the evaluator's
    np.testing.assert_allclose((x @ p.w) / p.w.sum(), s.evaluation["cm"][:, 0])


def test_overflowing_forces_are_not_feasible():
    """A mass so large that F_z overflows gives no finite ZMP: never a feasible verdict."""
    d = snapopt.load_model("paper").to_dict()
    d["masses"][0]["mass"] = 1e308
    p = snapopt.Problem(snapopt.model.model_from_dict(d), "walk")
    from snapopt.evaluate import evaluate
    with np.errstate(all="ignore"):
        e = evaluate(p, p.q_ref)
    assert not np.all(np.isfinite(e["fz"][1:-1]))
    assert e["feasible"] is False and e["finite"] is False


def test_gravity_is_in_the_file(saved):
    _, d = saved
    assert d["gravity"] == snapopt.physics.G == 9.81 and d["units"]["gravity"] == "m/s^2"


def test_message_none_is_empty_and_warnings_survive_loading(tmp_path):
    import warnings as w
    with w.catch_warnings():
        w.simplefilter("ignore")
        p = snapopt.Problem("paper", "walk", sample_time=0.015)
    from snapopt.solution import judge
    from snapopt.solvers.base import SolverResult
    s = judge(p, SolverResult(p.q_ref, "max_iterations", 0, 0.0, message=None), solver="iterative")
    assert s.message == ""
    s.save(tmp_path)
    with w.catch_warnings():
        w.simplefilter("error")                    # loading repeats no warning ...
        back = snapopt.load_solution(tmp_path)
    assert back.problem.warnings == p.warnings and "K = 67" in p.warnings[0]   # ... but keeps them


def _toml(name, kind):
    from snapopt.tomlio import read_toml, resolve
    return read_toml(resolve(name, kind))


@pytest.mark.parametrize("model_name, motion_name", [("paper", "walk"), ("kid", "kid_walk")])
def test_saved_definitions_hold_the_files_numbers_as_written(model_name, motion_name):
    """motion.definition and model keep the degrees the files wrote (no radians round trip)."""
    p = snapopt.Problem(model_name, motion_name)
    mo, md = _toml(motion_name, "motions"), _toml(model_name, "models")
    saved = json.loads(json.dumps(snapopt.solution.jsonable(p.motion.to_dict())))
    for got, want in zip(saved["snapshots"], mo["snapshots"]):
        assert got["t"] == want["t"]
        for joint, deg in want["angles"].items():
            assert got["angles"][joint] == deg, (joint, got["angles"][joint], deg)   # exactly
    model = p.model.to_dict()
    for got, want in zip(model["links"], md["links"]):
        assert got["offset"] == want.get("offset", 0)
        if "limits" in want:
            assert got["limits"] == list(want["limits"]), (got["name"], got["limits"])
    assert model["description"] == md["description"]


def test_a_changed_angle_is_saved_as_its_new_value():
    import dataclasses
    import math
    m = snapopt.load_motion("walk")
    s0 = m.snapshots[0]
    moved = dataclasses.replace(s0, angles={**s0.angles, "knee_sw": s0.angles["knee_sw"] + 0.01})
    m2 = dataclasses.replace(m, snapshots=(moved,) + m.snapshots[1:])
    got = m2.to_dict()["snapshots"][0]["angles"]["knee_sw"]
    assert got == pytest.approx(14.76 + math.degrees(0.01), abs=1e-12)


def test_saved_model_default_motion_is_usable_by_a_reader(tmp_path):
    """A bundled name stays a name; a path relative to the model file is made absolute."""
    from snapopt.tomlio import resolve
    assert snapopt.load_model("paper").to_dict()["default_motion"] == "walk"
    (tmp_path / "motions").mkdir()
    motion_file = tmp_path / "motions" / "mine.toml"
    motion_file.write_text(resolve("walk", "motions").read_text().replace('name = "walk"', 'name = "mine"'))
    text = resolve("paper", "models").read_text().replace('default_motion = "walk"',
                                                          'default_motion = "motions/mine.toml"')
    (tmp_path / "robot.toml").write_text(text)
    d = snapopt.load_model(tmp_path / "robot.toml").to_dict()
    assert d["default_motion"] == str(motion_file.resolve())
    assert snapopt.load_motion(d["default_motion"]).name == "mine"


def test_errors_doc_states_the_tolerance_the_code_uses():
    """docs/errors.md's tolerance rule is the one Problem applies (a band of 1e-6 -> 1e-8)."""
    from pathlib import Path
    from snapopt.motion import motion_from_dict
    doc = (Path(__file__).parents[1] / "docs" / "errors.md").read_text()
    assert "tol_h = min(1e-4, 1 % of the" in doc and "held to within\n  1e-8" in doc
    assert "band + 1e-4" not in doc
    for band in (1e-6, 1e-3, 0.02, 0.5):
        mo = snapopt.load_motion("walk").to_dict()
        mo["band"] = band
        p = snapopt.Problem("paper", motion_from_dict(mo))
        assert p.momentum_tol == pytest.approx(min(1e-4, 0.01 * band))
def test_a_schema_1_file_still_loads(saved, walk_iterative, tmp_path):
    """A snapopt.solution/1 file (written before the models had feet: nine joints, no
    [[feet]], none of the /2 keys) loads and re-evaluates to the same answer."""
    _, d = saved
    old = json.loads(json.dumps(d))
    old["schema"] = "snapopt.solution/1"
    for key in ("links", "feet", "supports", "stance"):
        old.pop(key)
    old["model"].pop("feet")
    j = old["joints"].index("ankle_sw")
    old["joints"].pop(j)
    old["weights"].pop(j)
    for key in ("q", "q_ref"):
        old[key] = [row[:j] + row[j + 1:] for row in old[key]]
    path = tmp_path / "solution.json"
    path.write_text(json.dumps(old))
    back = snapopt.load_solution(path)
    assert back.problem.n == 9 and not back.problem.model.feet
    np.testing.assert_allclose(back.q, walk_iterative.q[:, :9], rtol=0, atol=0)
    np.testing.assert_allclose(back.zmp, walk_iterative.zmp, rtol=1e-12, atol=1e-12, equal_nan=True)
    assert back.feasible == walk_iterative.feasible
