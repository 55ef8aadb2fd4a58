"""snapopt sweep: study files, the Dask engine, the table, resume, retries, the CLI."""
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import snapopt
from snapopt import cli, study as study_mod, sweep

import sweep_hooks

ROOT = Path(__file__).resolve().parents[1]


def small_study(**extra):
    d = {"study": {"name": "t", "model": "paper", "motion": "walk", "seed": 3},
         "axes": [{"field": "V", "values": [0.25, 0.3]}],
         "perturb": {"deg": 3.0, "count": 3}}
    d.update(extra)
    return study_mod.study_from_dict(d, source="<test>")


def loop_records(st, solve=None):
    return [sweep.solve_point(st, p, solve=solve) for p in st.points()]


def strip(records):
    """The records without what differs between runs (times, host, process)."""
    return [{k: v for k, v in r.items() if k not in sweep.RUN_FIELDS} for r in records]


@pytest.fixture()
def inproc_client():
    from dask.distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
    client = Client(cluster)
    yield client
    client.close()
    cluster.close()


@pytest.fixture()
def by_value():
    import cloudpickle
    cloudpickle.register_pickle_by_value(sweep_hooks)
    yield
    cloudpickle.unregister_pickle_by_value(sweep_hooks)


# ---------------------------------------------------------------- study files

def test_points_are_deterministic_and_ids_stable():
    a, b = small_study(), small_study()
    assert [(p.id, p.values, p.sample) for p in a.points()] == [(p.id, p.values, p.sample) for p in b.points()]
    assert len({p.id for p in a.points()}) == a.n_points == 6
    # the same seed gives the same perturbed motion; another seed another one
    p0 = a.points()[0]
    q1 = study_mod.point_problem(a, p0).q_ref
    q2 = study_mod.point_problem(b, b.points()[0]).q_ref
    assert (q1 == q2).all()
    c = small_study(study={"name": "t", "model": "paper", "motion": "walk", "seed": 4})
    assert c.points()[0].id != p0.id
    assert not (study_mod.point_problem(c, c.points()[0]).q_ref == q1).all()


def test_step_length_and_speed_set_the_duration_and_scale_the_angles():
    st = study_mod.study_from_dict({"study": {"motion": "walk"}, "axes": [
        {"field": "V", "values": [0.2]}, {"field": "step_length", "values": [0.4]}]})
    model_t, motion_t = study_mod.point_tables(st, st.points()[0])
    base = snapopt.load_motion("walk")
    assert motion_t["duration"] == pytest.approx(0.4 / 0.2)
    assert motion_t["V"] == 0.2
    scale = 0.4 / (base.V * base.duration)
    for s, b in zip(motion_t["snapshots"], base.to_dict()["snapshots"]):
        assert s["t"] == pytest.approx(b["t"] * 2.0)
        for j, a in b["angles"].items():
            assert s["angles"][j] == pytest.approx(a * scale)
    # V alone keeps the step length: duration = L0 / V
    st = study_mod.study_from_dict({"study": {}, "axes": [{"field": "V", "values": [0.54]}]})
    _, motion_t = study_mod.point_tables(st, st.points()[0])
    assert motion_t["duration"] == pytest.approx(base.V * base.duration / 0.54)


def test_axis_modes_and_model_fields():
    st = study_mod.study_from_dict({"study": {}, "axes": [
        {"field": "snapshots[1].hip_sw", "values": [-2.0], "mode": "add"},
        {"field": "foot_length", "values": [1.5], "mode": "scale"},
        {"field": "band", "values": [0.03]}]})
    model_t, motion_t = study_mod.point_tables(st, st.points()[0])
    base = snapopt.load_motion("walk").to_dict()
    assert motion_t["snapshots"][1]["angles"]["hip_sw"] == pytest.approx(base["snapshots"][1]["angles"]["hip_sw"] - 2)
    assert model_t["foot"]["heel"] == pytest.approx(0.07 * 1.5)
    assert model_t["foot"]["toe"] == pytest.approx(0.14 * 1.5)
    p = study_mod.point_problem(st, st.points()[0])
    assert p.band_n == 0.03 and p.zmp_upper[0] == pytest.approx(0.21)


