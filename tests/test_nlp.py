"""The Ipopt/CasADi NLP backend: optimality, feasibility, build once, warm starts."""
import copy
import json
import math
import signal

import casadi as ca
import numpy as np
import pytest

import snapopt
from support import (check_recomputation, run_cli, tiny_foot_model,
                     write_model_toml)
from snapopt.errors import InputError
from snapopt.formulation import FZ_MIN, NG_PER, Formulation
from snapopt.model import load_model, model_from_dict
from snapopt.motion import motion_from_dict
from snapopt.problem import ANKLE_TOL, MOMENTUM_TOL, ZMP_TOL
from snapopt.solvers import nlp
from snapopt.solvers.cache import BuildCache

G = 9.81


def _motion_table(motion) -> dict:
    d = copy.deepcopy(motion.to_dict())
    if "band_kind" in d:   # an older to_dict: band + band_kind
        d["band_absolute" if d.pop("band_kind") == "absolute" else "band"] = d.pop("band")
    return {k: v for k, v in d.items() if v is not None}


def perturbed(problem, deg=2.0, seed=1, **changes):
    """The same model and K, the interior snapshots' angles + U(-deg, deg) degrees."""
    d = _motion_table(problem.motion)
    d.update(changes)
    rng = np.random.default_rng(seed)
    for snap in d["snapshots"][1:-1]:
        for j in problem.model.link_joints:   # the feet's own ankles stay flat
            snap["angles"][j] = float(snap["angles"][j] + rng.uniform(-deg, deg))
    return snapopt.Problem(problem.model, motion_from_dict(d, source="perturbed"))


def foot_model(heel, toe):
    d = copy.deepcopy(load_model("paper").to_dict())
    d["foot"] = {"heel": heel, "toe": toe}
    d["name"] = "paper_odd_foot"
    return d


# the ZMP window 0.30..0.301 m in front of the ankle: without the contact row, F_z -> 0
# (where the moment form of eqs. 4-6 degenerates) "satisfies" it
FAR_FOOT = (-0.3, 0.301)


@pytest.fixture(scope="module")
def walk_nlp(walk_problem):
    return snapopt.solve(walk_problem, solver="nlp")


def assert_feasible(p, sol):
    m = sol.metrics
    inner = slice(1, p.K)
    assert sol.feasible
    # the Problem's own tolerances (at most the module defaults)
    assert p.zmp_tol <= ZMP_TOL and p.momentum_tol <= MOMENTUM_TOL and p.ankle_tol <= ANKLE_TOL
    assert np.all(sol.zmp[inner] >= p.zmp_lower[inner] - p.zmp_tol)
    assert np.all(sol.zmp[inner] <= p.zmp_upper[inner] + p.zmp_tol)
    assert np.max(np.abs(sol.hn[inner])) <= p.band_n + p.momentum_tol
    ankle = sol.evaluation["ankle"]
    assert np.max(np.linalg.norm(ankle - p.ankle_ref, axis=1)) <= p.ankle_tol
    assert m["max_swing_ankle_error_m"] <= p.ankle_tol
    assert np.all(sol.q >= p.limits[:, 0]) and np.all(sol.q <= p.limits[:, 1])
    np.testing.assert_array_equal(sol.q[[0, -1]], p.q_ref[[0, -1]])   # end postures fixed


def test_walk_is_feasible_and_beats_iterative(walk_problem, walk_nlp, walk_iterative):
    p, sol = walk_problem, walk_nlp
    assert sol.solver == "nlp" and sol.status == "converged"
    assert_feasible(p, sol)
    # the reference itself violates the criteria, so the NLP had work to do
    assert not sol.initial["feasible"]
    assert sol.metrics["objective"] == pytest.approx(p.objective(sol.q))
    assert sol.info["objective_ipopt"] == pytest.approx(sol.metrics["objective"], rel=1e-9)
    assert sol.metrics["objective"] <= walk_iterative.metrics["objective"]
    assert sol.metrics["objective"] < 0.01   # measured 0.0032 (iterative: about 0.057)


