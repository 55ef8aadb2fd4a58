"""Figures of ``snapopt verify`` (matplotlib Agg, Pillow for the GIF), written atomically.

``<stem>_zmp.png``: the file's ZMP on the samples, the playback's ZMP between them,
the foot's bounds and, with a simulation, the measured centre of pressure against the
planned one and the sole's tilt. ``<stem>_sim.gif`` (simulation only): the simulated robot
beside the planned one, 25 frames per second of motion time.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .atomic import atomic_path

GIF_FPS = 25


def _fig(w, h):
    fig = Figure(figsize=(w, h), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def zmp_figure(report, series):
    sim = series.get("sim")
    fig = _fig(7.5, 5.2 if sim else 3.8)
    axes = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1)) if sim else [fig.add_subplot()]
    ax = axes[0]
    dn, ident = series["dense"], series["id"]
    ax.plot(dn["t"], dn["upper"] * 100, color="C3", lw=1, label="toe bound")
    ax.plot(dn["t"], dn["lower"] * 100, color="C2", lw=1, label="heel bound")
    ax.plot(dn["t"], dn["zmp"] * 100, color="0.55", lw=1, label=f"planned ZMP, {report['between_samples']['playback']} playback (MuJoCo)")
    ax.plot(ident["t"], ident["zmp_matched"] * 100, ".", ms=3, color="C0", label="planned ZMP on the samples (MuJoCo)")
    if sim:
        ax.plot(sim["t"], sim["plan_cop"] * 100, "--", color="C1", lw=1,
                label="planned centre of pressure (with the sole's weight)")
        ax.plot(sim["t"], sim["cop"] * 100, color="C4", lw=1.4, label="simulated centre of pressure")
    lo, hi = float(np.nanmin(dn["lower"])), float(np.nanmax(dn["upper"]))
    span = hi - lo
    ax.set_ylim((lo - 0.5 * span) * 100, (hi + 0.5 * span) * 100)
    ax.set_ylabel("x [cm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    verdict = "passed" if report["passed"] else "FAILED: " + ", ".join(report["failed"])
    ax.set_title(f"verify {Path(report['solution']).name} ({report['solver']}, {report['trajectory']}): "
                 f"{verdict}", fontsize=8)
    if sim:
        axes[1].plot(sim["t"], sim["tilt"], color="C4")
        axes[1].set_ylabel("sole tilt [deg]")
        axes[1].grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    return fig


def _save_png(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def sim_gif(report, series, path: Path) -> Path:
    from PIL import Image
    sim = series["sim"]
    t = sim["t"]
    frames_t = np.arange(0.0, t[-1] + 1e-9, 1.0 / GIF_FPS)
    idx = np.searchsorted(t, frames_t).clip(0, len(t) - 1)
    pts = np.concatenate([np.array(sim["links_sim"]).reshape(-1, 2), np.array(sim["links_plan"]).reshape(-1, 2)])
    xmin, xmax = min(pts[:, 0].min(), sim["heel"]) - 0.1, max(pts[:, 0].max(), sim["toe"]) + 0.1
    zmax = pts[:, 1].max() + 0.1
    images = []
    fig = Figure(figsize=(7.0, 4.2), dpi=90)
    FigureCanvasAgg(fig)
    axs = fig.subplots(1, 2, sharey=True)
    art = []
    nlinks = len(sim["links_sim"][0])
    for ax, title in zip(axs, ("planned", "simulated (MuJoCo)")):
        ax.axhline(0, color="0.3", lw=1)
        links = [ax.plot([], [], color="C0", lw=2)[0] for _ in range(nlinks)]
        sole, = ax.plot([], [], color="C2", lw=4)
        mark, = ax.plot([], [], "^", color="C3", ms=8)
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(-0.1, zmax)
        ax.set_aspect("equal")
        art.append((ax, title, links, sole, mark))
    heel_toe = np.array([sim["heel"], sim["toe"]])
    for k in idx:
        for (ax, title, links, sole, mark), key in zip(art, ("links_plan", "links_sim")):
            for line, seg in zip(links, np.asarray(sim[key][k])):
                line.set_data(seg[:, 0], seg[:, 1])
            if key == "links_plan":
                sole.set_data(heel_toe, [0, 0])
                z = sim["plan_zmp"][k]
            else:
                x0, z0, tilt = sim["sole_pose"][k]
                c, s_ = np.cos(np.radians(tilt)), np.sin(np.radians(tilt))
                sole.set_data(x0 + c * heel_toe, z0 - s_ * heel_toe)
                z = sim["cop"][k]
            mark.set_data([z] if np.isfinite(z) else [], [0] if np.isfinite(z) else [])
            ax.set_title(f"{title}, t = {t[k]:.2f} s", fontsize=9)
        fig.canvas.draw()
        images.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()))
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / GIF_FPS),
                       loop=0)
    return path


def figures(report, series, out: Path, stem: str) -> list[Path]:
    files = [_save_png(zmp_figure(report, series), out / f"{stem}_zmp.png")]
    if "sim" in series:
        files.append(sim_gif(report, series, out / f"{stem}_sim.gif"))
    return files
