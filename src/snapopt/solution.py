"""Solution: the final trajectory, its evaluation and the solver's record; saving and loading."""
from __future__ import annotations

import csv
import io
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import physics
from .atomic import atomic_write_text
from .constraints import shortfalls
from .evaluate import evaluate, reference_evaluation
from .problem import SMOOTHNESS, Problem
from .solvers.base import STATUSES, SolverResult

SCHEMA = "snapopt.solution/2"
SCHEMAS = ("snapopt.solution/1", SCHEMA)   # load_solution reads both


@dataclass(frozen=True, eq=False, kw_only=True)
class Solution(SolverResult):
    """A backend's answer (the SolverResult fields) with the evaluator's verdict; made by ``judge``.

    ``q`` [K+1, n] rad; ``status`` is the solver's ending (one of STATUSES) after the rules
    of ``judge``; ``feasible`` is the evaluator's verdict on ``q``, never the solver's claim.
    ``solver``: the backend's name; ``evaluation``/``initial``: the evaluator on ``q`` and on
    the reference. ``warm`` (warm-start data) is not written to files. Times in s.
    """

    problem: Problem
    solver: str
    evaluation: dict
    initial: dict

    # ---- convenient views ----
    @property
    def feasible(self) -> bool:
        """The evaluator's verdict on the final trajectory."""
        return self.evaluation["feasible"]

    @property
    def metrics(self) -> dict:
        return self.evaluation["metrics"]

    @property
    def time(self) -> np.ndarray:
        return self.problem.t

    @property
    def zmp(self) -> np.ndarray:
        return self.evaluation["zmp"]

    @property
    def hn(self) -> np.ndarray:
        """Normalised CM angular momentum h_C,y / (M H V) [K+1] (NaN at the two end samples)."""
        return self.evaluation["hn"]

    @property
    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """Point-mass positions (x, z), each [K+1, N], m in the world frame (frame O, the
        stance ankle, in single support without contacts; names: problem.model.mass_names)."""
        return self.evaluation["x"], self.evaluation["z"]

    @property
    def swing_ankle(self) -> np.ndarray:
        """Swing-ankle position [K+1, 2] (x, z), m."""
        return self.evaluation["ankle"]

    @property
    def zmp_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The ZMP's lower and upper bound per sample, each [K+1], m."""
        return self.problem.zmp_lower, self.problem.zmp_upper

    def summary(self) -> str:
        m = self.metrics
        return (f"{self.solver}: {self.status}, feasible={self.feasible}, {self.iterations} iterations, "
                f"solve {self.solve_time_s * 1000:.1f} ms (build {self.build_time_s * 1000:.1f} ms); "
                f"max ZMP violation {m['max_zmp_violation_m'] * 1000:.3f} mm, max momentum violation "
                f"{m['max_momentum_violation']:.2e}, swing-ankle error "
                f"{m['max_swing_ankle_error_m'] * 1000:.3f} mm, RMS deviation {m['rms_deviation_deg']:.2f} deg, "
                f"objective {m['objective']:.5g}")

    # ---- files ----
    def to_json_dict(self) -> dict:
        p, e = self.problem, self.evaluation
        d = {
            "schema": SCHEMA,
            "solver": self.solver,
            "status": self.status,
            "feasible": self.feasible,
            "message": self.message,
            "warnings": list(getattr(p, "warnings", [])),
            "iterations": int(self.iterations),
            "solve_time_s": float(self.solve_time_s),
            "build_time_s": float(self.build_time_s),
            "sample_time": p.dt,
            "gravity": physics.G,
            "weights": p.weights,
            "smoothness": p.smoothness,
            "units": {"time": "s", "q": "rad", "points": "m", "zmp": "m", "mass": "kg", "gravity": "m/s^2",
                      "momentum.normalized": "1 (h_C,y / scale)" if p.motion.band_kind == "normalized"
                      else "kg m^2/s (absolute band, scale = 1)",
                      "momentum.h_cy": "kg m^2/s", "momentum.scale": "kg m^2/s",
                      "points.inertia": "kg m^2", "points.phi": "rad", "zmp.ankle_height": "m",
                      "links": "m", "feet.x": "m", "feet.z": "m", "feet.pitch": "rad", "supports.x": "m",
                      "supports.z": "m", "supports.from": "s", "supports.to": "s"},
            "time": p.t,
            "joints": list(p.joints),
            "q": self.q,
            "q_ref": p.q_ref,
            "model": p.model.to_dict(),
            "motion": {"name": p.motion.name, "V": p.motion.V, "band": p.band_n,
                       "band_kind": p.motion.band_kind, "height": p.motion.height,
                       "H_used": p.height, "definition": p.motion.to_dict()},
            "points": {"names": p.model.mass_names, "mass": p.w, "x": e["x"], "z": e["z"],
                       "inertia": p.model.inertia_vector,
                       "phi": _mass_link_directions(p, self.q)},
            "swing_ankle": {"x": e["ankle"][:, 0], "z": e["ankle"][:, 1],
                            "x_ref": p.ankle_ref[:, 0], "z_ref": p.ankle_ref[:, 1]},
            "links": _links_block(p, self.q),
            "feet": _feet_block(p, self.q),
            "supports": _supports_block(p),
            "stance": _stance_names(p),
            "zmp": _zmp_block(p, e),
            "momentum": _momentum_block(p, e),
            "initial": {"zmp": _zmp_block(p, self.initial), "momentum": _momentum_block(p, self.initial),
                        "metrics": self.initial["metrics"]},
            "history": self.history,
            "metrics": self.metrics,
            "info": self.info,
            "options": self.options,
        }
        return jsonable(d)

    def save(self, directory) -> list[Path]:
        """Write ``solution.json`` and ``trajectory.csv`` into ``directory`` (atomically)."""
        out = Path(directory)
        if out.exists() and not out.is_dir():
            from .errors import InputError
            raise InputError(f"{out}: exists and is a file, not a folder")
        out.mkdir(parents=True, exist_ok=True)
        text = json.dumps(self.to_json_dict(), indent=1, allow_nan=False)
        paths = [atomic_write_text(out / "solution.json", text),
                 atomic_write_text(out / "trajectory.csv", self.to_csv())]
        return paths

    def to_csv(self) -> str:
        p, e = self.problem, self.evaluation
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        feet = _feet_block(p, self.q)
        w.writerow(["t_s"] + [f"{j}_rad" for j in p.joints] + ["zmp_x_m", "zmp_lower_m", "zmp_upper_m",
                   "h_n", "cm_x_m", "cm_z_m", "ankle_x_m", "ankle_z_m"]
                   + [f"{f['name']}_{c}" for f in feet for c in ("x_m", "z_m", "pitch_rad")]
                   + (["stance_foot"] if feet else []))
        for k in range(p.K + 1):
            row = [p.t[k], *self.q[k], e["zmp"][k], p.zmp_lower[k], p.zmp_upper[k], e["hn"][k],
                   e["cm"][k, 0], e["cm"][k, 1], e["ankle"][k, 0], e["ankle"][k, 1]]
            row += [f[c][k] for f in feet for c in ("x", "z", "pitch")]
            w.writerow(["" if not math.isfinite(v) else repr(float(v)) for v in row]
                       + ([str(int(p.root[k]))] if feet else []))   # index in model.feet
        return buf.getvalue()


