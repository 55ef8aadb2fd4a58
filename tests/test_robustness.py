"""Hard problems end honestly (exit 3, files written, no NaN); nothing is lost (atomic
writes, Ctrl-C, concurrent runs)."""
from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import snapopt
from snapopt import atomic
from snapopt.cli import main
from snapopt.callbacks import IterationRecord, report
from snapopt.solution import judge
from snapopt.solvers.base import SolverResult
from support import stand_in

DATA = Path(snapopt.__file__).parent / "data"
FIGURES = ("zmp.png", "momentum.png", "convergence.png", "stick.png")
STATUSES_NOT_OK = ("infeasible", "max_iterations", "failed")


# ---------------------------------------------------------------- helpers

def _reject(token):
    raise ValueError(f"non-standard JSON constant {token}")


def strict_json(path: Path) -> dict:
    """Parse like a strict parser: NaN, Infinity and -Infinity are errors."""
    d = json.loads(path.read_text(encoding="utf-8"), parse_constant=_reject)

    def walk(o):
        if isinstance(o, dict):
            for v in o.values():
                walk(v)
        elif isinstance(o, list):
            for v in o:
                walk(v)
        elif isinstance(o, float):
            assert math.isfinite(o)
    walk(d)
    return d


def strict_csv(path: Path) -> list[list[str]]:
    rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
    for row in rows[1:]:
        for cell in row:
            if cell:
                assert "nan" not in cell.lower() and "inf" not in cell.lower(), cell
                assert math.isfinite(float(cell))
    return rows


