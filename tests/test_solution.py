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
            "time", "joints", "q", "units", "model", "motion", "points", "swing_ankle", "zmp",
            "momentum", "initial", "history", "metrics"]


def test_schema_keys(saved):
    _, d = saved
    for key in REQUIRED:
        assert key in d, key
    assert d["schema"] == "snapopt.solution/1"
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
