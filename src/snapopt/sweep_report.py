"""A study's summary, from its records: ``sweep.md`` and the figures (matplotlib, Agg).

- ``sweep.md``: per solver the success rate (feasible by the evaluator), the statuses and the
  times; per axis value and solver the success rate and the median solve time.
- ``feasibility.png``: the share of feasible points over two axes (the study's
  ``[summary] map``, else its first two numeric axes), one panel per solver; with one
  numeric axis, the success rate against it.
- ``distributions.png``: solve time and objective per solver.
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from .atomic import atomic_write_text

SOLVED = ("converged", "max_iterations", "infeasible", "failed")


def _median(v):
    v = [x for x in v if x is not None]
    return float(np.median(v)) if v else None


def _ms(v):
    return "-" if v is None else f"{v * 1000:.3g}"


def _g(v):
    return "-" if v is None else f"{v:.4g}"


def _solvers(records):
    return list(dict.fromkeys(r["solver"] for r in records))


def solver_rows(records) -> list[dict]:
    """Per solver: points, feasible, success rate, statuses, median/p90 solve time, iterations, objective."""
    out = []
    for s in _solvers(records):
        rs = [r for r in records if r["solver"] == s]
        ok = sum(bool(r["feasible"]) for r in rs)
        times = [r["solve_time_s"] for r in rs if r.get("solve_time_s") is not None]
        out.append({"solver": s, "n": len(rs), "feasible": ok, "rate": ok / len(rs),
                    "statuses": {st: [r["status"] for r in rs].count(st)
                                 for st in dict.fromkeys(r["status"] for r in rs)},
                    "solve_median_s": _median(times),
                    "solve_p90_s": float(np.percentile(times, 90)) if times else None,
                    "wall_median_s": _median([r.get("wall_time_s") for r in rs]),
                    "iterations_median": _median([r.get("iterations") for r in rs]),
                    "objective_median": _median([r.get("objective") for r in rs if r["feasible"]])})
    return out


def axis_rows(records, field) -> list[tuple]:
    """(value, {solver: (feasible, n, median solve time)}) per value of ``field``, in axis order."""
    cells = defaultdict(list)
    values = list(dict.fromkeys(r[field] for r in records))
    for r in records:
        cells[(r[field], r["solver"])].append(r)
    out = []
    for v in values:
        row = {}
        for s in _solvers(records):
            rs = cells.get((v, s), [])
            if rs:
                row[s] = (sum(bool(r["feasible"]) for r in rs), len(rs),
                          _median([r.get("solve_time_s") for r in rs]))
        out.append((v, row))
    return out


def map_axes(study) -> list[str]:
    if study.map_axes:
        return list(study.map_axes)
    from .errors import is_number
    return [a.field for a in study.axes if a.field != "solver" and all(is_number(v) for v in a.values)][:2]


def markdown(study, records, meta, figures) -> str:
    n = study.n_points
    lines = [f"# Sweep `{study.name}`", ""]
    if study.description:
        lines += [study.description, ""]
    axes = ", ".join(f"{a.field} ({len(a.values)} value{'s' * (len(a.values) > 1)}"
                     f"{', mode ' + a.mode if a.mode != 'set' else ''})" for a in study.axes) or "none"
    lines.append(f"Study `{study.source}` (fingerprint {study.fingerprint()}): {n} points; axes: {axes}"
                 + (f"; perturbation ±{study.perturb_deg:g}° on every snapshot angle, {study.perturb_count} "
                    f"draws, seed {study.seed}" if study.perturb_count else "") + ".")
    state = "complete" if meta.get("complete") else "INCOMPLETE (interrupted or errors; `--resume` finishes it)"
    lines.append(f"Run: started {meta.get('started_utc')}, finished {meta.get('finished_utc')}, "
                 + (f"{meta.get('wall_s', 0):.1f} s wall, {meta.get('workers')} workers"
                    + (f" on {meta['scheduler']}" if meta.get("scheduler") else " (LocalCluster)")
                    if meta.get("workers") else "nothing left to solve in this run")
                 + f"; {len(records)} of {n} points recorded, {state}.")
    hosts = sorted({r["host"] for r in records if r.get("host")})
    if hosts:
        lines.append(f"Hosts: {', '.join(hosts)}.")
    lines += ["", "Success = feasible by the evaluator (`snapopt.evaluate`), over every recorded point of "
              "the solver (invalid points and errors count as failures). Times are the solver's own "
              "solve time (build excluded); wall = the whole task (the Problem, the build and the solve).", "",
              "## Per solver", "",
              "| solver | points | feasible | success rate | statuses | median solve [ms] | p90 solve [ms] "
              "| median wall [ms] | median iterations | median objective (feasible) |",
              "|---|---:|---:|---:|---|---:|---:|---:|---:|---:|"]
    for r in solver_rows(records):
        st = ", ".join(f"{k} {v}" for k, v in r["statuses"].items())
        lines.append(f"| {r['solver']} | {r['n']} | {r['feasible']} | {r['rate']:.0%} | {st} | "
                     f"{_ms(r['solve_median_s'])} | {_ms(r['solve_p90_s'])} | {_ms(r['wall_median_s'])} | "
                     f"{_g(r['iterations_median'])} | {_g(r['objective_median'])} |")
    solvers = _solvers(records)
    for a in study.axes:
        if a.field == "solver":
            continue
        lines += ["", f"## By {a.field}" + (f" ({a.mode})" if a.mode != "set" else ""), "",
                  "Each cell: success rate (feasible / points), median solve time.", "",
                  f"| {a.field} | " + " | ".join(solvers) + " |", "|---:|" + "---:|" * len(solvers)]
        for v, row in axis_rows(records, a.field):
            cells = [f"{ok / k:.0%} ({ok}/{k}), {_ms(t)} ms" if s in row else "-"
                     for s in solvers for ok, k, t in [row.get(s, (0, 1, None))]]
            lines.append(f"| {v:g} | " + " | ".join(cells) + " |" if isinstance(v, float)
                         else f"| {v} | " + " | ".join(cells) + " |")
    if figures:
        lines += ["", "## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figures]
    errs = [r for r in records if r["status"] in ("error", "invalid")]
    if errs:
        lines += ["", f"## Errors and invalid points ({len(errs)}; the first 20)", ""]
        for r in errs[:20]:
            lines.append(f"- point {r['index']} (`{r['id']}`, {r['solver']}): {r['status']}: {r['message']}")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- figures

def _fig(w, h):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(w, h), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    from .atomic import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def feasibility_figure(study, records, path: Path) -> Path | None:
    axes = map_axes(study)
    solvers = _solvers(records)
    if not axes or not records:
        return None
    fig = _fig(3.6 * len(solvers) + 0.8, 3.4)
    if len(axes) == 1:
        f = axes[0]
        ax = fig.add_subplot()
        for s in solvers:
            rows = axis_rows([r for r in records if r["solver"] == s], f)
            ax.plot([v for v, _ in rows], [row[s][0] / row[s][1] for _, row in rows], "o-", label=s)
        ax.set_xlabel(f)
        ax.set_ylabel("share feasible")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{study.name}: feasible points", fontsize=9)
        return _save(fig, path)
    fx, fy = axes
    xs = next(list(a.values) for a in study.axes if a.field == fx)
    ys = next(list(a.values) for a in study.axes if a.field == fy)
    im = None
    for k, s in enumerate(solvers):
        grid = np.full((len(ys), len(xs)), np.nan)
        ok = np.zeros_like(grid)
        n = np.zeros_like(grid)
        for r in records:
            if r["solver"] == s and r[fx] in xs and r[fy] in ys:
                i, j = ys.index(r[fy]), xs.index(r[fx])
                n[i, j] += 1
                ok[i, j] += bool(r["feasible"])
        grid[n > 0] = ok[n > 0] / n[n > 0]
        ax = fig.add_subplot(1, len(solvers), k + 1)
        ax.set_facecolor("0.85")
        im = ax.imshow(np.ma.masked_invalid(grid), origin="lower", cmap="RdYlGn", vmin=0, vmax=1,
                       aspect="auto")
        for i in range(len(ys)):
            for j in range(len(xs)):
                if n[i, j]:
                    ax.text(j, i, f"{int(ok[i, j])}/{int(n[i, j])}" if n[i, j] > 1 else
                            ("ok" if ok[i, j] else "x"), ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(xs)), [f"{v:.3g}" for v in xs], fontsize=7)
        ax.set_yticks(range(len(ys)), [f"{v:.3g}" for v in ys], fontsize=7)
        ax.set_xlabel(fx)
        if k == 0:
            ax.set_ylabel(fy)
        ax.set_title(f"{s}", fontsize=9)
    fig.colorbar(im, ax=fig.axes, label="share feasible", shrink=0.9)
    fig.suptitle(f"{study.name}: feasible points (grey: not solved)", fontsize=9)
    return _save(fig, path)


def distributions_figure(study, records, path: Path) -> Path | None:
    solvers = _solvers(records)
    times = [[r["solve_time_s"] * 1000 for r in records if r["solver"] == s and r.get("solve_time_s")]
             for s in solvers]
    objs = [[r["objective"] for r in records if r["solver"] == s and r["feasible"]
             and r.get("objective") is not None and r["objective"] > 0] for s in solvers]
    if not any(times):
        return None
    fig = _fig(8.0, 3.4)
    for k, (data, label) in enumerate(((times, "solve time [ms]"), (objs, "objective (feasible points)"))):
        ax = fig.add_subplot(1, 2, k + 1)
        keep = [(s, d) for s, d in zip(solvers, data) if d]
        if keep:
            ax.boxplot([d for _, d in keep], tick_labels=[f"{s}\n(n={len(d)})" for s, d in keep], whis=(5, 95))
            ax.set_yscale("log")
        else:
            ax.text(0.5, 0.5, "no data", ha="center", transform=ax.transAxes)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"{study.name}: per solver (boxes: quartiles, whiskers: 5-95 %)", fontsize=9)
    return _save(fig, path)


def write(study, records, out: Path, meta: dict) -> list[Path]:
    """Write feasibility.png, distributions.png and sweep.md into ``out``; return the files written."""
    out = Path(out)
    figs = [f for f in (feasibility_figure(study, records, out / "feasibility.png"),
                        distributions_figure(study, records, out / "distributions.png")) if f is not None]
    md = out / "sweep.md"
    atomic_write_text(md, markdown(study, records, meta, figs))
    return figs + [md]
