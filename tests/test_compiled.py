"""Compiled per-sample derivatives (solvers/compiled.py): same answers as the SX path, an
on-disk cache that is reused, a clean fallback without a C compiler, ``snapopt cache``."""
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

import snapopt
from snapopt.solvers import compiled, nlp, qp

from support import run_cli

HAVE_CC = shutil.which(os.environ.get("CC", "cc").split()[0]) is not None
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="no C compiler")


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    """An empty cache folder, and no built solver or loaded library in this process."""
    d = tmp_path / "cache"
    monkeypatch.setenv("SNAPOPT_CACHE_DIR", str(d))
    nlp.clear_cache()
    qp.BUILDS.clear()
    compiled._LOADED.clear()
    yield d
    nlp.clear_cache()
    qp.BUILDS.clear()
    compiled._LOADED.clear()


def _nlp(problem):
    nlp.clear_cache()
    return snapopt.solve(problem, solver="nlp")


@needs_cc
@pytest.mark.slow
def test_compiled_and_sx_paths_agree(walk_problem, fresh_cache, monkeypatch):
    monkeypatch.setenv("SNAPOPT_COMPILE", "0")
    a = _nlp(walk_problem)
    monkeypatch.setenv("SNAPOPT_COMPILE", "1")
    b = _nlp(walk_problem)
    assert a.info["derivatives"] == "sx" and b.info["derivatives"] == "compiled"
    assert a.iterations == b.iterations
    assert a.status == b.status == "converged" and a.feasible and b.feasible
    assert b.metrics["objective"] == pytest.approx(a.metrics["objective"], rel=1e-9, abs=0)
    np.testing.assert_allclose(b.q, a.q, rtol=0, atol=1e-9)
    # the qp backend reads the same per-sample library
    monkeypatch.setenv("SNAPOPT_COMPILE", "0")
    qp.BUILDS.clear()
    c = snapopt.solve(walk_problem, solver="qp")
    monkeypatch.setenv("SNAPOPT_COMPILE", "1")
    qp.BUILDS.clear()
    d = snapopt.solve(walk_problem, solver="qp")
    assert c.iterations == d.iterations and c.status == d.status
    assert d.metrics["objective"] == pytest.approx(c.metrics["objective"], rel=1e-9, abs=0)


@needs_cc
@pytest.mark.slow
def test_cache_hit_does_not_recompile(walk_problem, fresh_cache):
    n0 = compiled.COMPILE_COUNT
    a = _nlp(walk_problem)
    assert compiled.COMPILE_COUNT == n0 + 1
    assert len(list(fresh_cache.glob("snapopt_*.so"))) == 1
    compiled._LOADED.clear()          # as a new process would: load from disk, do not compile
    b = _nlp(walk_problem)
    assert compiled.COMPILE_COUNT == n0 + 1
    assert b.info["derivatives"] == "compiled"
    # another K of the same model, weights and lambda: the same library
    p2 = snapopt.Problem("paper", "walk", sample_time=0.02)
    c = _nlp(p2)
    assert compiled.COMPILE_COUNT == n0 + 1 and c.info["derivatives"] == "compiled"
    # another lambda: another library
    p3 = snapopt.Problem("paper", "walk", sample_time=0.02, smoothness=2e-6)
    _nlp(p3)
    assert compiled.COMPILE_COUNT == n0 + 2
    assert len(list(fresh_cache.glob("snapopt_*.so"))) == 2
    assert a.iterations == b.iterations


def test_fallback_without_compiler(walk_problem, fresh_cache, monkeypatch):
    monkeypatch.setenv("CC", str(fresh_cache / "no-such-compiler"))
    n0 = compiled.COMPILE_COUNT
    sol = _nlp(walk_problem)
    assert sol.info["derivatives"] == "sx"
    assert sol.status == "converged" and sol.feasible
    assert compiled.COMPILE_COUNT == n0
    assert not list(fresh_cache.glob("snapopt_*.so"))
    b = nlp._get_built(walk_problem)[0]
    assert "C compilation failed" in b.derivatives["note"]