BAD = [
    ('[study]\n[[axes]]\nfield = "speed"\nvalues = [1.0]\n', "axes[0].field", "unknown axis 'speed'"),
    ('[study]\n[[axes]]\nfield = "V"\nvalues = []\n', "axes[0].values", "empty"),
    ('[study]\n[[axes]]\nfield = "V"\nstart = 0.2\nstop = 0.4\nnum = 0\n', "axes[0].num", "empty range"),
    ('[study]\n[[axes]]\nfield = "V"\nstart = 0.2\nstop = 0.2\nnum = 3\n', "axes[0].stop", "empty range"),
    ('[study]\nseed = -1\n[perturb]\ndeg = 5.0\ncount = 2\n', "study.seed", "integer"),
    ('[study]\nseed = "zero"\n[perturb]\ndeg = 5.0\ncount = 2\n', "study.seed", "integer"),
    ('[study]\n[perturb]\ndeg = 5.0\ncount = 2\n', "study.seed", "missing"),
    ('[study]\n[[axes]]\nfield = "solver"\nvalues = ["ipopt"]\n', "axes[0].values", "unknown solver"),
    ('[study]\n[[axes]]\nfield = "snapshots[7].hip_sw"\nvalues = [1.0]\n', "axes[0].field", "snapshots"),
    ('[study]\nmotion = "wlak"\n', "study.motion", "no bundled motion"),
    ('[study]\n[record]\nmetrics = ["speed"]\n', "record.metrics", "unknown metric"),
    ('[study]\n[[axes]]\nfield = "V"\nvalues = [0.2]\n[[axes]]\nfield = "duration"\nvalues = [1.0]\n'
     '[[axes]]\nfield = "step_length"\nvalues = [0.3]\n', "axes", "cannot all be swept"),
    ('[study]\n[[axes]]\nfield = "V"\nvalues = [0.2, 0.2]\n', "axes[0].values", "repeated"),
    ('[study]\n[solver_options.nlp]\nmax_iter = 3\n', "solver_options.nlp", "not a solver of this study"),
]


@pytest.mark.parametrize("text,field,what", BAD)
def test_bad_study_file_is_exit_2_with_one_line(tmp_path, capsys, text, field, what):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(f) in err and field in err and what in err, err
    assert not out.exists()


def test_invalid_points_are_recorded_not_fatal():
    st = study_mod.study_from_dict({"study": {}, "axes": [
        {"field": "step_length", "values": [0.27, 1.5]},
        {"field": "solver", "values": ["iterative", "nlp"]}],
        "solver_options": {"nlp": {"ipopt_options": {"no_such_option": 1}}}})
    recs = {(r["step_length"], r["solver"]): r for r in loop_records(st)}
    # 1.5 m scales knee_sw (52.95 deg in the middle snapshot) past its 120 deg limit
    bad = recs[(1.5, "iterative")]
    assert bad["status"] == "invalid" and not bad["feasible"] and "limits" in bad["message"]
    assert recs[(0.27, "iterative")]["status"] == "converged"
    assert recs[(0.27, "nlp")]["status"] == "invalid" and "no_such_option" in recs[(0.27, "nlp")]["message"]


def test_results_without_resume_is_refused(tmp_path, capsys):
    st = small_study()
    (tmp_path / sweep.RESULTS).write_text("index,id\n")
    with pytest.raises(snapopt.InputError, match="--resume"):
        sweep.check_out(tmp_path, st, resume=False)


# ---------------------------------------------------------------- the engine

@pytest.mark.slow
def test_cluster_gives_exactly_the_records_of_a_loop(tmp_path, inproc_client):
    st = small_study()
    res = sweep.run_study(st, tmp_path, client=inproc_client, quiet=True)
    assert res["complete"] and res["solved"] == st.n_points
    expect = strip(loop_records(st))
    assert strip(res["records"]) == expect
    # and the table on disk reads back to the same records, without NaN
    assert strip(sweep.read_table(tmp_path / sweep.RESULTS)) == expect
    assert "nan" not in (tmp_path / sweep.RESULTS).read_text().lower()
    md = (tmp_path / "sweep.md").read_text()
    n_ok = sum(r["feasible"] for r in expect)
    assert f"| iterative | {st.n_points} | {n_ok} |" in md
    assert (tmp_path / "feasibility.png").stat().st_size > 0


@pytest.mark.slow
def test_resume_after_interruption_solves_only_the_missing_points(tmp_path, inproc_client, monkeypatch):
    st = small_study()
    pts = st.points()
    log = tmp_path / "log"
    monkeypatch.setenv(sweep_hooks.LOG, str(log))
    monkeypatch.setenv(sweep_hooks.INTERRUPT_AT, pts[3].id)
    out = tmp_path / "out"
    out.mkdir()
    try:
        with pytest.raises(KeyboardInterrupt):
            sweep.run_study(st, out, client=inproc_client, solve=sweep_hooks.interrupting_solve, quiet=True,
                            batch=1)
    finally:
        sweep_hooks.RELEASE.set()
    kept = sweep.read_table(out / sweep.RESULTS)
    kept_ids = {r["id"] for r in kept}
    assert 0 < len(kept) < st.n_points
    assert pts[3].id not in kept_ids
    assert all(r["status"] != "error" for r in kept)
    first = log.read_text().split()
    log.unlink()
    monkeypatch.delenv(sweep_hooks.INTERRUPT_AT)
    res = sweep.run_study(st, out, client=inproc_client, solve=sweep_hooks.logged_solve, quiet=True,
                          resume=True)
    second = log.read_text().split()
    assert sorted(second) == sorted(p.id for p in pts if p.id not in kept_ids)
    assert set(first) >= kept_ids
    assert res["complete"] and res["skipped"] == len(kept)
    assert strip(res["records"]) == strip(loop_records(st))


