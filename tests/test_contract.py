"""The backend contract: every registered backend through the same checks, and a toy backend
registered in-process and through the ``snapopt.backends`` entry point."""
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import snapopt
from snapopt.callbacks import RECORD_KEYS
from snapopt.cli import main
from snapopt.errors import InputError
from snapopt.solvers import registry
from snapopt.solvers.base import Backend, SolverResult, validate_options
from support import (assert_interrupted_cleanly, check_recomputation, interrupt_cli, tiny_foot_model,
                     write_model_toml)

PLUGINS = Path(__file__).parent / "plugins"
BACKENDS = [n for n in registry.available() if n in registry.BUILTIN]   # the real backends
assert BACKENDS == ["iterative", "nlp", "qp"]


@pytest.fixture(scope="module")
def kid_problem():
    return snapopt.Problem("kid", "kid_walk")


@pytest.fixture(scope="module")
def solved(walk_problem, kid_problem):
    """Every backend on walk and kid_walk, each solved once for the module."""
    return {(b, name): snapopt.solve(p, solver=b) for b in BACKENDS
            for name, p in (("walk", walk_problem), ("kid_walk", kid_problem))}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("motion", ["walk", "kid_walk"])
def test_every_backend_is_feasible_and_recomputes(solved, backend, motion, tmp_path):
    sol = solved[(backend, motion)]
    assert sol.solver == backend and sol.status == "converged" and sol.feasible, sol.message
    sol.save(tmp_path)
    check_recomputation(json.loads((tmp_path / "solution.json").read_text()))


@pytest.mark.parametrize("backend", BACKENDS)
def test_history_has_the_common_record(solved, backend):
    sol = solved[(backend, "walk")]
    h = sol.history
    assert h and all(tuple(r) == RECORD_KEYS for r in h)
    assert [r["iteration"] for r in h] == list(range(len(h)))
    assert isinstance(h[0]["extra"], dict)
    # row 0 is the start (the reference); the last row is the reported trajectory
    assert h[0]["max_zmp_violation_m"] == pytest.approx(sol.initial["metrics"]["max_zmp_violation_m"], rel=1e-6)
    assert h[-1]["max_zmp_violation_m"] == pytest.approx(sol.metrics["max_zmp_violation_m"], rel=1e-6, abs=1e-12)
    assert h[-1]["objective"] == pytest.approx(sol.metrics["objective"], rel=1e-9)
    json.dumps(sol.to_json_dict(), allow_nan=False)


@pytest.mark.parametrize("backend", BACKENDS)
def test_options_are_one_dataclass_with_help(backend):
    b = registry.get(backend)
    fields = {f.name: f for f in dataclasses.fields(b.options)}
    assert "max_iter" in fields and "verbose" in fields
    assert all(f.metadata.get("help") for f in fields.values())
    assert b.summary and "\n" not in b.summary
    defaults = b.options()
    with pytest.raises(dataclasses.FrozenInstanceError):
        defaults.max_iter = 3


@pytest.mark.parametrize("bad", [2.0, True, -1, "3"])
def test_max_iter_errors_are_the_same_for_every_backend(walk_problem, bad):
    messages = set()
    for backend in BACKENDS:
        with pytest.raises(InputError) as e:
            snapopt.solve(walk_problem, solver=backend, max_iter=bad)
        msg = str(e.value)
        assert msg.startswith(f"{backend}: option max_iter: expected an integer >= 0, got {bad!r}"), msg
        messages.add(msg.removeprefix(backend))
    assert len(messages) == 1


def test_unknown_option_says_did_you_mean_for_every_backend(walk_problem):
    for backend in BACKENDS:
        with pytest.raises(InputError, match=rf"^{backend}: unknown option\(s\) max_iters; options are "
                                             r"max_iter, .*\(did you mean 'max_iter'\?\)$"):
            snapopt.solve(walk_problem, solver=backend, max_iters=3)