def leftovers(folder: Path) -> list[str]:
    """Temporary files or staging folders left behind."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def snapshot_files(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def _model_text(**foot):
    text = (DATA / "models" / "paper.toml").read_text()
    return text.replace("heel = 0.07\ntoe = 0.14", f"heel = {foot['heel']}\ntoe = {foot['toe']}")


def _walk_text():
    return (DATA / "motions" / "walk.toml").read_text()


def _violent_text():
    """walk squeezed into 0.3 s with the trunk and arms flung back and forth."""
    text = _walk_text().replace("duration = 1.0", "duration = 0.3").replace("t = 0.5", "t = 0.15")
    text = text.replace("t = 1.0", "t = 0.3")
    for old, new in [("hip_st = 14.26", "hip_st = 60"), ("hip_st = 2.83", "hip_st = -50"),
                     ("hip_st = -12.43", "hip_st = 60"), ("shoulder_1 = 10", "shoulder_1 = -80"),
                     ("shoulder_1 = 0\n", "shoulder_1 = 80\n"), ("shoulder_1 = -10", "shoulder_1 = -80")]:
        assert old in text
        text = text.replace(old, new)
    return text


# case -> (flag, file text, must it end infeasible?)
HARD = {
    # a foot of +-0.01 mm: the ZMP has to stay on the ankle. Hard, but not impossible: with
    # its margin scaled to the foot (1 um) the iterative scheme pins the ZMP there (34
    # iterations, 7.4 deg RMS from the snapshots), so the verdict may be feasible; the check
    # below then holds it to the tolerance of 1 % of the foot
    "tiny_foot": ("--model", lambda: _model_text(heel=0.00001, toe=0.00001), False),
    # a step in 0.3 s with the trunk flung 110 deg and back: the ZMP runs metres off the foot
    "violent_motion": ("--motion", _violent_text, True),
    # a band of 1e-6 (tolerance: 1 % of the band): hard, but the 9-joint model can counter-rotate
    # trunk and arms, and the iterative scheme does reach |h_n| <= 1.01e-6 (2.6 deg RMS from the
    # snapshots), so the verdict may be feasible; the check below holds it to the tight band
    "band_1e-6": ("--motion", lambda: _walk_text().replace("band = 0.02 ", "band = 1e-6 "), False),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(HARD))
def test_hard_problem_ends_honestly(case, tmp_path, capsys):
    flag, text, infeasible = HARD[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text())
    out = tmp_path / "out"
    code = main(["solve", flag, str(path), "--out", str(out)])
    stdout, err = capsys.readouterr()
    # no tracebacks on stderr; the only warning allowed says that the motion's momentum
    # impulse cannot fit the band (the walk's cannot fit a band of 1e-6)
    lines = err.splitlines()
    assert all(line.startswith("warning: ") and line.endswith("(ill-posed)") for line in lines), err
    assert len(lines) == (case == "band_1e-6") or case == "violent_motion"
    d = strict_json(out / "solution.json")
    assert d["status"] in stdout
    if infeasible:
        assert code == 3, stdout
    if d["feasible"]:
        # a legitimate answer: converged, exit 0, and the evaluator agrees criterion by criterion
        assert code == 0 and d["status"] == "converged"
        foot = d["model"]["foot"]["heel"] + d["model"]["foot"]["toe"]
        assert d["metrics"]["max_zmp_violation_m"] <= min(1e-4, 0.01 * foot)
        assert d["metrics"]["max_momentum_violation"] <= 0.01 * d["motion"]["band"]
        hn = [v for v in d["momentum"]["normalized"] if v is not None]
        assert max(abs(v) for v in hn) <= 1.01 * d["motion"]["band"]
    else:
        assert code == 3 and d["status"] in STATUSES_NOT_OK
    # the metrics show how far it got
    for key in ("max_zmp_violation_m", "max_momentum_violation", "rms_deviation_deg"):
        assert isinstance(d["metrics"][key], float), (key, d["metrics"][key])
    assert d["history"], "the history of iterations is kept"
    strict_csv(out / "trajectory.csv")
    for fig in FIGURES:
        assert (out / fig).stat().st_size > 1000
    assert leftovers(out) == []


def test_backend_that_returns_nan_ends_failed(tmp_path, monkeypatch, capsys):
    def broken(problem, options, callbacks):
        q = problem.q_ref.copy()
        q[5, 2] = np.nan
        q[7, 0] = np.inf
        report(callbacks, IterationRecord(0, 1.0, math.inf, math.nan))
        return SolverResult(q=q, status="converged", iterations=1, solve_time_s=0.0)
    stand_in(monkeypatch, "iterative", broken)
    out = tmp_path / "out"
    assert main(["solve", "--out", str(out), "--no-plots"]) == 3
    capsys.readouterr()
    d = strict_json(out / "solution.json")
    assert d["status"] == "failed"
    assert "non-finite joint angle from the solver at sample 5, joint hip_st" in d["message"]
    assert d["history"][0]["max_zmp_violation_m"] is None and d["history"][0]["max_momentum_violation"] is None
    strict_csv(out / "trajectory.csv")
    assert d["q"] == d["q_ref"]         # the reference is reported instead


def test_converged_but_foot_would_leave_the_ground_is_failed(walk_problem):
    q = walk_problem.q_ref.copy()
    q[50, 0] += 1.0                      # a kink: a huge downward acceleration at sample 50
    sol = judge(walk_problem, SolverResult(q=q, status="converged", iterations=1, solve_time_s=0.0), solver="fake")
    assert sol.status == "failed" and not sol.feasible
    assert "F_z" in sol.message and "the stance foot would leave the ground" in sol.message


def test_iterative_divergence_stops_failed(walk_problem):
    """A step size far too large makes the scheme diverge: it stops early with "failed".
    (The joint step's backtracking rescues alpha = 5, so it is switched off here.)"""
    sol = snapopt.solve(walk_problem, solver="iterative", alpha=5.0, max_iter=100, backtrack=0)
    assert sol.status == "failed", sol.message
    assert sol.iterations < 100
    assert any(w in sol.message for w in ("diverg", "exploded")), sol.message
    assert not sol.feasible
    assert all(np.isfinite(sol.q).ravel())
    # the least-violating iterate is reported, not the diverged last one
    k = sol.info["reported_iteration"]
    assert k < sol.iterations and f"iteration {k} of {sol.iterations}" in sol.message
    row = sol.history[k]
    assert sol.metrics["max_zmp_violation_m"] == pytest.approx(row["max_zmp_violation_m"], rel=1e-9)
    assert row["max_zmp_violation_m"] == min(r["max_zmp_violation_m"] for r in sol.history) or \
        row["max_momentum_violation"] <= sol.history[-1]["max_momentum_violation"]
    assert sol.metrics["max_zmp_violation_m"] < sol.history[-1]["max_zmp_violation_m"]


def test_iterative_divergence_reports_no_worse_than_the_start(walk_problem):
    """What a diverged run reports is never worse than the interpolated trajectory it started from."""
    sol = snapopt.solve(walk_problem, solver="iterative", alpha=5.0, step="mass")
    assert sol.status == "failed" and not sol.feasible
    assert sol.metrics["max_zmp_violation_m"] <= sol.initial["metrics"]["max_zmp_violation_m"] + 1e-12
    assert sol.metrics["min_normal_force_N"] > 0


@pytest.mark.parametrize("step", ["joint", "mass"])
def test_iterative_on_a_fine_grid_converges(step):
    """At dt = 2 ms (once a divergence: the momentum step put an impulse into the first segment)."""
    p = snapopt.Problem("paper", "walk", sample_time=0.002)
    sol = snapopt.solve(p, solver="iterative", step=step)
    assert sol.status == "converged" and sol.feasible and sol.iterations <= 15


# ---------------------------------------------------------------- atomic writes

def test_atomic_write_failing_midway_keeps_the_earlier_file(tmp_path, monkeypatch):
    target = tmp_path / "solution.json"
    atomic.atomic_write_text(target, "earlier, whole")

    def boom(fd):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(atomic.os, "fsync", boom)   # fails after the new bytes went to the temp file
    with pytest.raises(OSError, match="No space"):
        atomic.atomic_write_text(target, "x" * 100_000)
    assert target.read_text() == "earlier, whole"
    assert leftovers(tmp_path) == []


def test_atomic_path_interrupted_midway(tmp_path):
    target = tmp_path / "stick.png"
    target.write_bytes(b"old figure")
    with pytest.raises(KeyboardInterrupt):
        with atomic.atomic_path(target) as tmp:
            tmp.write_bytes(b"half a fig")
            raise KeyboardInterrupt
    assert target.read_bytes() == b"old figure"
    assert leftovers(tmp_path) == []
    # a fresh file that fails is simply absent
    with pytest.raises(RuntimeError):
        with atomic.atomic_path(tmp_path / "new.csv") as tmp:
            tmp.write_text("t,q\n0,")
            raise RuntimeError("killed")
    assert not (tmp_path / "new.csv").exists() and leftovers(tmp_path) == []


def test_atomic_write_keeps_permissions_and_content(tmp_path):
    p = atomic.atomic_write_text(tmp_path / "a.txt", "héllo\n")
    assert p.read_text(encoding="utf-8") == "héllo\n"
    assert (p.stat().st_mode & 0o777) == (0o666 & ~atomic._UMASK)


@pytest.mark.slow
def test_figure_write_failing_midway(tmp_path, monkeypatch, walk_iterative):
    """A figure that fails while being drawn leaves the earlier figure whole."""
    from matplotlib.figure import Figure
    snapopt.plot.report(walk_iterative, tmp_path)
    before = snapshot_files(tmp_path)

    def half(self, fname, **kw):
        Path(fname).write_bytes(b"\x89PNG half")
        raise OSError(5, "Input/output error")
    monkeypatch.setattr(Figure, "savefig", half)
    with pytest.raises(OSError):
        snapopt.plot.report(walk_iterative, tmp_path)
    assert snapshot_files(tmp_path) == before
    assert leftovers(tmp_path) == []


@pytest.mark.slow
def test_cli_failure_while_writing_keeps_earlier_run(tmp_path, monkeypatch, capsys):
    """An error after solution.json is written (while plotting) publishes nothing of this run."""
    out = tmp_path / "out"
    assert main(["solve", "--out", str(out)]) == 0
    before = snapshot_files(out)
    real = snapopt.plot.report

    def crash(sol, directory, **kw):
        real(sol, directory, **kw)       # every figure written into the staging folder...
        raise RuntimeError("disk gone")  # ...then a failure
    monkeypatch.setattr(snapopt.plot, "report", crash)
    capsys.readouterr()
    assert main(["solve", "--out", str(out), "--max-iter", "2"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("internal error: RuntimeError: disk gone") and len(err.splitlines()) == 1
    assert snapshot_files(out) == before
    assert leftovers(out) == []


# ---------------------------------------------------------------- Ctrl-C

def _interrupting(problem, options, callbacks):
    raise KeyboardInterrupt


def test_ctrl_c_during_solve(tmp_path, monkeypatch, capsys):
    stand_in(monkeypatch, "iterative", _interrupting)
    out = tmp_path / "new" / "out"
    assert main(["solve", "--out", str(out)]) == 130
    stdout, err = capsys.readouterr()
    assert err == "interrupted (Ctrl-C): stopped, no partial files written\n"
    assert not out.exists() and not out.parent.exists()   # the folders it made are gone


def test_ctrl_c_keeps_the_earlier_files(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    assert main(["solve", "--out", str(out), "--no-plots"]) == 0
    before = snapshot_files(out)
    stand_in(monkeypatch, "iterative", _interrupting)
    assert main(["solve", "--out", str(out)]) == 130
    assert snapshot_files(out) == before and leftovers(out) == []


@pytest.mark.slow
def test_ctrl_c_while_plotting(tmp_path, monkeypatch, capsys):
    """Ctrl-C after solution.json and a first figure are written: none of this run is published."""
    real, saved = snapopt.plot._save, []

    def save_then_interrupt(fig, path):
        saved.append(path)
        if len(saved) == 2:
            raise KeyboardInterrupt
        return real(fig, path)
    monkeypatch.setattr(snapopt.plot, "_save", save_then_interrupt)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["solve", "--out", str(out)]) == 130
    assert len(saved) == 2
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]   # nothing of this run


CHILD = textwrap.dedent("""
    import dataclasses, sys, time
    import snapopt

    def slow(problem, options, callbacks):
        print("SOLVING", flush=True)
        time.sleep(60)

    snapopt.register("iterative", dataclasses.replace(snapopt.solvers.registry.get("iterative"), solve=slow))
    from snapopt.cli import main
    sys.exit(main(sys.argv[1:]))
""")


@pytest.mark.slow
@pytest.mark.skipif(os.name != "posix", reason="SIGINT to a child process")
def test_sigint_to_a_running_solve(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, "solve", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "SOLVING"
        proc.send_signal(signal.SIGINT)
        stdout, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert err.splitlines() == ["interrupted (Ctrl-C): stopped, no partial files written"]
    assert not out.exists()


# ---------------------------------------------------------------- concurrent runs

def _cli(*args):
    return subprocess.Popen([sys.executable, "-m", "snapopt", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "MPLBACKEND": "Agg"})


@pytest.mark.slow
def test_two_runs_at_the_same_time_do_not_disturb_each_other(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    runs = [_cli("solve", "--out", str(a)), _cli("solve", "--model", "kid", "--out", str(b))]
    results = [r.communicate(timeout=300) for r in runs]
    for r, (stdout, err) in zip(runs, results):
        assert r.returncode == 0, err
    expected = {"paper": snapopt.solve(snapopt.Problem("paper", "walk")),
                "kid": snapopt.solve(snapopt.Problem("kid", "kid_walk"))}
    for folder, name in ((a, "paper"), (b, "kid")):
        d = strict_json(folder / "solution.json")
        assert d["model"]["name"] == name
        np.testing.assert_allclose(np.array(d["q"]), expected[name].q, rtol=0, atol=1e-12)
        assert sorted(p.name for p in folder.iterdir()) == sorted(("solution.json", "trajectory.csv") + FIGURES)


@pytest.mark.slow
def test_two_runs_into_the_same_folder_leave_whole_files(tmp_path):
    out = tmp_path / "same"
    runs = [_cli("solve", "--out", str(out), "--no-plots") for _ in range(2)]
    for r in runs:
        stdout, err = r.communicate(timeout=300)
        assert r.returncode == 0, err
    strict_json(out / "solution.json")
    strict_csv(out / "trajectory.csv")
    assert leftovers(out) == []


@pytest.mark.slow
def test_a_killed_runs_staging_folder_is_removed_by_the_next_run(tmp_path):
    """A run killed with SIGKILL leaves its staging folder; the next run into the same
    folder removes it, because its lock is free. A live run's folder (lock held), a folder
    without a lock file and the published files are left alone."""
    out = tmp_path / "out"
    out.mkdir()
    holder = ("import sys, time; from pathlib import Path; from snapopt.atomic import staging_dir; "
              "d = staging_dir(Path(sys.argv[1]), sys.argv[2]); (d / 'solution.json').write_text('{}'); "
              "print(d.name, flush=True); time.sleep(60)")
    dead = subprocess.Popen([sys.executable, "-c", holder, str(out), ""], stdout=subprocess.PIPE, text=True)
    live = subprocess.Popen([sys.executable, "-c", holder, str(out), "bench"], stdout=subprocess.PIPE, text=True)
    try:
        dead_name, live_name = dead.stdout.readline().strip(), live.stdout.readline().strip()
        dead.kill()                                   # SIGKILL: nothing can clean up
        dead.wait()
        (out / ".snapopt-notes").mkdir()              # no lock file: not ours
        assert {dead_name, live_name, ".snapopt-notes"} <= {p.name for p in out.iterdir()}
        assert main(["solve", "--out", str(out), "--no-plots", "-q"]) == 0
        left = {p.name for p in out.iterdir()}
        assert dead_name not in left
        assert live_name in left and ".snapopt-notes" in left
        assert (out / live_name / "solution.json").read_text() == "{}"
        assert {"solution.json", "trajectory.csv"} <= left
        assert len([n for n in left if n.startswith(".snapopt-")]) == 2   # the run's own is gone too
    finally:
        for p in (dead, live):
            p.kill()
            p.wait()
            p.stdout.close()
    assert atomic.remove_dead_stages(out) == [out / live_name]       # its holder is gone now


def test_the_command_imports_light_so_an_early_ctrl_c_is_caught():
    """``import snapopt.cli`` (what the console script runs before main) loads no numpy,
    scipy, CasADi or matplotlib: those load inside main, where Ctrl-C is one line and 130."""
    code = ("import sys, snapopt.cli; heavy = [m for m in ('numpy', 'scipy', 'casadi', 'osqp', 'matplotlib') "
            "if m in sys.modules]; print(heavy)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout + r.stderr


@pytest.mark.slow
def test_sigint_while_the_libraries_load(tmp_path):
    """SIGINT as soon as the command's entry point is imported (what the console script does
    before it calls main) lands while numpy/scipy load (or later): one line, exit 130. The
    child says when it is there: a fixed delay can land before Python's own start-up is done
    on a loaded machine, which would test Python, not snapopt."""
    out = tmp_path / "out"
    code = ("import sys; from snapopt.cli import main; print('up', flush=True); "
            "sys.exit(main(['solve', '--out', sys.argv[1]]))")
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "up"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:          # pragma: no cover - a very fast machine finished first
        pytest.skip("the run finished before the signal")
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["interrupted (Ctrl-C): stopped, no partial files written"]
    assert not out.exists() or not any(out.iterdir())
