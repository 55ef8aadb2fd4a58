"""Golden regression data for the default walk, one digest per backend.

tests/data/golden_walk.json is the iterative backend's, tests/data/golden_<backend>.json
every other built-in backend's. A silent change of the physics, the spline, the walk or a
solver shows up here. After an intended change, regenerate with
``SNAPOPT_UPDATE_GOLDEN=1 python -m pytest tests/test_golden.py`` (or
``SNAPOPT_UPDATE_GOLDEN=nlp`` for one backend, ``=talos_walk`` for the talos digest) and say why
in the commit message.
"""
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

import snapopt
from snapopt import physics
from snapopt.solvers import registry

DATA = Path(__file__).parent / "data"
GOLDEN = DATA / "golden_walk.json"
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
    joints = sol.problem.joints
    # paper's walk: the 9 golden joints; another model (talos): all of its joints
    cols = [joints.index(j) for j in JOINTS] if set(JOINTS) <= set(joints) else list(range(len(joints)))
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


def golden_path(backend: str) -> Path:
    return GOLDEN if backend == "iterative" else DATA / f"golden_{backend}.json"


def _update(backend: str) -> bool:
    flag = os.environ.get("SNAPOPT_UPDATE_GOLDEN", "")
    return flag in ("1", "all") or backend in flag.split(",")


def check_golden(sol, backend, path=None):
    got = digest(sol)
    path = golden_path(backend) if path is None else path
    if _update(backend):
        path.parent.mkdir(exist_ok=True)
        path.write_text(json.dumps(got, indent=1) + "\n")
        pytest.skip(f"golden file {path.name} rewritten")
    want = json.loads(path.read_text())
    assert got["status"] == want["status"] and got["iterations"] == want["iterations"]
    assert got["feasible"] == want["feasible"]
    for key in ("q_ref", "q", "zmp_initial", "zmp", "hn", "history_zmp"):
        np.testing.assert_allclose(np.array(got[key], float), np.array(want[key], float), rtol=1e-6, atol=1e-9,
                                   err_msg=key)
    for key, value in want["metrics"].items():
        assert got["metrics"][key] == pytest.approx(value, rel=1e-6), key


def test_default_walk_matches_golden(walk_iterative):
    check_golden(walk_iterative, "iterative")


@pytest.mark.parametrize("backend", [b for b in registry.BUILTIN if b != "iterative"])
def test_every_builtin_backend_matches_its_golden(walk_problem, backend):
    check_golden(snapopt.solve(walk_problem, solver=backend), backend)


def test_talos_walk_matches_golden():
    """The bundled talos model (ZMP on the sole, links' inertia) on talos_walk, iterative."""
    sol = snapopt.solve(snapopt.Problem("talos", "talos_walk"), solver="iterative")
    check_golden(sol, "talos_walk", DATA / "golden_talos_walk.json")
def test_massless_foot_joint_stays_on_its_reference(walk_iterative):
    """walk gives no ankle_sw: it is splined from the sole-flat angles and, moving no mass and
    no task point in single support, the solver leaves it where the reference puts it."""
    p = walk_iterative.problem
    j = p.joints.index("ankle_sw")
    np.testing.assert_allclose(walk_iterative.q[:, j], p.q_ref[:, j], atol=1e-12)
