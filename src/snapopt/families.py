"""What the benchmark, its speed sections and the sweeps share: the perturbed family of a
problem (every snapshot angle + U(-deg, deg), seeded) and the fit of time against K."""
from __future__ import annotations

import math
import warnings

import numpy as np

from .errors import InputError

MAX_DRAWS_PER_INSTANCE = 20   # a family draw whose Problem is invalid is drawn again, this many times at most


def perturbed_family(problem, n: int, deg: float, seed: int):
    """``n`` valid Problems from the motion of ``problem``, every snapshot angle + U(-deg, deg), clipped.

    A draw whose Problem is invalid (InputError) is recorded and drawn again from the same
    Generator; the warnings a valid one gives (e.g. the reference swing ankle dipping below
    the ground) are kept with the instance. Returns (problems, instances, rejected).
    """
    from .motion import motion_from_dict
    from .problem import Problem
    model, motion = problem.model, problem.motion
    base = _motion_table(motion)
    lim = {j: (math.degrees(lo), math.degrees(hi)) for j, (lo, hi) in zip(model.joints, model.limits)}
    rng = np.random.default_rng(seed)
    problems, instances, rejected = [], [], []
    draw = 0
    while len(problems) < n:
        if draw >= MAX_DRAWS_PER_INSTANCE * n:
            raise InputError(f"--perturb {deg:g}: only {len(problems)} of {draw} perturbed motions are valid "
                             f"problems (last: {rejected[-1]['reason']}); use a smaller --perturb")
        table = dict(base, name=f"{motion.name}+perturb{deg:g}#{len(problems)}")
        snaps = []
        for s in base["snapshots"]:
            angles = {}
            for j in model.joints:   # a fixed order, so that a seed means the same draw
                if j not in s["angles"]:  # a foot's ankle left out keeps its sole flat
                    continue
                a = float(s["angles"][j]) + float(rng.uniform(-deg, deg))
                angles[j] = float(min(max(a, lim[j][0]), lim[j][1]))
            snaps.append({"t": s["t"], "angles": angles})
        table["snapshots"] = snaps
        draw += 1
        try:
            with warnings.catch_warnings(record=True) as caught:  # kept with the instance, not on stderr
                warnings.simplefilter("always")
                p = Problem(model, motion_from_dict(table, source=f"family draw {draw - 1}"),
                            sample_time=problem.dt)
        except InputError as e:
            rejected.append({"draw": draw - 1, "reason": str(e)})
            continue
        instances.append({"instance": len(problems), "draw": draw - 1, "K": p.K,
                          "warnings": [f"{w.category.__name__}: {w.message}" for w in caught],
                          "snapshots_deg": snaps})
        problems.append(p)
    return problems, instances, rejected


def _motion_table(motion) -> dict:
    """The motion as a motion-file table (degrees), whichever form ``Motion.to_dict`` has."""
    from .motion import _MOTION_KEYS
    d = dict(motion.to_dict())
    if "band_kind" in d:  # older to_dict: band + band_kind
        kind = d.pop("band_kind")
        if kind == "absolute":
            d["band_absolute"] = d.pop("band")
    return {k: v for k, v in d.items() if v is not None and k in _MOTION_KEYS}


def fit_exponent(points) -> dict:
    """Least squares of log t = p log K + c over (K, t) with t > 0; p is None with fewer than 2 sizes."""
    pts = [(k, t) for k, t in points if t is not None and t > 0]
    ks = sorted({k for k, _ in pts})
    if len(ks) < 2:
        return {"p": None, "log_c": None, "sizes": ks}
    lk = np.log([k for k, _ in pts])
    lt = np.log([t for _, t in pts])
    p, c = np.polyfit(lk, lt, 1)
    return {"p": float(p), "log_c": float(c), "sizes": ks}
