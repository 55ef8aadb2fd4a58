"""Report figures (matplotlib, Agg, PNG): zmp, momentum, convergence, stick, animation.

Figures are drawn on Agg canvases without pyplot, so nothing opens a window and nothing
shares global state; ``show=True`` opens the saved figures afterwards.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from . import physics
from .atomic import atomic_path

FLOOR = 1e-7  # violations of exactly 0 drawn at this floor on the log axis


def _fig(w=7.0, h=3.6):
    fig = Figure(figsize=(w, h), dpi=130, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip("."))
    return path


def _title(sol) -> str:
    p = sol.problem
    return f"{p.model.name} / {p.motion.name}, solver {sol.solver}: {sol.status}"


def zmp_figure(sol):
    """Initial and final ZMP against the support bounds (paper Figs. 8a, 9a)."""
    p = sol.problem
    fig = _fig()
    ax = fig.add_subplot()
    ax.plot(p.t, sol.initial["zmp"] * 100, "--", color="0.5", label="initial (interpolated)")
    ax.plot(p.t, sol.zmp * 100, color="C0", lw=1.8, label=f"final ({sol.solver})")
    if p.contacts:   # a walk: the bounds step with the supports (world frame)
        ax.step(p.t, p.zmp_upper * 100, where="mid", color="C3", lw=1, label="front toe of the support region")
        ax.step(p.t, p.zmp_lower * 100, where="mid", color="C2", lw=1, label="rear heel of the support region")
    else:
        ax.plot(p.t, p.zmp_upper * 100, color="C3", lw=1, label=f"toe bound (+{p.model.toe * 100:g} cm)")
        ax.plot(p.t, p.zmp_lower * 100, color="C2", lw=1, label=f"heel bound (−{p.model.heel * 100:g} cm)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("ZMP x [cm]")
    ax.set_title(_title(sol), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def momentum_figure(sol):
    """Initial and final normalised CM angular momentum against ±band (Figs. 8b, 9b)."""
    p = sol.problem
    fig = _fig()
    ax = fig.add_subplot()
    ax.plot(p.t, sol.initial["hn"], "--", color="0.5", label="initial (interpolated)")
    ax.plot(p.t, sol.hn, color="C0", lw=1.8, label=f"final ({sol.solver})")
    ax.axhline(p.band_n, color="C3", lw=1, label=f"±band ({p.band_n:g})")
    ax.axhline(-p.band_n, color="C3", lw=1)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("h_C,y / (M H V)" if p.motion.band_kind == "normalized" else "h_C,y [kg m²/s]")
    ax.set_title(_title(sol), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def convergence_figure(sol):
    """The two criteria every backend's history holds, per iteration, on a log axis."""
    fig = _fig()
    ax = fig.add_subplot()
    h = sol.history
    series = (("max_zmp_violation_m", "o-", "max ZMP violation [m]"),
              ("max_momentum_violation", "s-", "max |h_n| − band"))
    for key, style, label in series:
        rows = [(r.get("iteration", i), r[key]) for i, r in enumerate(h) if r.get(key) is not None]
        if rows:
            it, v = zip(*rows)
            ax.semilogy(it, np.maximum(v, FLOOR), style, ms=3, label=label)
    if not h:
        ax.text(0.5, 0.5, "no iteration history", transform=ax.transAxes, ha="center", color="0.4")
    tols = {sol.problem.zmp_tol, sol.problem.momentum_tol}
    for tol in sorted(tols):
        ax.axhline(tol, color="0.4", ls=":", lw=1, label=f"tolerance {tol:g}")
    ax.set_xlabel("iteration")
    ax.set_ylabel(f"violation (0 drawn at {FLOOR:g})")
    ax.set_title(_title(sol), fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


def _frame_indices(p, frames=12, spacing=1 / 14):
    times = np.arange(frames) * spacing
    if times[-1] > p.t[-1]:
        times = np.linspace(0, p.t[-1], frames)
    return [int(np.argmin(np.abs(p.t - t))) for t in times]


def _draw_posture(ax, p, q, zmp, dx=0.0, color="k"):
    kin = p.kin
    px, pz = physics.points(kin, q[None, :], kin.prox)
    ex, ez = physics.points(kin, q[None, :], kin.dist)
    for a, b, c, d in zip(px[0], pz[0], ex[0], ez[0]):
        ax.plot([a + dx, c + dx], [b, d], "-", color=color, lw=1.6, solid_capstyle="round")
    x, z = physics.mass_positions(kin, q[None, :])
    ax.scatter(x[0] + dx, z[0], s=6 + 60 * p.w / p.w.max(), color="C1", zorder=3)
    g = -p.model.ankle_height   # the ground (sole) plane, where the ZMP is taken
    ax.plot([-p.model.heel + dx, p.model.toe + dx], [g, g], color="C0", lw=3, solid_capstyle="butt")
    if np.isfinite(zmp):
        ax.plot([zmp + dx], [g], marker="^", color="C3", ms=5, zorder=4)


def _draw_walk_frame(ax, p, ends, x, z, zmp, k, color, level):
    """One frame of a walk in the world frame: the links, the masses, the ZMP and the
    support region of sample k drawn as a bar just under the floor at depth ``level``."""
    x0, z0, x1, z1 = (e[k] for e in ends)
    for a, b, c, d in zip(x0, z0, x1, z1):
        ax.plot([a, c], [b, d], "-", color=color, lw=1.3, solid_capstyle="round")
    ax.scatter(x[k], z[k], s=4 + 40 * p.w / p.w.max(), color=color, zorder=3)
    ax.plot([p.zmp_lower[k], p.zmp_upper[k]], [level, level], color=color, lw=3, solid_capstyle="butt")
    if np.isfinite(zmp):
        ax.plot([zmp], [level], marker="^", color="C3", ms=4, zorder=4)


def _draw_footprints(ax, p):
    """Every contact's sole on the floor (grey)."""
    feet = {f.name: f for f in p.model.feet}
    for c in p.contacts:
        f = feet[c.foot]
        ax.plot([c.x - f.heel, c.x + f.toe], [0, 0], color="0.55", lw=5, alpha=0.5, solid_capstyle="butt")


def walk_stick_figure(sol, frames=12):
    """A walk: frames evenly spread over the motion, in the world frame, travelling over the
    footprints (grey); under the floor each frame's support region in its colour, ZMP ▲."""
    p = sol.problem
    idx = [int(round(k)) for k in np.linspace(0, p.K, frames)]
    ends = p.link_ends(sol.q)
    x, z = sol.points
    fig = _fig(11, 3.6)
    ax = fig.add_subplot()
    _draw_footprints(ax, p)
    cmap = __import__("matplotlib").colormaps["viridis"]
    depth = 0.012 * p.model.H
    for i, k in enumerate(idx):
        _draw_walk_frame(ax, p, ends, x, z, sol.zmp[k], k, cmap(i / max(frames - 1, 1)), -(i + 1) * depth)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.7", lw=0.8, zorder=0)
    ax.set_xlabel("x [m] (world)")
    ax.set_ylabel("z [m]")
    ax.set_title(f"{_title(sol)}: {frames} frames {p.t[idx[1]] - p.t[idx[0]]:.2f} s apart; grey: footprints, "
                 "bars under the floor: each frame's support region, red ▲: ZMP", fontsize=8)
    return fig


def stick_figure(sol, frames=12, spacing=1 / 14):
    """Frames of the final motion, 1/14 s apart, side by side (paper Fig. 10); a walk
    travels over its footprints instead (walk_stick_figure)."""
    p = sol.problem
    if p.contacts:
        return walk_stick_figure(sol, frames)
    idx = _frame_indices(p, frames, spacing)
    gap = 1.1 * (p.model.heel + p.model.toe) + 0.25 * p.model.H
    fig = _fig(11, 3.2)
    ax = fig.add_subplot()
    for i, k in enumerate(idx):
        _draw_posture(ax, p, sol.q[k], sol.zmp[k], dx=i * gap)
        ax.text(i * gap, -0.08 * p.model.H, f"{i + 1}", ha="center", fontsize=8)
    ax.set_aspect("equal")
    ax.axhline(-p.model.ankle_height, color="0.7", lw=0.8, zorder=0)
    ax.set_yticks([0, round(p.model.H / 2, 2), round(p.model.H, 2)])
    ax.set_xticks([])
    ax.set_ylabel("z [m]")
    ax.set_title(f"{_title(sol)} — frames {1000 * (p.t[idx[1]] - p.t[idx[0]]):.0f} ms apart "
                 f"(nearest samples to {1000 * spacing:.1f} ms); "
                 "blue: stance foot, red ▲: ZMP", fontsize=9)
    return fig


def save_animation(sol, path: Path, fps: int = 25) -> Path:
    """An animated GIF of the final motion (Pillow writer)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    p = sol.problem
    step = max(1, int(round(1 / (fps * p.dt))))
    ks = list(range(0, p.K + 1, step))
    fig = _fig(4, 4)
    ax = fig.add_subplot()

    if p.contacts:
        ends = p.link_ends(sol.q)
        x, z = sol.points
        lo, hi = float(np.min(p.zmp_lower)), float(np.max(p.zmp_upper))

    def draw(k):
        ax.clear()
        if p.contacts:   # a walk travels over its footprints, with its support region
            _draw_footprints(ax, p)
            _draw_walk_frame(ax, p, ends, x, z, sol.zmp[k], k, "k", -0.015 * p.model.H)
            ax.set_xlim(lo - 0.4 * p.model.H, hi + 0.4 * p.model.H)
            ax.set_ylim(-0.1 * p.model.H, 1.05 * p.model.H)
            ax.set_aspect("equal")
            ax.set_title(f"t = {p.t[k]:.2f} s", fontsize=9)
            return
        _draw_posture(ax, p, sol.q[k], sol.zmp[k])
        ax.set_xlim(-0.6 * p.model.H, 0.6 * p.model.H)
        ax.set_ylim(-0.1 * p.model.H, 1.05 * p.model.H)
        ax.set_aspect("equal")
        ax.set_title(f"t = {p.t[k]:.2f} s", fontsize=9)

    anim = FuncAnimation(fig, draw, frames=ks)
    with atomic_path(path) as tmp:
        anim.save(tmp, writer=PillowWriter(fps=fps))
    return path


def report(sol, directory, animate: bool = False, show: bool = False) -> list[Path]:
    """Write zmp.png, momentum.png, convergence.png, stick.png (and animation.gif) into ``directory``."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    figs = {"zmp.png": zmp_figure(sol), "momentum.png": momentum_figure(sol),
            "convergence.png": convergence_figure(sol), "stick.png": stick_figure(sol)}
    paths = [_save(f, out / name) for name, f in figs.items()]
    if animate:
        paths.append(save_animation(sol, out / "animation.gif"))
    if show:
        _show(paths)
    return paths


def _show(paths) -> None:
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    for path in paths:
        if path.suffix == ".png":
            f = plt.figure()
            f.figimage(mpimg.imread(path))
    plt.show()
