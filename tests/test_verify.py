"""snapopt verify: MuJoCo's physics against the files, between the samples, and in a simulation."""
import json
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

import snapopt  # noqa: E402
from snapopt import verify  # noqa: E402
from snapopt.cli import main  # noqa: E402

ID_CHECKS = ("zmp_matched_rates", "zmp_central_differences", "momentum_midpoint")


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """The default walk solved by every backend, saved: {solver: path of solution.json}."""
    out = {}
    problem = snapopt.Problem("paper", "walk")
    for solver in snapopt.available_solvers():
        d = tmp_path_factory.mktemp(solver)
        snapopt.solve(problem, solver=solver).save(d)
        out[solver] = d / "solution.json"
    return out


def checks(report):
    return {c["name"]: c for c in report["checks"]}


@pytest.mark.parametrize("solver", ["iterative", "nlp", "qp"])
def test_inverse_dynamics_agrees_with_every_backend(saved, solver):
    c = checks(verify.run(saved[solver]))
    for name in ID_CHECKS:
        assert c[name]["passed"], c[name]
    assert c["zmp_matched_rates"]["value"] <= 1e-6
    assert c["zmp_central_differences"]["value"] <= 1e-3
    # the sampled criteria hold in MuJoCo's physics as they do in the evaluator's
    assert c["zmp_on_samples"]["passed"] and c["momentum_on_samples"]["passed"]


def test_nlp_answer_passes_every_check_and_the_report_has_no_nan(saved, tmp_path):
    report = verify.run(saved["nlp"])
    assert report["passed"], report["failed"]
    files = verify.write(report, tmp_path)
    text = (tmp_path / "verify.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in verify.json"))
    assert {f.name for f in files} == {"verify.json", "verify.md", "verify_zmp.png"}
    assert "PASSED" in (tmp_path / "verify.md").read_text()


def test_h_is_the_midpoint_value(saved):
    """h^k of eq. (37) matches MuJoCo at the midpoint state to second order, and only to
    first order at t_k."""
    report = verify.run(saved["nlp"])
    mid = checks(report)["momentum_midpoint"]["value"]
    at_tk = report["inverse_dynamics"]["momentum_at_sample_time"]["max"]
    assert mid < at_tk / 10


def _corrupt(src, tmp_path, edit):
    d = json.loads(src.read_text())
    edit(d)
    p = tmp_path / "solution.json"
    p.write_text(json.dumps(d))
    return p


def test_a_mass_moved_1mm_fails(saved, tmp_path):
    def move(d):
        m = d["model"]["masses"][1]                      # the body, on the trunk
        length = next(l["length"] for l in d["model"]["links"] if l["name"] == m["link"])
        m["at"] = m["at"] + 0.001 / length
    report = verify.run(_corrupt(saved["nlp"], tmp_path, move))
    c = checks(report)
    assert not report["passed"]
    assert not c["zmp_matched_rates"]["passed"]
    assert c["zmp_matched_rates"]["value"] > 10 * verify.ZMP_MATCHED_TOL


def test_a_flipped_zmp_sign_fails_and_the_cli_exits_3(saved, tmp_path):
    def flip(d):
        d["zmp"]["x"] = [None if v is None else -v for v in d["zmp"]["x"]]
    p = _corrupt(saved["nlp"], tmp_path, flip)
    assert main(["verify", str(p), "--out", str(tmp_path / "out")]) == 3
    rep = json.loads((tmp_path / "out" / "verify.json").read_text())
    assert "zmp_matched_rates" in rep["failed"] and "zmp_central_differences" in rep["failed"]


def test_a_flipped_momentum_sign_fails(saved, tmp_path):
    def flip(d):
        d["momentum"]["h_cy"] = [None if v is None else -v for v in d["momentum"]["h_cy"]]
    report = verify.run(_corrupt(saved["nlp"], tmp_path, flip))
    assert "momentum_midpoint" in report["failed"]


# ---- between the samples: a trajectory built to cross the bound there ----

L, M, G = 1.0, 10.0, 9.81


