"""Speed sections of ``snapopt bench``: the NLP's warm re-solve and the large-K scaling run.

- ``warm_resolve``: a perturbed family at each amplitude (every snapshot angle + U(-deg, deg),
  ``families.perturbed_family``); each instance solved cold (from its reference) and warm (from
  the unperturbed motion's NLP Solution, ``warm_start=sol``), interleaved.
- ``scaling_to``: K = 100, 300, 1000, 3000, 10000 (up to N), one fresh subprocess per size and
  solver, so that each size's peak resident memory (``ru_maxrss``) is its own; the solve
  time, build time, iterations and the fitted exponent of time ~ K^p.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np

SIZES = (100, 300, 1000, 3000, 10000)
WARM_DEGS = (0.5, 2.0)


def warm_resolve(problem, n: int, seed: int = 0, degs=WARM_DEGS) -> list[dict]:
    """Cold vs warm NLP solves of ``n`` perturbed motions per amplitude in ``degs``."""
    import snapopt
    from .families import perturbed_family
    base = snapopt.solve(problem, solver="nlp")
    out = []
    for deg in degs:
        fam, _, _ = perturbed_family(problem, n, deg, seed)
        cold, warm = [], []
        for p in fam:
            c = snapopt.solve(p, solver="nlp")
            w = snapopt.solve(p, solver="nlp", warm_start=base)
            cold.append((c.solve_time_s, c.iterations, c.feasible))
            warm.append((w.solve_time_s, w.iterations, w.feasible))
        out.append({"perturb_deg": deg, "n": len(fam),
                    "cold_median_s": float(np.median([c[0] for c in cold])),
                    "warm_median_s": float(np.median([w[0] for w in warm])),
                    "warm_min_s": float(min(w[0] for w in warm)),
                    "cold_iterations": [c[1] for c in cold], "warm_iterations": [w[1] for w in warm],
                    "cold_feasible": sum(c[2] for c in cold), "warm_feasible": sum(w[2] for w in warm)})
    return out


_WORKER = r"""
import json, resource, sys, time, warnings
warnings.simplefilter("ignore")
import snapopt
model, motion, K, solver = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
m = snapopt.load_motion(motion)
p = snapopt.Problem(model, m, sample_time=m.duration / K)
t = time.perf_counter()
try:
    s = snapopt.solve(p, solver=solver)
    r = {"status": s.status, "feasible": bool(s.feasible), "iterations": int(s.iterations),
         "solve_s": s.solve_time_s, "build_s": s.build_time_s}
except snapopt.InputError as e:
    r = {"status": "refused", "message": str(e)}
r.update(K=p.K, solver=solver, wall_s=time.perf_counter() - t,
         peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
print(json.dumps(r))
"""


def _one(model: str, motion: str, K: int, solver: str, timeout: float) -> dict:
    try:
        r = subprocess.run([sys.executable, "-c", _WORKER, model, motion, str(K), solver],
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"K": K, "solver": solver, "status": f"timeout after {timeout:g} s"}
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode != 0 or not lines:
        last = (r.stderr.strip().splitlines() or ["no output"])[-1]
        return {"K": K, "solver": solver, "status": f"error: {last}"}
    return json.loads(lines[-1])


def scaling_to(N: int, solvers, model: str, motion: str, timeout: float = 900.0, progress=None) -> dict:
    """Sizes K in SIZES up to N (and N itself), one subprocess per size and solver."""
    from .families import fit_exponent
    sizes = sorted({k for k in SIZES if k <= N} | {int(N)})
    rows = []
    for K in sizes:
        for s in solvers:
            if progress:
                progress(f"scaling-to: {s} K = {K}")
            rows.append(_one(model, motion, K, s, timeout))
    fits = {}
    for s in solvers:
        pts = [(r["K"], r["solve_s"]) for r in rows if r["solver"] == s and r.get("feasible")]
        fits[s] = fit_exponent(pts)
    return {"sizes": sizes, "runs": rows, "fits": fits}


def _ms(v):
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{1000 * v:.1f}"


def markdown(warm, scal) -> str:
    L = []
    if warm:
        L += ["", "### NLP warm re-solve (from the unperturbed motion's Solution)", "",
              "| perturbation | instances | cold median | warm median | warm min | cold iterations | "
              "warm iterations | feasible cold / warm |", "|---|---:|---:|---:|---:|---|---|---|"]
        for w in warm:
            L.append(f"| ±{w['perturb_deg']:g}° | {w['n']} | {_ms(w['cold_median_s'])} | {_ms(w['warm_median_s'])} | "
                     f"{_ms(w['warm_min_s'])} | {min(w['cold_iterations'])}–{max(w['cold_iterations'])} | "
                     f"{min(w['warm_iterations'])}–{max(w['warm_iterations'])} | "
                     f"{w['cold_feasible']} / {w['warm_feasible']} |")
    if scal:
        L += ["", "### Scaling to K = " + str(max(scal["sizes"])) + " (one fresh process per size)", "",
              "| solver | K | status | iterations | build [ms] | solve [ms] | peak memory [MB] |",
              "|---|---:|---|---:|---:|---:|---:|"]
        for r in scal["runs"]:
            L.append(f"| {r['solver']} | {r['K']} | {r['status']} | {r.get('iterations', '–')} | "
                     f"{_ms(r.get('build_s'))} | {_ms(r.get('solve_s'))} | "
                     f"{r['peak_mb']:.0f} |" if "peak_mb" in r else
                     f"| {r['solver']} | {r['K']} | {r['status']} | – | – | – | – |")
        for s, f in scal["fits"].items():
            p = f.get("p") if isinstance(f, dict) else None
            L.append(f"\n{s}: solve time ~ K^p, p = {p:.2f} (goal ≤ 1.1)" if p is not None else f"\n{s}: no fit")
    return "\n".join(L) + "\n" if L else ""
