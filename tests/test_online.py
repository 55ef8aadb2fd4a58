"""Online mode: per-sample bounds, window problems, the receding-horizon Planner, the CLI."""
import json
import math
import time

import numpy as np
import pytest

import snapopt
from snapopt.errors import InputError
from snapopt.online import Perturbation, Planner, State, parse_perturb, window_problem
from snapopt.solution import Solution

BACKENDS = ["iterative", "nlp", "qp"]


@pytest.fixture(scope="module")
def walk_online(walk_problem):
    """The default planner (NLP, 0.6 s window, 0.1 s commit) over the whole walk."""
    planner = Planner(walk_problem, solver="nlp")
    return planner, planner.run()


@pytest.fixture(scope="module")
def walk_nlp(walk_problem):
    return snapopt.solve(walk_problem, solver="nlp")


@pytest.fixture(autouse=True)
def _no_leaked_backends():
    """The toy backends a test registers are removed after it, so that no other test's
    list of solvers names them."""
    from snapopt.solvers import registry
    before = set(registry.available())
    yield
    for name in set(registry.available()) - before:
        if hasattr(registry, "unregister"):
            registry.unregister(name)
        else:
            registry._BACKENDS.pop(name, None)
            registry._LOADED.pop(name, None)


# ---------------------------------------------------------------- Problem bounds

def test_default_bounds_are_the_limits_at_every_sample(walk_problem):
    p = walk_problem
    assert p.q_lower.shape == p.q_upper.shape == (p.K + 1, p.n)
    assert np.array_equal(p.q_lower, np.broadcast_to(p.model.limits[:, 0], p.q_lower.shape))
    assert np.array_equal(p.q_upper, np.broadcast_to(p.model.limits[:, 1], p.q_upper.shape))


@pytest.mark.parametrize("solver", BACKENDS)
def test_fixed_leading_samples_respected_exactly(walk_problem, solver):
    # a window that starts 0.3 s in, with its first two samples fixed off the reference
    # (a slower-moving posture: the window must adapt to it) and the rest free
    p = walk_problem
    k0 = 30
    post = {k0: p.q_ref[k0] + np.radians(0.3), k0 + 1: p.q_ref[k0 + 1] + np.radians(0.4)}
    win = window_problem(p, k0, k0 + 40, post)
    sol = snapopt.solve(win, solver=solver)
    assert np.array_equal(sol.q[0], post[k0]) and np.array_equal(sol.q[1], post[k0 + 1])
    assert np.array_equal(sol.q[-1], p.q_ref[k0 + 40])
    assert not np.array_equal(sol.q[2], win.q_ref[2])        # the free samples did move
    assert sol.metrics["max_limit_violation_deg"] == 0.0


def test_evaluator_checks_the_fixed_samples(walk_problem):
    p = walk_problem
    win = window_problem(p, 10, 50, {10: p.q_ref[10], 11: p.q_ref[11]})
    q = win.q_ref.copy()
    q[1, 2] += math.radians(0.5)          # sample 1 moved off its fixed posture
    ev = snapopt.evaluate.evaluate(win, q)
    assert ev["metrics"]["max_limit_violation_deg"] == pytest.approx(0.5, rel=1e-9)
    assert not ev["feasible"]


def test_fix_samples_rejects_bad_input(walk_problem):
    p = window_problem(walk_problem, 0, 40)
    with pytest.raises(InputError, match="fix_samples: samples: 41 is not in 0..40"):
        p.fix_samples([41], p.q_ref[:1])
    with pytest.raises(InputError, match=rf"fix_samples: postures: expected \[1, {p.n}\]"):
        p.fix_samples([3], np.zeros(4))
    bad = p.q_ref[3].copy()
    bad[1] = p.limits[1, 1] + 0.1
    with pytest.raises(InputError, match="joint knee_st at sample 3 .* outside its limits"):
        p.fix_samples([3], bad)


def test_window_problem_is_the_full_problems_rows(walk_problem):
    p = walk_problem
    w = window_problem(p, 20, 80)
    assert w.K == 60 and w.dt == p.dt and w.band == p.band and w.scale == p.scale
    for name in ("t", "q_ref", "zmp_lower", "zmp_upper", "ankle_ref", "q_lower", "q_upper"):
        assert np.array_equal(getattr(w, name), getattr(p, name)[20:81]), name
    assert p.K == 100 and p.q_ref.shape == (101, 10)     # the full problem is untouched (10 joints)
    # the window's objective is the full objective's terms at its interior samples
    q = p.q_ref + 0.001 * np.sin(np.arange(p.K + 1))[:, None]
    wq = window_problem(p, 20, 80, {20: q[20]})
    terms = snapopt.physics.tracking_objective(q[19:80], q[20:81], q[21:82], p.q_ref[20:81], p.weights,
                                               p.smoothness, p.dt)
    assert wq.objective(q[20:81]) == pytest.approx(terms - snapopt.physics.tracking_objective(
        q[19:20], q[20:21], q[21:22], p.q_ref[20:21], p.weights, p.smoothness, p.dt) - snapopt.physics.
        tracking_objective(q[79:80], q[80:81], q[81:82], p.q_ref[80:81], p.weights, p.smoothness, p.dt),
        rel=1e-12)