def test_history_is_ipopt_per_iteration_record(walk_problem, walk_nlp):
    sol, h = walk_nlp, walk_nlp.history
    # row 0 is the starting point, then one row per Ipopt iteration
    assert len(h) == sol.iterations + 1
    assert [r["iteration"] for r in h] == list(range(len(h)))
    for r in h:
        assert isinstance(r["objective"], float) and math.isfinite(r["objective"])
        for key in ("max_constraint_violation", "ipopt_inf_pr", "ipopt_inf_du", "ipopt_mu"):
            assert isinstance(r["extra"][key], float) and math.isfinite(r["extra"][key]), key
        for key in ("max_zmp_violation_m", "max_momentum_violation"):   # from g, by the constraint blocks
            assert isinstance(r[key], float) and math.isfinite(r[key]), key
    # the violation is that of the NLP's constraints (Ipopt's printed inf_pr), in the
    # formulation's units: the reference's at row 0, within constr_viol_tol at the end
    F = Formulation(walk_problem)
    x0 = np.clip(F.x_of(walk_problem.q_ref), F.lbx, F.ubx)
    g0 = np.array(ca.Function("g", [F.x, F.p], [F.g])(x0, F.params(walk_problem))).ravel()
    assert h[0]["extra"]["max_constraint_violation"] == pytest.approx(max(np.max(F.lbg - g0), np.max(g0 - F.ubg)))
    assert h[0]["extra"]["max_constraint_violation"] > 0.1
    assert h[-1]["extra"]["max_constraint_violation"] <= 1e-6
    assert h[0]["objective"] == pytest.approx(walk_problem.objective(F.q_of(x0, walk_problem)), rel=1e-9)
    assert h[-1]["objective"] == pytest.approx(sol.metrics["objective"], rel=1e-9)
    # the common criteria: the reference's at row 0, the evaluator's at the end
    assert h[0]["max_zmp_violation_m"] == pytest.approx(sol.initial["metrics"]["max_zmp_violation_m"], rel=1e-6)
    assert h[0]["max_momentum_violation"] == pytest.approx(sol.initial["metrics"]["max_momentum_violation"],
                                                           rel=1e-6)
    assert h[-1]["max_zmp_violation_m"] == pytest.approx(sol.metrics["max_zmp_violation_m"], abs=1e-12)
    json.dumps(sol.to_json_dict()["history"], allow_nan=False)


def test_history_of_a_warm_start_and_of_max_iter(walk_problem, walk_nlp):
    again = snapopt.solve(walk_problem, solver="nlp", warm_start=walk_nlp)
    assert len(again.history) == again.iterations + 1
    assert again.history[-1]["extra"]["max_constraint_violation"] <= 1e-6
    short = snapopt.solve(walk_problem, solver="nlp", max_iter=1)
    assert short.status == "max_iterations" and len(short.history) == 2


def test_solved_to_acceptable_level_is_failed():
    """Ipopt's acceptable level is looser than tol on optimality: not "converged"."""
    p = snapopt.Problem("paper", "walk", sample_time=0.02)
    sol = snapopt.solve(p, solver="nlp", ipopt_options={"tol": 1e-14, "acceptable_iter": 2})
    assert sol.info["return_status"] == "Solved_To_Acceptable_Level"
    assert sol.status == "failed"
    assert "Solved_To_Acceptable_Level" in sol.message
    assert sol.feasible   # the evaluator's verdict is separate


def test_ipopt_record_in_solution(walk_nlp):
    sol = walk_nlp
    assert sol.info["return_status"] == "Solve_Succeeded"
    assert sol.iterations == sol.info["iter_count"] > 0
    assert sol.solve_time_s == sol.info["t_wall"] > 0
    assert sol.options["ipopt_options"]["constr_viol_tol"] == 1e-6
    json.dumps(sol.info)
    json.dumps(sol.options)
    json.dumps(sol.to_json_dict(), allow_nan=False)
    assert sol.warm["lam_g"].shape == (NG_PER * (sol.problem.K - 1),) and NG_PER == 6


