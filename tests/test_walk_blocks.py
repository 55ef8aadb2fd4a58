"""A walk through the named constraint blocks: the SolePitch rows, the walk's stage function,
the iterative step choice, the compiled-derivatives key and what a walk refuses."""
import copy
import json

import casadi as ca
import numpy as np
import pytest

import snapopt
from snapopt import constraints as cons
from snapopt.errors import InputError
from snapopt.evaluate import evaluate
from snapopt.formulation import Formulation
from snapopt.model import model_from_dict
from snapopt.solvers import compiled


@pytest.fixture(scope="module")
def walk3():
    return snapopt.Problem("paper", "walk3")


def _perturbed(p, seed=0, size=0.02):
    rng = np.random.default_rng(seed)
    q = p.q_ref.copy()
    q[1:-1] += size * rng.standard_normal(q[1:-1].shape)
    return np.clip(q, p.q_lower, p.q_upper)


def test_walk_blocks_and_offsets():
    assert cons.g_blocks(False) == cons.G_BLOCKS and cons.PITCH not in cons.G_BLOCKS
    assert cons.g_blocks(True) == cons.G_BLOCKS + (cons.PITCH,)
    assert cons.ng_per(False) == 6 and cons.ng_per(True) == 7
    assert cons.offsets(True) == {**cons.offsets(False), "pitch": 6}


def test_pitch_rows_of_g_are_the_evaluators_pitch_error(walk3):
    """violations_from_g on the Formulation's g is the evaluator's sole-pitch error (and every
    other block's) at the interior samples of a perturbed walk."""
    p = walk3
    F = Formulation(p)
    assert F.walk and F.ng_per == 7 and F.n_p == len(F.params(p))
    q = _perturbed(p)
    g = np.asarray(ca.Function("g", [F.x, F.p], [F.g])(F.x_of(q), F.params(p))).ravel()
    got = cons.violations_from_g(p, g)
    # from the problem's own world-frame pitch (rooting.py), on the interior samples
    want = float(np.max(np.abs(p.task_pitch(q) - p.pitch_ref)[1:-1]))
    assert want > 1e-3                       # the perturbation tilts the task foot
    assert got["pitch"] == pytest.approx(want, rel=1e-9)
    ev = evaluate(p, q)
    assert ev["violations"]["pitch"] >= got["pitch"] - 1e-15   # the evaluator adds the end samples
    # the ZMP and momentum rows of the rooted program are the evaluator's world-frame measures
    assert ev["violations"]["zmp"] > 1e-3
    for name, inner in (("zmp", ev["zmp_violation"]), ("momentum", ev["momentum_violation"])):
        assert got[name] == pytest.approx(float(np.max(inner)), rel=1e-7, abs=1e-12), name


def test_walk_stage_mapped_is_the_whole_g(walk3):
    """The stage function with the walk's seven extra inputs, mapped over the samples, gives the
    whole-trajectory f and g (what the compiled derivatives are built from)."""
    p = walk3
    F = Formulation(p)
    assert F.stage.n_in() == 16 and F.stage.size1_out(1) == 7
    q = _perturbed(p, 1)
    x, pv = F.x_of(q), F.params(p)
    fk, gk = F.stage.map(p.K - 1)(*F.stage_args(ca.DM(x), ca.DM(pv)))
    f, g = ca.Function("fg", [F.x, F.p], [F.f, F.g])(x, pv)
    np.testing.assert_allclose(np.asarray(ca.reshape(gk, -1, 1)).ravel(), np.asarray(g).ravel(), rtol=1e-12, atol=1e-12)
    assert float(ca.sum2(fk)) == pytest.approx(float(f), rel=1e-12)
    assert float(f) == pytest.approx(p.objective(q), rel=1e-10)


def test_single_support_formulation_is_unchanged(walk_problem):
    F = Formulation(walk_problem)
    assert not F.walk and F.ng_per == cons.NG_PER == 6 and F.stage.n_in() == 9


