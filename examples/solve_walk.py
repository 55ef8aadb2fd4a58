"""The library end to end: solve the bundled walk with the paper's scheme and draw the report.

    python examples/solve_walk.py [OUT_DIR]
"""
import sys

import snapopt

out = sys.argv[1] if len(sys.argv) > 1 else "example-walk"

model = snapopt.load_model("paper")          # bundled name, or a path to a model TOML file
motion = snapopt.load_motion("walk")
problem = snapopt.Problem(model, motion)      # sample_time=... overrides the motion's dt
print(problem)

solution = snapopt.solve(problem, solver="iterative")
print(solution.summary())
print(f"initial ZMP range [{min(solution.initial['zmp'][1:-1]):.3f}, {max(solution.initial['zmp'][1:-1]):.3f}] m"
      f" -> final [{min(solution.zmp[1:-1]):.3f}, {max(solution.zmp[1:-1]):.3f}] m"
      f" (bounds [-{model.heel}, {model.toe}])")

solution.save(out)                            # solution.json + trajectory.csv
snapopt.plot.report(solution, out)            # zmp.png, momentum.png, convergence.png, stick.png
again = snapopt.load_solution(out)            # reads solution.json back
assert again.feasible == solution.feasible
sys.exit(0 if solution.feasible else 3)