def test_shape_cache_is_least_recently_used():
    class P:
        def __init__(self, key):
            self.shape_key = key
    built = []

    def build(p):
        built.append(p.shape_key)
        return f"built {p.shape_key}"
    c = BuildCache(2)
    assert c.get(P("a"), build)[:2] == ("built a", True)
    assert c.get(P("b"), build)[1] is True
    v, fresh, secs = c.get(P("a"), build)                  # a is now the most recent
    assert (v, fresh, secs) == ("built a", False, 0.0)
    c.get(P("c"), build)                                   # evicts b, not a
    assert "a" in c and "b" not in c and "c" in c and len(c) == 2
    assert c.pop("a") == "built a" and c.pop("a") is None
    c.clear()
    assert len(c) == 0 and built == ["a", "b", "c"]
    assert (c.builds, c.hits) == (3, 1)                    # the counters are the cache's attributes
    assert nlp.BUILDS.size == nlp.CACHE_SIZE and snapopt.solvers.registry.get("nlp").builds is nlp.BUILDS


def test_same_shape_reuses_the_built_solver(walk_problem, walk_nlp):
    p2 = perturbed(walk_problem, deg=3.0)
    assert p2.shape_key == walk_problem.shape_key
    assert not np.allclose(p2.q_ref, walk_problem.q_ref)
    builds, solvers = nlp.BUILDS.builds, nlp.BUILDS.events["ipopt_instances"]
    sol = snapopt.solve(p2, solver="nlp")
    assert nlp.BUILDS.builds == builds and nlp.BUILDS.events["ipopt_instances"] == solvers
    assert sol.build_time_s == 0.0 and sol.info["built"] is False
    assert sol.status == "converged"
    assert_feasible(p2, sol)
    # another shape (K) builds once, then is cached too
    p3 = snapopt.Problem("paper", "walk", sample_time=0.02)
    nlp.BUILDS.pop(p3.shape_key, None)   # another test may have built this shape already
    first = snapopt.solve(p3, solver="nlp")
    assert nlp.BUILDS.builds == builds + 1 and first.build_time_s > 0
    snapopt.solve(p3, solver="nlp")
    assert nlp.BUILDS.builds == builds + 1
    assert first.feasible


def test_warm_resolve_takes_fewer_iterations(walk_problem, walk_nlp):
    # the same reference with a tighter band: start at the previous answer and multipliers
    tight = snapopt.Problem(walk_problem.model, motion_from_dict(
        dict(_motion_table(walk_problem.motion), band=0.015), source="tighter band"))
    cold = snapopt.solve(tight, solver="nlp")
    warm = snapopt.solve(tight, solver="nlp", warm_start=walk_nlp)
    assert cold.feasible and warm.feasible and warm.status == "converged"
    assert warm.info["warm_start_init_point"] is True
    assert warm.iterations < cold.iterations
    assert warm.metrics["objective"] == pytest.approx(cold.metrics["objective"], rel=1e-2)
    # the very same problem again: (almost) nothing left to do
    again = snapopt.solve(walk_problem, solver="nlp", warm_start=walk_nlp)
    assert again.feasible and again.iterations <= 2 < walk_nlp.iterations
    # another motion of the same shape: its multipliers help, from the new reference
    p2 = perturbed(walk_problem, deg=0.5)
    cold2 = snapopt.solve(p2, solver="nlp")
    warm2 = snapopt.solve(p2, solver="nlp", warm_start=walk_nlp)
    assert warm2.feasible and warm2.status == "converged"
    assert warm2.iterations < cold2.iterations


def test_warm_start_from_another_shape_is_input_error(walk_nlp):
    other = snapopt.Problem("paper", "walk", sample_time=0.02)
    with pytest.raises(InputError, match="warm_start"):
        snapopt.solve(other, solver="nlp", warm_start=walk_nlp)


