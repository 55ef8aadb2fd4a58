"""How much memory an nlp or qp solve will take, estimated before it starts, and whether it fits.

The peak resident memory of a solve grows linearly in K (measured with
``resource.getrusage(RUSAGE_SELF).ru_maxrss`` in a fresh subprocess per size; ``snapopt bench
--scaling-to N`` reports the same measurement per size). What grows is the per-sample part of
the sparse derivatives and of the linear algebra on them (MUMPS's factors, OSQP's KKT
factor), so the estimate is

    peak = BASE_MB + BYTES_PER_NNZ * (K - 1) * nnz_per_sample * max(1, ((K - 1) / K_LINEAR) ** (P_BEYOND - 1))

(linear up to K_LINEAR samples, then growing as K^P_BEYOND), with nnz_per_sample = (rows per sample) x 3n (the constraint Jacobian's block) + 3n (3n + 1) / 2
(the Lagrangian Hessian's upper triangle), n the number of joints. Calibrated 2026-12-16 on
paper/walk (n = 9, 540 entries per sample), peaks at K = 100, 1000 and 3000:

    nlp: 111, 162, 276 MB  -> 0.057 MB per sample, 105 bytes per entry, base 105 MB
    qp:  104, 154, 266 MB  -> 0.056 MB per sample, 104 bytes per entry, base 100 MB

Beyond K = 3000 the growth is faster than linear: an nlp solve at K = 10 000 held 1288 MB
(resident, read with ps while it ran; it did not finish within 15 min on the loaded machine,
so that is a lower bound of its peak), where the linear model says 675 MB. From K = 3000
(276 MB) to 10 000 (>= 1288 MB) the part above the base grows as K^1.62: P_BEYOND = 1.62 (rounded up), for
both backends (the qp backend's factorisations grow alike; not measured at 10 000).

A solve is refused (InputError, CLI exit 2) when the estimate times SAFETY exceeds the
memory available: /proc/meminfo's MemAvailable, the cgroup's memory limit less its current
use when there is one, and ``$SNAPOPT_MEMORY_LIMIT_MB`` when set (the least of them). The
message says how large a K fits.
"""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError

BASE_MB = {"nlp": 105.0, "qp": 100.0}
BYTES_PER_NNZ = {"nlp": 105.0, "qp": 104.0}
SAFETY = 1.25
K_LINEAR = 3000         # samples up to which the measured peaks grow linearly ...
P_BEYOND = 1.62         # ... and the exponent beyond (lower bound from K = 10 000)
ROWS_PER_SAMPLE = 6    # constraints.NG_PER (a walk has one more, the sole pitch)


def nnz_per_sample(n: int, rows: int = ROWS_PER_SAMPLE) -> int:
    v = 3 * n
    return rows * v + v * (v + 1) // 2


def estimate_mb(solver: str, K: int, n: int, rows: int = ROWS_PER_SAMPLE) -> float:
    """Estimated peak resident memory (MB) of a ``solver`` solve with K intervals, n joints and
    ``rows`` constraint rows per sample."""
    m = max(K - 1, 0)
    return BASE_MB[solver] + BYTES_PER_NNZ[solver] * m * nnz_per_sample(n, rows) / 1e6 * _growth(m)


def _growth(m: int) -> float:
    return max(1.0, (m / K_LINEAR) ** (P_BEYOND - 1.0))


def _read(path: str) -> str | None:
    try:
        return Path(path).read_text().strip()
    except OSError:
        return None


def available_mb() -> tuple[float | None, str]:
    """The memory a solve may use (MB) and where that figure comes from; (None, "") if unknown."""
    found = []
    text = _read("/proc/meminfo")
    if text:
        for line in text.splitlines():
            if line.startswith("MemAvailable:"):
                found.append((int(line.split()[1]) / 1024.0, "MemAvailable"))
    # cgroup v2, then v1: the limit less what the group already uses
    for lim_p, use_p in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                         ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                          "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        lim, use = _read(lim_p), _read(use_p)
        if lim and lim.isdigit() and int(lim) < 1 << 60:
            used = int(use) if use and use.isdigit() else 0
            found.append(((int(lim) - used) / 2**20, "cgroup memory limit"))
            break
    env = os.environ.get("SNAPOPT_MEMORY_LIMIT_MB")
    if env:
        try:
            found.append((float(env), "SNAPOPT_MEMORY_LIMIT_MB"))
        except ValueError:
            raise InputError(f"SNAPOPT_MEMORY_LIMIT_MB: expected a number of MB, got {env!r}") from None
    if not found:
        return None, ""
    return min(found)


def check_fits(solver: str, problem) -> None:
    """InputError, saying how large a K fits, when ``problem``'s solve would not fit in memory."""
    from ..constraints import is_walk, ng_per
    K, n, duration = problem.K, problem.n, problem.motion.duration
    rows = ng_per(is_walk(problem))
    avail, source = available_mb()
    if avail is None:
        return
    need = SAFETY * estimate_mb(solver, K, n, rows)
    if need <= avail:
        return
    # the largest K with need(K) <= avail (need grows with K): bisection
    lo, hi = 1, K
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if SAFETY * estimate_mb(solver, mid, n, rows) <= avail:
            lo = mid
        else:
            hi = mid
    k_max = lo
    fits = (f"at most K = {k_max} fits (--sample-time {duration / k_max:.3g} s or more)" if k_max >= 2
            else "no K fits")
    raise InputError(f"{solver}: K = {K} needs about {need:.0f} MB, more than the {avail:.0f} MB available "
                     f"({source}); {fits}")
