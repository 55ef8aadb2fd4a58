"""solution.json of a walk (snapopt.solution/2): a reader redoes the physics from the file alone.

ZMP and h_n from ``points`` and ``time``; the contacts from ``feet`` and ``supports``; the
posture from ``links`` against the model table in the same file. Nothing here calls snapopt's
kinematics.
"""
import csv
import json
import math

import numpy as np
import pytest

import snapopt
from support import check_recomputation


@pytest.fixture(scope="module")
def walk3_saved(tmp_path_factory):
    sol = snapopt.solve(snapopt.Problem("paper", "walk3"), solver="iterative")
    out = tmp_path_factory.mktemp("walk3")
    sol.save(out)
    snapopt.plot.report(sol, out)
    return sol, out, json.loads((out / "solution.json").read_text())


def test_zmp_and_momentum_from_points_and_time(walk3_saved):
    _, _, d = walk3_saved
    assert d["schema"] == "snapopt.solution/2" and d["feasible"] is True
    check_recomputation(d)


def test_contacts_from_feet_and_supports(walk3_saved):
    """Every foot on the ground (by ``supports``) has its ankle at the footprint within 1 mm
    and its sole flat within 1 mrad (by ``feet``); the ZMP bounds are the support region."""
    _, _, d = walk3_saved
    t = np.array(d["time"])
    feet = {f["name"]: f for f in d["feet"]}
    assert [s["foot"] for s in d["supports"]] == ["left", "right", "left", "right", "left"]
    lo, hi = np.array(d["zmp"]["lower"]), np.array(d["zmp"]["upper"])
    checked = 0
    for k, tk in enumerate(t):
        down = [s for s in d["supports"] if s["from"] - 1e-9 <= tk <= s["to"] + 1e-9]
        assert down, tk
        for s in down:
            f = feet[s["foot"]]
            assert math.hypot(f["x"][k] - s["x"], f["z"][k] - s["z"]) <= 1e-3, (tk, s)
            assert abs(f["pitch"][k]) <= 1e-3, (tk, s)
            checked += 1
        assert lo[k] == pytest.approx(min(s["x"] - feet[s["foot"]]["heel"] for s in down), abs=1e-12)
        assert hi[k] == pytest.approx(max(s["x"] + feet[s["foot"]]["toe"] for s in down), abs=1e-12)
    assert checked > len(t)   # double support was checked too
    assert set(d["stance"]) == {"left", "right"}


def test_posture_from_links(walk3_saved):
    """Links are rigid, connected as the model table says (attach points), their directions
    obey the angle rule with the file's q, and the feet sit at the ends the model names."""
    _, _, d = walk3_saved
    links = {l["name"]: l for l in d["model"]["links"]}
    L = d["links"]
    col = {n: i for i, n in enumerate(L["names"])}
    x0, z0, x1, z1 = (np.array(L[k]) for k in ("x0", "z0", "x1", "z1"))
    q = np.array(d["q"])
    jcol = {j: i for i, j in enumerate(d["joints"])}
    for name, l in links.items():
        i = col[name]
        np.testing.assert_allclose(np.hypot(x1[:, i] - x0[:, i], z1[:, i] - z0[:, i]), l["length"], atol=1e-12)
        if l["parent"] != "ground":
            p = col[l["parent"]]
            a = l["attach"]
            np.testing.assert_allclose(x0[:, i], x0[:, p] + a * (x1[:, p] - x0[:, p]), atol=1e-12)
            np.testing.assert_allclose(z0[:, i], z0[:, p] + a * (z1[:, p] - z0[:, p]), atol=1e-12)
            # direction = parent's + offset + joint angle
            phi = np.arctan2(x1[:, i] - x0[:, i], z1[:, i] - z0[:, i])
            phip = np.arctan2(x1[:, p] - x0[:, p], z1[:, p] - z0[:, p])
            rel = phip + math.radians(l["offset"]) + (q[:, jcol[l["joint"]]] if "joint" in l else 0.0)
            np.testing.assert_allclose(np.angle(np.exp(1j * (phi - rel))), 0.0, atol=1e-9)
    # the feet: ankle at the root link's proximal end / the other link's distal end
    for f in d["feet"]:
        i = col[f["link"]]
        root = links[f["link"]]["parent"] == "ground"
        ex, ez = (x0[:, i], z0[:, i]) if root else (x1[:, i], z1[:, i])
        np.testing.assert_allclose(f["x"], ex, atol=1e-12)
        np.testing.assert_allclose(f["z"], ez, atol=1e-12)
    # the point masses on their links
    pts = d["points"]
    for m_i, m in enumerate(d["model"]["masses"]):
        i = col[m["link"]]
        np.testing.assert_allclose(np.array(pts["x"])[:, m_i], x0[:, i] + m["at"] * (x1[:, i] - x0[:, i]), atol=1e-12)


def test_trajectory_csv_is_in_the_world_frame(walk3_saved):
    sol, out, d = walk3_saved
    with (out / "trajectory.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(d["time"])
    k = len(rows) // 2
    assert float(rows[k]["left_x_m"]) == pytest.approx(d["feet"][1]["x"][k], abs=1e-12)
    assert float(rows[k]["cm_x_m"]) > 0.2          # the body has travelled
    assert d["feet"][int(rows[k]["stance_foot"])]["name"] == d["stance"][k]
    for name in ("zmp.png", "momentum.png", "stick.png", "convergence.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_walk3_round_trip(walk3_saved):
    sol, out, _ = walk3_saved
    back = snapopt.load_solution(out)
    np.testing.assert_allclose(back.q, sol.q, rtol=0, atol=0)
    assert back.feasible and back.problem.contacts == sol.problem.contacts
