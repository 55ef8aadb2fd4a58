"""Parameter studies on Dask: one task per point, records streamed to a table.

``run_points`` is the engine (any list of points and any ``solve_one(point) -> record``;
``snapopt bench`` can run its family through it); ``run_study`` runs a study file's points
into an output folder: ``results.csv`` (written atomically in batches as records arrive, so
a study killed halfway keeps what it finished), ``study.json``, and the summary
(``sweep.md`` and figures, ``sweep_report``). The formats are in docs/formats.md and
docs/sweep.md.

Dask (``dask.distributed``) is imported lazily. Without a scheduler address a
``LocalCluster`` is started with one worker process per usable core, one thread each (the
solvers' caches are per process and not safe to share between threads); with one, the same
code submits to that cluster.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import socket
import sys
import time
import uuid
from contextlib import ExitStack, contextmanager
from pathlib import Path

from .atomic import atomic_write_text
from .errors import InputError, one_line

SCHEMA = "snapopt.sweep/1"
RESULTS = "results.csv"
STUDY_JSON = "study.json"
STATUSES_EXTRA = ("invalid", "error")   # besides the solver statuses of snapopt.solution.STATUSES
# columns that differ between two runs of the same points (timings, where it ran)
RUN_FIELDS = ("solve_time_s", "build_time_s", "wall_time_s", "host", "pid")


def usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


# ---------------------------------------------------------------- one task

def solve_point(study, point, solve=None) -> dict:
    """Solve one point of ``study`` and return its record (a flat dict of plain values).

    ``solve(problem, solver, **options)`` defaults to ``snapopt.solve``. A point whose model or
    motion is invalid, or whose solver rejects its options (InputError), is recorded with
    status ``invalid`` (and the message); any other
    exception propagates, so that the engine retries the task and then records ``error``.
    """
    from .study import point_problem
    rec = base_record(study, point)
    solver = point.values.get("solver", "iterative")
    t0 = time.perf_counter()
    try:
        problem = point_problem(study, point)
    except InputError as e:
        rec.update(status="invalid", feasible=False, message=str(e), wall_time_s=time.perf_counter() - t0)
        return rec
    if solve is None:
        from .solving import solve
    import warnings
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sol = solve(problem, solver, **study.solver_options.get(solver, {}))
    except InputError as e:   # a bad [solver_options] entry: the same on every try
        rec.update(status="invalid", feasible=False, K=problem.K, message=str(e),
                   wall_time_s=time.perf_counter() - t0)
        return rec
    wall = time.perf_counter() - t0
    metrics = sol.metrics
    rec.update(status=sol.status, feasible=bool(sol.feasible), iterations=int(sol.iterations), K=problem.K,
               solve_time_s=_finite(sol.solve_time_s), build_time_s=_finite(getattr(sol, "build_time_s", 0.0)),
               wall_time_s=wall, message=one_line(sol.message or ""),
               **{m: _finite(metrics.get(m)) for m in study.metrics})
    if problem.warnings:
        rec["message"] = "; ".join([rec["message"]] * bool(rec["message"]) + problem.warnings)
    return rec


def base_record(study, point) -> dict:
    """A record with the point's identity filled in and every result empty."""
    rec = {"index": point.index, "id": point.id, **point.values}
    if study.perturb_count:
        rec["sample"] = point.sample
    rec.setdefault("solver", "iterative")
    rec.update({"status": None, "feasible": None, "iterations": None, "K": None, "solve_time_s": None,
                "build_time_s": None, "wall_time_s": None, **{m: None for m in study.metrics},
                "host": socket.gethostname(), "pid": os.getpid(), "message": ""})
    return rec


def error_record(study, point, exc) -> dict:
    rec = base_record(study, point)
    rec.update(status="error", feasible=False, host=None, pid=None, message=describe(exc))
    return rec


def describe(exc) -> str:
    name = type(exc).__name__
    if name == "KilledWorker":
        return "KilledWorker: the worker running this point died twice (segfault, OOM killer or killed)"
    return one_line(f"{name}: {exc}")[:500]


def _finite(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def columns(study, point) -> list[str]:
    """The table's columns: index, id, the axes, sample (with [perturb]), solver, the results."""
    return list(base_record(study, point))


# ---------------------------------------------------------------- the engine

@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, client=None, verbose: bool = False):
    """A ``dask.distributed.Client``: the one given, one connected to ``scheduler``, or one on a
    new LocalCluster (``workers`` processes, default one per usable core, one thread each).

    A worker that dies mid-task costs that task one retry (``allowed-failures`` = 1 on a
    LocalCluster; an external scheduler uses its own setting, docs/sweep.md).
    """
    if client is not None:
        yield client
        return
    try:
        import dask
        from dask.distributed import Client, LocalCluster
    except ImportError as e:  # pragma: no cover - dask is a core dependency
        raise InputError(f"snapopt sweep needs dask.distributed ({e.name} is missing): "
                         "python -m pip install 'dask[distributed]'") from None
    import logging
    if not verbose:
        for name in ("distributed", "tornado"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
    if scheduler is not None:
        try:
            c = Client(scheduler, timeout=20)
        except (OSError, TimeoutError, ValueError, TypeError) as e:
            raise InputError(f"--scheduler {scheduler}: cannot connect: {one_line(e)}") from None
        try:
            yield c
        finally:
            c.close()
        return
    n = workers or usable_cores()
    # Worker processes start with SIGINT ignored (a disposition kept across exec), so a
    # Ctrl-C in the terminal reaches this process only, which cancels the futures itself.
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if _main_thread() else None
    try:
        # Dask's worker-saturation (1.1) keeps a second task queued on each worker, which
        # hides the dispatch round trip (about 3 ms a task here); that queued task is charged
        # too when the worker dies (worker-saturation 1.0 avoids it, at that cost per task)
        with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.CRITICAL if not verbose
                                   else logging.WARNING)
            c = Client(cluster)
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