def judge(problem: Problem, result: SolverResult, solver: str, history=None) -> Solution:
    """The Solution of ``result``: the evaluator's verdict on its trajectory, and the two rules
    that overrule a backend's status.

    - A trajectory with a non-finite angle is never reported: the reference is reported
      instead, status "failed", and the message names the first bad sample and joint (no
      NaN reaches a file).
    - "converged" with F_z <= 0 at some interior sample is "failed": the ZMP is meaningless
      where the stance foot would have to pull on the ground.
    - "converged" but not feasible by the evaluator keeps its status; the message says which
      criterion fails (the backend's own test passed, the evaluator's did not).
    ``history``: the IterationRecord rows (the front door's HistoryLogger); default
    ``result.history``.
    """
    p = problem
    message = str(result.message or "")
    status = result.status
    if status not in STATUSES:
        raise ValueError(f"unknown status {status!r}")
    q = np.asarray(result.q, dtype=float)
    if q.shape != (p.K + 1, p.n):
        raise ValueError(f"{solver}: q has shape {q.shape}, expected ({p.K + 1}, {p.n})")

    def note(text):
        return (message + "; " if message else "") + text

    if not np.all(np.isfinite(q)):
        bad = np.argwhere(~np.isfinite(q))
        message = note(f"non-finite joint angle from the solver at sample {bad[0][0]}, joint "
                       f"{p.joints[bad[0][1]]}; the reference is reported instead")
        status = "failed"
        q = p.q_ref.copy()
    evaluation = evaluate(p, q)
    fz = evaluation["fz"][1:-1]
    if status == "converged" and np.any(fz <= 0):
        k = int(np.argmax(fz <= 0)) + 1
        message = note(f"the solver reports convergence but the vertical ground force F_z = {fz[k - 1]:.3g} N "
                       f"<= 0 at sample {k} (t = {p.t[k]:.3f} s): the stance foot would leave the ground")
        status = "failed"
    elif status == "converged" and not evaluation["feasible"]:
        text = ("the solver's own criteria hold, but the evaluator finds the trajectory not feasible: "
                + ", ".join(shortfalls(p, evaluation["violations"])))
        if text not in message:      # a loaded Solution already says so
            message = note(text)
    return Solution(problem=p, solver=solver, q=q, status=status, iterations=int(result.iterations),
                    solve_time_s=float(result.solve_time_s), evaluation=evaluation,
                    initial=reference_evaluation(p), build_time_s=float(result.build_time_s),
                    history=list(result.history if history is None else history), info=dict(result.info),
                    message=message, options=dict(result.options), warm=result.warm)


