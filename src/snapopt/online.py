"""Online mode: segment-wise re-planning as a receding horizon (the paper's §5).

The paper closes by proposing to compute the motion in segments and to adjust each one
during execution. Here that is a receding horizon on the Problem's own grid:

- a *window* is the sub-motion over ``window`` seconds of the full grid (same dt, the full
  problem's q_ref rows, ZMP bounds, swing-ankle path and band; ``window_problem``). Its
  last sample is fixed at the reference, and every sample already committed is fixed at
  the posture executed there through the Problem's per-sample bounds (``fix_samples``):
  the last two committed samples set the position and the velocity at which the new plan
  starts (the criteria use central and forward differences, eqs. 19 and 37);
- each ``Planner.step`` solves one window from the state reached (the plan's own, or a
  measured one), warm-started from the previous plan, and commits the next ``commit``
  seconds of it. Windows keep one length until they reach the end of the motion, then
  shrink (a backend builds once per length: ``Planner`` solves each length once before
  the first step);
- a step whose solve takes longer than the commit period is a missed deadline (counted and
  reported); a window whose answer the evaluator rejects is not used: the previous plan's
  tail is committed instead (as PlaCo's ``replan`` keeps its last trajectory) and the
  Segment says so.

``Planner.run`` goes over the whole motion and returns the executed trajectory as a
Solution of the full Problem, judged by the evaluator like any other.
"""
from __future__ import annotations

import copy
import math
import statistics
import time
from dataclasses import dataclass, field

import numpy as np

from . import physics
from .errors import InputError
from .problem import Problem
from .solution import Solution, judge
from .solvers.base import SolverResult
from .solvers.registry import get as get_backend
from .solving import solve

WINDOW_S = 0.6   # s: the window (the prototype: 0.6 s kept the objective within 1 %)
COMMIT_S = 0.1   # s: committed per solve, the real-time budget of one solve