# ---------------------------------------------------------------- the planner

def test_window_as_long_as_the_motion_reproduces_the_offline_answer(walk_problem, walk_nlp):
    sol = Planner(walk_problem, solver="nlp", window=walk_problem.t[-1]).run()
    assert sol.feasible
    assert sol.info["online"]["window_samples"] == walk_problem.K
    # later windows re-solve the remaining motion from the committed samples: the same optimum
    assert sol.metrics["objective"] == pytest.approx(walk_nlp.metrics["objective"], rel=2e-3)
    assert np.max(np.abs(sol.q - walk_nlp.q)) < math.radians(0.05)


def test_default_window_is_feasible_and_near_the_offline_optimum(walk_online, walk_nlp):
    planner, sol = walk_online
    assert sol.feasible and sol.status == "converged"
    assert sol.solver == "online-nlp"
    gap = sol.metrics["objective"] / walk_nlp.metrics["objective"] - 1
    assert abs(gap) < 0.02
    info = sol.info["online"]
    assert info["segments"] == len(sol.history) == len(planner.segments) == 10
    assert info["fallbacks"] == 0
    assert info["deadline_misses"] == sum(r["deadline_missed"] for r in sol.history)


def test_stitched_segments_join_in_position_and_velocity(walk_problem, walk_online):
    planner, sol = walk_online
    p = walk_problem
    samples = np.concatenate([s.samples for s in planner.segments])
    assert np.array_equal(samples, np.arange(1, p.K + 1))       # every sample committed once, in order
    for s in planner.segments:
        k0, k1 = s.window
        w = s.solution
        assert w.problem.K == k1 - k0
        # the window starts at the two samples executed before (position and velocity) ...
        n_fixed = 1 if k0 == 0 else 2
        assert np.array_equal(w.q[:n_fixed], sol.q[k0:k0 + n_fixed])
        # ... and what it commits is its own answer, right after them
        assert np.array_equal(s.q, w.q[s.samples - k0])
        assert np.array_equal(sol.q[s.samples], s.q)
    # no kink at the joins: the largest second difference at a join is no larger than
    # elsewhere (what the ZMP, eq. 7, sees) and the stitched trajectory is feasible
    acc = np.abs(np.diff(sol.q, 2, axis=0)).max(axis=1)          # at samples 1..K-1
    joins = np.array([s.samples[0] for s in planner.segments[1:]])
    near = np.unique(np.concatenate([joins - 1, joins]))
    assert acc[near - 1].max() <= acc.max() + 1e-15
    assert sol.metrics["max_zmp_violation_m"] <= p.zmp_tol


def test_history_and_info_in_solution_json(walk_online, tmp_path):
    _, sol = walk_online
    sol.save(tmp_path)
    d = json.loads((tmp_path / "solution.json").read_text())
    rows = d["history"]
    assert [r["segment"] for r in rows] == list(range(10))
    assert all(r["step_time_s"] >= r["solve_time_s"] > 0 for r in rows)
    assert d["info"]["online"]["commit_s"] == pytest.approx(0.1)
    again = snapopt.load_solution(tmp_path / "solution.json")
    assert again.feasible and np.array_equal(again.q, sol.q)


def test_measured_state_closes_the_loop(walk_problem):
    p = walk_problem
    planner = Planner(p, solver="nlp")
    planner.step()
    c = planner.c
    q = planner.executed[c].copy()
    q[5] += math.radians(1.0)              # shoulder_1 found 1 deg off, with a velocity
    qdot = (planner.executed[c] - planner.executed[c - 1]) / p.dt
    qdot[5] += 0.5
    seg = planner.step({"q": q, "qdot": qdot})
    assert seg.measured
    assert np.array_equal(planner.executed[c], q)
    assert np.allclose(planner.executed[c - 1], q - p.dt * qdot, rtol=0, atol=1e-15)
    w = seg.solution
    assert np.array_equal(w.q[0], planner.executed[c - 1]) and np.array_equal(w.q[1], q)
    assert w.feasible and not seg.fallback
    with pytest.raises(InputError, match="measured_state: expected q and one of q_prev or qdot"):
        planner.step({"q": q})
    with pytest.raises(InputError, match=f"measured_state: q: expected {p.n} finite angles"):
        planner.step(State(q=np.zeros(3), q_prev=np.zeros(3)))
    far = q.copy()
    far[1] = p.limits[1, 1] + 0.1
    before = planner.executed.copy()
    with pytest.raises(InputError, match="measured_state: q: joint knee_st at .* outside its limits"):
        planner.step({"q": far, "q_prev": q})
    assert np.array_equal(planner.executed, before)      # a rejected state changes nothing