@pytest.mark.parametrize("backend", BACKENDS)
def test_option_types_are_strict(backend):
    b = registry.get(backend)
    hints = {f.name: f for f in dataclasses.fields(b.options)}
    assert validate_options(b, {"max_iter": np.int64(3)}).max_iter == 3
    with pytest.raises(InputError, match=rf"^{backend}: option verbose: expected True or False, got 1$"):
        validate_options(b, {"verbose": 1})
    assert validate_options(b, {"verbose": None}).verbose is False          # None: the default
    assert set(hints) >= {"max_iter", "verbose"}


@pytest.mark.parametrize("backend", BACKENDS)
def test_ctrl_c_in_a_callback_stops_the_solve(walk_problem, backend):
    """A KeyboardInterrupt raised while an iterate is reported reaches the caller."""
    def stop(record):
        raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        snapopt.solve(walk_problem, solver=backend, callbacks=[stop])


# A long solve of each backend whose native solver takes a SIGINT itself (Ipopt through
# CasADi's signal check, OSQP's own handler); the solver's log on stdout says when it is
# iterating, so that the signal lands inside it.
LONG_SOLVES = {
    "nlp": ["--sample-time", "0.0025", "--max-iter", "100000", "-v"],
    "qp": ["--osqp-option", "max_iter=100000000", "--osqp-option", "eps_abs=1e-12",
           "--osqp-option", "eps_rel=1e-12", "--osqp-option", "verbose=true"],
}


@pytest.mark.slow
@pytest.mark.parametrize("backend", [b for b in BACKENDS if b in LONG_SOLVES])
def test_sigint_inside_the_native_solver_exits_130_and_writes_nothing(tmp_path, backend):
    model = write_model_toml(tiny_foot_model(tight_limits=True), tmp_path / "tight.toml")
    out = tmp_path / "out"
    t0 = time.monotonic()
    result = interrupt_cli("solve", "--solver", backend, "--model", str(model), "--motion", "walk",
                           "--out", str(out), "--no-plots", *LONG_SOLVES[backend])
    assert_interrupted_cleanly(backend, result, out, t0)


def test_callbacks_see_what_the_history_keeps(walk_problem):
    seen = []
    sol = snapopt.solve(walk_problem, solver="iterative", callbacks=[seen.append])
    assert [r.as_dict() for r in seen] == sol.history


def test_verbose_prints_one_line_per_record(walk_problem, capsys):
    for backend in ("iterative", "qp"):
        sol = snapopt.solve(walk_problem, solver=backend, verbose=True)
        err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith(f"{backend} ")]
        assert len(err) == len(sol.history) and "max ZMP violation" in err[0]


# ---------------------------------------------------------------- a toy backend

def _toy():
    sys.path.insert(0, str(PLUGINS))
    try:
        import snapopt_toy
    finally:
        sys.path.remove(str(PLUGINS))
    return snapopt_toy


@pytest.fixture
def toy(monkeypatch):
    mod = _toy()
    monkeypatch.setitem(registry._REGISTERED, "toy", mod.BACKEND)   # undone after the test
    return mod.BACKEND


def test_registered_backend_is_usable_everywhere_in_process(toy, walk_problem, tmp_path, capsys):
    sol = snapopt.solve(walk_problem, solver="toy", step=0.25)
    assert sol.solver == "toy" and not sol.feasible and sol.options["step"] == 0.25
    assert sol.history[0]["extra"] == {"step": 0.25}
    with pytest.raises(InputError, match=r"^toy: option step: expected a finite number in \[0, 1\], got 2$"):
        snapopt.solve(walk_problem, solver="toy", step=2)
    assert "toy" in snapopt.available_solvers()
    assert main(["list"]) == 0
    assert "toy        returns the reference" in capsys.readouterr().out
    out = tmp_path / "o"
    assert main(["solve", "--solver", "toy", "--toy-step", "0.3", "--out", str(out), "--no-plots", "-q"]) == 3
    d = json.loads((out / "solution.json").read_text())
    assert d["solver"] == "toy" and d["options"]["step"] == 0.3 and d["feasible"] is False
    assert main(["solve", "--toy-step", "0.3", "--out", str(tmp_path / "x")]) == 2
    assert "--toy-step: applies to --solver toy, not 'iterative'" in capsys.readouterr().err


