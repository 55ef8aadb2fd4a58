"""Golden regression data for the default walk (iterative backend).

A silent change of the physics, the spline, the walk or the solver shows up here. After an
intended change, regenerate with ``SNAPOPT_UPDATE_GOLDEN=1 python -m pytest tests/test_golden.py``
and say why in the commit message.
"""
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from snapopt import physics

GOLDEN = Path(__file__).parent / "data" / "golden_walk.json"
SAMPLES = [1, 10, 25, 50, 75, 90, 99]
# the joints the golden file was made with; the model's later foot joint (ankle_sw, a
# massless sole) is checked on its own below
JOINTS = ["ankle_st", "knee_st", "hip_st", "hip_sw", "knee_sw", "shoulder_1", "elbow_1", "shoulder_2", "elbow_2"]


def legacy_metrics(sol, cols):
    """The golden metrics over the golden joints (the objective and the RMS figures of
    evaluate.py, restricted to those columns)."""
    p, q = sol.problem, sol.q[:, cols]
    qr = p.q_ref[:, cols]
    acc = (q[2:] - 2 * q[1:-1] + q[:-2]) / p.dt**2
    return {"objective": physics.tracking_objective(q[:-2], q[1:-1], q[2:], qr[1:-1], p.weights[cols],
                                                    p.smoothness, p.dt),
            "rms_deviation_deg": math.degrees(float(np.sqrt(np.mean((q - qr) ** 2)))),
            "max_abs_momentum": sol.metrics["max_abs_momentum"],
            "rms_joint_acceleration_rad_s2": float(np.sqrt(np.mean(acc**2)))}


def digest(sol):
    cols = [sol.problem.joints.index(j) for j in JOINTS]
    return {
        "status": sol.status,
        "iterations": sol.iterations,
        "feasible": sol.feasible,
        "metrics": legacy_metrics(sol, cols),
        "samples": SAMPLES,
        "q_ref": sol.problem.q_ref[SAMPLES][:, cols].tolist(),
        "q": sol.q[SAMPLES][:, cols].tolist(),
        "zmp_initial": sol.initial["zmp"][SAMPLES].tolist(),
        "zmp": sol.zmp[SAMPLES].tolist(),
        "hn": sol.hn[SAMPLES].tolist(),
        "history_zmp": [r["max_zmp_violation_m"] for r in sol.history],
    }


def test_default_walk_matches_golden(walk_iterative):
    got = digest(walk_iterative)
    if os.environ.get("SNAPOPT_UPDATE_GOLDEN"):
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(got, indent=1) + "\n")
        pytest.skip("golden file rewritten")
    want = json.loads(GOLDEN.read_text())
    assert got["status"] == want["status"] and got["iterations"] == want["iterations"]
    assert got["feasible"] == want["feasible"]
    for key in ("q_ref", "q", "zmp_initial", "zmp", "hn", "history_zmp"):
        np.testing.assert_allclose(got[key], want[key], rtol=1e-6, atol=1e-9, err_msg=key)
    for key, value in want["metrics"].items():
        assert got["metrics"][key] == pytest.approx(value, rel=1e-6), key


def test_massless_foot_joint_stays_on_its_reference(walk_iterative):
    """walk gives no ankle_sw: it is splined from the sole-flat angles and, moving no mass and
    no task point in single support, the solver leaves it where the reference puts it."""
    p = walk_iterative.problem
    j = p.joints.index("ankle_sw")
    np.testing.assert_allclose(walk_iterative.q[:, j], p.q_ref[:, j], atol=1e-12)