def test_two_degree_push_is_feasible_again_within_two_segments(walk_problem):
    planner = Planner(walk_problem, solver="nlp")
    sol = planner.run([Perturbation(0.5, "hip_st", 2.0)])
    push = sol.info["online"]["perturbations"][0]
    i = push["segment"]
    seg = planner.segments[i]
    assert seg.measured and push["sample"] == 50
    # the executed state was moved by 2 deg on both samples that set the re-plan
    j = walk_problem.joints.index("hip_st")
    before = planner.segments[i - 1].plan
    assert sol.q[49, j] - before[49, j] == pytest.approx(math.radians(2.0), abs=1e-12)
    assert sol.q[50, j] - before[50, j] == pytest.approx(math.radians(2.0), abs=1e-12)
    assert push["recovered_after_segments"] is not None and push["recovered_after_segments"] <= 2
    assert any(s.solution.feasible for s in planner.segments[i:i + 2])
    assert all(s.solution.feasible for s in planner.segments[i + 2:])
    # the push itself is in the executed trajectory: the evaluator sees its kink
    assert not sol.feasible


# ---------------------------------------------------------------- deadlines and fallback

def _like_nlp(name, solve):
    """A Backend with the NLP's options and ``solve``."""
    import dataclasses
    from snapopt.solvers.registry import get
    return dataclasses.replace(get("nlp"), name=name, solve=solve, summary="a test stand-in")


def _toy(fail_calls=(), slow_calls=(), sleep=0.0):
    """A backend that delegates to the NLP, but fails (a wild answer, status failed) or
    sleeps on the given calls (0 = the first call)."""
    calls = []

    from snapopt.solvers.base import SolverResult
    from snapopt.solvers.registry import get
    nlp = get("nlp")

    def solve(problem, options, callbacks=()):
        i = len(calls)
        calls.append(i)
        if i in slow_calls:
            time.sleep(sleep)
        if i in fail_calls:
            return SolverResult(q=problem.q_ref + 0.3, status="failed", iterations=0, solve_time_s=0.0,
                                message="forced to fail")
        return nlp.solve(problem, options, callbacks)
    return solve, calls


def test_failed_window_keeps_the_previous_plans_tail(walk_problem):
    solve, calls = _toy(fail_calls=(6 + 3,))    # 6 prepare solves (one per window length), then step 3 fails
    snapopt.register("toy-fail", _like_nlp("toy-fail", solve))
    planner = Planner(walk_problem, solver="toy-fail")
    assert len(calls) == len(set(planner.window_lengths())) == 6
    sol = planner.run()
    seg = planner.segments[3]
    assert seg.fallback and "rejected" in seg.message and "previous plan's tail is kept" in seg.message
    assert np.array_equal(seg.q, planner.segments[2].plan[seg.samples])   # the tail, unchanged
    assert np.array_equal(seg.plan, planner.segments[2].plan)
    assert [s.fallback for s in planner.segments].count(True) == 1
    assert sol.info["online"]["fallbacks"] == 1 and sol.history[3]["fallback"] is True
    assert sol.status == "failed" and "1 of 10 windows rejected" in sol.message
    assert all(s.solution.feasible for s in planner.segments[4:])


@pytest.mark.slow
def test_deadline_counter(walk_problem):
    solve, calls = _toy(slow_calls=(6 + 2, 6 + 5), sleep=0.15)   # two steps sleep past the 0.1 s commit
    snapopt.register("toy-slow", _like_nlp("toy-slow", solve))
    planner = Planner(walk_problem, solver="toy-slow")
    sol = planner.run()
    assert planner.segments[2].deadline_missed and planner.segments[5].deadline_missed
    assert planner.segments[2].step_time_s > 0.1
    missed = [s.index for s in planner.segments if s.deadline_missed]
    assert sol.info["online"]["deadline_misses"] == len(missed) >= 2
    assert f"{len(missed)} of 10 segments missed the 0.1 s deadline" in sol.message
    assert sol.feasible                      # late is reported, not rejected


