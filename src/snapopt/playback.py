"""Playback of a sampled trajectory between its samples (docs/formats.md, "Playback").

snapopt imposes its criteria on the samples only. A controller that runs faster than the
samples has to interpolate; the documented playback of ``trajectory.csv`` (and of ``q`` in
solution.json) is a not-a-knot cubic spline of every joint angle through all samples
(scipy ``CubicSpline(t, q, bc_type="not-a-knot")``), with its first and second
derivatives as the joint rates and accelerations.
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline


def spline(t, q) -> CubicSpline:
    """The playback spline of ``q`` [K+1, n] (rad) over the sample times ``t`` [K+1] (s)."""
    return CubicSpline(np.asarray(t, dtype=float), np.asarray(q, dtype=float), axis=0, bc_type="not-a-knot")


def dense_times(t0: float, t1: float, rate: float) -> np.ndarray:
    """Times from ``t0`` to ``t1`` inclusive every 1/``rate`` s (the last step may be shorter)."""
    n = int(np.floor((t1 - t0) * rate + 1e-9))
    ts = t0 + np.arange(n + 1) / rate
    return ts if ts[-1] >= t1 - 1e-12 else np.append(ts, t1)


def resample(t, q, rate: float, t0: float | None = None, t1: float | None = None):
    """(times, q, qdot, qddot) of the playback at ``rate`` Hz over [t0, t1] (default: all of t)."""
    s = spline(t, q)
    ts = dense_times(t[0] if t0 is None else t0, t[-1] if t1 is None else t1, rate)
    return ts, s(ts), s(ts, 1), s(ts, 2)
