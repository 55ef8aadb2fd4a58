"""Playback of a sampled trajectory between its samples (docs/formats.md, "Playback").

snapopt imposes its criteria on the samples only, with the accelerations of eq. (19). A
controller that runs faster than the samples has to interpolate. Two playbacks:

- ``"snapopt"`` (the documented playback of ``trajectory.csv`` and of ``q`` in
  solution.json): in every joint, the piecewise cubic through the samples whose second
  derivative at each interior sample is the central second difference of eq. (19),
  a_k = (q_k+1 - 2 q_k + q_k-1) / dt^2 (a_0 = a_1, a_K = a_K-1), and varies linearly in
  between. Its accelerations are the ones the constraints were imposed with; its
  first derivative jumps at sample k by dt (2 a_k - a_k-1 - a_k+1) / 6 (third order in dt,
  reported by ``velocity_jumps``).
- ``"spline"``: scipy ``CubicSpline(t, q, bc_type="not-a-knot")``, what a controller most
  likely does with samples alone (C2, but its accelerations between the samples are not the
  constrained ones).
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

PLAYBACKS = ("snapopt", "spline")


def spline(t, q) -> CubicSpline:
    """The not-a-knot cubic spline of ``q`` [K+1, n] (rad) over the sample times ``t`` [K+1] (s)."""
    return CubicSpline(np.asarray(t, dtype=float), np.asarray(q, dtype=float), axis=0, bc_type="not-a-knot")


def sample_accelerations(t, q) -> np.ndarray:
    """a_k [K+1, n]: eq. (19)'s central second difference, the end rows copied from their neighbours."""
    q = np.asarray(q, dtype=float)
    dt = float(t[1] - t[0])
    a = np.empty_like(q)
    a[1:-1] = (q[2:] - 2 * q[1:-1] + q[:-2]) / dt**2
    a[0], a[-1] = a[1], a[-2]
    return a


class MatchedCubic:
    """The ``"snapopt"`` playback: ``self(ts, nu)`` is the nu-th derivative (nu = 0, 1, 2) at times ``ts``."""

    def __init__(self, t, q):
        self.t = np.asarray(t, dtype=float)
        self.q = np.asarray(q, dtype=float)
        self.dt = float(self.t[1] - self.t[0])
        self.a = sample_accelerations(self.t, self.q)

    def __call__(self, ts, nu: int = 0):
        ts = np.asarray(ts, dtype=float)
        scalar = ts.ndim == 0
        ts = np.atleast_1d(ts)
        h = self.dt
        k = np.clip(np.floor((ts - self.t[0]) / h + 1e-9).astype(int), 0, len(self.t) - 2)
        B = ((ts - self.t[k]) / h)[:, None]      # 0 at t_k, 1 at t_k+1
        A = 1.0 - B
        q0, q1, a0, a1 = self.q[k], self.q[k + 1], self.a[k], self.a[k + 1]
        if nu == 0:
            out = A * q0 + B * q1 + h * h / 6 * ((A**3 - A) * a0 + (B**3 - B) * a1)
        elif nu == 1:
            out = (q1 - q0) / h + h / 6 * (-(3 * A**2 - 1) * a0 + (3 * B**2 - 1) * a1)
        elif nu == 2:
            out = A * a0 + B * a1
        else:
            raise ValueError("nu must be 0, 1 or 2")
        return out[0] if scalar else out


def playback(t, q, kind: str = "snapopt"):
    """The playback ``kind`` (one of PLAYBACKS) of q [K+1, n]: a callable f(ts, nu)."""
    if kind == "snapopt":
        return MatchedCubic(t, q)
    if kind == "spline":
        return spline(t, q)
    raise ValueError(f"unknown playback {kind!r}; expected one of {PLAYBACKS}")


def velocity_jumps(t, q) -> np.ndarray:
    """|jump| of the ``"snapopt"`` playback's rate at the interior samples, [K-1, n] rad/s."""
    a = sample_accelerations(t, q)
    dt = float(t[1] - t[0])
    return np.abs(dt * (2 * a[1:-1] - a[:-2] - a[2:]) / 6)


def dense_times(t0: float, t1: float, rate: float) -> np.ndarray:
    """Times from ``t0`` to ``t1`` inclusive every 1/``rate`` s (the last step may be shorter)."""
    n = int(np.floor((t1 - t0) * rate + 1e-9))
    ts = t0 + np.arange(n + 1) / rate
    return ts if ts[-1] >= t1 - 1e-12 else np.append(ts, t1)


def resample(t, q, rate: float, kind: str = "snapopt", t0: float | None = None, t1: float | None = None):
    """(times, q, qdot, qddot) of the playback ``kind`` at ``rate`` Hz over [t0, t1] (default: all of t)."""
    s = playback(t, q, kind)
    ts = dense_times(t[0] if t0 is None else t0, t[-1] if t1 is None else t1, rate)
    return ts, s(ts), s(ts, 1), s(ts, 2)