def _pendulum_file(tmp_path, coef, dt, upper):
    """One link of length L with a point mass M at its tip, q(t) a cubic polynomial (which the
    not-a-knot spline reproduces exactly, and the snapopt playback too on t_1..t_K-1, since
    eq. (19) is exact for a cubic). The file's ZMP is eq. (7) with the central
    differences of eq. (19), computed here from the closed-form positions."""
    t = np.arange(0, round(1 / dt) + 1) * dt
    q = np.polyval(coef, t)
    x, z = L * np.sin(q), L * np.cos(q)
    ax = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt**2
    az = (z[2:] - 2 * z[1:-1] + z[:-2]) / dt**2
    zmp = [None] + list(((az + G) * x[1:-1] - ax * z[1:-1]) / (az + G)) + [None]
    model = {"name": "pendulum", "H": 1.0, "foot": {"heel": 0.3, "toe": upper}, "swing_ankle": "leg",
             "links": [{"name": "leg", "parent": "ground", "joint": "ankle", "length": L, "limits": [-90, 90]}],
             "masses": [{"name": "tip", "link": "leg", "at": 1.0, "mass": M}]}
    n = len(t)
    d = {"schema": "snapopt.solution/1", "solver": "test", "gravity": G, "time": t.tolist(), "joints": ["ankle"],
         "q": q[:, None].tolist(), "q_ref": q[:, None].tolist(), "model": model,
         "motion": {"band_kind": "absolute"},
         "zmp": {"x": zmp, "lower": [-0.3] * n, "upper": [upper] * n},
         "momentum": {"h_cy": [None] + [0.0] * (n - 2) + [None], "scale": 1.0, "band": 1.0}}
    p = tmp_path / "solution.json"
    p.write_text(json.dumps(d))
    return p, t, q


def _exact_zmp(coef, ts):
    """ZMP of the point mass from the exact derivatives of q(t) (independent of MuJoCo)."""
    q, qd, qdd = (np.polyval(np.polyder(coef, k), ts) for k in range(3))
    x, z = L * np.sin(q), L * np.cos(q)
    ax = L * (np.cos(q) * qdd - np.sin(q) * qd**2)
    az = L * (-np.sin(q) * qdd - np.cos(q) * qd**2)
    return ((az + G) * x - ax * z) / (az + G)


@pytest.mark.parametrize("playback", ["snapopt", "spline"])
def test_dense_grid_finds_a_crossing_between_samples(tmp_path, playback):
    coef = np.array([0.0, -0.9, 0.45, 0.0])     # q = 0.45 t - 0.9 t^2: the ZMP peaks at t = 0.25
    dt = 0.1                                     # samples at 0.2 and 0.3, either side of the peak
    ts = np.arange(0, 1001) / 1000
    exact = _exact_zmp(coef, ts)
    p, t, q = _pendulum_file(tmp_path, coef, dt, 1.0)
    upper = max(v for v in json.loads(p.read_text())["zmp"]["x"] if v is not None)   # the sampled peak
    p, t, q = _pendulum_file(tmp_path, coef, dt, upper)
    c = checks(verify.run(p, playback=playback))   # both playbacks reproduce a cubic q(t) on t_1..t_K-1
    assert c["zmp_on_samples"]["passed"], c["zmp_on_samples"]
    inner = (ts >= t[1]) & (ts <= t[-2])
    expected = float(np.max(exact[inner]) - upper)
    assert expected > 1.5 * verify.DENSE_ZMP_TOL     # built to cross by more than the tolerance
    assert not c["dense_zmp"]["passed"]
    assert c["dense_zmp"]["value"] == pytest.approx(expected, abs=1e-9)
    assert c["dense_zmp"]["t_s"] == pytest.approx(ts[inner][np.argmax(exact[inner])], abs=1e-3)
    # and MuJoCo's ZMP from matched rates equals the file's eq. (7) to round-off
    assert c["zmp_matched_rates"]["value"] < 1e-9


def test_dense_grid_passes_when_the_bound_clears_the_peak(tmp_path):
    coef = np.array([0.0, -0.9, 0.45, 0.0])
    ts = np.arange(0, 1001) / 1000
    upper = float(np.max(_exact_zmp(coef, ts))) + 1e-4
    p, _, _ = _pendulum_file(tmp_path, coef, 0.1, upper)
    c = checks(verify.run(p))
    assert c["dense_zmp"]["passed"] and c["dense_zmp"]["value"] == 0.0


# ---- the playbacks ----

def test_snapopt_playback_interpolates_with_the_sampled_accelerations():
    from snapopt.playback import MatchedCubic, velocity_jumps
    rng = np.random.default_rng(0)
    t = np.arange(21) * 0.05
    q = np.cumsum(rng.normal(size=(21, 3)), axis=0) * 0.1
    f = MatchedCubic(t, q)
    assert np.allclose(f(t), q, atol=1e-12)
    fd = (q[2:] - 2 * q[1:-1] + q[:-2]) / 0.05**2
    assert np.allclose(f(t[1:-1], 2), fd, atol=1e-9)
    # the rate is the derivative of the position (inside a segment), the acceleration that of the rate
    ts = t[3] + np.array([0.01, 0.02, 0.03])
    e = 1e-6
    assert np.allclose((f(ts + e) - f(ts - e)) / (2 * e), f(ts, 1), atol=1e-6)
    assert np.allclose((f(ts + e, 1) - f(ts - e, 1)) / (2 * e), f(ts, 2), atol=1e-5)
    # the rate jumps at the samples by exactly velocity_jumps
    jump = np.abs(f(t[1:-1] + 1e-9, 1) - f(t[1:-1] - 1e-9, 1))
    assert np.allclose(jump, velocity_jumps(t, q), atol=1e-6)