def _main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


def run_points(points, solve_one, *, client=None, scheduler=None, workers=None, retries: int = 1,
               on_error=None, verbose: bool = False):
    """Run ``solve_one(point)`` for every point on Dask and yield each result as it finishes.

    ``points`` are picklable objects with an ``id`` (for the task key); ``solve_one`` must be
    picklable too (a module-level function or a ``functools.partial`` of one). A task that
    raises is retried ``retries`` times; if it still fails (or its worker died twice), the
    result is ``on_error(point, exception)`` (default: the exception is raised). Leaving the
    loop early (an exception, Ctrl-C, ``break``) cancels the futures not yet finished.
    The cluster is ``dask_client(scheduler, workers, client)``.

    For ``snapopt bench``: ``for row in run_points(instances, partial(bench_solve, solver, opts),
    scheduler=args.scheduler): ...``, with the rows ordered by instance afterwards.
    """
    from dask.distributed import as_completed
    with dask_client(scheduler, workers, client, verbose) as c:
        token = uuid.uuid4().hex[:8]
        futures = {}
        for p in points:
            f = c.submit(solve_one, p, key=f"snapopt-{token}-{p.id}", retries=retries, pure=False)
            futures[f] = p
        done = set()
        try:
            for f in as_completed(futures):
                p = futures[f]
                try:
                    res = f.result()
                except Exception as e:  # noqa: BLE001 - a failed task is a record, never the end
                    if on_error is None:
                        raise
                    res = on_error(p, e)
                done.add(f)
                f.release()
                yield res
        finally:
            pending = [f for f in futures if f not in done]
            if pending:
                c.cancel(pending)


# ---------------------------------------------------------------- the table

class Table:
    """The results table: records by point id, written whole and atomically to ``results.csv``
    every ``batch`` records or ``interval_s`` seconds, whichever comes first; a large table is
    written at most once per 50 times its last write took, so that writing it stays under
    2 % of the run however many points it holds."""

    def __init__(self, path: Path, cols: list[str], batch: int = 20, interval_s: float = 5.0):
        self.path, self.cols, self.batch, self.interval_s = Path(path), cols, batch, interval_s
        self.rows: dict[str, dict] = {}
        self.unsaved = 0
        self.last = time.monotonic()
        self.write_s = 0.0

    def add(self, rec: dict) -> None:
        self.rows[rec["id"]] = rec
        self.unsaved += 1
        since = time.monotonic() - self.last
        if since >= 50 * self.write_s and (self.unsaved >= self.batch or since >= self.interval_s):
            self.flush()

    def flush(self) -> None:
        t0 = time.monotonic()
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.cols, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in sorted(self.rows.values(), key=lambda r: r["index"]):
            w.writerow({k: _cell(r.get(k)) for k in self.cols})
        atomic_write_text(self.path, buf.getvalue())
        self.unsaved = 0
        self.last = time.monotonic()
        self.write_s = self.last - t0


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return v


_INT = ("index", "sample", "iterations", "K", "pid")
_TEXT = ("id", "solver", "status", "host", "message", "interpolation", "height")


def read_table(path: Path) -> list[dict]:
    """The records of a ``results.csv`` with their types back (empty cells are None)."""
    out = []
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            r = {}
            for k, v in row.items():
                if v == "" or v is None:
                    r[k] = None if k != "message" else ""
                elif k == "feasible":
                    r[k] = v == "true"
                elif k in _INT:
                    r[k] = int(v)
                elif k in _TEXT:
                    r[k] = v
                else:
                    try:
                        r[k] = float(v)
                    except ValueError:
                        r[k] = v
            out.append(r)
    return out


# ---------------------------------------------------------------- a study

