"""`snapopt bench`: the quick run, its files, the family's counts, bad input."""
import csv
import dataclasses
import json
import math

import numpy as np
import pytest

import snapopt
from snapopt import bench
from snapopt.cli import main
from snapopt.solvers import registry
from support import stand_in


# The real default list: a backend that does not import must fail these tests, not vanish
# from them (the bench itself would turn it into failed rows and exit 0).
SOLVERS = list(bench.DEFAULT_SOLVERS)


def _no_nan(text):
    def bad(c):
        raise AssertionError(f"non-JSON constant {c} in bench.json")
    return json.loads(text, parse_constant=bad)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    code = main(["bench", "--quick", "--out", str(out), "--solvers", ",".join(SOLVERS), "-q"])
    rep = _no_nan((out / "bench.json").read_text())
    with open(out / "bench.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return code, out, rep, rows


def test_default_solvers_are_all_three():
    from snapopt.cli import build_parser
    assert build_parser().parse_args(["bench"]).solvers == "iterative,nlp,qp"
    assert SOLVERS == ["iterative", "nlp", "qp"]


@pytest.mark.parametrize("name", bench.DEFAULT_SOLVERS)
def test_every_default_backend_imports(name):
    assert callable(registry.get(name).solve)   # an ImportError fails here


@pytest.mark.slow
def test_quick_exits_0_and_writes_everything(quick, capsys):
    code, out, rep, rows = quick
    assert code == 0
    for name in ("bench.json", "bench.csv", "bench.md", "bench_scaling.png", "bench_family.png"):
        assert (out / name).stat().st_size > 0, name
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no staging or temp files left
    assert (out / "bench_scaling.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert rep["schema"] == "snapopt.bench/1"
    o = rep["options"]
    assert o["solvers"] == SOLVERS and o["quick"] and o["repeat"] == 1 and o["family"] == 3
    assert o["sample_times_s"] == [0.02, 0.01]
    for key in ("python", "numpy", "casadi", "ipopt", "osqp"):
        assert rep["versions"][key], key
    assert rep["machine"]["cpu"] and rep["machine"]["cores"] >= 1
    assert rep["date"][:2] == "20"


@pytest.mark.slow
def test_head_to_head_one_row_per_solver(quick):
    _, out, rep, rows = quick
    summ = rep["head_to_head"]["summary"]
    assert [r["solver"] for r in summ] == SOLVERS
    for r in summ:
        assert r["runs"] == 1
        assert r["status"] in snapopt.solution.STATUSES
        assert isinstance(r["feasible"], bool)
        # build and solve are separate numbers; a solved row has both
        if r["solve_median_s"] is not None:
            assert r["build_s"] is not None and r["build_s"] >= 0
            assert r["solve_min_s"] <= r["solve_median_s"] <= r["solve_max_s"]
    # every backend solved walk: a backend that crashed or failed to import would be a
    # "failed" row here
    assert all(r["feasible"] is True and r["status"] == "converged" for r in summ), summ
    it = next(r for r in summ if r["solver"] == "iterative")
    assert it["feasible"] and it["status"] == "converged"
    assert it["max_zmp_violation_m"] <= 1e-4 and it["rms_deviation_deg"] > 0
    # the raw runs: one warm-up and `repeat` timed solves per solver
    head = [r for r in rows if r["section"] == "head"]
    for s in SOLVERS:
        mine = [r for r in head if r["solver"] == s]
        assert [r["warmup"] for r in mine] == ["true", "false"]
    table = (out / "bench.md").read_text()
    for s in SOLVERS:
        assert f"| {s} |" in table


@pytest.mark.slow
def test_scaling_one_row_per_solver_and_size(quick):
    _, _, rep, rows = quick
    Ks = [50, 100]
    summ = rep["scaling"]["summary"]
    assert sorted((r["solver"], r["K"]) for r in summ) == sorted((s, k) for s in SOLVERS for k in Ks)
    csv_pairs = {(r["solver"], int(r["K"])) for r in rows if r["section"] == "scaling"}
    assert csv_pairs == {(s, k) for s in SOLVERS for k in Ks}
    for s in SOLVERS:
        assert len([r for r in rows if r["section"] == "scaling" and r["solver"] == s]) == 2 * 2
        f = rep["scaling"]["fits"][s]
        if all(r["solve_median_s"] for r in summ if r["solver"] == s):
            assert f["sizes"] == Ks and math.isfinite(f["p"])


@pytest.mark.slow
def test_family_counts_add_up(quick):
    _, _, rep, rows = quick
    fam = rep["family"]
    assert fam["n"] == 3 and len(fam["instances"]) == 3
    assert all(isinstance(i["warnings"], list) and len(i["snapshots_deg"]) >= 2 for i in fam["instances"])
    fam_rows = [r for r in rows if r["section"] == "family"]
    assert len(fam_rows) == 3 * len(SOLVERS)
    for r in fam["summary"]:
        mine = [x for x in fam_rows if x["solver"] == r["solver"]]
        assert r["successes"] + r["failures"] == r["n"] == len(mine) == 3
        assert r["successes"] == sum(x["feasible"] == "true" for x in mine)
        assert sum(r["statuses"].values()) == 3
        assert r["success_rate"] == pytest.approx(r["successes"] / 3)
        assert r["objective_vs_nlp_n"] is not None   # nlp is among the solvers


def test_family_is_seeded_and_clipped():
    p = snapopt.Problem("paper", "walk")
    a, ia, ra = bench.perturbed_family(p, 4, 5.0, 7)
    b, ib, rb = bench.perturbed_family(p, 4, 5.0, 7)
    c, _, _ = bench.perturbed_family(p, 4, 5.0, 8)
    assert ia == ib and ra == rb
    assert all(np.array_equal(x.q_ref, y.q_ref) for x, y in zip(a, b))
    assert not np.array_equal(a[0].q_ref, c[0].q_ref)
    base = {j: math.degrees(v) for j, v in p.motion.snapshots[1].angles.items()}
    lim = np.degrees(p.limits)
    for inst in ia:
        for snap in inst["snapshots_deg"]:
            assert set(snap["angles"]) == set(base)   # ankle_sw stays left out (its sole flat)
            for j, (lo, hi) in zip(p.joints, lim):
                assert j not in snap["angles"] or lo <= snap["angles"][j] <= hi
        mid = inst["snapshots_deg"][1]["angles"]
        assert max(abs(mid[j] - base[j]) for j in base) <= 5.0 + 1e-9
    # every valid draw is used; the rejected ones are recorded with their reason
    assert [i["draw"] for i in ia] == sorted(set(range(len(ia) + len(ra))) - {r["draw"] for r in ra})


def test_fit_exponent():
    K = np.array([50, 100, 200, 400])
    f = bench.fit_exponent(list(zip(K, 3e-5 * K**1.5)))
    assert f["p"] == pytest.approx(1.5) and f["sizes"] == list(K)
    assert bench.fit_exponent([(100, 0.01)])["p"] is None
    assert bench.fit_exponent([(50, None), (100, 0.01)])["p"] is None


@pytest.mark.slow
def test_a_crashing_solve_is_a_failed_row(tmp_path, monkeypatch, capsys):
    calls = []

    def boom(problem, options, callbacks):
        calls.append(problem.K)
        if len(calls) % 2 == 0:
            raise RuntimeError("went wrong\nsecond line")
        return registry.get("iterative").solve(problem, dataclasses.replace(options, max_iter=0), callbacks)

    stand_in(monkeypatch, "boom", boom)
    code = main(["bench", "--solvers", "iterative,boom", "--repeat", "2", "--sample-times", "0.02",
                 "--family", "2", "--out", str(tmp_path), "-q"])
    assert code == 0
    rep = _no_nan((tmp_path / "bench.json").read_text())
    runs = [r for r in rep["head_to_head"]["runs"] + rep["scaling"]["runs"] + rep["family"]["runs"]
            if r["solver"] == "boom"]
    assert len(runs) == 3 + 3 + 2 == len(calls)  # nothing dropped
    failed = [r for r in runs if r["message"].startswith("RuntimeError")]
    assert failed and all(r["status"] == "failed" and r["feasible"] is False for r in failed)
    assert all(r["message"] == "RuntimeError: went wrong" for r in failed)
    fam = next(r for r in rep["family"]["summary"] if r["solver"] == "boom")
    assert fam["successes"] + fam["failures"] == 2 and fam["statuses"].get("failed", 0) >= 1
    out = capsys.readouterr().out
    assert "| boom |" in out and "failed" in out


def test_unknown_solver_is_exit_2_with_one_line(tmp_path, capsys):
    code = main(["bench", "--solvers", "iterative,nope", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "nope" in err and "available" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv, word", [
    (["--sample-times", "0.01,abc"], "--sample-times"),
    (["--sample-times", "0.01,-0.02"], "--sample-times"),
    (["--sample-times", "0.01,0.01"], "--sample-times"),
    (["--sample-times", ""], "--sample-times"),
    (["--sample-times", "5"], "--sample-times"),
    (["--family", "-1"], "--family"),
    (["--family", "two"], "--family"),
    (["--perturb", "-3"], "--perturb"),
    (["--repeat", "0"], "--repeat"),
    (["--solvers", "iterative,iterative"], "--solvers"),
    (["--ipopt-option", "tol=1e-8", "--solvers", "iterative"], "--ipopt-option"),
])
def test_bad_values_are_exit_2(tmp_path, capsys, argv, word):
    code = main(["bench", *argv, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and word in err
    assert not (tmp_path / "o").exists()


TIMING = {"wall_s", "solve_s", "build_s", "reported_solve_s"}


@pytest.mark.slow
def test_family_on_dask_gives_the_rows_of_the_in_process_run():
    """The robustness family through the sweep engine (a LocalCluster of 2 workers) gives the
    same rows as one process, timing apart, in instance order."""
    cfg = dict(solvers=("iterative", "nlp"), quick=True, family=4, sample_times=(0.02,), warn=False)
    here = bench.run(bench.BenchConfig(**cfg))
    there = bench.run(bench.BenchConfig(**cfg, workers=2))

    def rows(rep):
        return [{k: v for k, v in r.items() if k not in TIMING} for r in rep["family"]["runs"]]
    assert rows(there) == rows(here) and len(rows(here)) == 8
    assert [r["instance"] for r in there["family"]["runs"]] == [0, 1, 2, 3] * 2


def test_family_workers_and_scheduler_are_checked():
    with pytest.raises(snapopt.InputError, match="--workers: must be an integer >= 1"):
        bench.run(bench.BenchConfig(quick=True, workers=0))
    with pytest.raises(snapopt.InputError, match="an external --scheduler has its own workers"):
        bench.run(bench.BenchConfig(quick=True, workers=2, scheduler="tcp://127.0.0.1:1"))