# ---- command line ----

def test_cli_exit_0_and_files(saved, tmp_path, capsys):
    assert main(["verify", str(saved["nlp"]), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "every check within its tolerance" in out
    assert (tmp_path / "verify.json").is_file() and (tmp_path / "verify.md").is_file()


def test_cli_reference_exits_3_and_says_why(saved, tmp_path, capsys):
    assert main(["verify", str(saved["nlp"]), "--reference", "--out", str(tmp_path)]) == 3
    out = capsys.readouterr().out
    assert "FAIL zmp_on_samples" in out and "FAIL dense_zmp" in out
    assert (tmp_path / "verify-reference.json").is_file()


@pytest.mark.parametrize("edit, field", [
    (lambda d: d.pop("q"), "'q'"),
    (lambda d: d.update(gravity="down"), "gravity"),
    (lambda d: d["zmp"].update(x=[1.0] * 3), "zmp.x"),
    (lambda d: d["model"]["masses"][0].update(mass=-1), "masses[0].mass"),
])
def test_cli_bad_input_exits_2_names_the_field_and_writes_nothing(saved, tmp_path, capsys, edit, field):
    d = json.loads(saved["nlp"].read_text())
    edit(d)
    src = tmp_path / "in" / "solution.json"
    src.parent.mkdir()
    src.write_text(json.dumps(d))
    out = tmp_path / "out"
    assert main(["verify", str(src), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(src) in err and field in err
    assert not out.exists() and sorted(p.name for p in src.parent.iterdir()) == ["solution.json"]


def test_cli_not_json_and_bad_rate_exit_2(saved, tmp_path, capsys):
    p = tmp_path / "solution.json"
    p.write_text("{not json")
    assert main(["verify", str(p)]) == 2
    assert main(["verify", str(saved["nlp"]), "--rate", "0"]) == 2
    assert "--rate" in capsys.readouterr().err


def test_cli_without_mujoco_says_what_to_install(saved, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "mujoco", None)      # import mujoco -> ImportError
    assert main(["verify", str(saved["nlp"]), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "pip install 'snapopt[sim]'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


# ---- simulation ----

@pytest.mark.slow
def test_simulated_adapted_walk_stands_and_reference_does_not(saved, tmp_path):
    adapted = verify.run(saved["nlp"], simulate=True)
    c = checks(adapted)
    assert adapted["passed"], adapted["failed"]
    assert c["sim_tilt"]["value"] < 1.0 and c["sim_slip"]["value"] < 1e-3 and c["sim_cop"]["value"] < 5e-3
    files = verify.write(adapted, tmp_path)
    assert {"verify_zmp.png", "verify_sim.gif"} <= {f.name for f in files}
    from PIL import Image
    with Image.open(tmp_path / "verify_sim.gif") as im:
        assert im.n_frames >= 20
    ref = verify.run(saved["nlp"], simulate=True, reference=True)
    r = checks(ref)
    assert not r["sim_cop"]["passed"]
    # where the plan asks for a ZMP beyond the toe, the simulated CoP stops at the toe
    sim_cop_max = ref["simulation"]["max_abs_cop_minus_file_zmp_m"]
    assert sim_cop_max > 0.01
    assert "the centre of pressure is" in ref["simulation"]["summary"]


@pytest.mark.slow
def test_cli_simulate_exit_codes(saved, tmp_path):
    assert main(["verify", str(saved["nlp"]), "--simulate", "--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "verify_sim.gif").is_file()
    assert main(["verify", str(saved["nlp"]), "--simulate", "--reference", "--out", str(tmp_path / "b")]) == 3


def test_a_new_solve_removes_the_earlier_verify_report(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["solve", "--solver", "nlp", "--no-plots", "-q", "--out", str(out)]) == 0
    assert main(["verify", str(out / "solution.json")]) == 0
    assert (out / "verify.json").is_file() and (out / "verify_zmp.png").is_file()
    capsys.readouterr()
    assert main(["solve", "--solver", "nlp", "--no-plots", "--out", str(out)]) == 0
    assert not (out / "verify.json").exists() and not (out / "verify_zmp.png").exists()
    assert "verify.json" in capsys.readouterr().out      # the removal is reported