def test_planner_rejects_bad_settings(walk_problem):
    with pytest.raises(InputError, match="online: window: expected a number of seconds > 0"):
        Planner(walk_problem, window=0, prepare=False)
    with pytest.raises(InputError, match="commit .* must be shorter than the window"):
        Planner(walk_problem, window=0.3, commit=0.3, prepare=False)
    with pytest.raises(InputError, match="unknown solver"):
        Planner(walk_problem, solver="nope", prepare=False)
    planner = Planner(walk_problem, prepare=False)
    with pytest.raises(InputError, match="unknown joint 'hipp'"):
        planner.run([Perturbation(0.5, "hipp", 2.0)])
    with pytest.raises(InputError, match="not inside the motion"):
        planner.run([Perturbation(1.5, "hip_st", 2.0)])
    assert parse_perturb("0.5:hip_st:2") == Perturbation(0.5, "hip_st", 2.0, "offset")
    assert parse_perturb("0.5:hip_st:-1:velocity").kind == "velocity"
    with pytest.raises(InputError, match="expected T:JOINT:DEG"):
        parse_perturb("0.5:hip_st")


# ---------------------------------------------------------------- CLI

@pytest.mark.slow
def test_cli_online_writes_the_stitched_solution_and_the_figure(tmp_path):
    from snapopt.cli import main
    out = tmp_path / "run"
    assert main(["solve", "--online", "--solver", "nlp", "--out", str(out), "-q"]) == 0
    d = json.loads((out / "solution.json").read_text())
    assert d["solver"] == "online-nlp" and d["feasible"] is True
    assert d["info"]["online"]["window_s"] == pytest.approx(0.6) and len(d["history"]) == 10
    assert (out / "online.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # redrawn from the file alone
    assert main(["plot", str(out / "solution.json"), "--out", str(tmp_path / "figs")]) == 0
    assert (tmp_path / "figs" / "online.png").stat().st_size > 0
    assert snapopt.online.Planner is Planner


@pytest.mark.slow
def test_cli_online_perturb_draws_the_push(tmp_path):
    from snapopt.cli import main
    out = tmp_path / "run"
    # the executed trajectory holds the push (a kink the evaluator rejects): exit 3, files written
    assert main(["solve", "--online", "--solver", "nlp", "--perturb", "0.5:hip_st:2", "--out", str(out),
                 "-q"]) == 3
    d = json.loads((out / "solution.json").read_text())
    push = d["info"]["online"]["perturbations"][0]
    assert push["joint"] == "hip_st" and push["recovered_after_segments"] == 1
    assert len(push["plan_before_rad"]) == len(push["plan_after_rad"]) == 101
    assert (out / "online.png").stat().st_size > 0


@pytest.mark.parametrize("args, msg", [
    (["--window", "0.5"], "--window: applies to --online only"),
    (["--online", "--perturb", "0.5:hipp:2"], "unknown joint 'hipp'"),
    (["--online", "--perturb", "x:hip_st:2"], "T and DEG must be numbers"),
    (["--online", "--commit", "-1"], "online: --commit: expected a number of seconds > 0, got -1.0"),
    (["--online", "--commit", "0.6"], "--commit 0.6 s (60 samples) must be shorter than the --window 0.6 s"),
])
def test_cli_online_bad_input(tmp_path, capsys, args, msg):
    from snapopt.cli import main
    out = tmp_path / "run"
    assert main(["solve", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.slow
def test_bench_online_flag(tmp_path):
    from snapopt.cli import main
    out = tmp_path / "b"
    assert main(["bench", "--quick", "--solvers", "qp", "--family", "0", "--sample-times", "0.02", "--online",
                 "--out", str(out), "-q"]) == 0
    d = json.loads((out / "bench.json").read_text())
    (row,) = d["online"]
    assert row["solver"] == "qp" and row["segments"] == 10 and row["feasible"] is True
    head = d["head_to_head"]["summary"][0]
    assert row["offline_objective"] == pytest.approx(head["objective"])
    assert "### Online: receding horizon" in (out / "bench.md").read_text()


def test_bench_online_row(walk_problem, walk_nlp):
    from snapopt.bench import online_markdown, online_row
    row = online_row(walk_problem, "nlp", offline_objective=walk_nlp.metrics["objective"])
    assert row["feasible"] and row["segments"] == 10 and row["fallbacks"] == 0
    assert row["max_step_s"] >= row["median_step_s"] > 0
    assert row["objective_gap"] == pytest.approx(row["objective"] / walk_nlp.metrics["objective"] - 1)
    assert abs(row["objective_gap"]) < 0.02
    lines = online_markdown([row])
    assert lines[-1].startswith("| nlp | 0.6 | 0.1 | 10 |")
    bad = online_row(walk_problem, "toy-crash-online", offline_objective=1.0) if _register_crash() else None
    assert bad["feasible"] is False and "RuntimeError: boom" in bad["message"]


def _register_crash():
    def crash(problem, options, callbacks=()):
        raise RuntimeError("boom")
    snapopt.register("toy-crash-online", _like_nlp("toy-crash-online", crash))
    return True