@pytest.mark.slow
def test_cli_fallback_note_with_v(tmp_path):
    env = dict(os.environ, PATH=str(tmp_path / "nothing"), SNAPOPT_CACHE_DIR=str(tmp_path / "c"))
    env.pop("CC", None)
    r = subprocess.run([sys.executable, "-m", "snapopt", "solve", "--solver", "nlp", "-v", "--no-plots",
                        "--out", str(tmp_path / "o"), "--sample-time", "0.05"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    notes = [ln for ln in r.stderr.splitlines() if "no compiled derivatives" in ln]
    assert len(notes) == 1 and "SX virtual machine" in notes[0]
    r = subprocess.run([sys.executable, "-m", "snapopt", "solve", "--solver", "nlp", "--no-plots",
                        "--out", str(tmp_path / "o2"), "--sample-time", "0.05"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0 and "no compiled derivatives" not in r.stderr


@needs_cc
@pytest.mark.slow
def test_two_processes_compiling_at_once(tmp_path):
    env = dict(os.environ, SNAPOPT_CACHE_DIR=str(tmp_path / "c"))
    code = ("import snapopt; s = snapopt.solve(snapopt.Problem('kid', 'kid_walk', sample_time=0.05), "
            "solver='nlp'); print(s.info['derivatives'], s.iterations, repr(s.metrics['objective']))")
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    lines = [o[0].split() for o in outs]
    assert lines[0][0] == lines[1][0] == "compiled"
    assert lines[0][1:] == lines[1][1:]
    libs = list((tmp_path / "c").glob("snapopt_*.so"))
    assert len(libs) == 1
    assert [p.name for p in (tmp_path / "c").iterdir()] == [libs[0].name]   # no temporary left


@needs_cc
@pytest.mark.slow
def test_cache_cli_info_and_clear(walk_problem, fresh_cache):
    _nlp(walk_problem)
    r = run_cli("cache", "info")
    assert r.returncode == 0 and str(fresh_cache) in r.stdout and "libraries: 1," in r.stdout
    r = run_cli("cache", "clear")
    assert r.returncode == 0 and "removed 1 compiled library" in r.stdout
    assert not list(fresh_cache.glob("snapopt_*.so"))
    assert "libraries: 0," in run_cli("cache", "info").stdout
    assert run_cli("cache", "bogus").returncode == 2


def test_cache_dir_order(monkeypatch, tmp_path):
    monkeypatch.setenv("SNAPOPT_CACHE_DIR", str(tmp_path / "a"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert compiled.cache_dir() == tmp_path / "a"
    monkeypatch.delenv("SNAPOPT_CACHE_DIR")
    assert compiled.cache_dir() == tmp_path / "x" / "snapopt"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "h"))
    assert compiled.cache_dir() == tmp_path / "h" / ".cache" / "snapopt"


# ---- memory estimate (solvers/memory.py) ----

from snapopt.errors import InputError  # noqa: E402
from snapopt.solvers import memory  # noqa: E402


def test_memory_estimate_is_linear_and_matches_its_calibration():
    # the calibration points of the docstring (paper: n = 9), within 10 %
    for solver, K, mb in (("nlp", 1000, 162.0), ("nlp", 3000, 276.0), ("qp", 3000, 266.0)):
        assert memory.estimate_mb(solver, K, 9) == pytest.approx(mb, rel=0.1)
    a, b, c = (memory.estimate_mb("nlp", K, 9) for K in (1001, 2001, 3001))
    assert b - a == pytest.approx(c - b, rel=1e-12)          # linear up to K = 3000
    # beyond, at least the 1288 MB held at K = 10 000
    assert memory.estimate_mb("nlp", 10000, 9) >= 1288
    assert memory.estimate_mb("nlp", 10000, 9) - memory.estimate_mb("nlp", 9000, 9) > c - a


@pytest.mark.parametrize("solver", ["nlp", "qp"])
def test_a_problem_that_does_not_fit_is_refused(solver, monkeypatch):
    monkeypatch.setenv("SNAPOPT_MEMORY_LIMIT_MB", "300")
    nlp.clear_cache()
    qp.BUILDS.clear()
    p = snapopt.Problem("paper", "walk", sample_time=1e-4)         # K = 10 000
    builds = (nlp.BUILDS.builds, qp.BUILDS.builds)
    with pytest.raises(InputError) as e:
        snapopt.solve(p, solver=solver)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{solver}: K = 10000 needs about")
    assert "300 MB available (SNAPOPT_MEMORY_LIMIT_MB)" in msg
    k_max = int(msg.split("at most K = ")[1].split()[0])
    # the K it names fits, one more does not
    assert 1.25 * memory.estimate_mb(solver, k_max, p.n) <= 300 < 1.25 * memory.estimate_mb(solver, k_max + 1, p.n)
    assert (nlp.BUILDS.builds, qp.BUILDS.builds) == builds              # refused before building


@pytest.mark.slow
def test_cli_memory_refusal_is_exit_2_and_writes_nothing(tmp_path):
    env = dict(os.environ, SNAPOPT_MEMORY_LIMIT_MB="250")
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "-m", "snapopt", "solve", "--solver", "nlp", "--sample-time", "1e-4",
                        "--out", str(out)], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "K = 10000 needs about" in lines[0] and "at most K = " in lines[0]
    assert not out.exists()