def _mass_link_directions(p: Problem, q) -> np.ndarray:
    """[K+1, N] rad: the direction of each mass's link, world frame (each sample's rooted
    kinematics in a walk, where a root switch turns the whole body)."""
    return p._by_root(q, lambda kin, qq: (physics.link_directions(kin, qq) @ kin.E.T,))[0]


def _links_block(p: Problem, q) -> dict:
    """Each link's proximal and distal end in the world frame, [K+1][L] (proximal and distal
    as the model defines them, whichever foot is the root)."""
    x0, z0, x1, z1 = p.link_ends(q)
    return {"names": [l.name for l in p.model.links], "x0": x0, "z0": z0, "x1": x1, "z1": z1}


def _feet_block(p: Problem, q) -> list:
    """Each foot's ankle x, z (m) and sole pitch (rad, 0 flat) [K+1], world frame."""
    out = []
    for g, f in enumerate(p.model.feet):
        x, z = p.foot_ankle(q, g)
        out.append({"name": f.name, "link": f.link, "heel": f.heel, "toe": f.toe,
                    "ankle_height": f.ankle_height, "x": x[:, 0], "z": z[:, 0], "pitch": p.foot_pitch(q, g)})
    return out


def _supports_block(p: Problem) -> list:
    """The contact list as used: foot, footprint ankle x and z (m), closed interval [from, to] s."""
    if p.contacts:
        h = {f.name: f.ankle_height for f in p.model.feet}
        return [c.to_dict(h[c.foot]) for c in p.contacts]
    name = p.model.feet[0].name if p.model.feet else "stance"
    return [{"foot": name, "x": 0.0, "z": 0.0, "from": 0.0, "to": float(p.t[-1])}]


def _stance_names(p: Problem) -> list:
    names = [f.name for f in p.model.feet] or ["stance"]
    return [names[int(r)] for r in p.root]


def _zmp_block(p: Problem, e: dict) -> dict:
    return {"x": e["zmp"], "lower": p.zmp_lower, "upper": p.zmp_upper, "ankle_height": p.ankle_height}


def _momentum_block(p: Problem, e: dict) -> dict:
    return {"normalized": e["hn"], "h_cy": e["h"], "band": p.band_n, "scale": p.scale}


def jsonable(o):
    """numpy to plain Python, NaN and inf to null (never NaN in a file), keys to strings."""
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, (float, np.floating)):
        f = float(o)
        return f if math.isfinite(f) else None
    return o


def load_solution(path) -> Solution:
    """Read a saved ``solution.json`` (or its folder) back into a Solution, re-evaluated."""
    from .errors import InputError
    from .model import model_from_dict
    from .motion import motion_from_dict

    path = Path(path)
    if path.is_dir():
        path = path / "solution.json"
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: not a solution.json: not JSON ({e})") from None
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a solution.json: not UTF-8 text ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read solution: {e.strerror or e}") from None
    if not isinstance(d, dict) or d.get("schema") not in SCHEMAS:
        raise InputError(f"{path}: schema: expected {SCHEMA!r} (or {SCHEMAS[0]!r}), got {d.get('schema') if isinstance(d, dict) else None!r}")
    try:
        model = model_from_dict(d["model"], source=f"{path}:model")
        motion = motion_from_dict(d["motion"]["definition"], source=f"{path}:motion")
        with warnings.catch_warnings():     # the file keeps the warnings of the run that wrote it
            warnings.simplefilter("ignore", UserWarning)
            problem = Problem(model, motion, sample_time=d["sample_time"], weights=d.get("weights"),
                              smoothness=d.get("smoothness", SMOOTHNESS))
        if isinstance(d.get("warnings"), list):
            problem.warnings = [str(w) for w in d["warnings"]]
        q = np.array(d["q"], dtype=float)
        if q.shape != (problem.K + 1, problem.n):
            raise InputError(f"{path}: q: expected [{problem.K + 1}][{problem.n}] angles, got shape {q.shape}")
        result = SolverResult(q=q, status=d["status"], iterations=int(d["iterations"]),
                              solve_time_s=float(d["solve_time_s"]),
                              build_time_s=float(d.get("build_time_s", 0.0)), history=d.get("history", []),
                              info=d.get("info", {}), message=d.get("message", ""),
                              options=d.get("options", {}))
        return judge(problem, result, solver=str(d["solver"]))
    except KeyError as e:
        raise InputError(f"{path}: missing required field {e.args[0]!r}") from None
    except (TypeError, ValueError) as e:   # wrong types, or a status that is not one of STATUSES
        raise InputError(f"{path}: malformed solution: {e}") from None