def horizon_samples(p: Problem, window, commit, names=("window", "commit")) -> tuple[int, int]:
    """(W, m): the window and the commit period in intervals of ``p``'s grid (rounded, the
    window at most the whole motion). InputError naming ``names`` when either is not a number
    of seconds > 0, or when the commit does not leave two samples of the window free."""
    for name, v in zip(names, (window, commit)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise InputError(f"online: {name}: expected a number of seconds > 0, got {v!r}")
    W = min(max(2, int(round(window / p.dt))), p.K)
    m = max(1, int(round(commit / p.dt)))
    if m >= W - 1 and W < p.K:
        raise InputError(f"online: {names[1]} {commit:g} s ({m} samples) must be shorter than the "
                         f"{names[0]} {window:g} s ({W} samples) by 2 samples or more")
    return W, m


def window_problem(problem: Problem, k0: int, k1: int, fixed=None) -> Problem:
    """The sub-motion of ``problem`` over its samples k0..k1 (t[k0]..t[k1]), as a Problem.

    Every per-sample array (first dimension K+1: q_ref, ZMP bounds, swing-ankle path, joint
    bounds, ...) is cut to rows k0..k1; dt, band, scale, tolerances and weights are the full
    problem's. Sample 0 and the last sample of the window are fixed by the formulation at
    the window's q_ref rows (the full reference at k1). ``fixed``: {full-grid sample: posture}
    fixed through the bounds (and, for sample k0, in q_ref too). The window's ``offset`` is k0.
    """
    K = problem.K
    if not (0 <= k0 < k1 <= K) or k1 - k0 < 2:
        raise InputError(f"window: samples {k0}..{k1} are not a window of 0..{K} with 2 intervals or more")
    w = copy.copy(problem)
    for name, value in vars(problem).items():
        if (isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == K + 1
                and name not in ("weights", "w", "limits")):
            setattr(w, name, value[k0:k1 + 1].copy())
    w.K = k1 - k0
    w.warnings = list(problem.warnings)
    w.q_start, w.q_end = w.q_ref[0].copy(), w.q_ref[-1].copy()
    w.offset = k0
    if fixed:
        ks = sorted(fixed)
        local = np.array([k - k0 for k in ks])
        post = np.array([fixed[k] for k in ks])
        w.fix_samples(local, post)
        # A fixed sample is executed (committed or measured): its swing ankle is where it
        # is, and the path is kept where the plan can still move. Without this a measured
        # state off the path would make every window infeasible at samples nothing can
        # change. The stitched Solution is judged on the full problem's path.
        # (world frame, each sample's rooted kinematics: task_ankle; in a walk the task foot's
        # sole pitch is where it is too)
        ax, az = w.task_ankle(w.q_lower)
        w.ankle_ref = w.ankle_ref.copy()
        w.ankle_ref[local] = np.hstack([ax, az])[local]
        if w.pitch_ref is not None:
            w.pitch_ref = w.pitch_ref.copy()
            w.pitch_ref[local] = w.task_pitch(w.q_lower)[local]
    return w


@dataclass
class State:
    """A measured state at the last committed sample: that posture ``q`` [n] rad and the one
    a sample before, ``q_prev`` [n] rad (from joint velocities: ``State.from_velocity``)."""

    q: np.ndarray
    q_prev: np.ndarray

    @classmethod
    def from_velocity(cls, q, qdot, dt: float) -> "State":
        """A posture q [n] rad and joint velocities qdot [n] rad/s, converted with the grid's
        dt to the posture one sample before (q - dt qdot, the backward difference)."""
        q = np.asarray(q, float)
        return cls(q=q, q_prev=q - float(dt) * np.asarray(qdot, float))


@dataclass
class Perturbation:
    """A push of the measured state off the plan at time ``time`` s (at the first committed
    sample at or after it): joint ``joint`` moved by ``degrees``. ``kind`` "offset": both
    last postures move (the robot is found off its plan, at the planned velocity);
    "velocity": only the last one (a velocity kick of degrees/dt)."""

    time: float
    joint: str
    degrees: float
    kind: str = "offset"


@dataclass
class Segment:
    """One step of the planner: the samples it committed and how the window went.

    ``samples`` [m] indices of the full grid, ``t`` [m] s and ``q`` [m, n] rad the committed
    samples; ``window`` (k0, k1) the window's samples on the full grid; ``solution`` the
    window's Solution (a Problem over the window); ``solve_time_s`` the backend call's wall
    time, ``step_time_s`` the whole step's (window set-up included), compared with the
    commit period for ``deadline_missed``; ``step_cpu_s`` the process's CPU time over the
    step (what the step costs when the machine is shared); ``fallback``: the window was rejected and the
    previous plan's tail was committed; ``plan`` [K+1, n] the plan of the whole motion after
    the step (committed samples, the window's answer, the reference beyond).
    """

    index: int
    samples: np.ndarray
    t: np.ndarray
    q: np.ndarray
    window: tuple
    solution: Solution | None
    solve_time_s: float
    step_time_s: float
    step_cpu_s: float
    deadline_missed: bool
    fallback: bool
    measured: bool
    message: str = ""
    plan: np.ndarray | None = field(default=None, repr=False)


@dataclass
class WarmStart:
    """What the NLP's ``warm_start`` takes from a previous answer: its problem, trajectory and
    multipliers (``warm``: x, lam_x, lam_g, or None)."""

    problem: Problem
    q: np.ndarray
    solver: str = "online-guess"
    warm: dict | None = None


class Planner:
    """A receding-horizon planner over ``problem``: windows of ``window`` s re-solved with
    backend ``solver`` every ``commit`` s (both rounded to whole samples of the grid).

    ``prepare`` solves the first window, and once each shorter window of the end of the
    motion, at construction (the segment "computed in advance" of the paper's §5), so that
    no step pays a backend's one-off build; its time is ``prepare_time_s``. ``warm``: start each window from the current plan (the NLP
    also from the last window's multipliers, shifted; the iterative scheme and the QP take
    it as ``q0``; another backend starts where it starts), else from the reference.
    ``solver_options`` go to the backend unchanged.
    """

    def __init__(self, problem: Problem, solver: str = "nlp", window: float = WINDOW_S,
                 commit: float = COMMIT_S, prepare: bool = True, warm: bool = True, **solver_options):
        self.problem = p = problem
        self.solver = solver
        self.backend = get_backend(solver)
        self.solver_options = dict(solver_options)
        self.W, self.m = horizon_samples(p, window, commit)
        self.warm = bool(warm)
        self.window_s, self.commit_s = self.W * p.dt, self.m * p.dt
        self.executed = p.q_ref.copy()        # rows 0..c: what was executed (committed or measured)
        self.plan = p.q_ref.copy()            # the current plan of the whole motion
        self.c = 0                            # the last committed sample
        self.segments: list[Segment] = []
        self._last: Solution | None = None    # the last accepted window Solution
        self.prepare_time_s = 0.0
        if prepare:
            t0 = time.perf_counter()
            k0, k1 = self._window()
            sol = self._solve(window_problem(p, k0, k1, {0: self.executed[0]}), None)
            if sol.feasible:
                self._last = sol
                self.plan[k0:k1 + 1] = sol.q
            # the shorter windows at the end of the motion: one solve each builds the backend
            # for that length (their answers are not used)
            for length in sorted(set(self.window_lengths()) - {k1 - k0}):
                self._solve(window_problem(p, p.K - length, p.K), None)
            self.prepare_time_s = time.perf_counter() - t0

    @property
    def done(self) -> bool:
        return self.c >= self.problem.K

    def _window(self, c: int | None = None) -> tuple[int, int]:
        """The window's samples (k0, k1) when sample ``c`` (default: the last committed one)
        is the last committed: from the sample before it, W intervals long, cut at the end
        of the motion (a shrinking horizon: the samples already committed are never in a
        window but the two that set the state)."""
        c = self.c if c is None else c
        k0 = max(0, c - 1)
        return k0, min(k0 + self.W, self.problem.K)

    def _next_commit(self, c: int) -> int:
        """The last sample committed by the step that starts with ``c`` committed."""
        K = self.problem.K
        last = min(c + self.m, K)
        return K if last >= K - 1 else last     # a last sample alone is the fixed end: commit it now

    def window_lengths(self) -> list[int]:
        """The window length (intervals) of every step, in order: the same each run, since
        the commit schedule does not depend on the state."""
        out, c = [], 0
        while c < self.problem.K:
            k0, k1 = self._window(c)
            out.append(k1 - k0)
            c = self._next_commit(c)
        return out

    def _guess(self, win: Problem) -> np.ndarray:
        """The starting point [win.K+1, n]: the current plan over the window (the previous
        window's answer shifted onto the new one, the reference beyond it)."""
        k0 = win.offset
        q0 = np.clip(self.plan[k0:k0 + win.K + 1], win.q_lower, win.q_upper)
        return q0

    def _solve(self, win: Problem, q0) -> Solution:
        opts = dict(self.solver_options)
        if q0 is not None:
            if self.solver == "nlp":
                opts["warm_start"] = self._nlp_start(win, q0)
            elif self.solver in ("iterative", "qp"):
                opts["q0"] = q0
        return solve(win, solver=self.solver, **opts)

    def _nlp_start(self, win: Problem, q0: np.ndarray) -> "WarmStart":
        """A previous answer of ``win`` at ``q0`` (the NLP starts at a previous Solution's q when
        the reference is the same) carrying the last window's multipliers, shifted by the samples
        the window moved, zero where the new window has no counterpart."""
        start = WarmStart(problem=win, q=q0)
        last = self._last
        warm = getattr(last, "warm", None) if last is not None else None
        if warm is not None:
            from .constraints import is_walk, ng_per
            NG_PER = ng_per(is_walk(win))
            n, m, mo = win.n, win.K - 1, last.problem.K - 1
            # new interior sample j (1..m) is the old window's sample j + shift
            j = np.arange(1, m + 1) + (win.offset - last.problem.offset)
            ok = (j >= 1) & (j <= mo)
            lam_x, lam_g = np.zeros((m, n)), np.zeros((m, NG_PER))
            lam_x[ok] = warm["lam_x"].reshape(mo, n)[j[ok] - 1]
            lam_g[ok] = warm["lam_g"].reshape(mo, NG_PER)[j[ok] - 1]
            start.warm = {"x": q0[1:-1].ravel(), "lam_x": lam_x.ravel(), "lam_g": lam_g.ravel()}
        return start

    def step(self, measured_state: State | dict | None = None) -> Segment:
        """Solve the window from the state reached and commit the next samples.

        ``measured_state``: None (the plan's own state), a State, or a mapping with ``q`` and
        either ``q_prev`` (the posture a sample before) or ``qdot`` (rad/s). It replaces the
        last two executed postures (at the first step, before anything is committed, only
        ``q`` is used: it replaces the start posture).
        """
        if self.done:
            raise InputError("online: step: the motion is over (every sample is committed)")
        t_start, cpu_start = time.perf_counter(), time.process_time()
        p = self.problem
        measured = measured_state is not None
        if measured:
            st = self._state(measured_state)
            self.executed[self.c] = st.q
            if self.c >= 1:
                self.executed[self.c - 1] = st.q_prev
        k0, k1 = self._window()
        fixed = {k: self.executed[k] for k in range(k0, self.c + 1)}
        win = window_problem(p, k0, k1, fixed)
        if measured:        # the plan up to the state reached is what was executed
            self.plan[:self.c + 1] = self.executed[:self.c + 1]
        q0 = self._guess(win) if self.warm else None
        t0 = time.perf_counter()
        message = ""
        try:
            sol = self._solve(win, q0)
        except InputError:
            raise
        except Exception as e:  # noqa: BLE001 - a backend that breaks is a failed window, kept going
            sol, message = None, f"the backend raised {type(e).__name__}: {e}"
        solve_time = time.perf_counter() - t0
        ok = sol is not None and sol.feasible
        if ok:
            self.plan[k0:k1 + 1] = sol.q
            self._last = sol
        else:
            why = message or (f"the window's answer is not feasible ({sol.status}"
                              f"{': ' + sol.message if sol.message else ''})")
            message = (f"window {p.t[k0]:.3f}-{p.t[k1]:.3f} s rejected: {why}; the previous plan's tail "
                       f"is kept")
        last = self._next_commit(self.c)
        idx = np.arange(self.c + 1, last + 1)
        self.executed[idx] = self.plan[idx]
        self.c = last
        step_time = time.perf_counter() - t_start
        step_cpu = time.process_time() - cpu_start
        missed = step_time > self.commit_s
        seg = Segment(index=len(self.segments), samples=idx, t=p.t[idx], q=self.executed[idx].copy(),
                      window=(k0, k1), solution=sol, solve_time_s=solve_time, step_time_s=step_time,
                      step_cpu_s=step_cpu,
                      deadline_missed=missed, fallback=not ok, measured=measured, message=message,
                      plan=self.plan.copy())
        self.segments.append(seg)
        return seg

    def _state(self, s) -> State:
        p = self.problem
        if isinstance(s, dict):
            if "q" not in s or ("q_prev" in s) == ("qdot" in s):
                raise InputError("online: measured_state: expected q and one of q_prev or qdot")
            s = State(np.asarray(s["q"], float), np.asarray(s["q_prev"], float)) if "q_prev" in s else \
                State.from_velocity(s["q"], s["qdot"], p.dt)
        if not isinstance(s, State):
            raise InputError(f"online: measured_state: expected a State or a mapping, got {type(s).__name__}")
        for name in ("q", "q_prev"):
            v = np.asarray(getattr(s, name), float)
            if v.shape != (p.n,) or not np.all(np.isfinite(v)):
                raise InputError(f"online: measured_state: {name}: expected {p.n} finite angles (rad), "
                                 f"got shape {v.shape}")
            bad = np.flatnonzero((v < p.limits[:, 0]) | (v > p.limits[:, 1]))
            if bad.size:
                j = bad[0]
                raise InputError(f"online: measured_state: {name}: joint {p.joints[j]} at "
                                 f"{math.degrees(v[j]):.3f} deg is outside its limits "
                                 f"[{math.degrees(p.limits[j, 0]):g}, {math.degrees(p.limits[j, 1]):g}] deg")
        return State(np.asarray(s.q, float), np.asarray(s.q_prev, float))

    def run(self, perturb=()) -> Solution:
        """Step to the end of the motion and return the executed trajectory as a Solution of
        the full problem (the evaluator's verdict). ``perturb``: Perturbations applied to the
        measured state at their times."""
        p = self.problem
        pushes = sorted((check_perturbation(p, x) for x in perturb), key=lambda x: x.time)
        applied = []
        while not self.done:
            state = None
            while pushes and p.t[self.c] >= pushes[0].time - 1e-9:
                x = pushes.pop(0)
                j = p.joints.index(x.joint)
                q = (self.executed[self.c] if state is None else state.q).copy()
                qp = (self.executed[max(self.c - 1, 0)] if state is None else state.q_prev).copy()
                q[j] += math.radians(x.degrees)
                if x.kind == "offset":
                    qp[j] += math.radians(x.degrees)
                lo, hi = p.limits[j]
                q[j], qp[j] = np.clip(q[j], lo, hi), np.clip(qp[j], lo, hi)
                state = State(q, qp)
                applied.append({"time_s": float(p.t[self.c]), "sample": int(self.c), "joint": x.joint,
                                "degrees": float(x.degrees), "kind": x.kind,
                                "segment": len(self.segments)})
            self.step(state)
        return self.solution(applied)

    def solution(self, perturbations=()) -> Solution:
        """The executed trajectory so far (the plan beyond it) as a Solution of the full problem:
        ``history`` one row per segment, ``info["online"]`` the summary."""
        p, segs = self.problem, self.segments
        times = [s.step_time_s for s in segs]
        misses = sum(s.deadline_missed for s in segs)
        falls = sum(s.fallback for s in segs)
        history = []
        for s in segs:
            sol = s.solution
            history.append({"segment": s.index, "t_s": float(s.t[0]), "window": [int(s.window[0]), int(s.window[1])],
                            "samples": [int(s.samples[0]), int(s.samples[-1])],
                            "solve_time_s": s.solve_time_s, "step_time_s": s.step_time_s,
                            "step_cpu_s": s.step_cpu_s,
                            "deadline_missed": s.deadline_missed, "fallback": s.fallback, "measured": s.measured,
                            "status": sol.status if sol is not None else "failed",
                            "window_feasible": bool(sol is not None and sol.feasible),
                            "iterations": int(sol.iterations) if sol is not None else 0,
                            "window_objective": sol.metrics["objective"] if sol is not None else None,
                            "message": s.message})
        q = np.where(np.arange(p.K + 1)[:, None] <= self.c, self.executed, self.plan)
        pushes = []
        for x in perturbations:
            i, j = x["segment"], p.joints.index(x["joint"])
            before = segs[i - 1].plan if i >= 1 else p.q_ref
            ok = [k for k in range(i, len(segs)) if segs[k].solution is not None and segs[k].solution.feasible]
            pushes.append({**x, "plan_before_rad": before[:, j].copy(),
                           "plan_after_rad": segs[i].plan[:, j].copy() if i < len(segs) else None,
                           # 1: the first window solved from the pushed state is feasible
                           "recovered_after_segments": (ok[0] - i + 1) if ok else None})
        all_ok = bool(segs) and self.done and falls == 0
        notes = []
        if misses:
            notes.append(f"{misses} of {len(segs)} segments missed the {self.commit_s:g} s deadline")
        if falls:
            notes.append(f"{falls} of {len(segs)} windows rejected (previous plan's tail kept)")
        n_meas = sum(s.measured for s in segs)
        if n_meas and not perturbations:
            notes.append(f"{n_meas} of {len(segs)} segments started from a measured state (the executed "
                         f"trajectory holds it)")
        if perturbations:
            notes.append("perturbed at " + ", ".join(f"{x['time_s']:.3f} s ({x['joint']} {x['degrees']:+g} deg "
                                                     f"{x['kind']})" for x in perturbations))
        if not self.done:
            notes.append(f"stopped at t = {p.t[self.c]:.3f} s; the plan is reported beyond")
        info = {"online": {
            "solver": self.solver, "window_s": self.window_s, "commit_s": self.commit_s,
            "window_samples": self.W, "commit_samples": self.m, "segments": len(segs),
            "deadline_misses": misses, "fallbacks": falls, "prepare_time_s": self.prepare_time_s,
            "median_step_time_s": statistics.median(times) if times else None,
            "max_step_time_s": max(times) if times else None,
            "median_solve_time_s": statistics.median([s.solve_time_s for s in segs]) if segs else None,
            "median_step_cpu_s": statistics.median([s.step_cpu_s for s in segs]) if segs else None,
            "max_step_cpu_s": max(s.step_cpu_s for s in segs) if segs else None,
            "perturbations": pushes}}
        result = SolverResult(q=q, status="converged" if all_ok else "failed",
                              iterations=sum(h["iterations"] for h in history),
                              solve_time_s=float(sum(s.solve_time_s for s in segs)),
                              build_time_s=self.prepare_time_s, history=history, info=info,
                              message="; ".join(notes),
                              options={"solver": self.solver, "window": self.window_s, "commit": self.commit_s,
                                       **{k: v for k, v in self.solver_options.items()
                                          if k not in ("warm_start", "q0")}})
        return judge(p, result, f"online-{self.solver}")


def check_perturbation(p: Problem, x, flag: str = "perturb") -> Perturbation:
    """``x`` checked against ``p``: a known joint, a known kind, a time inside the motion."""
    if not isinstance(x, Perturbation):
        raise InputError(f"online: {flag}: expected a Perturbation, got {type(x).__name__}")
    if x.joint not in p.joints:
        raise InputError(f"online: {flag}: unknown joint {x.joint!r}; joints are {', '.join(p.joints)}")
    if x.kind not in ("offset", "velocity"):
        raise InputError(f"online: {flag}: kind must be 'offset' or 'velocity', got {x.kind!r}")
    if not (math.isfinite(x.time) and math.isfinite(x.degrees)):
        raise InputError(f"online: {flag}: time and degrees must be finite numbers")
    if not 0 < x.time < p.t[-1]:
        raise InputError(f"online: {flag}: time {x.time:g} s is not inside the motion (0, {p.t[-1]:g}) s")
    return x


def parse_perturb(text: str) -> Perturbation:
    """``T:JOINT:DEG`` (a joint offset at T s) or ``T:JOINT:DEG:velocity``."""
    parts = str(text).split(":")
    if len(parts) not in (3, 4):
        raise InputError(f"--perturb {text!r}: expected T:JOINT:DEG (e.g. 0.5:hip:2)")
    try:
        t, deg = float(parts[0]), float(parts[2])
    except ValueError:
        raise InputError(f"--perturb {text!r}: T and DEG must be numbers (seconds, degrees)") from None
    kind = parts[3] if len(parts) == 4 else "offset"
    if kind not in ("offset", "velocity"):
        raise InputError(f"--perturb {text!r}: the fourth field must be offset or velocity, got {kind!r}")
    return Perturbation(time=t, joint=parts[1], degrees=deg, kind=kind)