def check_out(out: Path, study, resume: bool) -> list[dict]:
    """The records to keep from an earlier run in ``out`` (InputError if the folder holds
    another study's results, or results without ``--resume``)."""
    res, meta = out / RESULTS, out / STUDY_JSON
    if not res.exists():
        return []
    if not resume:
        raise InputError(f"--out {out}: already holds {RESULTS} of a study; use --resume to finish it, "
                         "or another --out")
    try:
        old = json.loads(meta.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise InputError(f"--resume: {meta}: missing or not JSON; cannot tell which study {res} holds") from None
    if old.get("study", {}).get("fingerprint") != study.fingerprint():
        raise InputError(f"--resume: {res} holds another study ({old.get('study', {}).get('name')!r}, "
                         f"fingerprint {old.get('study', {}).get('fingerprint')}); the points differ")
    try:
        rows = read_table(res)
    except (OSError, ValueError, csv.Error) as e:
        raise InputError(f"--resume: {res}: cannot read: {one_line(e)}") from None
    return rows


def run_study(study, out, *, scheduler=None, workers=None, resume=False, quiet=False, verbose=False,
              client=None, solve=None, batch=20, interval_s=5.0, summary=True) -> dict:
    """Run every point of ``study`` not yet in ``out/results.csv`` and write the summary.

    Returns ``{"records": [...], "solved": n, "skipped": n, "errors": n, "interrupted": bool,
    "files": [...], "wall_s": s, "workers": n}``. A Ctrl-C cancels what is left, keeps every
    finished record (the table is flushed) and re-raises KeyboardInterrupt.
    ``solve`` replaces ``snapopt.solve`` in the workers (a picklable function).
    """
    from functools import partial
    out = Path(out)
    points = study.points()
    kept = [r for r in check_out(out, study, resume) if r.get("status") != "error"]
    cols = columns(study, points[0])
    ids = {p.id for p in points}
    table = Table(out / RESULTS, cols, batch=batch, interval_s=interval_s)
    for r in kept:
        if r.get("id") in ids:
            table.rows[r["id"]] = r
    todo = [p for p in points if p.id not in table.rows]
    n_err = 0
    interrupted = False
    with ExitStack() as stack:
        # connect first: a scheduler that cannot be reached is exit 2 with nothing written
        c = stack.enter_context(dask_client(scheduler, workers, client, verbose)) if todo else None
        started = time.time()
        meta = {"schema": SCHEMA, "study": study.to_dict(), "started_utc": _utc(started),
                "scheduler": scheduler, "workers": len(c.scheduler_info().get("workers", {})) if c else None,
                "finished_utc": None, "complete": False}
        atomic_write_text(out / STUDY_JSON, json.dumps(meta, indent=1))
        report = _Reporter(len(points), len(table.rows), quiet, _progress(len(points), len(table.rows), quiet))
        t0 = time.perf_counter()
        try:
            if todo:
                for rec in run_points(todo, partial(solve_point, study, solve=solve), client=c,
                                      on_error=partial(error_record, study)):
                    table.add(rec)
                    n_err += rec["status"] == "error"
                    report.update(rec)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            report.close()
            table.flush()
    wall = time.perf_counter() - t0
    records = sorted(table.rows.values(), key=lambda r: r["index"])
    complete = (len(records) == len(points) and not interrupted
                and not any(r.get("status") == "error" for r in records))
    meta.update(finished_utc=_utc(time.time()), complete=complete, wall_s=wall,
                solved_this_run=len(table.rows) - (len(points) - len(todo)), skipped=len(points) - len(todo))
    atomic_write_text(out / STUDY_JSON, json.dumps(meta, indent=1))
    files = [out / RESULTS, out / STUDY_JSON]
    if summary:
        from . import sweep_report
        files += sweep_report.write(study, records, out, meta)
    result = {"records": records, "solved": meta["solved_this_run"],
              "skipped": len(points) - len(todo), "errors": n_err, "interrupted": interrupted,
              "files": files, "wall_s": wall, "workers": meta["workers"], "complete": complete}
    if interrupted:
        raise _Interrupted(result)
    return result


class _Interrupted(KeyboardInterrupt):
    """Ctrl-C during a study, with what it had done (``args[0]``, the run_study result)."""


def _utc(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


def _progress(total, initial, quiet):
    if quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, desc="sweep", unit="pt", file=sys.stderr, dynamic_ncols=True,
                smoothing=0.05)


class _Reporter:
    """The tqdm bar (done, failed, rate) on a terminal; a line every 10 % in a log file."""

    def __init__(self, total, done, quiet, bar):
        self.total, self.done, self.quiet, self.bar = total, done, quiet, bar
        self.failed = self.errors = 0
        self.t0 = time.perf_counter()
        self.start = done
        self.next_line = done + max(total // 10, 1)

    def update(self, rec):
        self.done += 1
        self.failed += not rec.get("feasible")
        self.errors += rec.get("status") == "error"
        if self.bar is not None:
            self.bar.set_postfix_str(f"infeasible {self.failed - self.errors}, errors {self.errors}", refresh=False)
            self.bar.update(1)
        elif not self.quiet and self.done >= self.next_line:
            rate = (self.done - self.start) / max(time.perf_counter() - self.t0, 1e-9)
            print(f"sweep: {self.done}/{self.total} points, {self.failed - self.errors} infeasible, "
                  f"{self.errors} errors, {rate:.2f} points/s", file=sys.stderr, flush=True)
            self.next_line += max(self.total // 10, 1)

    def close(self):
        if self.bar is not None:
            self.bar.close()
