"""The sequential-QP backend: OSQP per iteration, judged by the one evaluator."""
import json
import math
from types import SimpleNamespace

import numpy as np
import osqp
import pytest

import snapopt
from support import (flat_history, check_recomputation, run_cli, tiny_foot_model,
                     write_model_toml)
from snapopt.errors import InputError
from snapopt.model import model_from_dict
from snapopt.problem import ANKLE_TOL, MOMENTUM_TOL, ZMP_TOL
from snapopt.solvers import qp

G = 9.81


# ---- problems ----

def nlp_answer(p):
    """The NLP backend's answer (the reference optimum for the QP)."""
    return snapopt.solve(p, solver="nlp")


@pytest.fixture(scope="module")
def walk(walk_problem):
    return walk_problem


@pytest.fixture(scope="module")
def walk_qp(walk):
    return snapopt.solve(walk, solver="qp")


@pytest.fixture(scope="module")
def kid():
    return snapopt.Problem("kid", "kid_walk")


def assert_feasible(sol):
    m, p = sol.metrics, sol.problem
    assert sol.feasible is True
    # the Problem's own tolerances (at most the module defaults)
    assert p.zmp_tol <= ZMP_TOL and p.momentum_tol <= MOMENTUM_TOL and p.ankle_tol <= ANKLE_TOL
    assert m["max_zmp_violation_m"] <= p.zmp_tol
    assert m["max_momentum_violation"] <= p.momentum_tol
    assert m["max_swing_ankle_error_m"] <= p.ankle_tol + 1e-9
    assert m["max_limit_violation_deg"] == 0.0


def assert_matches_nlp(p, sol):
    ref = nlp_answer(p)
    assert ref.feasible
    rms_deg = math.degrees(float(np.sqrt(np.mean((sol.q - ref.q) ** 2))))
    assert rms_deg <= 0.5
    fo, fr = sol.metrics["objective"], ref.metrics["objective"]
    assert abs(fo - fr) <= 0.01 * fr
    return rms_deg


# ---- the bundled problems ----

def test_walk_is_feasible_and_converged(walk_qp, walk):
    assert walk_qp.solver == "qp" and walk_qp.status == "converged"
    assert_feasible(walk_qp)
    # it actually had work to do: the reference breaks both criteria
    assert walk_qp.initial["metrics"]["max_zmp_violation_m"] > 0.03
    assert walk_qp.initial["metrics"]["max_momentum_violation"] > 0.005
    # the end postures stay the snapshots'
    np.testing.assert_array_equal(walk_qp.q[0], walk.q_ref[0])
    np.testing.assert_array_equal(walk_qp.q[-1], walk.q_ref[-1])
    # measured 0.0032 on the nine body joints (the massless ankle_sw only trades its own
    # smoothness term against its tracking)
    from snapopt import physics
    q, qr = walk_qp.q[:, :9], walk.q_ref[:, :9]
    body = physics.tracking_objective(q[:-2], q[1:-1], q[2:], qr[1:-1], walk.weights[:9], walk.smoothness, walk.dt)
    assert body == pytest.approx(0.0032, rel=0.05)


def test_walk_converges_to_the_nlp_answer(walk_qp, walk):
    assert_matches_nlp(walk, walk_qp)


def test_kid_walk_solves_and_matches_nlp(kid):
    sol = snapopt.solve(kid, solver="qp")
    assert sol.status == "converged"
    assert_feasible(sol)
    assert_matches_nlp(kid, sol)


def test_history_and_info_record_the_qps(walk_qp):
    h = flat_history(walk_qp)
    assert [r["iteration"] for r in h] == list(range(len(h)))
    assert walk_qp.iterations == h[-1]["iteration"]
    for r in h:
        for key in ("max_zmp_violation_m", "max_momentum_violation", "objective", "merit", "penalty",
                    "trust_radius", "osqp_iterations"):
            assert isinstance(r[key], (int, float)) and not isinstance(r[key], bool), key
        assert isinstance(r["accepted"], bool) and isinstance(r["qp_status"], str)
    assert h[0]["max_zmp_violation_m"] == pytest.approx(walk_qp.initial["metrics"]["max_zmp_violation_m"])
    assert h[-1]["max_zmp_violation_m"] <= walk_qp.problem.zmp_tol
    info = walk_qp.info
    assert info["qp_count"] == sum(r["qp_solves"] for r in h) >= 1
    # converged on the KKT test at the last step's multipliers: no QP at the last iterate
    assert h[-1]["qp_status"] == "not solved (KKT test)" and h[-1]["qp_solves"] == 0
    assert 0 <= h[-1]["kkt_step_estimate_rad"] <= qp.STEP_TOL
    assert info["osqp_iterations_total"] == sum(r["osqp_iterations"] for r in h) > 0
    assert info["osqp_setups"] == 1
    text = json.dumps(walk_qp.to_json_dict(), allow_nan=False)   # plain JSON, no NaN
    assert '"qp_count"' in text