def test_compiled_key_tells_a_walk_from_single_support():
    """Same model, weights and lambda: a walk's stage has other inputs, so another library."""
    a = snapopt.Problem("paper", "walk")
    d = copy.deepcopy(snapopt.load_motion("walk").raw)
    d["contacts"] = [{"foot": "right", "x": 0.0, "from": 0.0, "to": 1.0}]
    b = snapopt.Problem("paper", snapopt.motion.motion_from_dict(d, source="walk_ss.toml"))
    assert b.contacts and not a.contacts
    assert compiled.key_of(a) != compiled.key_of(b)


@pytest.mark.parametrize("step", ["joint", "mass"])
def test_both_iterative_steps_solve_a_walk_with_the_feet_on_their_tasks(walk3, step):
    """The joint step (the default) and the mass step on walk3: feasible by the evaluator, and
    every foot on the ground at its footprint and flat, from the world-frame kinematics."""
    kw = {} if step == "joint" else {"step": "mass"}
    sol = snapopt.solve(walk3, solver="iterative", **kw)
    assert sol.options["step"] == step and sol.status == "converged" and sol.feasible, sol.message
    p, q = walk3, sol.q
    for g, f in enumerate(p.model.feet):
        x, z = p.foot_ankle(q, g)
        on = p.plan.contact[:, g]
        assert on.any() and not on.all()
        np.testing.assert_allclose(x[on, 0], p.plan.footprint[on, g], atol=1e-3)
        np.testing.assert_allclose(z[on, 0], f.ankle_height, atol=1e-3)
        assert np.max(np.abs(p.foot_pitch(q, g)[on])) <= p.pitch_tol


def test_the_joint_step_tracks_the_reference_closer_than_the_mass_step(walk3):
    """Both land on feasible trajectories; the joint step minimises the objective's metric."""
    joint = snapopt.solve(walk3, solver="iterative")
    mass = snapopt.solve(walk3, solver="iterative", step="mass")
    assert joint.feasible and mass.feasible
    assert joint.metrics["objective"] < mass.metrics["objective"]


def test_walk_with_inertia_is_refused():
    raw = copy.deepcopy(snapopt.load_model("paper").raw)
    raw["masses"][0]["inertia"] = 0.01
    model = model_from_dict(raw, source="paper_inertia.toml")
    with pytest.raises(InputError, match=r"paper_inertia.toml: masses.inertia: a walk"):
        snapopt.Problem(model, "walk3")
    assert snapopt.Problem(model, "walk").spin is not None      # single support keeps it


def test_feet_ankle_height_defaults_to_the_foot_tables():
    raw = copy.deepcopy(snapopt.load_model("paper").raw)
    raw["foot"]["ankle_height"] = 0.03
    for f in raw["feet"]:
        f.pop("ankle_height", None)
    m = model_from_dict(raw, source="high.toml")
    assert m.ankle_height == 0.03 and [f.ankle_height for f in m.feet] == [0.03, 0.03]
    raw["feet"][1]["ankle_height"] = 0.01
    m = model_from_dict(raw, source="high.toml")
    assert [f.ankle_height for f in m.feet] == [0.03, 0.01]


def test_verify_refuses_a_walk(tmp_path):
    pytest.importorskip("mujoco")
    from snapopt import verify
    sol = snapopt.solve(snapopt.Problem("kid", "kid_walk3"), solver="iterative")
    sol.save(tmp_path)
    with pytest.raises(InputError, match=r"solution.json: stance: verify checks single support only"):
        verify.read(tmp_path)
    d = json.loads((tmp_path / "solution.json").read_text())
    assert d["schema"] == "snapopt.solution/2" and len(set(d["stance"])) == 2


@pytest.mark.parametrize("solver", ["iterative", "nlp", "qp"])
def test_walk_solution_json_recomputes_from_points_alone(solver):
    """A walk's solution.json: the ZMP and h_n recomputed from the world-frame points, time
    and zmp.ankle_height (0 in a walk) equal the stored values and lie in the bounds, for
    every backend (tests/support.py, no snapopt code)."""
    from support import check_recomputation
    sol = snapopt.solve(snapopt.Problem("kid", "kid_walk3"), solver=solver)
    assert sol.feasible, sol.message
    d = json.loads(json.dumps(sol.to_json_dict()))
    assert d["zmp"]["ankle_height"] == 0.0 and d["schema"] == "snapopt.solution/2"
    check_recomputation(d)
