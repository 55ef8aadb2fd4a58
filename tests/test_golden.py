"""Golden regression data for the default walk (iterative backend).

A silent change of the physics, the spline, the walk or the solver shows up here. After an
intended change, regenerate with ``SNAPOPT_UPDATE_GOLDEN=1 python -m pytest tests/test_golden.py``
and say why in the commit message.
"""
import json
import os
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).parent / "data" / "golden_walk.json"
SAMPLES = [1, 10, 25, 50, 75, 90, 99]


def digest(sol):
    return {
        "status": sol.status,
        "iterations": sol.iterations,
        "feasible": sol.feasible,
        "metrics": {k: sol.metrics[k] for k in ("objective", "rms_deviation_deg", "max_abs_momentum",
                                                "rms_joint_acceleration_rad_s2")},
        "samples": SAMPLES,
        "q_ref": sol.problem.q_ref[SAMPLES].tolist(),
        "q": sol.q[SAMPLES].tolist(),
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


GOLDEN_TALOS = Path(__file__).parent / "data" / "golden_talos_walk.json"


def test_talos_walk_matches_golden():
    """The bundled talos model (ZMP on the sole, links' inertia) on talos_walk, iterative."""
    import snapopt
    sol = snapopt.solve(snapopt.Problem("talos", "talos_walk"), solver="iterative")
    got = digest(sol)
    if os.environ.get("SNAPOPT_UPDATE_GOLDEN"):
        GOLDEN_TALOS.write_text(json.dumps(got, indent=1) + "\n")
        pytest.skip("golden file rewritten")
    want = json.loads(GOLDEN_TALOS.read_text())
    assert (got["status"], got["iterations"], got["feasible"]) == (want["status"], want["iterations"], want["feasible"])
    for key in ("q_ref", "q", "zmp_initial", "zmp", "hn", "history_zmp"):
        np.testing.assert_allclose(got[key], want[key], rtol=1e-6, atol=1e-9, err_msg=key)
    for key, value in want["metrics"].items():
        assert got["metrics"][key] == pytest.approx(value, rel=1e-6), key