def test_warm_start_iterative(walk_problem, walk_iterative):
    sol = snapopt.solve(walk_problem, solver="nlp", warm_start="iterative")
    assert sol.status == "converged" and sol.info["warm_start"] == "iterative"
    assert sol.info["iterative_status"] == walk_iterative.status
    assert_feasible(walk_problem, sol)
    assert sol.metrics["objective"] <= walk_iterative.metrics["objective"]


def test_kid_model_solves():
    p = snapopt.Problem("kid", "kid_walk")
    sol = snapopt.solve(p, solver="nlp")
    it = snapopt.solve(p, solver="iterative")
    assert sol.status == "converged"
    assert_feasible(p, sol)
    assert sol.metrics["objective"] <= it.metrics["objective"]


@pytest.mark.slow
def test_infeasible_problem_detected_is_infeasible():
    """A 1 mm foot with every joint held to the range its snapshots span: Ipopt proves it
    infeasible (Infeasible_Problem_Detected), which is the status "infeasible"."""
    p = snapopt.Problem(model_from_dict(tiny_foot_model(tight_limits=True)), "walk", sample_time=0.05)
    sol = snapopt.solve(p, solver="nlp")
    assert sol.info["return_status"] == "Infeasible_Problem_Detected"
    assert sol.status == "infeasible" and sol.feasible is False
    assert "Infeasible_Problem_Detected" in sol.message
    assert sol.metrics["max_zmp_violation_m"] > 1e-3      # how far it got, from the evaluator


@pytest.mark.slow
def test_contact_row_keeps_the_foot_pressing():
    """The ZMP rows alone admit F_z -> 0 for any window; the contact row F_z >= FZ_MIN M g
    keeps every converged answer on the ground, so Ipopt's verdict and the evaluator's agree.
    The window 0.30..0.301 m ahead is then met by a motion that drops towards free fall,
    which the criteria (ZMP and band) accept."""
    p = snapopt.Problem(model_from_dict(foot_model(*FAR_FOOT)), "walk")
    sol = snapopt.solve(p, solver="nlp")
    assert sol.status == "converged"
    fz = sol.evaluation["fz"][1:-1]
    Mg = p.w.sum() * 9.81
    assert np.min(fz) >= FZ_MIN * Mg * (1 - 1e-4)
    assert np.min(fz) < 0.5 * Mg            # the row is active: the foot is barely loaded
    assert sol.feasible is True             # the evaluator's verdict agrees with Ipopt's
    assert np.all((sol.zmp[1:-1] >= 0.3 - p.zmp_tol) & (sol.zmp[1:-1] <= 0.301 + p.zmp_tol))


@pytest.mark.slow
def test_one_mm_foot_is_feasible_for_the_nlp():
    """Not an infeasible problem: the NLP keeps the ZMP within ±0.5 mm of the ankle, by the
    evaluator, with a positive ground force and moderate accelerations."""
    p = snapopt.Problem(model_from_dict(foot_model(0.0005, 0.0005)), "walk")
    sol = snapopt.solve(p, solver="nlp")
    assert sol.status == "converged"
    assert_feasible(p, sol)
    assert np.all(sol.evaluation["fz"][1:-1] > 0.5 * p.w.sum() * G)


@pytest.mark.slow
def test_max_iter_is_reported():
    p = snapopt.Problem(model_from_dict(foot_model(-0.5, 0.501)), "walk", sample_time=0.02)
    sol = snapopt.solve(p, solver="nlp", max_iter=5)
    assert sol.status == "max_iterations" and sol.iterations == 5
    assert sol.info["return_status"] == "Maximum_Iterations_Exceeded" and not sol.feasible
    assert "Maximum_Iterations_Exceeded" in sol.message