@pytest.mark.slow
def test_registered_backend_in_a_bench_run(toy, capsys):
    from snapopt import bench
    rep = bench.run(bench.BenchConfig(solvers=("iterative", "toy"), repeat=1, sample_times=(0.02,), family=1,
                                      solver_options={"toy": {"step": 0.1}}))
    head = {r["solver"]: r for r in rep["head_to_head"]["summary"]}
    assert head["toy"]["status"] == "max_iterations" and head["toy"]["feasible"] is False
    assert head["iterative"]["feasible"] is True
    assert rep["options"]["solver_options_used"]["toy"]["step"] == 0.1
    assert [r["solver"] for r in rep["family"]["summary"]] == ["iterative", "toy"]
    json.dumps(rep, default=float)


def test_register_refuses_what_is_not_a_backend():
    with pytest.raises(TypeError, match="Backend"):
        snapopt.register("bad", lambda problem, **o: None)
    with pytest.raises(TypeError, match="options must be a dataclass type"):
        Backend(name="x", options=type("O", (), {}), solve=print, summary="")
    with pytest.raises(TypeError, match="common field"):
        Backend(name="x", options=dataclasses.make_dataclass("O", [("a", int, 1)], frozen=True),
                solve=print, summary="")


def test_solver_result_status_is_checked():
    with pytest.raises(ValueError, match="unknown status"):
        SolverResult(q=np.zeros((3, 2)), status="done", iterations=0, solve_time_s=0.0)


def _dist(tmp_path, entry: str) -> dict:
    """A tmp folder with the toy module and a dist-info declaring ``entry`` in snapopt.backends."""
    site = tmp_path / "site"
    info = site / "snapopt_toy-0.1.dist-info"
    info.mkdir(parents=True)
    (site / "snapopt_toy.py").write_text((PLUGINS / "snapopt_toy.py").read_text())
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: snapopt-toy\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[snapopt.backends]\n{entry}\n")
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]),
                MPLBACKEND="Agg")


def _run(env, *args):
    return subprocess.run([sys.executable, "-m", "snapopt", *args], capture_output=True, text=True, env=env,
                          timeout=300)


@pytest.mark.slow
def test_entry_point_backend_in_list_solve_and_bench(tmp_path):
    env = _dist(tmp_path, "toy = snapopt_toy:BACKEND")
    r = _run(env, "list")
    assert r.returncode == 0 and "toy        returns the reference" in r.stdout, r.stderr
    r = _run(env, "solve", "--help")
    assert "toy: returns the reference" in r.stdout and "--toy-step" in r.stdout
    out = tmp_path / "o"
    r = _run(env, "solve", "--solver", "toy", "--toy-step", "0.2", "--out", str(out), "--no-plots")
    assert r.returncode == 3, r.stderr
    assert json.loads((out / "solution.json").read_text())["options"]["step"] == 0.2
    r = _run(env, "bench", "--solvers", "iterative,toy", "--repeat", "1", "--sample-times", "0.02",
             "--family", "0", "--out", str(tmp_path / "b"), "-q")
    assert r.returncode == 0, r.stderr
    assert "| toy |" in r.stdout
    rep = json.loads((tmp_path / "b" / "bench.json").read_text())
    assert [s["solver"] for s in rep["head_to_head"]["summary"]] == ["iterative", "toy"]


@pytest.mark.slow
def test_a_broken_plugin_is_one_warning(tmp_path):
    env = _dist(tmp_path, "toy = snapopt_toy:NOT_A_BACKEND")
    r = _run(env, "solve", "--solver", "toy", "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert any("snapopt.backends: backend 'toy' (snapopt_toy:NOT_A_BACKEND) cannot be loaded" in ln for ln in lines)
    assert lines[-1].startswith("error: solver: unknown solver 'toy'")
    assert "Traceback" not in r.stderr
    r = _run(env, "list")
    assert r.returncode == 0 and "iterative" in r.stdout
