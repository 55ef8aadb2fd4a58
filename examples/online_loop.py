"""Online mode, one step at a time: a controller loop that feeds the planner a measured state.

    python examples/online_loop.py [OUT_DIR]

The "robot" here executes the committed samples exactly, except that at t = 0.5 s its
stance hip is found 2 degrees off the plan (a push); the planner re-plans from that
measured state. A real controller would measure q and qdot instead.
"""
import math
import sys

import snapopt
from snapopt.online import Planner

out = sys.argv[1] if len(sys.argv) > 1 else "example-online"

problem = snapopt.Problem("paper", "walk")
planner = Planner(problem, solver="nlp", window=0.6, commit=0.1)   # solves each window length once first
print(f"{problem}; window {planner.window_s:g} s, commit {planner.commit_s:g} s, "
      f"prepared in {planner.prepare_time_s:.2f} s")

hip = problem.joints.index("hip_st")
pushed = False
while not planner.done:
    measured = None
    t = problem.t[planner.c]
    if not pushed and t >= 0.5:
        # the state at the last committed sample, as a controller would measure it
        q = planner.executed[planner.c].copy()
        q_prev = planner.executed[planner.c - 1].copy()
        q[hip] += math.radians(2.0)
        q_prev[hip] += math.radians(2.0)
        measured = {"q": q, "qdot": (q - q_prev) / problem.dt}
        pushed = True
    seg = planner.step(measured)
    w = seg.solution
    print(f"t = {seg.t[0]:.2f}-{seg.t[-1]:.2f} s: step {1000 * seg.step_time_s:6.1f} ms "
          f"(CPU {1000 * seg.step_cpu_s:5.1f} ms){' MISSED' if seg.deadline_missed else ''}, "
          f"window {'feasible' if w is not None and w.feasible else 'rejected'}"
          f"{', measured state' if seg.measured else ''}{'; ' + seg.message if seg.message else ''}")

solution = planner.solution()           # the executed trajectory, judged on the whole motion
print(solution.summary())
if solution.message:
    print(f"note: {solution.message}")
solution.save(out)
snapopt.plot.report(solution, out)
from snapopt.online_plot import save_online_figure   # noqa: E402 - matplotlib only when drawing
save_online_figure(solution, out)
after = [s for s in planner.segments if s.measured]
recovered = any(s.solution is not None and s.solution.feasible for s in planner.segments[after[0].index:][:2])
print("re-planned feasibly within two segments of the push" if recovered else "did not recover from the push")
sys.exit(0 if recovered else 3)
