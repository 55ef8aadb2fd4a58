"""The online-mode figure (matplotlib, Agg): segment solve times against the commit period
and, after a push, the plan of the pushed joint before and after it. Drawn from a stitched
Solution alone (its ``history`` and ``info["online"]``)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .plot import _fig, _save, _title


def online_figure(sol):
    """Top: each segment's step time [ms] at the time it starts, the commit period as the
    real-time line, missed deadlines and rejected windows marked. Bottom (with a push): the
    pushed joint's plan before and after the push and the executed trajectory [deg]."""
    info = sol.info.get("online", {})
    rows = [r for r in sol.history if "step_time_s" in r]
    pushes = info.get("perturbations") or []
    fig = _fig(7.0, 6.0 if pushes else 3.6)
    axes = fig.subplots(2 if pushes else 1, 1, squeeze=False)[:, 0]
    ax = axes[0]
    t = np.array([r["t_s"] for r in rows])
    ms = np.array([1000 * r["step_time_s"] for r in rows])
    commit_ms = 1000 * float(info.get("commit_s", np.nan))
    ok = np.array([not r["deadline_missed"] and not r["fallback"] for r in rows], dtype=bool)
    ax.bar(t, ms, width=0.8 * float(info.get("commit_s", 0.01)), align="edge",
           color=np.where(ok, "C0", "C3") if len(rows) else "C0", label="step time (solve + set-up)")
    ax.axhline(commit_ms, color="k", lw=1.2, ls="--", label=f"commit period {commit_ms:g} ms (real time)")
    for r in rows:
        if r["fallback"]:
            ax.annotate("rejected: tail kept", (r["t_s"], 1000 * r["step_time_s"]), fontsize=7,
                        color="C3", rotation=90, va="bottom")
    ax.set_xlabel("segment start [s]")
    ax.set_ylabel("time per segment [ms]")
    med = info.get("median_step_time_s")
    ax.set_title(f"{_title(sol)}\nwindow {info.get('window_s', 0):g} s, commit {info.get('commit_s', 0):g} s: "
                 f"median {1000 * med if med is not None else float('nan'):.1f} ms, "
                 f"{info.get('deadline_misses', 0)} missed, {info.get('fallbacks', 0)} rejected", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if pushes:
        ax = axes[1]
        p = sol.problem
        for i, x in enumerate(pushes):
            j = p.joints.index(x["joint"])
            c = f"C{i % 10}"
            ax.plot(p.t, np.degrees(np.asarray(x["plan_before_rad"], float)), ":", color=c,
                    label=f"{x['joint']}: plan before the push")
            if x.get("plan_after_rad") is not None:
                ax.plot(p.t, np.degrees(np.asarray(x["plan_after_rad"], float)), "--", color=c,
                        label=f"{x['joint']}: plan after it")
            ax.plot(p.t, np.degrees(sol.q[:, j]), "-", color=c, lw=1.8, alpha=0.6,
                    label=f"{x['joint']}: executed")
            ax.axvline(x["time_s"], color="0.4", lw=0.8)
            rec = x.get("recovered_after_segments")
            ax.annotate(f"push {x['degrees']:+g}° ({x['kind']}); "
                        + (f"feasible again after {rec} segment(s)" if rec else "not recovered"),
                        (x["time_s"], 1.0 - 0.08 * (i + 1)), xycoords=("data", "axes fraction"), fontsize=7)
        ax.plot(p.t, np.degrees(p.q_ref[:, p.joints.index(pushes[0]["joint"])]), color="0.6", lw=0.8,
                label="reference")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("joint angle [deg]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return fig


def save_online_figure(sol, directory) -> Path:
    """Write ``online.png`` into ``directory`` (atomically)."""
    return _save(online_figure(sol), Path(directory) / "online.png")