@pytest.mark.slow
def test_dead_worker_costs_a_retry_and_twice_is_an_error(tmp_path, monkeypatch, by_value):
    st = small_study()
    pts = st.points()
    log = tmp_path / "log"
    monkeypatch.setenv(sweep_hooks.LOG, str(log))
    monkeypatch.setenv(sweep_hooks.KILL_ONCE, pts[1].id)
    monkeypatch.setenv(sweep_hooks.KILL_ALWAYS, pts[4].id)
    import dask
    import dask.distributed  # noqa: F401 - its config defaults must be loaded before config.set
    # one task per worker at a time: a death is charged to the dying task alone
    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        res = sweep.run_study(st, tmp_path, workers=2, solve=sweep_hooks.dying_solve, quiet=True)
    attempts = log.read_text().split()
    by_id = {r["id"]: r for r in res["records"]}
    assert len(by_id) == st.n_points
    assert attempts.count(pts[1].id) == 2 and by_id[pts[1].id]["status"] != "error"
    assert attempts.count(pts[4].id) == 2
    assert by_id[pts[4].id]["status"] == "error" and "KilledWorker" in by_id[pts[4].id]["message"]
    assert res["errors"] == 1 and not res["complete"]
    good = [r for r in strip(res["records"]) if r["id"] != pts[4].id]
    assert good == [r for r in strip(loop_records(st)) if r["id"] != pts[4].id]
    # an error is solved again on --resume
    monkeypatch.delenv(sweep_hooks.KILL_ALWAYS)
    log.unlink()
    again = sweep.run_study(st, tmp_path, workers=1, solve=sweep_hooks.logged_solve, quiet=True, resume=True)
    assert log.read_text().split() == [pts[4].id]
    assert again["complete"] and again["errors"] == 0


# ---------------------------------------------------------------- an external cluster

def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


@pytest.mark.slow
def test_external_scheduler_and_worker_give_the_same_table(tmp_path):
    study_file = tmp_path / "s.toml"
    study_file.write_text('[study]\nname = "ext"\nseed = 1\n[perturb]\ndeg = 2.0\ncount = 3\n'
                          '[[axes]]\nfield = "solver"\nvalues = ["iterative"]\n')
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="1")
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                              "--port", str(port), "--no-dashboard"], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nthreads", "1",
                                   "--nworkers", "1", "--no-dashboard"], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        from dask.distributed import Client
        with Client(addr, timeout=60) as c:
            c.wait_for_workers(1, timeout=60)
        ext = tmp_path / "ext"
        assert cli.main(["sweep", str(study_file), "--scheduler", addr, "--out", str(ext), "-q"]) == 0
        loc = tmp_path / "loc"
        assert cli.main(["sweep", str(study_file), "--workers", "1", "--out", str(loc), "-q"]) == 0
        a, b = sweep.read_table(ext / sweep.RESULTS), sweep.read_table(loc / sweep.RESULTS)
        assert len(a) == 3 and strip(a) == strip(b)
        assert json.loads((ext / sweep.STUDY_JSON).read_text())["scheduler"] == addr
    finally:
        for p in (worker, sched):
            if p is not None:
                _stop(p)


@pytest.mark.slow
def test_ctrl_c_on_the_command_line_keeps_the_records_and_resume_finishes(tmp_path):
    """SIGINT to the whole process group, as a terminal's Ctrl-C: exit 130, one line, the
    finished records kept; --resume then solves the rest and exits 0."""
    import signal
    study_file = tmp_path / "s.toml"
    study_file.write_text('[study]\nname = "cc"\nseed = 2\n[perturb]\ndeg = 3.0\ncount = 40\n'
                          '[[axes]]\nfield = "solver"\nvalues = ["nlp", "iterative"]\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "snapopt", "sweep", str(study_file), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / sweep.STUDY_JSON).exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        time.sleep(1.5)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    n = 80                            # 40 draws x 2 solvers
    kept = sweep.read_table(out / sweep.RESULTS) if (out / sweep.RESULTS).exists() else []
    if proc.returncode == 0 or len(kept) == n:   # pragma: no cover - a fast machine finished first
        pytest.skip("the study finished before the signal")
    assert proc.returncode == 130, err
    lines = [l for l in err.strip().splitlines() if not l.startswith("sweep: ")]
    assert len(lines) == 1 and lines[0].startswith("interrupted (Ctrl-C): futures cancelled"), err
    kept = sweep.read_table(out / sweep.RESULTS)
    assert len(kept) < n and all(r["status"] != "error" for r in kept)
    assert not json.loads((out / sweep.STUDY_JSON).read_text())["complete"]
    done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"({n - len(kept)} solved now, {len(kept)} from an earlier run)" in done.stdout
    final = sweep.read_table(out / sweep.RESULTS)
    assert len({r["id"] for r in final}) == n
    assert strip([r for r in final if r["id"] in {k["id"] for k in kept}]) == strip(kept)
