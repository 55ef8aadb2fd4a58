"""bench's speed sections (benchspeed.py): the NLP warm re-solve and --scaling-to."""
import json

import pytest

import snapopt
from snapopt import benchspeed
from support import run_cli


@pytest.mark.slow
def test_warm_resolve_solves_each_instance_cold_and_warm():
    p = snapopt.Problem("paper", "walk", sample_time=0.02)
    rows = benchspeed.warm_resolve(p, 2, seed=0, degs=(0.5,))
    (r,) = rows
    assert r["perturb_deg"] == 0.5 and r["n"] == 2
    assert len(r["cold_iterations"]) == len(r["warm_iterations"]) == 2
    assert r["cold_feasible"] == r["warm_feasible"] == 2
    assert 0 < r["warm_min_s"] <= r["warm_median_s"]
    text = benchspeed.markdown(rows, None)
    assert "| ±0.5° | 2 |" in text


@pytest.mark.slow
def test_scaling_to_one_process_per_size_with_peak_memory():
    s = benchspeed.scaling_to(150, ["nlp"], "paper", "walk")
    assert s["sizes"] == [100, 150]
    assert [r["K"] for r in s["runs"]] == [100, 150]
    for r in s["runs"]:
        assert r["status"] == "converged" and r["feasible"] and r["peak_mb"] > 10 and r["solve_s"] > 0
    assert s["fits"]["nlp"]["p"] is not None
    assert "| nlp | 150 | converged |" in benchspeed.markdown(None, s)


@pytest.mark.slow
def test_bench_speed_options_checked(tmp_path):
    r = run_cli("bench", "--quick", "--scaling-to", "1", "--out", str(tmp_path / "b"))
    assert r.returncode == 2 and "--scaling-to: must be a K >= 2" in r.stderr
    r = run_cli("bench", "--quick", "--warm-resolve", "-1", "--out", str(tmp_path / "b"))
    assert r.returncode == 2 and "--warm-resolve" in r.stderr
    assert not (tmp_path / "b").exists()