def test_options_are_checked(walk_problem):
    with pytest.raises(InputError, match=r"unknown option\(s\) alpha; options are max_iter, warm_start"):
        snapopt.solve(walk_problem, solver="nlp", alpha=0.5)
    with pytest.raises(InputError, match="ipopt option no_such_option: no such Ipopt option"):
        snapopt.solve(walk_problem, solver="nlp", ipopt_options={"no_such_option": 1})
    with pytest.raises(InputError, match="ipopt option mu_strategy='sideways'"):
        snapopt.solve(walk_problem, solver="nlp", ipopt_options={"tol": 1e-7, "mu_strategy": "sideways"})
    with pytest.raises(InputError, match="ipopt option tol=-1.0"):
        snapopt.solve(walk_problem, solver="nlp", ipopt_options={"tol": -1.0})
    with pytest.raises(InputError, match="ipopt option tol='tight'"):
        snapopt.solve(walk_problem, solver="nlp", ipopt_options={"ipopt.tol": "tight"})
    with pytest.raises(InputError, match="linear_solver='ma27'"):
        snapopt.solve(walk_problem, solver="nlp", ipopt_options={"linear_solver": "ma27"})
    with pytest.raises(InputError, match="warm_start"):
        snapopt.solve(walk_problem, solver="nlp", warm_start="hot")
    with pytest.raises(InputError, match="max_iter"):
        snapopt.solve(walk_problem, solver="nlp", max_iter=-1)


def test_user_ipopt_options_apply(walk_problem, walk_nlp):
    tight = snapopt.solve(walk_problem, solver="nlp", ipopt_options={"tol": 1e-8, "print_level": 0})
    assert tight.options["ipopt_options"]["tol"] == 1e-8
    assert tight.iterations > walk_nlp.iterations
    assert tight.metrics["objective"] <= walk_nlp.metrics["objective"] * (1 + 1e-9)
    assert tight.metrics["objective"] == pytest.approx(walk_nlp.metrics["objective"], rel=2e-3)


def test_silent_unless_verbose(walk_problem, capfd):
    snapopt.solve(walk_problem, solver="nlp", max_iter=3)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    snapopt.solve(walk_problem, solver="nlp", max_iter=3, verbose=True)
    out, _ = capfd.readouterr()
    assert "iter" in out and "objective" in out


def test_stage_cut_matches_whole_program():
    p = snapopt.Problem("kid", "kid_walk")
    F = Formulation(p)
    rng = np.random.default_rng(0)
    x = F.x_of(p.q_ref) + 0.02 * rng.standard_normal(F.nx)
    pv = F.params(p)
    fk, gk = F.stage.map(p.K - 1)(*F.stage_args(ca.DM(x), ca.DM(pv)))
    f, g = ca.Function("fg", [F.x, F.p], [F.f, F.g])(x, pv)
    assert float(ca.sum2(fk)) == pytest.approx(float(f), rel=1e-12)
    assert float(f) == pytest.approx(p.objective(F.q_of(x, p)), rel=1e-12)
    np.testing.assert_allclose(np.array(ca.vec(gk)).ravel(), np.array(g).ravel(), rtol=0, atol=1e-12)


def test_mapped_derivatives_equal_whole_trajectory_ad():
    """The scattered per-sample Jacobian and Hessian equal CasADi's AD of the whole program."""
    p = snapopt.Problem("paper", "walk", sample_time=0.05)
    b, _ = nlp._get_built(p)
    F = b.form
    rng = np.random.default_rng(1)
    x = F.x_of(p.q_ref) + 0.05 * rng.standard_normal(F.nx)
    pv, lam, sig = F.params(p), rng.standard_normal(F.lbg.size), 0.7
    ls, ss = ca.SX.sym("l", F.lbg.size), ca.SX.sym("s")
    H = ca.Function("H", [F.x, F.p, ss, ls], [ca.triu(ca.hessian(ss * F.f + ca.dot(ls, F.g), F.x)[0])])
    J = ca.Function("J", [F.x, F.p], [ca.jacobian(F.g, F.x)])
    Hm = b.fns["hess_lag"](x, pv, sig, lam)
    Jm = b.fns["jac_g"](x, pv)[1]
    He, Je = H(x, pv, sig, lam), J(x, pv)
    scale = float(ca.mmax(ca.fabs(He)))
    assert float(ca.mmax(ca.fabs(Hm - He))) <= 1e-10 * scale
    assert float(ca.mmax(ca.fabs(Jm - Je))) <= 1e-10 * float(ca.mmax(ca.fabs(Je)))
    grad = b.fns["grad_f"](x, pv)[1]
    exact = ca.Function("gf", [F.x, F.p], [ca.gradient(F.f, F.x)])(x, pv)
    np.testing.assert_allclose(np.array(grad).ravel(), np.array(exact).ravel())


