"""Bad input: one test per case, asserting on the message; the CLI over tests/data/bad/.

Every broken file in tests/data/bad/ must appear in CASES (and the other way round). A
case's message must name the file, the field and the problem, and the library raises
snapopt.InputError with the very message the CLI prints after "error: ".

``python tests/test_errors.py`` rewrites the table of docs/errors.md from the real messages.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import snapopt
from snapopt import InputError
from snapopt.cli import main
from snapopt.errors import Problems, did_you_mean
from snapopt.model import model_from_dict
from snapopt.motion import motion_from_dict

ROOT = Path(__file__).resolve().parents[1]
BAD = ROOT / "tests" / "data" / "bad"
DOC = ROOT / "docs" / "errors.md"
DATA = Path(snapopt.__file__).parent / "data"

# file -> (field named in the message, words the message must contain)
CASES = {
    # TOML that does not parse: the parser's line number
    "model_toml_syntax.toml": ("", ["TOML syntax error", "line 23"]),
    "motion_toml_syntax.toml": ("", ["TOML syntax error", "line 24"]),
    # a missing required field
    "model_missing_field.toml": ("links[1].length", ["missing required field"]),
    "model_missing_foot.toml": ("foot", ["missing required table", "heel and toe"]),
    "motion_missing_duration.toml": ("duration", ["missing required field"]),
    # a field of the wrong type
    "model_wrong_type_length.toml": ("links[2].length", ["expected a number", "string", "'0.4032'"]),
    "model_wrong_type_limits.toml": ("links[2].limits", ["expected [lo, hi]", "string 'wide'"]),
    "model_wrong_type_foot.toml": ("foot", ["expected a table", "float 0.21"]),
    "model_wrong_type_name.toml": ("masses[0].name", ["expected a string", "integer 1"]),
    "model_wrong_type_H.toml": ("H", ["expected a number", "boolean true"]),
    "motion_wrong_type_t.toml": ("snapshots[1].t", ["expected a number", "string '0.5'"]),
    "motion_wrong_type_angle.toml": ("snapshots[1].angles.hip_st", ["expected a number", "array"]),
    "motion_wrong_type_snapshots.toml": ("snapshots", ["expected an array of tables", "[[snapshots]]", "got table"]),
    # an unknown key, with "did you mean"
    "model_unknown_key.toml": ("links[2].lenght", ["unknown key", "did you mean 'length'?"]),
    "model_unknown_key_top.toml": ("swing_ancle", ["unknown key", "did you mean 'swing_ankle'?"]),
    "motion_unknown_key.toml": ("sample_tme", ["unknown key", "did you mean 'sample_time'?"]),
    "motion_bad_interpolation.toml": ("interpolation", ["must be one of cubic, pchip, linear", "did you mean 'cubic'?"]),
    # NaN or infinite numbers (TOML has nan and inf literals)
    "model_nan_length.toml": ("links[2].length", ["must be a finite number", "nan"]),
    "model_inf_mass.toml": ("masses[1].mass", ["must be a finite number", "inf"]),
    "model_nan_limit.toml": ("links[2].limits[1]", ["must be a finite number", "nan"]),
    "motion_nan_angle.toml": ("snapshots[1].angles.hip_st", ["must be a finite number", "nan"]),
    "motion_inf_duration.toml": ("duration", ["must be a finite number", "inf"]),
    # a zero or negative length or mass
    "model_zero_length.toml": ("links[2].length", ["must be > 0", "got 0"]),
    "model_negative_length.toml": ("links[2].length", ["must be > 0", "got -0.4032"]),
    "model_zero_mass.toml": ("masses[1].mass", ["must be > 0", "got 0"]),
    "model_negative_mass.toml": ("masses[1].mass", ["must be > 0", "got -18.28"]),
    "model_negative_H.toml": ("H", ["must be > 0", "got -1.4"]),
    "model_no_masses.toml": ("masses", ["need at least one point mass"]),
    "model_no_joints.toml": ("links", ["no link has a joint: nothing to adapt"]),
    # duplicate link, joint or mass names
    "model_duplicate_link.toml": ("links[3].name", ["duplicate link name 'trunk'"]),
    "model_duplicate_joint.toml": ("links[9].joint", ["duplicate joint name 'elbow_1'"]),
    "model_duplicate_mass.toml": ("masses[4].name", ["duplicate mass name 'uarm_1'"]),
    # a parent that is not defined, or a cycle (distinct messages), or listed too late
    "model_undefined_parent.toml": ("links[6].parent", ["undefined parent 'trunc'", "did you mean 'trunk'?"]),
    "model_cycle.toml": ("links[6].parent", ["cycle in the link tree", "uarm_1 -> farm_1 -> uarm_1"]),
    "model_parent_listed_after.toml": ("links[5].parent", ["parent 'uarm_1' is listed after this link"]),
    "model_two_roots.toml": ("links", ["exactly one link must have parent = \"ground\"", "found 2"]),
    # a mass on a link that does not exist; at / attach outside the allowed range
    "model_mass_on_undefined_link.toml": ("masses[1].link", ["undefined link 'trunks'", "did you mean 'trunk'?"]),
    "model_at_out_of_range.toml": ("masses[1].at", ["must lie in [0, 1]", "got 1.5"]),
    "model_attach_out_of_range.toml": ("links[4].attach", ["must lie in [0, 1]", "got -0.2"]),
    # a swing-ankle link that is not defined
    "model_undefined_swing_ankle.toml": ("swing_ankle", ["undefined link 'shin_sw'", "did you mean 'shank_sw'?"]),
    # joint limits with lo > hi; foot with heel + toe <= 0
    "model_limits_lo_gt_hi.toml": ("links[1].limits", ["lo > hi", "0 > -120"]),
    "model_foot_no_length.toml": ("foot", ["heel + toe must be > 0", "= -0.07"]),
    # snapshots
    "motion_unknown_joint.toml": ("snapshots[1].angles.knee_sv", ["unknown joint", "did you mean 'knee_sw'?"]),
    "motion_missing_joint.toml": ("snapshots[1].angles", ["missing joint elbow_2"]),
    "motion_one_snapshot.toml": ("snapshots", ["need at least 2 snapshots", "got 1"]),
    "motion_times_not_increasing.toml": ("snapshots[1].t", ["strictly increasing"]),
    "motion_time_outside_duration.toml": ("snapshots[2].t", ["1.5 s lies outside [0, duration = 1 s]"]),
    "motion_last_time_not_duration.toml": ("snapshots", ["the last at t = duration", "0.9 s"]),
    "motion_angle_outside_limits.toml": ("snapshots[1].angles.knee_st", ["10 deg is outside the joint limits [-120, 0]"]),
    # sample_time <= 0 or larger than the duration
    "motion_sample_time_zero.toml": ("sample_time", ["must be > 0", "got 0"]),
    "motion_sample_time_negative.toml": ("sample_time", ["must be > 0", "got -0.01"]),
    "motion_sample_time_too_large.toml": ("sample_time", ["2 s is larger than the duration 1 s"]),
    "motion_sample_time_too_coarse.toml": ("sample_time", ["0.8 s gives fewer than 2 intervals", "at most 0.5 s"]),
    # a normalised band with V <= 0, a band <= 0
    "motion_band_needs_V.toml": ("V", ["normalised band needs a walking speed V > 0", "band_absolute"]),
    "motion_negative_V.toml": ("V", ["must be >= 0", "got -0.27"]),
    "motion_band_zero.toml": ("band", ["must be > 0", "got 0"]),
    "motion_band_negative.toml": ("band", ["must be > 0", "got -0.02"]),
    "motion_band_absolute_zero.toml": ("band_absolute", ["must be > 0", "got 0"]),
    "motion_band_and_band_absolute.toml": ("band", ["either band", "or band_absolute", "not both"]),
    # contact lists of a walk (supports.py)
    "motion_contacts_overlap.toml": ("contacts[2]", ["overlaps contacts[1]", "foot 'left'"]),
    "motion_contacts_no_foot_down.toml": ("contacts", ["no foot is on the ground from 1.4 s to 1.5 s"]),
    "motion_contacts_footprint_moves.toml": ("contacts[2].x", ["moves during its contact", "foot 'left'"]),
    "motion_contacts_step_too_long.toml": ("contacts[2].x", ["longer than the legs reach", "1.6 m"]),
}


def bad_files():
    return sorted(p.name for p in BAD.glob("*.toml"))


def role(name: str) -> str:
    return "--model" if name.startswith("model_") else "--motion"


def library_call(path: Path):
    """What research code does with the file; raises the InputError."""
    if path.name.startswith("model_"):
        return snapopt.Problem(snapopt.load_model(path), "walk")
    return snapopt.Problem("paper", snapopt.load_motion(path))


def cli(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def assert_message(msg: str, path, field: str, words):
    assert msg.startswith(f"{path}: "), msg
    if field:
        assert f": {field}: " in msg, (field, msg)
    for w in words:
        assert w in msg, (w, msg)
    assert "\n" not in msg
    assert "Traceback" not in msg


def test_every_bad_file_has_a_case():
    assert bad_files() == sorted(CASES), "add the new file to CASES (or remove the stale case)"


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_message(name):
    """One test per case: the library raises InputError naming the file, the field, the problem."""
    field, words = CASES[name]
    path = BAD / name
    with pytest.raises(InputError) as e:
        library_call(path)
    assert_message(str(e.value), path, field, words)
    assert e.value.problems and all(p.startswith(f"{path}: ") for p in e.value.problems)


@pytest.mark.parametrize("name", bad_files())
def test_cli_over_bad_files(name, tmp_path, capsys):
    """exit 2, exactly one line on stderr naming the file, and --out not created."""
    path = BAD / name
    out = tmp_path / "out"
    code, stdout, err = cli(["solve", role(name), path, "--out", out], capsys)
    assert code == 2
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"error: {path}: ")
    assert not out.exists()
    # the library carries the very same message
    with pytest.raises(InputError) as e:
        library_call(path)
    assert lines[0] == f"error: {e.value}"
    # `snapopt check` reports it too, every line naming the file
    code, stdout, err = cli(["check", path], capsys)
    assert code == 2
    assert err.splitlines() and all(l.startswith(f"error: {path}: ") for l in err.splitlines())
    assert err.splitlines()[0] == f"error: {e.value.problems[0]}"


@pytest.mark.slow
def test_cli_bad_file_in_a_subprocess(tmp_path):
    """The real command: no traceback, one line, exit 2."""
    path = BAD / "model_cycle.toml"
    r = subprocess.run([sys.executable, "-m", "snapopt", "solve", "--model", str(path), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and str(path) in r.stderr and "cycle" in r.stderr
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------- more than one problem

def _paper_text():
    return (DATA / "models" / "paper.toml").read_text()


def test_check_reports_every_problem_in_a_model(tmp_path, capsys):
    text = _paper_text().replace("length = 0.4032", "length = -1").replace(
        'swing_ankle = "shank_sw"', 'swing_ankle = "shin"').replace("mass = 18.28", "mass = nan").replace(
        "limits = [-120, 0]", "limits = [0, -120]").replace("heel = 0.07", "heal = 0.07")
    path = tmp_path / "many.toml"
    path.write_text(text)
    code, _, err = cli(["check", path], capsys)
    assert code == 2
    lines = err.splitlines()
    for field in ("foot.heal", "foot.heel", "links[1].limits", "links[2].length", "masses[1].mass", "swing_ankle"):
        assert any(f"{path}: {field}: " in l for l in lines), (field, lines)
    assert len(lines) == 6
    with pytest.raises(InputError) as e:
        snapopt.load_model(path)
    assert e.value.problems == [l[len("error: "):] for l in lines]
    assert str(e.value).endswith("(and 5 more problems)")
    # solve prints one line only
    code, _, err = cli(["solve", "--model", path, "--out", tmp_path / "o"], capsys)
    assert code == 2 and len(err.splitlines()) == 1 and not (tmp_path / "o").exists()


def test_check_reports_file_and_joint_problems_of_a_motion(tmp_path, capsys):
    text = (DATA / "motions" / "walk.toml").read_text().replace("band = 0.02 ", "band = -1 ").replace(
        "knee_sw = 52.95", "knee_sv = 52.95").replace("hip_st = 14.26", "hip_st = 170")
    path = tmp_path / "m.toml"
    path.write_text(text)
    code, _, err = cli(["check", path], capsys)
    assert code == 2
    joined = err
    assert "band: must be > 0" in joined
    assert "snapshots[1].angles.knee_sv: unknown joint" in joined
    assert "snapshots[1].angles: missing joint knee_sw" in joined
    assert "snapshots[0].angles.hip_st: 170 deg is outside the joint limits" in joined
    assert len(err.splitlines()) == 4


def test_cycle_and_undefined_parent_are_told_apart():
    base = {"name": "t", "H": 1.0, "foot": {"heel": 0.1, "toe": 0.1}, "swing_ankle": "b",
            "masses": [{"name": "m", "link": "a", "mass": 1.0}]}
    cyc = dict(base, links=[{"name": "a", "parent": "ground", "joint": "ja", "length": 1.0},
                            {"name": "b", "parent": "c", "joint": "jb", "length": 1.0},
                            {"name": "c", "parent": "b", "joint": "jc", "length": 1.0}])
    undef = dict(base, links=[{"name": "a", "parent": "ground", "joint": "ja", "length": 1.0},
                              {"name": "b", "parent": "x", "joint": "jb", "length": 1.0}])
    own = dict(base, links=[{"name": "a", "parent": "ground", "joint": "ja", "length": 1.0},
                            {"name": "b", "parent": "b", "joint": "jb", "length": 1.0}])
    with pytest.raises(InputError) as e:
        model_from_dict(cyc, "cyc.toml")
    assert e.value.problems == ["cyc.toml: links[1].parent: cycle in the link tree: b -> c -> b "
                                "(every chain of parents must end at \"ground\")"]
    with pytest.raises(InputError) as e:
        model_from_dict(undef, "undef.toml")
    assert e.value.problems == ["undef.toml: links[1].parent: undefined parent 'x': no link has that name"]
    with pytest.raises(InputError, match=r"links\[1\]\.parent: cycle in the link tree: b -> b"):
        model_from_dict(own, "own.toml")


def test_library_dicts_raise_the_same_way():
    md = snapopt.load_model("paper").to_dict()
    md["links"][0]["length"] = float("inf")
    with pytest.raises(InputError, match=r"^<dict>: links\[0\]\.length: must be a finite number, got inf$"):
        model_from_dict(md)
    with pytest.raises(InputError, match="expected a table at top level, got array"):
        model_from_dict([1, 2], "x.toml")
    with pytest.raises(InputError, match="expected a table at top level"):
        motion_from_dict("walk", "y.toml")
    wd = snapopt.load_motion("walk").to_dict()
    wd["snapshots"][1]["angles"]["knee_st"] = 10.0
    with pytest.raises(InputError, match=r"snapshots\[1\]\.angles\.knee_st: 10 deg is outside"):
        snapopt.Problem("paper", motion_from_dict(wd, "w.toml"))
    # bundled files round-trip through their own validation
    for name in ("paper", "kid"):
        model_from_dict(snapopt.load_model(name).to_dict())
    for name in ("walk", "kid_walk"):
        motion_from_dict(snapopt.load_motion(name).to_dict())


def _leaves(o, path=""):
    """(field path as the messages write it, container, key) of every value in a parsed file."""
    if isinstance(o, dict):
        for k, v in o.items():
            p = f"{path}.{k}" if path else k
            yield p, o, k
            if isinstance(v, (dict, list)):
                yield from _leaves(v, p)
    elif isinstance(o, list):
        for i, v in enumerate(o):
            if isinstance(v, (dict, list)):
                yield from _leaves(v, f"{path}[{i}]")
            else:
                yield f"{path}[{i}]", o, i


def _kind(v):
    return "bool" if isinstance(v, bool) else "num" if isinstance(v, (int, float)) else type(v).__name__


WRONG = {"str": "text", "num": 1.5, "bool": True, "list": [1, 2], "dict": {"a": 1}}


@pytest.mark.parametrize("kind", ["model", "motion"])
def test_every_field_with_a_wrong_type_is_named(kind):
    """Every field of the bundled files, given each wrong type in turn: an InputError naming it."""
    import copy
    from snapopt.tomlio import read_toml
    path = DATA / ("models/paper.toml" if kind == "model" else "motions/walk.toml")
    data = read_toml(path)
    model = snapopt.load_model("paper")
    load = (lambda d: model_from_dict(d, "f.toml")) if kind == "model" else (
        lambda d: motion_from_dict(d, "f.toml", model=model))
    checked = 0
    for field, _, _ in list(_leaves(data)):
        for wrong_kind, wrong in WRONG.items():
            bad = copy.deepcopy(data)
            target = next((c, k) for f, c, k in _leaves(bad) if f == field)
            if _kind(target[0][target[1]]) == wrong_kind:
                continue
            if field == "snapshots" or field.endswith(".angles") and wrong_kind == "dict":
                continue   # a table of the right kind (the whole list; angles with a wrong joint)
            target[0][target[1]] = copy.deepcopy(wrong)
            with pytest.raises(InputError) as e:
                load(bad)
            named = field.split("[")[0] if field.endswith("]") and "limits" not in field else field
            assert any(p.startswith(f"f.toml: {named}") or f": {named}" in p for p in e.value.problems), \
                (field, wrong, e.value.problems)
            checked += 1
    assert checked > (200 if kind == "model" else 100)


def test_wrong_kind_of_file(capsys):
    walk = DATA / "motions" / "walk.toml"
    paper = DATA / "models" / "paper.toml"
    code, _, err = cli(["solve", "--model", walk, "--out", "/nonexistent/never"], capsys)
    assert code == 2 and f"{walk}: this looks like a motion file" in err
    code, _, err = cli(["solve", "--motion", paper, "--out", "/nonexistent/never"], capsys)
    assert code == 2 and f"{paper}: this looks like a model file" in err


def test_file_not_found_and_unknown_bundled_name(capsys, tmp_path):
    code, _, err = cli(["solve", "--model", tmp_path / "nope.toml", "--out", tmp_path / "o"], capsys)
    assert code == 2 and err == f"error: {tmp_path / 'nope.toml'}: file not found\n"
    code, _, err = cli(["solve", "--motion", "wlak", "--out", tmp_path / "o"], capsys)
    assert code == 2 and "wlak: no bundled motion of that name" in err and "did you mean 'walk'?" in err
    code, _, err = cli(["check", tmp_path], capsys)
    assert code == 2 and "is a folder" in err
    assert not (tmp_path / "o").exists()


def test_motion_model_field_that_does_not_exist(tmp_path, capsys):
    path = tmp_path / "m.toml"
    path.write_text((DATA / "motions" / "walk.toml").read_text().replace('model = "paper"', 'model = "papr"'))
    code, _, err = cli(["solve", "--motion", path, "--out", tmp_path / "o"], capsys)
    assert code == 2
    assert err.startswith(f"error: {path}: model: papr: no bundled model") and "did you mean 'paper'?" in err
    assert not (tmp_path / "o").exists()


def test_not_utf8(tmp_path):
    path = tmp_path / "latin.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(InputError, match=r"latin\.toml: cannot read file: not UTF-8"):
        snapopt.load_model(path)


# ---------------------------------------------------------------- swing ankle under the floor

def _crouch_motion(tmp_path) -> Path:
    """walk with the stance knee bent 40 deg and the swing leg straight: its ankle is in the floor."""
    text = (DATA / "motions" / "walk.toml").read_text()
    for old, new in [("knee_st = -8.98", "knee_st = -40"), ("hip_st = 2.83", "hip_st = 35"),
                     ("hip_sw = -24.67", "hip_sw = -35"), ("knee_sw = 52.95", "knee_sw = 0")]:
        text = text.replace(old, new)
    path = tmp_path / "crouch.toml"
    path.write_text(text)
    return path


def test_ankle_below_ground_is_a_warning(tmp_path, capsys):
    """Documented choice (docs/formats.md, docs/errors.md): a warning, one line, and the run goes on."""
    from snapopt.problem import GroundWarning
    path = _crouch_motion(tmp_path)
    with pytest.warns(GroundWarning, match=r"crouch\.toml: snapshots: the interpolated swing ankle goes below the ground"):
        p = snapopt.Problem("paper", path)
    assert len(p.warnings) == 1
    code, _, err = cli(["solve", "--motion", path, "--out", tmp_path / "o", "--no-plots", "--max-iter", "3"], capsys)
    assert code in (0, 3)
    assert err.splitlines() == [f"warning: {p.warnings[0]}"]
    import json
    saved = json.loads((tmp_path / "o" / "solution.json").read_text())
    assert saved["warnings"] == p.warnings
    code, out, err = cli(["check", path], capsys)
    assert code == 0 and err.splitlines() == [f"warning: {p.warnings[0]}"] and "valid for model 'paper'" in out


# ---------------------------------------------------------------- command-line input

def test_unknown_solver(capsys, tmp_path):
    code, _, err = cli(["solve", "--solver", "iteratve", "--out", tmp_path / "o"], capsys)
    assert code == 2 and len(err.splitlines()) == 1
    assert "solver: unknown solver 'iteratve'" in err and "iterative" in err and "did you mean 'iterative'?" in err
    assert not (tmp_path / "o").exists()
    with pytest.raises(InputError, match="unknown solver 'nope'"):
        snapopt.solve(snapopt.Problem("paper", "walk"), solver="nope")


def test_unknown_option_library():
    p = snapopt.Problem("paper", "walk")
    with pytest.raises(InputError, match=r"iterative: unknown option\(s\) alpah"):
        snapopt.solve(p, alpah=0.5)


def test_option_for_another_solver(capsys, tmp_path):
    code, _, err = cli(["solve", "--warm-start", "iterative", "--out", tmp_path / "o"], capsys)
    assert code == 2 and err == "error: --warm-start: applies to --solver nlp, not 'iterative'\n"
    code, _, err = cli(["solve", "--max-iter", "-3", "--out", tmp_path / "o"], capsys)
    assert code == 2 and "--max-iter: must be >= 0" in err
    code, _, err = cli(["solve", "--max-iter", "many", "--out", tmp_path / "o"], capsys)
    assert code == 2 and "--max-iter: invalid int value: 'many'" in err and len(err.splitlines()) == 1
    code, _, err = cli(["solve", "--frobnicate", "--out", tmp_path / "o"], capsys)
    assert code == 2 and "unrecognized arguments: --frobnicate" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("value, words", [("0", "must be a finite number > 0"), ("-0.01", "must be a finite number > 0"),
                                          ("nan", "must be a finite number > 0"), ("2", "larger than the duration 1 s"),
                                          ("0.9", "fewer than 2 intervals over the duration 1 s"),
                                          ("1e-9", "at most 100000 are allowed")])
def test_sample_time_flag(value, words, capsys, tmp_path):
    code, _, err = cli(["solve", "--sample-time", value, "--out", tmp_path / "o"], capsys)
    assert code == 2 and err.startswith("error: --sample-time: ") and words in err
    assert not (tmp_path / "o").exists()


def test_sample_time_library():
    with pytest.raises(InputError, match="sample_time"):
        snapopt.Problem("paper", "walk", sample_time=-1)
    with pytest.raises(InputError, match="fewer than 2 intervals"):
        snapopt.Problem("paper", "walk", sample_time=0.9)


def test_sample_time_that_does_not_divide_the_duration_warns(capsys, tmp_path):
    from snapopt.problem import SampleTimeWarning
    with pytest.warns(SampleTimeWarning, match=r"0.015 s does not divide the duration 1 s .*using 0.0149254 s \(K = 67\)"):
        p = snapopt.Problem("paper", "walk", sample_time=0.015)
    assert p.K == 67 and p.dt == pytest.approx(1 / 67) and len(p.warnings) == 1
    assert np.allclose(np.diff(p.t), p.dt)
    code, _, err = cli(["solve", "--sample-time", "0.015", "--out", tmp_path / "o", "--no-plots"], capsys)
    # named as the user wrote it: the flag on the command line, the keyword in the library
    assert code == 0 and err.count("warning: --sample-time: 0.015 s does not divide") == 1
    assert "warning: sample_time:" not in err
    assert p.warnings[0].startswith("sample_time: 0.015 s")
    d = json.loads((tmp_path / "o" / "solution.json").read_text())
    assert d["sample_time"] == pytest.approx(1 / 67) and "K = 67" in d["warnings"][0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # a sample time that divides: no warning
        snapopt.Problem("paper", "walk", sample_time=0.02)


def test_out_is_a_file(capsys, tmp_path):
    f = tmp_path / "file"
    f.write_text("keep")
    code, _, err = cli(["solve", "--out", f], capsys)
    assert code == 2 and err == f"error: --out {f}: exists and is a file, not a folder\n"
    code, _, err = cli(["solve", "--out", f / "sub"], capsys)
    assert code == 2 and err.startswith(f"error: --out {f / 'sub'}: cannot write there: ")
    assert f.read_text() == "keep"


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root can write anywhere")
def test_out_is_read_only(capsys, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        code, _, err = cli(["solve", "--out", ro / "x"], capsys)
        assert code == 2 and "cannot write there: Permission denied" in err
    finally:
        ro.chmod(0o700)


def test_out_unwritable_even_as_root(capsys, tmp_path, monkeypatch):
    """The writability probe itself failing (as on a read-only file system) is reported, not raised."""
    import tempfile as _tf

    def refuse(*a, **k):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(_tf, "TemporaryFile", refuse)
    code, _, err = cli(["solve", "--out", tmp_path / "o"], capsys)
    assert code == 2 and err == f"error: --out {tmp_path / 'o'}: cannot write there: Permission denied\n"


# ---------------------------------------------------------------- the collector itself

def test_problems_collector_goes_on():
    pr = Problems("f.toml")
    t = {"a": "x", "b": float("nan"), "c": True, "d": 10**400, "e": -1.0}
    assert pr.number(t, "a", "s") is None
    assert pr.number(t, "b", "s") is None
    assert pr.number(t, "c", "s") is None
    assert pr.number(t, "d", "s") is None
    assert pr.number(t, "e", "s", positive=True) is None
    assert pr.number(t, "z", "s", required=False, default=3.0) == 3.0
    assert pr.number(t, "z", "s") is None
    assert len(pr.items) == 6
    assert pr.items[0] == "f.toml: s.a: expected a number, got string 'x'"
    assert pr.items[3] == "f.toml: s.d: number too large: 1000000000000000000000000000000000000..."
    assert pr.items[5] == "f.toml: s.z: missing required field"


def test_input_error_is_one_line():
    e = InputError("a.toml: x: bad\nsecond line")
    assert str(e) == "a.toml: x: bad second line"
    assert isinstance(e, ValueError)
    assert snapopt.InputError is InputError


def test_did_you_mean():
    assert did_you_mean("lenght", ["length", "mass"]) == " (did you mean 'length'?)"
    assert did_you_mean("zzz", ["length"]) == ""
    assert did_you_mean("H", ["h"]) == " (did you mean 'h'?)"


# ---------------------------------------------------------------- docs/errors.md

def real_messages() -> list[tuple[str, str]]:
    """(case, message) for every bad file and for the command-line cases, run from the repo root."""
    import contextlib
    import io
    rows = []
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        def run(argv):
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                code = main(argv)
            assert code == 2, argv
            return err.getvalue().strip()
        for name in [n for n in CASES if n in bad_files()]:
            path = f"tests/data/bad/{name}"
            first = (BAD / name).read_text(encoding="utf-8").splitlines()[0]
            what = first.removeprefix("# Broken on purpose: ").rstrip(".")
            rows.append((f"{what} (`{name}`)", run(["solve", role(name), path, "--out", "/nonexistent/never"])))
        walk = "src/snapopt/data/motions/walk.toml"
        rows += [
            ("file not found: `--model nope.toml`", run(["solve", "--model", "nope.toml", "--out", "/nonexistent/x"])),
            ("unknown bundled name: `--motion wlak`", run(["solve", "--motion", "wlak", "--out", "/nonexistent/x"])),
            (f"a motion given as the model: `--model {walk}`", run(["solve", "--model", walk, "--out", "/nonexistent/x"])),
            ("unknown solver: `--solver iteratve`", run(["solve", "--solver", "iteratve", "--out", "/nonexistent/x"])),
            ("option for another solver: `--warm-start iterative`", run(["solve", "--warm-start", "iterative", "--out", "/nonexistent/x"])),
            ("unknown option: `--frobnicate`", run(["solve", "--frobnicate"])),
            ("`--max-iter -3`", run(["solve", "--max-iter", "-3", "--out", "/nonexistent/x"])),
            ("`--sample-time 0`", run(["solve", "--sample-time", "0", "--out", "/nonexistent/x"])),
            ("`--sample-time 2` (longer than the motion)", run(["solve", "--sample-time", "2", "--out", "/nonexistent/x"])),
            ("`--out` is an existing file: `--out pyproject.toml`", run(["solve", "--out", "pyproject.toml"])),
            ("`--out` under a file: `--out pyproject.toml/sub`", run(["solve", "--out", "pyproject.toml/sub"])),
            ("online flag without `--online`: `--window 0.5`", run(["solve", "--window", "0.5", "--out", "/nonexistent/x"])),
            ("`--online --commit 0.6` (not shorter than the window)", run(["solve", "--online", "--commit", "0.6", "--out", "/nonexistent/x"])),
            ("`--online --perturb 0.5:hipp:2` (unknown joint)", run(["solve", "--online", "--perturb", "0.5:hipp:2", "--out", "/nonexistent/x"])),
            ("`--online --perturb 0.5:hip_st` (no degrees)", run(["solve", "--online", "--perturb", "0.5:hip_st", "--out", "/nonexistent/x"])),
        ]
        biped = "tests/data/urdf/planar_biped.urdf"
        imp = ["import-urdf", biped, "--out", "/nonexistent/m.toml"]
        rows += [
            (f"import-urdf with a sole frame the URDF lacks (the Talos default on `{biped}`)", run(imp)),
            ("import-urdf with both soles on one foot", run(imp + ["--stance-sole", "l_sole", "--swing-sole", "l_sole"])),
            ("import-urdf whose axes leave no joint about the sagittal normal: `--forward +y`",
             run(imp + ["--stance-sole", "l_sole", "--swing-sole", "r_sole", "--forward", "+y"])),
            ("import-urdf with `--up +x --forward +x`", run(imp + ["--up", "+x"])),
            ("check --against with a model that was not imported",
             run(["check", "src/snapopt/data/models/paper.toml", "--against", biped])),
        ]
    finally:
        os.chdir(cwd)
    return rows


def render_table() -> str:
    lines = ["| case | exact message (stderr, exit 2) |", "| --- | --- |"]
    for case, msg in real_messages():
        lines.append(f"| {case} | `{msg.replace('|', '&#124;')}` |")
    return "\n".join(lines) + "\n"


BEGIN, END = "<!-- begin generated table -->\n", "<!-- end generated table -->\n"


def test_docs_table_is_current():
    """docs/errors.md holds exactly the messages the code prints (regenerate: python tests/test_errors.py)."""
    text = DOC.read_text(encoding="utf-8")
    assert BEGIN in text and END in text
    table = text.split(BEGIN, 1)[1].split(END, 1)[0]
    assert table == render_table(), "docs/errors.md is stale: run `python tests/test_errors.py`"


if __name__ == "__main__":
    text = DOC.read_text(encoding="utf-8")
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    DOC.write_text(head + BEGIN + render_table() + END + tail, encoding="utf-8")
    print(f"wrote {DOC}")


def test_a_motion_made_in_code_has_its_sample_time_checked_too():
    import dataclasses
    m = snapopt.load_motion("walk")
    with pytest.raises(InputError, match="walk.toml: sample_time: 0.8 s gives fewer than 2 intervals"):
        snapopt.Problem("paper", dataclasses.replace(m, sample_time=0.8))
    with pytest.raises(InputError, match="3 s is larger than the duration 1 s"):
        snapopt.Problem("paper", dataclasses.replace(m, sample_time=3.0))


@pytest.mark.slow
def test_bench_says_which_sample_time_it_used(tmp_path, capsys):
    code = main(["bench", "--quick", "--solvers", "iterative", "--family", "0", "--sample-times", "0.015,0.02",
                 "--out", str(tmp_path / "b")])
    assert code == 0
    err = capsys.readouterr().err
    assert err.count("warning: --sample-times: 0.015 s does not divide the duration 1 s") == 1
    d = json.loads((tmp_path / "b" / "bench.json").read_text())
    assert list(d["scaling"]["warnings"]) == ["67"]


@pytest.mark.parametrize("call, words", [
    (lambda: snapopt.Problem(snapopt.load_motion("walk"), snapopt.load_model("paper")), "are the model and the motion swapped?"),
    (lambda: snapopt.Problem("paper", "walk", sample_time="0.005"), "sample_time: expected a number of seconds, got '0.005'"),
    (lambda: snapopt.Problem("paper", "walk", sample_time=True), "sample_time: expected a number of seconds, got True"),
    (lambda: snapopt.solve(snapopt.Problem("paper", "walk"), zmp_margin=1.0), "zmp_margin must be less than half the foot"),
    (lambda: snapopt.solve(snapopt.Problem("paper", "walk"), diverge_window=0), "iterative: option diverge_window: expected an integer >= 1, got 0"),
    (lambda: snapopt.solve(snapopt.Problem("paper", "walk"), momentum_margin=1.5), "iterative: option momentum_margin: expected a finite number in [0, 1), got 1.5"),
])
def test_library_misuse_is_input_error(call, words):
    with pytest.raises(InputError) as e:
        call()
    assert words in str(e.value) and "\n" not in str(e.value)


def test_saving_onto_a_file_is_input_error(walk_iterative, tmp_path):
    f = tmp_path / "file.toml"
    f.write_text("keep")
    with pytest.raises(InputError, match="exists and is a file, not a folder"):
        walk_iterative.save(f)
    assert f.read_text() == "keep"


def test_check_follows_a_models_default_motion(tmp_path, capsys):
    src = (Path(snapopt.__file__).parent / "data" / "models" / "paper.toml").read_text()
    assert 'default_motion = "walk"' in src
    bad = tmp_path / "dm.toml"
    bad.write_text(src.replace('default_motion = "walk"', 'default_motion = "nope"'))
    code, _, err = cli(["check", bad], capsys)
    assert code == 2 and err.strip() == (f"error: {bad}: default_motion: nope: no bundled motion of that name "
                                         "(bundled: kid_walk, kid_walk3, talos_walk, walk, walk3)")
    offset = tmp_path / "offset.toml"     # a foot window ahead of the ankle: heel < 0
    offset.write_text(src.replace("heel = 0.07", "heel = -0.02"))
    code, out, _ = cli(["check", offset], capsys)
    assert code == 0 and "foot [0.02, 0.14] m" in out and "default motion 'walk' (checked)" in out


def test_plot_of_a_file_that_is_not_json(tmp_path, capsys):
    f = tmp_path / "walk.toml"
    f.write_text('name = "walk"\n')
    code, _, err = cli(["plot", f], capsys)
    assert code == 2 and err.startswith(f"error: {f}: not a solution.json: not JSON (")