def merit_checks(sol):
    """For every accepted step k: the merit at step k's penalty fell from x_k to x_{k+1}
    (x_{k+1}'s objective and violation are in the next record). Returns how many."""
    h = flat_history(sol)
    n = 0
    for r, nxt in zip(h, h[1:]):
        if not r["accepted"]:
            continue
        after = nxt["objective"] + r["penalty"] * nxt["violation_l1"]
        assert after == pytest.approx(r["merit_trial"], rel=1e-9, abs=1e-12)
        assert after < r["merit"]
        if nxt["penalty"] == r["penalty"]:
            assert nxt["merit"] < r["merit"]
        n += 1
    return n


@pytest.mark.slow
def test_merit_decreases_from_one_accepted_step_to_the_next(walk_qp):
    assert merit_checks(walk_qp) >= 1
    # a harder, still feasible problem takes several accepted steps
    p = snapopt.Problem(model_from_dict(tiny_foot_model()), "walk")
    sol = snapopt.solve(p, solver="qp")
    assert merit_checks(sol) >= 3
    # honest: the 1 mm foot is feasible (the NLP agrees), and the status says so
    assert sol.status == "converged"
    assert_feasible(sol)


def test_osqp_is_set_up_once_per_solve(walk, monkeypatch):
    monkeypatch.setattr(qp, "KKT_TEST", False)     # the QP at the last iterate too: two QPs
    calls = {"setup": 0, "update": 0, "solve": 0}
    for name in calls:
        orig = getattr(osqp.OSQP, name)

        def counted(self, *a, _orig=orig, _name=name, **k):
            calls[_name] += 1
            return _orig(self, *a, **k)
        monkeypatch.setattr(osqp.OSQP, name, counted)
    before = qp.BUILDS.events["osqp_setups"]
    sol = snapopt.solve(walk, solver="qp")
    assert calls["setup"] == 1 and qp.BUILDS.events["osqp_setups"] == before + 1
    assert calls["solve"] == sol.info["qp_count"] >= 2
    assert calls["update"] == calls["solve"]     # every QP after setup only updates data
    # a second solve of the same shape rebuilds nothing in CasADi
    builds = qp.BUILDS.builds
    again = snapopt.solve(walk, solver="qp")
    assert qp.BUILDS.builds == builds and again.build_time_s == 0.0
    assert calls["setup"] == 2
    np.testing.assert_allclose(again.q, sol.q, atol=1e-12)


# ---- infeasible problems ----

@pytest.mark.slow
def test_infeasible_problem_is_reported_honestly():
    p = snapopt.Problem(model_from_dict(tiny_foot_model(tight_limits=True)), "walk", sample_time=0.05)
    sol = snapopt.solve(p, solver="qp")
    assert sol.status == "infeasible"
    assert sol.feasible is False
    assert sol.metrics["max_zmp_violation_m"] > 0.05       # far outside the 1 mm foot
    assert "violation" in sol.message
    assert np.all(np.isfinite(sol.q))
    assert sol.metrics["max_limit_violation_deg"] == 0.0   # the box is kept even so
    # the last record is the reported trajectory, in the evaluator's units
    assert sol.iterations == sol.history[-1]["iteration"]
    assert sol.history[-1]["max_zmp_violation_m"] == pytest.approx(sol.metrics["max_zmp_violation_m"], rel=1e-6)
    json.dumps(sol.to_json_dict(), allow_nan=False)


@pytest.mark.slow
def test_infeasible_full_size_stops_at_max_iter_without_crash():
    p = snapopt.Problem(model_from_dict(tiny_foot_model(tight_limits=True)), "walk")
    sol = snapopt.solve(p, solver="qp", max_iter=2)
    assert sol.status in ("max_iterations", "infeasible")
    assert sol.feasible is False and sol.iterations <= 2
    assert sol.options["max_iter"] == 2