# ---------------------------------------------------------------- the command line

@pytest.mark.slow
def test_cli_nlp_on_defaults(tmp_path):
    r = run_cli("solve", "--solver", "nlp", "--out", str(tmp_path), "--no-plots")
    assert r.returncode == 0, r.stderr
    assert "Ipopt" not in r.stdout and "EXIT" not in r.stdout   # no banner, no log
    d = json.loads((tmp_path / "solution.json").read_text())
    assert d["solver"] == "nlp" and d["status"] == "converged" and d["feasible"] is True
    assert d["info"]["return_status"] == "Solve_Succeeded" and d["iterations"] == d["info"]["iter_count"]
    check_recomputation(d)   # the same check from points and time as for the other backends
    back = snapopt.load_solution(tmp_path)
    assert back.solver == "nlp" and back.feasible and back.info == d["info"]


@pytest.mark.slow
def test_cli_infeasible_exits_3_and_bad_option_exits_2(tmp_path):
    model = write_model_toml(tiny_foot_model(tight_limits=True), tmp_path / "tight.toml")
    r = run_cli("solve", "--solver", "nlp", "--model", str(model), "--motion", "walk", "--sample-time", "0.05",
             "--out", str(tmp_path / "out"), "--no-plots")
    assert r.returncode == 3, r.stdout + r.stderr
    d = json.loads((tmp_path / "out" / "solution.json").read_text())
    assert d["feasible"] is False and d["status"] == "infeasible"
    assert d["info"]["return_status"] == "Infeasible_Problem_Detected"
    r = run_cli("solve", "--solver", "nlp", "--ipopt-option", "mu_strategy=sideways",
             "--out", str(tmp_path / "bad"), "--no-plots")
    assert r.returncode == 2
    assert "mu_strategy" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "bad" / "solution.json").exists()
    assert math.isfinite(d["solve_time_s"])


# ---------------------------------------------------------------- Ctrl-C

def test_sigint_watch_chains_to_the_previous_handler():
    before = signal.getsignal(signal.SIGINT)
    # Python's default handler: the KeyboardInterrupt goes on, and is kept
    with nlp._sigint_watch() as st:
        assert signal.getsignal(signal.SIGINT) is not before
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    assert isinstance(st["raised"], KeyboardInterrupt)
    assert signal.getsignal(signal.SIGINT) is before
    # a handler of the program's own that does not raise: called, nothing kept
    calls = []
    signal.signal(signal.SIGINT, lambda s, f: calls.append(s))
    try:
        with nlp._sigint_watch() as st:
            signal.raise_signal(signal.SIGINT)
        assert calls == [signal.SIGINT] and st["raised"] is None
    finally:
        signal.signal(signal.SIGINT, before)
    # SIGINT ignored: left alone
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with nlp._sigint_watch() as st:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            signal.raise_signal(signal.SIGINT)
        assert st["raised"] is None
    finally:
        signal.signal(signal.SIGINT, before)


def test_no_sigint_no_interrupt_and_stderr_kept(walk_problem, capfd):
    """Without a SIGINT the watch changes nothing: the solve returns its Solution and the
    handler in place before is in place after."""
    before = signal.getsignal(signal.SIGINT)
    sol = snapopt.solve(walk_problem, solver="nlp", max_iter=2)
    assert sol.status == "max_iterations"
    assert signal.getsignal(signal.SIGINT) is before
    out, err = capfd.readouterr()
    assert out == "" and err == ""
