"""The snapopt command end to end in a temporary folder."""
import json
import subprocess
import sys

import pytest

from snapopt.cli import main

FILES = ["solution.json", "trajectory.csv", "zmp.png", "momentum.png", "convergence.png", "stick.png"]


@pytest.mark.slow
def test_solve_defaults_writes_all_files(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["solve", "--out", str(out)]) == 0
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    assert (out / "zmp.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    d = json.loads((out / "solution.json").read_text())
    assert d["schema"] == "snapopt.solution/2" and d["feasible"] is True and d["status"] == "converged"
    text = capsys.readouterr().out
    assert "converged" in text and "max ZMP violation" in text
    assert not list(out.glob("*.tmp*"))


@pytest.mark.slow
def test_plot_redraws_from_saved_solution(tmp_path):
    out = tmp_path / "run"
    assert main(["solve", "--out", str(out), "--no-plots", "-q"]) == 0
    assert not (out / "zmp.png").exists()
    assert main(["plot", str(out / "solution.json"), "--out", str(tmp_path / "figs")]) == 0
    for name in FILES[2:]:
        assert (tmp_path / "figs" / name).exists()


@pytest.mark.slow
def test_animate_writes_gif(tmp_path):
    out = tmp_path / "run"
    assert main(["solve", "--model", "kid", "--out", str(out), "--animate", "-q"]) == 0
    assert (out / "animation.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_paper_exact_flag_reported(tmp_path):
    """The raw update drifts the swing ankle 4.4 mm off its path: converged by the paper's
    two criteria, not feasible by the evaluator, exit 3."""
    code = main(["solve", "--paper-exact", "--out", str(tmp_path), "--no-plots", "-q"])
    d = json.loads((tmp_path / "solution.json").read_text())
    assert d["options"]["paper_exact"] is True and d["options"]["momentum_step"] == "smooth"
    assert d["status"] == "converged" and d["feasible"] is False and code == 3
    assert "swing ankle" in d["message"]


@pytest.mark.slow
def test_momentum_step_flag_runs_the_papers_step(tmp_path, capsys):
    code = main(["solve", "--momentum-step", "paper", "--out", str(tmp_path / "p"), "--no-plots", "-q"])
    d = json.loads((tmp_path / "p" / "solution.json").read_text())
    assert d["options"]["momentum_step"] == "paper"
    # measured: the paper's momentum step diverges on walk (README, "How it works")
    assert d["status"] == "failed" and "diverging" in d["message"] and code == 3
    assert main(["solve", "--momentum-step", "paper", "--solver", "nlp", "--out", str(tmp_path / "x")]) == 2
    assert "--momentum-step: applies to --solver iterative" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_verbose_iterative_prints_one_line_per_iteration(tmp_path, capsys):
    assert main(["solve", "-v", "--out", str(tmp_path), "--no-plots"]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("iterative ")]
    d = json.loads((tmp_path / "solution.json").read_text())
    assert len(lines) == d["iterations"] + 1 == len(d["history"])
    assert "max ZMP violation" in lines[0]


def test_option_for_wrong_solver_is_usage_error(tmp_path, capsys):
    assert main(["solve", "--paper-exact", "--solver", "qp", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--paper-exact" in err[0]
    assert not (tmp_path / "x").exists()


def test_list_names_bundled_files(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("paper", "kid", "walk", "kid_walk", "iterative", "nlp", "qp"):
        assert name in out


@pytest.mark.slow
def test_python_dash_m_entry_point(tmp_path):
    r = subprocess.run([sys.executable, "-m", "snapopt", "solve", "--no-plots", "-q", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "solution.json").exists()


@pytest.mark.slow
def test_rerun_removes_an_earlier_runs_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["solve", "--out", str(out), "-q"]) == 0
    assert (out / "stick.png").exists()
    assert main(["solve", "--out", str(out), "--no-plots"]) == 0
    assert not (out / "stick.png").exists() and (out / "solution.json").exists()
    assert "removed zmp.png" in capsys.readouterr().out


def test_step_flag_chooses_the_iterative_step(tmp_path, capsys):
    assert main(["solve", "--step", "mass", "--out", str(tmp_path / "m"), "--no-plots", "-q"]) == 0
    d = json.loads((tmp_path / "m" / "solution.json").read_text())
    assert d["options"]["step"] == "mass" and d["feasible"] is True
    assert main(["solve", "--out", str(tmp_path / "j"), "--no-plots", "-q"]) == 0
    j = json.loads((tmp_path / "j" / "solution.json").read_text())
    assert j["options"]["step"] == "joint"
    # the joint-space step lands closer to the snapshots than the per-mass step
    assert j["metrics"]["objective"] < d["metrics"]["objective"]
    capsys.readouterr()
    assert main(["solve", "--step", "joint", "--momentum-step", "paper", "--out", str(tmp_path / "x")]) == 2
    assert "applies to step='mass'" in capsys.readouterr().err
    assert main(["solve", "--step", "joint", "--solver", "qp", "--out", str(tmp_path / "y")]) == 2
    assert "--step: applies to --solver iterative" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
