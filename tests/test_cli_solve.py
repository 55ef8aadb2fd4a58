"""The snapopt command end to end in a temporary folder."""
import json
import subprocess
import sys


from snapopt.cli import main

FILES = ["solution.json", "trajectory.csv", "zmp.png", "momentum.png", "convergence.png", "stick.png"]


def test_solve_defaults_writes_all_files(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["solve", "--out", str(out)]) == 0
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    assert (out / "zmp.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    d = json.loads((out / "solution.json").read_text())
    assert d["schema"] == "snapopt.solution/1" and d["feasible"] is True and d["status"] == "converged"
    text = capsys.readouterr().out
    assert "converged" in text and "max ZMP violation" in text
    assert not list(out.glob("*.tmp*"))


def test_plot_redraws_from_saved_solution(tmp_path):
    out = tmp_path / "run"
    assert main(["solve", "--out", str(out), "--no-plots", "-q"]) == 0
    assert not (out / "zmp.png").exists()
    assert main(["plot", str(out / "solution.json"), "--out", str(tmp_path / "figs")]) == 0
    for name in FILES[2:]:
        assert (tmp_path / "figs" / name).exists()


def test_animate_writes_gif(tmp_path):
    out = tmp_path / "run"
    assert main(["solve", "--model", "kid", "--out", str(out), "--animate", "-q"]) == 0
    assert (out / "animation.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_paper_exact_flag_reported(tmp_path):
    code = main(["solve", "--paper-exact", "--out", str(tmp_path), "--no-plots", "-q"])
    d = json.loads((tmp_path / "solution.json").read_text())
    assert d["options"]["paper_exact"] is True
    assert code == (0 if d["feasible"] else 3)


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


def test_python_dash_m_entry_point(tmp_path):
    r = subprocess.run([sys.executable, "-m", "snapopt", "solve", "--no-plots", "-q", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "solution.json").exists()


def test_rerun_removes_an_earlier_runs_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["solve", "--out", str(out), "-q"]) == 0
    assert (out / "stick.png").exists()
    assert main(["solve", "--out", str(out), "--no-plots"]) == 0
    assert not (out / "stick.png").exists() and (out / "solution.json").exists()
    assert "removed zmp.png" in capsys.readouterr().out
