"""Helpers shared by the tests: the CLI in a subprocess (and interrupted), a TOML writer, the
recomputation check, the 1 mm foot model."""
import copy
import json
import math
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np

import snapopt
from snapopt.model import load_model
from snapopt.problem import snapshot_angles


def stand_in(monkeypatch, name, solve, like="iterative"):
    """Register, for one test, a backend ``name`` whose ``solve(problem, options, callbacks)``
    is given, with the options of the backend ``like``."""
    import dataclasses
    from snapopt.solvers import registry
    backend = dataclasses.replace(registry.get(like), name=name, solve=solve, summary=f"stand-in for {like}")
    monkeypatch.setitem(registry._REGISTERED, name, backend)
    return backend


def flat_history(sol):
    """The history rows with the backend's own figures (``extra``) beside the common keys."""
    return [{**{k: v for k, v in r.items() if k != "extra"}, **r["extra"]} for r in sol.history]


def run_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "snapopt", *args], capture_output=True, text=True,
                          timeout=timeout)


def _toml_value(v):
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else repr(v)


def write_model_toml(d: dict, path):
    """Write a model table (as ``Model.to_dict`` gives it) as a TOML file."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, (dict, list))]
    for k, v in d.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    for k, v in d.items():
        if isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def check_recomputation(d: dict) -> None:
    """Independent of snapopt: ZMP (eq. 7 on the ground plane, central differences) and h_n
    (forward differences) recomputed from ``points``, ``time`` and ``zmp.ankle_height`` of a
    solution.json equal the stored values and lie inside the bounds; each mass's rotational
    inertia turns with its link's direction ``points.phi``."""
    t = np.array(d["time"])
    dt = t[1] - t[0]
    G = d["gravity"]
    assert G == 9.81 and d["units"]["gravity"] == "m/s^2"
    m = np.array(d["points"]["mass"])
    x, z = np.array(d["points"]["x"]), np.array(d["points"]["z"])
    ax = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt**2
    az = (z[2:] - 2 * z[1:-1] + z[:-2]) / dt**2
    inertia, phi, d_ankle = np.array(d["points"]["inertia"]), np.array(d["points"]["phi"]), d["zmp"]["ankle_height"]
    spin_acc = (inertia * (phi[2:] - 2 * phi[1:-1] + phi[:-2]) / dt**2).sum(1)
    zmp = ((m * ((az + G) * x[1:-1] - ax * z[1:-1])).sum(1) - d_ankle * (m * ax).sum(1) - spin_acc) \
        / (m * (az + G)).sum(1)
    np.testing.assert_allclose(zmp, np.array(d["zmp"]["x"][1:-1], float), atol=1e-12)
    assert np.all(zmp >= np.array(d["zmp"]["lower"][1:-1]) - 1e-4)
    assert np.all(zmp <= np.array(d["zmp"]["upper"][1:-1]) + 1e-4)
    xd, zd = (x[2:] - x[1:-1]) / dt, (z[2:] - z[1:-1]) / dt
    xc = (m * x[1:-1]).sum(1) / m.sum()
    zc = (m * z[1:-1]).sum(1) / m.sum()
    h = (m * ((z[1:-1] - zc[:, None]) * xd - (x[1:-1] - xc[:, None]) * zd)).sum(1) \
        + (inertia * (phi[2:] - phi[1:-1]) / dt).sum(1)
    hn = h / d["momentum"]["scale"]
    np.testing.assert_allclose(hn, np.array(d["momentum"]["normalized"][1:-1], float), atol=1e-12)
    assert np.all(np.abs(hn) <= d["momentum"]["band"] + 1e-4)


SOLVER_LINE = re.compile(r"^\s*\d+r?\s+-?\d\.\d+e[-+]\d+")   # an Ipopt or OSQP iteration line


def interrupt_cli(*args, ready=SOLVER_LINE, timeout=12.0):
    """Run ``python -m snapopt *args``; send SIGINT as soon as a line of stdout matches
    ``ready`` (the solver is iterating). Returns (returncode, stdout, stderr, signalled)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "snapopt", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    lines: queue.Queue = queue.Queue()
    out: list = []

    def read():
        for line in proc.stdout:
            out.append(line)
            lines.put(line)
        lines.put(None)
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    signalled = False
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                break
            if line is None:
                break
            if ready.search(line):
                proc.send_signal(signal.SIGINT)
                signalled = True
                break
        proc.wait(timeout=timeout)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    reader.join(timeout=5)
    proc.stdout.close()
    proc.stderr.close()
    return proc.returncode, "".join(out), err, signalled


def tiny_foot_model(tight_limits=False):
    """The paper model with a 1 mm foot (heel = toe = 0.5 mm); optionally every joint limited to
    the range its walk snapshots span (the spline is clipped to that), which leaves the body
    too little freedom to keep the ZMP within +-0.5 mm: an infeasible problem."""
    d = copy.deepcopy(load_model("paper").to_dict())
    d["foot"] = {"heel": 0.0005, "toe": 0.0005}
    d["name"] = "paper_tiny_foot" + ("_tight" if tight_limits else "")
    if tight_limits:
        snaps = snapopt.load_motion("walk").snapshots
        for link in d["links"]:
            if "joint" in link:
                vals = [math.degrees(s.angles[link["joint"]]) for s in snaps]
                link["limits"] = [min(vals), max(vals)]
        ys = snapshot_angles(snapopt.load_motion("walk"), load_model("paper"))
        joints = load_model("paper").joints
        for foot in d.get("feet", []):   # a foot's own ankle: the range of its sole-flat angles
            if "limits" in foot:
                vals = np.degrees(ys[:, joints.index(foot["joint"])])
                foot["limits"] = [float(vals.min()), float(vals.max())]
    return d


def assert_interrupted_cleanly(solver, result, out, started):
    """What ``interrupt_cli`` returned for ``snapopt solve --solver SOLVER --out OUT``: the
    SIGINT landed, exit 130 with one line, no solution.json and no summary line, in < 15 s."""
    rc, stdout, stderr, signalled = result
    assert signalled, stdout[-2000:] + stderr
    assert rc == 130, stdout[-2000:] + stderr
    assert len(stderr.strip().splitlines()) == 1 and "interrupted" in stderr, stderr
    assert not (out / "solution.json").exists()
    assert f"{solver}:" not in stdout          # no summary line: no Solution was made
    assert time.monotonic() - started < 15