# ---- options ----

def test_unknown_option_lists_the_valid_ones(walk):
    with pytest.raises(InputError) as e:
        snapopt.solve(walk, solver="qp", max_iters=3)
    msg = str(e.value)
    assert "max_iters" in msg and "max_iter" in msg and "osqp_options" in msg and "verbose" in msg


@pytest.mark.parametrize("opts, word", [
    ({"polish": True}, "polish"),              # the 0.x name: 1.x calls it polishing
    ({"eps_abs": -1.0}, "eps_abs"),
    ({"polishing": "yes"}, "polishing"),
    ({"max_iter": 2.5}, "max_iter"),
    ({"alpha": 2.5}, "alpha"),
    ({"eps_abs": 0, "eps_rel": 0}, "eps_abs"),
])
def test_bad_osqp_setting_is_named(walk, opts, word):
    with pytest.raises(InputError) as e:
        snapopt.solve(walk, solver="qp", osqp_options=opts)
    assert word in str(e.value)


def test_unknown_setting_suggests_the_new_name(walk):
    with pytest.raises(InputError, match="polishing"):
        snapopt.solve(walk, solver="qp", osqp_options={"polish": True})


@pytest.mark.parametrize("bad", [-1, 1.5, "ten", True])
def test_bad_max_iter(walk, bad):
    with pytest.raises(InputError, match="max_iter"):
        snapopt.solve(walk, solver="qp", max_iter=bad)


def test_osqp_options_are_used_and_recorded(walk):
    sol = snapopt.solve(walk, solver="qp", osqp_options={"eps_abs": 1e-5, "eps_rel": 1e-5, "polishing": 1})
    assert sol.info["osqp_settings"]["eps_abs"] == 1e-5
    assert sol.info["osqp_settings"]["polishing"] is True
    assert sol.options["osqp_options"] == {"eps_abs": 1e-5, "eps_rel": 1e-5, "polishing": True}
    assert sol.feasible


def test_max_iter_with_an_unusable_last_qp_is_max_iterations():
    """Stopping because max_iter is reached is max_iterations even if the last QP was
    unusable; only FAILED_QP_LIMIT unusable QPs in a row are "failed"."""
    p = snapopt.Problem("paper", "walk", sample_time=0.05)
    never = {"time_limit": 1e-9}          # every QP stops at OSQP's time limit: unusable
    for max_iter in (0, 2):
        sol = snapopt.solve(p, solver="qp", max_iter=max_iter, osqp_options=never)
        assert [r["qp_status"] for r in flat_history(sol)] == ["run time limit reached"] * (max_iter + 1)
        assert sol.status == "max_iterations" and sol.iterations == max_iter
        assert "unusable" in sol.message and not sol.feasible
        np.testing.assert_array_equal(sol.q, p.q_ref)
    sol = snapopt.solve(p, solver="qp", max_iter=10, osqp_options=never)
    assert sol.status == "failed" and len(sol.history) == qp.FAILED_QP_LIMIT
    # the limit reached together with the unusable-QP limit: failed
    sol = snapopt.solve(p, solver="qp", max_iter=qp.FAILED_QP_LIMIT - 1, osqp_options=never)
    assert sol.status == "failed"


def test_warm_start_from_the_last_primal_moved_to_the_new_iterate(walk, monkeypatch):
    monkeypatch.setattr(qp, "KKT_TEST", False)     # a second QP, warm-started from the first
    calls = []
    orig_ws, orig_solve = osqp.OSQP.warm_start, osqp.OSQP.solve
    results = []

    def warm_start(self, *a, **k):
        calls.append((np.array(k["x"]), np.array(k["y"])))
        return orig_ws(self, *a, **k)

    def solve(self, *a, **k):
        res = orig_solve(self, *a, **k)
        results.append((np.array(res.x), np.array(res.y)))
        return res
    monkeypatch.setattr(osqp.OSQP, "warm_start", warm_start)
    monkeypatch.setattr(osqp.OSQP, "solve", solve)
    sol = snapopt.solve(walk, solver="qp")
    assert flat_history(sol)[0]["accepted"] and sol.info["qp_count"] == 2
    nx, ng = sol.info["n_variables"], sol.info["n_constraints"]
    assert len(calls) == 1                       # the first QP starts from OSQP's zero
    x, y = calls[0]
    x_prev, y_prev = results[0]
    assert x.shape == (nx + ng,) and y.shape == (2 * ng + nx,)
    np.testing.assert_array_equal(y, y_prev)     # the last dual
    np.testing.assert_array_equal(x[nx:], x_prev[nx:])   # the last slacks
    # the last step, seen from the iterate it led to: what is left of it (nothing, unclipped)
    step = (sol.q - walk.q_ref)[1:-1].ravel()
    np.testing.assert_allclose(x[:nx], x_prev[:nx] - step, atol=1e-12)
    assert np.max(np.abs(x[:nx])) <= 1e-9 < np.max(np.abs(x_prev[:nx]))


def test_max_iter_zero_reports_the_reference(walk):
    sol = snapopt.solve(walk, solver="qp", max_iter=0)
    assert sol.status == "max_iterations" and sol.iterations == 0
    np.testing.assert_array_equal(sol.q, walk.q_ref)
    assert sol.feasible is False


# ---- the command line ----

@pytest.mark.slow
def test_cli_qp_on_defaults(tmp_path):
    r = run_cli("solve", "--solver", "qp", "--out", str(tmp_path), "--no-plots",
             "--osqp-option", "eps_abs=1e-4", "--osqp-option", "polishing=true")
    assert r.returncode == 0, r.stdout + r.stderr
    d = json.loads((tmp_path / "solution.json").read_text())
    assert d["solver"] == "qp" and d["status"] == "converged" and d["feasible"] is True
    assert d["options"]["osqp_options"] == {"eps_abs": 1e-4, "polishing": True}
    assert d["info"]["qp_count"] >= 1 and d["info"]["osqp_setups"] == 1
    check_recomputation(d)   # the same check from points and time as for the other backends
    back = snapopt.load_solution(tmp_path)
    assert back.solver == "qp" and back.feasible and back.history == d["history"]


@pytest.mark.slow
def test_cli_infeasible_exits_3_and_bad_setting_exits_2(tmp_path):
    model = write_model_toml(tiny_foot_model(tight_limits=True), tmp_path / "tiny_tight.toml")
    r = run_cli("solve", "--solver", "qp", "--model", str(model), "--motion", "walk", "--sample-time", "0.05",
             "--out", str(tmp_path / "out"), "--no-plots")
    assert r.returncode == 3, r.stdout + r.stderr
    d = json.loads((tmp_path / "out" / "solution.json").read_text())
    assert d["feasible"] is False and d["status"] == "infeasible"
    r = run_cli("solve", "--solver", "qp", "--osqp-option", "polish=true", "--out", str(tmp_path / "bad"),
             "--no-plots")
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "polish" in err[0]
    assert not (tmp_path / "bad" / "solution.json").exists()


# ---- Ctrl-C ----

def test_interrupted_osqp_raises_keyboard_interrupt(walk, monkeypatch):
    """OSQP's own SIGINT handler takes a Ctrl-C during a QP and returns "interrupted": the
    SQP must stop with KeyboardInterrupt, not go on with an unusable QP."""
    orig = osqp.OSQP.solve
    n = []

    def solve(self, *a, **k):
        res = orig(self, *a, **k)
        n.append(1)
        return SimpleNamespace(x=res.x, y=res.y, info=SimpleNamespace(
            status="interrupted", iter=res.info.iter, status_polish=res.info.status_polish))
    monkeypatch.setattr(osqp.OSQP, "solve", solve)
    with pytest.raises(KeyboardInterrupt):
        snapopt.solve(walk, solver="qp")
    assert len(n) == 1


def test_osqp_messages_are_kept_not_printed(walk, monkeypatch, capfd):
    """OSQP prints errors (e.g. a failed polishing) through Python's stdout and again on the
    C stderr even when not verbose: they go into info["osqp_messages"], not the terminal."""
    import os
    orig = osqp.OSQP.solve

    def noisy(self, *a, **k):
        res = orig(self, *a, **k)
        print("ERROR in osqp_solve: Failed polishing")
        os.write(2, b"ERROR in LDL_factor: Error in KKT matrix LDL factorization\n")
        return res
    monkeypatch.setattr(osqp.OSQP, "solve", noisy)
    sol = snapopt.solve(walk, solver="qp")
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert sol.info["osqp_messages"] == ["ERROR in osqp_solve: Failed polishing",
                                         "ERROR in LDL_factor: Error in KKT matrix LDL factorization"]
    assert sol.feasible


@pytest.mark.slow
def test_no_resource_warning_at_exit():
    """The temporary file that holds OSQP's C stderr is closed at exit (no ResourceWarning)."""
    import subprocess
    import sys
    code = ("import snapopt\n"
            "p = snapopt.Problem('paper', 'walk', sample_time=0.05)\n"
            "print(snapopt.solve(p, solver='qp').status)\n")
    r = subprocess.run([sys.executable, "-X", "dev", "-W", "error::ResourceWarning", "-c", code],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() in ("converged", "max_iterations", "infeasible", "failed")
    assert "ResourceWarning" not in r.stderr and "unclosed" not in r.stderr, r.stderr


@pytest.mark.parametrize("name", ["walk", "kid"])
def test_kkt_convergence_test_agrees_with_the_second_qp(name, walk, kid, monkeypatch):
    """Stopping on the step's multipliers gives what solving one more QP to see gave."""
    p = {"walk": walk, "kid": kid}[name]
    monkeypatch.setattr(qp, "KKT_TEST", False)
    old = snapopt.solve(p, solver="qp")
    monkeypatch.setattr(qp, "KKT_TEST", True)
    new = snapopt.solve(p, solver="qp")
    assert old.status == new.status == "converged" and old.feasible and new.feasible
    assert new.iterations == old.iterations
    assert new.info["qp_count"] == old.info["qp_count"] - 1
    np.testing.assert_array_equal(new.q, old.q)
    assert new.metrics["objective"] == old.metrics["objective"]
    assert "KKT test" in new.message and old.history[-1]["extra"]["qp_solves"] >= 1


def test_piqp_and_osqp_reach_the_same_optimum(walk, kid):
    pytest.importorskip("piqp")
    for p in (walk, kid):
        a = snapopt.solve(p, solver="qp")
        b = snapopt.solve(p, solver="qp", qp_solver="piqp")
        assert a.info["qp_solver"] == "osqp" and b.info["qp_solver"] == "piqp"
        assert a.status == b.status == "converged" and a.feasible and b.feasible
        # both within their QP tolerances of one optimum, which is the NLP's
        ref = nlp_answer(p).metrics["objective"]
        for s in (a, b):
            assert s.metrics["objective"] == pytest.approx(ref, rel=2e-3)
        assert b.metrics["objective"] == pytest.approx(a.metrics["objective"], rel=1e-4)
        assert np.max(np.abs(a.q - b.q)) < 1e-4


def test_piqp_missing_is_one_line_input_error(walk, monkeypatch, tmp_path):
    import sys
    monkeypatch.setitem(sys.modules, "piqp", None)      # import piqp raises ImportError
    with pytest.raises(InputError, match=r"qp_solver='piqp' needs the piqp package: pip install"):
        snapopt.solve(walk, solver="qp", qp_solver="piqp")
    with pytest.raises(InputError, match="qp: option qp_solver: expected one of .osqp., .piqp., got .gurobi."):
        snapopt.solve(walk, solver="qp", qp_solver="gurobi")
    with pytest.raises(InputError, match="OSQP settings, but qp_solver is 'piqp'"):
        snapopt.solve(walk, solver="qp", qp_solver="piqp", osqp_options={"eps_abs": 1e-5})


@pytest.mark.slow
def test_cli_qp_solver_flag(tmp_path):
    pytest.importorskip("piqp")
    r = run_cli("solve", "--solver", "qp", "--qp-solver", "piqp", "--out", str(tmp_path), "--no-plots")
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp_path / "solution.json").read_text())
    assert d["info"]["qp_solver"] == "piqp" and d["options"]["qp_solver"] == "piqp" and d["feasible"]
    r = run_cli("solve", "--solver", "nlp", "--qp-solver", "piqp", "--out", str(tmp_path / "x"), "--no-plots")
    assert r.returncode == 2 and "--qp-solver: applies to --solver qp" in r.stderr
    assert not (tmp_path / "x").exists()
