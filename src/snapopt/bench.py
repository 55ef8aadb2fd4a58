"""``snapopt bench``: every chosen backend on the same Problems, in one process.

From Python: ``report = snapopt.bench.run(snapopt.bench.BenchConfig(...))`` returns what
``bench.json`` holds; ``snapopt.bench.write(report, folder)`` writes the files.

Three parts, run in this order and one solve at a time:

* head to head: each solver on the chosen problem, one warm-up solve, then ``--repeat``
  timed solves;
* scaling: the same at each of ``--sample-times`` (K = duration / dt), with a
  least-squares fit of p in solve time ∝ K^p;
* robustness family: ``--family`` motions whose snapshot angles are perturbed by a uniform
  ±``--perturb`` degrees (numpy Generator seeded by ``--seed``), clipped to the joint limits.

Timing: ``time.perf_counter`` around ``snapopt.solve`` alone (garbage collection off during
the call); the solve time is that wall time minus the build time the backend reports, so
build and solve are separate columns. A solve that raises is a row with status "failed"
and the message; no row is ever dropped. Output: a markdown table on stdout, ``bench.json``
(every raw measurement, machine, versions, options), ``bench.csv`` (one line per solve),
``bench.md`` (the table), ``bench_scaling.png`` and ``bench_family.png``.
"""
from __future__ import annotations

import csv
import datetime as _dt
import gc
import io
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from dataclasses import dataclass, field

from . import benchspeed
from .atomic import publish
from .errors import InputError
from .families import MAX_DRAWS_PER_INSTANCE, fit_exponent, perturbed_family  # noqa: F401 - bench's API
from .solvers import registry
from .solving import solve

SCHEMA = "snapopt.bench/1"
DEFAULT_SOLVERS = tuple(registry.BUILTIN)
DEFAULTS = dict(repeat=5, sample_times=(0.02, 0.01, 0.005, 0.0025), family=20, perturb=5.0, seed=0)
QUICK = dict(repeat=1, sample_times=(0.02, 0.01), family=3, perturb=5.0, seed=0)
METRICS = ("max_zmp_violation_m", "max_momentum_violation", "rms_deviation_deg",
           "max_swing_ankle_error_m", "objective", "rms_joint_acceleration_rad_s2")
OBJ_ZERO = 1e-12   # rad^2: an objective this small is the reference itself (ratios of it are noise)
CSV_FIELDS = ("section", "solver", "instance", "K", "sample_time_s", "run", "warmup", "wall_s", "solve_s",
              "build_s", "reported_solve_s", "status", "feasible", "iterations") + METRICS + ("message",)


# ---------------------------------------------------------------- configuration

@dataclass(frozen=True)
class BenchConfig:
    """What to run. ``None`` fields take ``QUICK``'s value with ``quick=True``, else ``DEFAULTS``'.

    ``solvers``: backend names (default: every registered one); ``model``/``motion``: a
    bundled name or a TOML file (default: as ``snapopt solve``); ``solver_options``: per
    solver name, keyword options for ``snapopt.solve``; ``sample_times`` in s; ``perturb``
    in degrees; ``progress``: a progress bar on stderr when it is a terminal.
    """

    solvers: tuple | None = None
    model: str | None = None
    motion: str | None = None
    repeat: int | None = None
    sample_times: tuple | None = None
    family: int | None = None
    perturb: float | None = None
    seed: int | None = None
    quick: bool = False
    solver_options: dict = field(default_factory=dict)
    progress: bool = False
    warn: bool = True      # print the sample-time warnings of the scaling sizes on stderr
    online: bool = False   # add the online row: each solver as a receding horizon (online_row)
    warm_resolve: int | None = None   # nlp: perturbed motions at ±0.5° and ±2°, cold and warm (default 5, quick 2)
    scaling_to: int | None = None     # also K = 100, 300, ... up to this, one process per size (benchspeed)
    # the robustness family on Dask (sweep.run_points): a running scheduler, or a LocalCluster
    # of this many single-threaded workers; neither: in this process, one solve at a time
    scheduler: str | None = None
    workers: int | None = None


def parse_solvers(text) -> list[str]:
    if isinstance(text, (list, tuple)):
        text = ",".join(str(t) for t in text)
    names = [s.strip() for s in str(text).split(",")]
    if not names or any(not s for s in names):
        raise InputError(f"--solvers {text!r}: expected comma-separated solver names, e.g. iterative,nlp,qp")
    seen = set()
    for s in names:
        if s in seen:
            raise InputError(f"--solvers: {s!r} is given twice")
        seen.add(s)
        if s not in registry.available():
            try:
                registry.get(s)
            except InputError as e:  # the registry's one line, with "did you mean"
                raise InputError(f"--solvers: {str(e).removeprefix('solver: ')}") from None
    return names


def parse_sample_times(text) -> list[float]:
    if isinstance(text, (list, tuple)):
        return [float(v) for v in text]
    items = [s.strip() for s in str(text).split(",")]
    out = []
    for s in items:
        try:
            v = float(s)
        except ValueError:
            raise InputError(f"--sample-times {text!r}: {s!r} is not a number") from None
        if not math.isfinite(v) or v <= 0:
            raise InputError(f"--sample-times {text!r}: every sample time must be a finite number > 0, got {s!r}")
        if v in out:
            raise InputError(f"--sample-times {text!r}: {s} is given twice")
        out.append(v)
    return out


def resolve_config(config: BenchConfig) -> dict:
    """The run's configuration: --quick's or the defaults, overridden by what is given."""
    base = QUICK if config.quick else DEFAULTS
    cfg = {k: (getattr(config, k) if getattr(config, k) is not None else v) for k, v in base.items()}
    cfg["sample_times"] = parse_sample_times(cfg["sample_times"])
    for k in ("repeat", "family", "seed"):
        if isinstance(cfg[k], bool) or not isinstance(cfg[k], (int, np.integer)):
            raise InputError(f"--{k}: expected an integer, got {cfg[k]!r}")
    if cfg["repeat"] < 1:
        raise InputError(f"--repeat: must be >= 1, got {cfg['repeat']}")
    if config.workers is not None and (isinstance(config.workers, bool) or not isinstance(config.workers, int)
                                       or config.workers < 1):
        raise InputError(f"--workers: must be an integer >= 1, got {config.workers!r}")
    if config.workers is not None and config.scheduler:
        raise InputError("--workers: sets the size of a LocalCluster; an external --scheduler has its own workers")
    if cfg["family"] < 0:
        raise InputError(f"--family: must be >= 0 (0 skips the family), got {cfg['family']}")
    if cfg["perturb"] < 0:
        raise InputError(f"--perturb: must be >= 0 degrees, got {cfg['perturb']:g}")
    if cfg["seed"] < 0:
        raise InputError(f"--seed: must be >= 0, got {cfg['seed']}")
    cfg["solvers"] = parse_solvers(config.solvers if config.solvers is not None else registry.available())
    cfg["quick"] = bool(config.quick)
    extra = sorted(set(config.solver_options) - set(cfg["solvers"]))
    if extra:
        raise InputError(f"solver_options: for {', '.join(extra)}, which is not in --solvers "
                         f"{','.join(cfg['solvers'])}")
    return cfg


# ---------------------------------------------------------------- problems

# ---------------------------------------------------------------- measuring

class _Runner:
    """Runs solves one at a time, times them and turns each into a flat row."""

    def __init__(self, solvers, options, bar):
        self.options = options
        self.bar = bar
        self.funcs, self.load_errors = {}, {}
        for s in solvers:
            try:
                self.funcs[s] = registry.get(s)
            except InputError:
                raise
            except Exception as e:  # noqa: BLE001 - a backend that cannot load is a failed row, not a crash
                self.load_errors[s] = f"cannot load the backend: {type(e).__name__}: {e}"
        self.used_options: dict = {}
        self.strict = True  # during the warm-ups an InputError (a bad option) ends the bench with exit 2

    def run(self, section, solver, problem, run, warmup, instance=None) -> dict:
        if self.bar is not None:
            self.bar.set_postfix_str(f"{section} {solver} K={problem.K}", refresh=False)
        row = _row(section, solver, problem, run, warmup, instance)
        if solver in self.load_errors:
            row["message"] = self.load_errors[solver]
        else:
            opts = self.options[solver]
            gc.collect()
            gc.disable()
            t0 = time.perf_counter()
            try:
                sol = solve(problem, solver=solver, **opts)
                wall = time.perf_counter() - t0
            except InputError as e:
                if self.strict:
                    raise  # a bad option: exit 2, early (the warm-ups run first)
                wall = time.perf_counter() - t0
                sol = None
                row["message"] = f"InputError: {e}".splitlines()[0]
            except Exception as e:  # noqa: BLE001 - one solve's crash is a row, never the end of the bench
                wall = time.perf_counter() - t0
                sol = None
                row["message"] = f"{type(e).__name__}: {e}".splitlines()[0]
            finally:
                gc.enable()
            row["wall_s"] = wall
            if sol is not None:
                build = float(getattr(sol, "build_time_s", 0.0) or 0.0)
                row.update(build_s=build, solve_s=max(wall - build, 0.0),
                           reported_solve_s=float(sol.solve_time_s), status=sol.status,
                           feasible=bool(sol.feasible), iterations=int(sol.iterations),
                           message=sol.message or "", **{m: _num(sol.metrics.get(m)) for m in METRICS})
                self.used_options.setdefault(solver, dict(sol.options))
        if self.bar is not None:
            self.bar.update(1)
        return row


@dataclass(frozen=True)
class _FamilyPoint:
    """One solve of the family for a Dask task (sweep.run_points needs an ``id``)."""

    id: str
    instance: int
    solver: str
    problem: object
    options: dict


def _family_row(point: _FamilyPoint) -> dict:
    """The bench row of one family solve, on whichever worker runs it (timed there)."""
    runner = _Runner([point.solver], {point.solver: point.options}, None)
    runner.strict = False
    return runner.run("family", point.solver, point.problem, 1, False, instance=point.instance)


def _family_on_dask(config, solvers, opts, family, bar) -> dict:
    """The family's rows per solver, solved as Dask tasks (the same rows as in-process, timed on
    the workers), in instance order."""
    from .sweep import run_points
    points = [_FamilyPoint(f"family-{i}-{s}", i, s, p, dict(opts[s])) for i, p in enumerate(family)
              for s in solvers]

    def failed(point, e):      # a task that failed twice (e.g. its worker died): a failed row
        return {**_row("family", point.solver, point.problem, 1, False, point.instance),
                "message": f"{type(e).__name__}: {e}".splitlines()[0]}

    fam = {s: [] for s in solvers}
    for row in run_points(points, _family_row, scheduler=config.scheduler, workers=config.workers,
                          on_error=failed):
        fam[row["solver"]].append(row)
        if bar is not None:
            bar.update(1)
    for s in solvers:
        fam[s].sort(key=lambda r: r["instance"])
    return fam


def _row(section, solver, problem, run, warmup, instance=None) -> dict:
    """A bench row before its solve: every field, the outcome "failed" until the solve says otherwise."""
    return {"section": section, "solver": solver, "instance": instance, "K": problem.K,
            "sample_time_s": problem.dt, "run": run, "warmup": warmup, "wall_s": None, "solve_s": None,
            "build_s": None, "reported_solve_s": None, "status": "failed", "feasible": False,
            "iterations": None, **{m: None for m in METRICS}, "message": ""}


def _num(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _summary(rows) -> dict:
    """Summary of the timed runs of one solver on one problem (warm-up excluded, failures kept)."""
    timed = [r for r in rows if not r["warmup"]]
    warm = [r for r in rows if r["warmup"]]
    times = [r["solve_s"] for r in timed if r["solve_s"] is not None]
    statuses = [r["status"] for r in timed]
    last = timed[-1]
    counts = {s: statuses.count(s) for s in dict.fromkeys(statuses)}
    return {"solver": last["solver"], "K": last["K"], "sample_time_s": last["sample_time_s"],
            "runs": len(timed),
            "build_s": warm[0]["build_s"] if warm else None,
            "max_build_s_timed": max((r["build_s"] for r in timed if r["build_s"] is not None), default=None),
            "solve_median_s": float(np.median(times)) if times else None,
            "solve_min_s": min(times) if times else None,
            "solve_max_s": max(times) if times else None,
            "iterations": last["iterations"], "status": last["status"], "statuses": counts,
            "feasible": last["feasible"], "feasible_runs": sum(bool(r["feasible"]) for r in timed),
            **{m: last[m] for m in METRICS}, "message": last["message"]}


# ---------------------------------------------------------------- the run

def run(config: BenchConfig) -> dict:
    """Every solve of the benchmark ``config`` describes; returns the report (bench.json's content).

    Everything is validated before the first solve (InputError); a bad solver option is an
    InputError at the warm-ups, before anything long runs.
    """
    from .problem import check_sample_time
    from .workflow import load_problem, make_problem

    cfg = resolve_config(config)
    if config.warm_resolve is not None and config.warm_resolve < 0:
        raise InputError(f"--warm-resolve: must be >= 0 (0 skips it), got {config.warm_resolve}")
    if config.scaling_to is not None and config.scaling_to < 2:
        raise InputError(f"--scaling-to: must be a K >= 2, got {config.scaling_to}")
    solvers = cfg["solvers"]
    opts = {s: dict(config.solver_options.get(s, {})) for s in solvers}
    problem = load_problem(config.model, config.motion)
    sizes = []
    for dt in cfg["sample_times"]:
        check_sample_time(dt, problem.motion.duration, "--sample-times", f" of motion {problem.motion.name!r}")
        try:
            p = make_problem(problem.model, problem.motion, sample_time=dt, sample_time_name="--sample-times")   # warnings kept in p.warnings
        except InputError as e:
            raise InputError(f"--sample-times: {dt:g} s for motion {problem.motion.name!r}: {e}") from None
        if any(q.K == p.K for q in sizes):
            raise InputError(f"--sample-times: {dt:g} s gives K = {p.K}, the same as another sample time")
        sizes.append(p)
    if config.warn:
        for w in dict.fromkeys(w for p in sizes for w in p.warnings if w not in problem.warnings):
            print(f"warning: {w}", file=sys.stderr)
    family, instances, rejected = ([], [], [])
    if cfg["family"] > 0:
        family, instances, rejected = perturbed_family(problem, cfg["family"], cfg["perturb"], cfg["seed"])
    report = _measure(config, cfg, opts, problem, sizes, family, instances, rejected)
    _speed_sections(config, cfg, problem, report)
    return report


def _speed_sections(config, cfg, problem, report) -> None:
    """The NLP's warm re-solve and the --scaling-to run (benchspeed.py), into ``report``."""
    n = config.warm_resolve if config.warm_resolve is not None else (2 if cfg["quick"] else 5)
    report["warm_resolve"] = (benchspeed.warm_resolve(problem, n, cfg["seed"])
                              if n and "nlp" in cfg["solvers"] else None)
    say = (lambda text: print(text, file=sys.stderr)) if config.progress else None
    report["scaling_to"] = (benchspeed.scaling_to(config.scaling_to, [s for s in cfg["solvers"] if s != "iterative"]
                                                  or cfg["solvers"], config.model or problem.model.name,
                                                  config.motion or problem.motion.name, progress=say)
                            if config.scaling_to else None)


def write(report: dict, out) -> list[Path]:
    """bench.json, bench.csv, bench.md and the figures of ``report`` into the folder ``out``
    (which must exist), all or none of them."""
    table = markdown(report) + benchspeed.markdown(report.get("warm_resolve"), report.get("scaling_to"))
    return write_outputs(report, table, Path(out))


def _measure(config, cfg, opts, problem, sizes, family, instances, rejected) -> dict:
    """Run every solve (head to head, scaling, family) and gather the report dict."""
    solvers = cfg["solvers"]
    R, S = cfg["repeat"], len(solvers)
    total = S * (1 + R) + S * len(sizes) * (1 + R) + S * len(family)
    started = _dt.datetime.now(_dt.timezone.utc)
    load_start = _loadavg()
    bar = _progress(total, not config.progress)
    try:
        runner = _Runner(solvers, opts, bar)
        # head to head: all warm-ups first (a bad option stops the bench before anything long runs)
        head = {s: [runner.run("head", s, problem, 0, True)] for s in solvers}
        runner.strict = False
        for s in solvers:
            head[s] += [runner.run("head", s, problem, i, False) for i in range(1, R + 1)]
        scaling = {}
        for p in sizes:
            for s in solvers:
                rows = [runner.run("scaling", s, p, 0, True)]
                rows += [runner.run("scaling", s, p, i, False) for i in range(1, R + 1)]
                scaling[(s, p.K)] = rows
        if config.scheduler or config.workers:
            fam = _family_on_dask(config, solvers, opts, family, bar)
        else:
            fam = {s: [] for s in solvers}
            for i, p in enumerate(family):
                for s in solvers:
                    fam[s].append(runner.run("family", s, p, 1, False, instance=i))
    finally:
        if bar is not None:
            bar.close()
    finished = _dt.datetime.now(_dt.timezone.utc)

    head_summary = [_summary(head[s]) for s in solvers]
    scaling_summary = [_summary(scaling[(s, p.K)]) for s in solvers for p in sizes]
    # fits over the feasible sizes only: a solve that gave up early is fast for the wrong reason
    fits = {s: fit_exponent([(r["K"], r["solve_median_s"]) for r in scaling_summary
                             if r["solver"] == s and r["feasible_runs"] == r["runs"]]) for s in solvers}
    for s in solvers:  # the same fit of the time per iteration: separates cost per step from step count
        fits[s]["per_iteration"] = fit_exponent(
            [(r["K"], r["solve_median_s"] / r["iterations"]) for r in scaling_summary
             if r["solver"] == s and r["feasible_runs"] == r["runs"] and r["solve_median_s"] is not None
             and r["iterations"]])
    fam_summary = _family_summary(fam, solvers) if family else []

    report = {
        "schema": SCHEMA,
        "date": started.isoformat(timespec="seconds"),
        "finished": finished.isoformat(timespec="seconds"),
        "machine": {**machine(), "load_average_start": load_start, "load_average_end": _loadavg()},
        "versions": versions(),
        "options": {"solvers": solvers, "model": config.model or problem.model.name,
                    "motion": config.motion or problem.motion.name,
                    "repeat": R, "sample_times_s": cfg["sample_times"], "family": cfg["family"],
                    "perturb_deg": cfg["perturb"], "seed": cfg["seed"], "quick": cfg["quick"],
                    "command_line_solver_options": opts,
                    "solver_options_used": runner.used_options,
                    "timing": "time.perf_counter around snapopt.solve (options check, backend, evaluator); solve_s = wall_s - build_s "
                              "(the build time the backend reports); garbage collection off during the call; "
                              "one solve at a time"},
        "problem": {"model": problem.model.name, "motion": problem.motion.name, "K": problem.K,
                    "sample_time_s": problem.dt, "joints": list(problem.joints)},
        "head_to_head": {"summary": head_summary, "runs": [r for s in solvers for r in head[s]]},
        "scaling": {"summary": scaling_summary, "fits": fits,
                    "warnings": {str(p.K): list(p.warnings) for p in sizes if p.warnings},
                    "runs": [r for s in solvers for p in sizes for r in scaling[(s, p.K)]]},
        "family": None if not family else {
            "n": len(family), "perturb_deg": cfg["perturb"], "seed": cfg["seed"],
            "rejected_draws": rejected, "instances": instances, "summary": fam_summary,
            "runs": [r for s in solvers for r in fam[s]]},
    }
    if config.online:
        report["online"] = [online_row(problem, s, offline_objective=_median(
            [r["objective"] for r in head[s] if r["feasible"]]), **opts[s]) for s in solvers]
    report["goals"] = goals(report)
    return report


def online_row(problem, solver, window=None, commit=None, offline_objective=None, **options) -> dict:
    """``solver`` as a receding horizon over ``problem`` (snapopt.online.Planner): the median
    and worst time per segment (the whole step; the commit period is the real-time budget),
    missed deadlines, rejected windows, and the stitched objective against the offline one
    (``offline_objective``; solved here when not given). Never raises for a failing solve."""
    from .online import COMMIT_S, WINDOW_S, Planner
    window = WINDOW_S if window is None else window
    commit = COMMIT_S if commit is None else commit
    row = {"solver": solver, "window_s": window, "commit_s": commit, "segments": None,
           "median_step_s": None, "max_step_s": None, "median_solve_s": None, "median_step_cpu_s": None,
           "max_step_cpu_s": None, "deadline_misses": None,
           "fallbacks": None, "prepare_s": None, "feasible": False, "objective": None,
           "offline_objective": offline_objective, "objective_gap": None, "load_average": _loadavg(),
           "message": ""}
    try:
        if offline_objective is None:
            from .solving import solve
            off = solve(problem, solver=solver, **options)
            row["offline_objective"] = offline_objective = off.metrics["objective"] if off.feasible else None
        sol = Planner(problem, solver=solver, window=window, commit=commit, **options).run()
    except InputError:
        raise
    except Exception as e:  # noqa: BLE001 - a crash is a row
        row["message"] = f"{type(e).__name__}: {e}".splitlines()[0]
        return row
    info = sol.info["online"]
    obj = _num(sol.metrics["objective"])
    row.update(segments=info["segments"], median_step_s=info["median_step_time_s"],
               max_step_s=info["max_step_time_s"], median_solve_s=info["median_solve_time_s"],
               median_step_cpu_s=info["median_step_cpu_s"], max_step_cpu_s=info["max_step_cpu_s"],
               deadline_misses=info["deadline_misses"], fallbacks=info["fallbacks"],
               prepare_s=info["prepare_time_s"], feasible=bool(sol.feasible), objective=obj,
               message=sol.message)
    if obj is not None and offline_objective and offline_objective > OBJ_ZERO:
        row["objective_gap"] = obj / offline_objective - 1.0
    return row


def online_markdown(rows) -> list[str]:
    """The online table's lines."""
    L = ["", "### Online: receding horizon (time per segment = the whole step; budget = the commit period)", "",
         "| solver | window [s] | commit [s] | segments | median step | worst step | median / worst CPU "
         "| missed deadlines | rejected windows | feasible | objective gap vs offline | load |",
         "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---|"]
    for r in rows:
        gap = "—" if r["objective_gap"] is None else f"{100 * r['objective_gap']:+.2f} %"
        L.append(f"| {r['solver']} | {r['window_s']:g} | {r['commit_s']:g} | {_g(r['segments'], 'd')} "
                 f"| {_ms(r['median_step_s'])} | {_ms(r['max_step_s'])} "
                 f"| {_ms(r['median_step_cpu_s'])} / {_ms(r['max_step_cpu_s'])} | {_g(r['deadline_misses'], 'd')} "
                 f"| {_g(r['fallbacks'], 'd')} | {'yes' if r['feasible'] else 'no'} | {gap} | {r['load_average']} |")
    return L


def write_outputs(report, table, out: Path) -> list[Path]:
    """Write every file into a staging folder inside ``out``, then rename them in together
    (an error or Ctrl-C on the way leaves none of them, and no temporary file)."""
    from .atomic import atomic_write_text, remove_dead_stages, remove_stage, staging_dir
    remove_dead_stages(out)
    from .solution import jsonable
    stage = staging_dir(out, "bench")
    try:
        files = [atomic_write_text(stage / "bench.json", json.dumps(jsonable(report), indent=1, allow_nan=False)),
                 atomic_write_text(stage / "bench.csv", to_csv(report)),
                 atomic_write_text(stage / "bench.md", table),
                 scaling_figure(report, stage / "bench_scaling.png")]
        if report["family"]:
            files.append(family_figure(report, stage / "bench_family.png"))
        return publish(files, out)
    finally:
        remove_stage(stage)


def _progress(total, quiet):
    if quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm
    return tqdm(total=total, desc="bench", unit="solve", file=sys.stderr, leave=False, dynamic_ncols=True)


def _family_summary(fam, solvers) -> list[dict]:
    nlp_obj = None   # the reference backend's objectives (bench.json names it objective_vs_nlp_*)
    if registry.REFERENCE in fam:
        nlp_obj = [r["objective"] if r["feasible"] else None for r in fam[registry.REFERENCE]]
    out = []
    for s in solvers:
        rows = fam[s]
        n_ok = sum(bool(r["feasible"]) for r in rows)
        times = [r["solve_s"] for r in rows if r["solve_s"] is not None]
        its = [r["iterations"] for r in rows if r["iterations"] is not None]
        ratios = []
        if nlp_obj is not None:
            for r, ref in zip(rows, nlp_obj):
                if not (r["feasible"] and r["objective"] is not None and ref is not None):
                    continue
                if ref > OBJ_ZERO:
                    ratios.append(r["objective"] / ref)
                elif r["objective"] <= OBJ_ZERO:   # both at the reference: a ratio of round-off
                    ratios.append(1.0)
        out.append({"solver": s, "n": len(rows), "successes": n_ok, "failures": len(rows) - n_ok,
                    "success_rate": n_ok / len(rows) if rows else None,
                    "statuses": {st: [r["status"] for r in rows].count(st)
                                 for st in dict.fromkeys(r["status"] for r in rows)},
                    "solve_median_s": float(np.median(times)) if times else None,
                    "iterations_median": float(np.median(its)) if its else None,
                    "objective_median": _median([r["objective"] for r in rows]),
                    "objective_vs_nlp_median": float(np.median(ratios)) if ratios else None,
                    "objective_vs_nlp_n": len(ratios) if nlp_obj is not None else None})
    return out


def _median(vals):
    v = [x for x in vals if x is not None]
    return float(np.median(v)) if v else None


# ---------------------------------------------------------------- machine and versions

def machine() -> dict:
    cpu = None
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    cpu = cpu or platform.processor() or platform.machine() or "unknown"
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    return {"cpu": cpu, "cores": os.cpu_count(), "usable_cores": usable,
            "platform": platform.platform(), "machine": platform.machine()}


def _loadavg():
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def versions() -> dict:
    from . import __version__
    v = {"snapopt": __version__, "python": platform.python_version(), "numpy": np.__version__}
    for mod in ("scipy", "casadi", "osqp", "matplotlib"):
        try:
            v[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001
            v[mod] = None
    v["ipopt"] = ipopt_version(v.get("casadi"))
    return v


def ipopt_version(casadi_version) -> str | None:
    """Ipopt's version from the library casadi ships (libipopt.so.X.Y.Z), else "bundled with casadi X"."""
    if casadi_version is None:
        return None
    import re
    try:
        import casadi
        names = os.listdir(os.path.dirname(casadi.__file__))
    except Exception:  # noqa: BLE001
        names = []
    found = []
    for n in names:
        m = re.match(r"libipopt[.-]?(?:so\.|\.)?(\d+\.\d+\.\d+)", n) or re.match(r"libipopt\.(\d+\.\d+\.\d+)\.dylib", n)
        if m:
            found.append(tuple(int(x) for x in m.group(1).split(".")))
    if found:
        return f"{'.'.join(map(str, max(found)))} (bundled with casadi {casadi_version})"
    return f"bundled with casadi {casadi_version}"


# ---------------------------------------------------------------- goals

def _goal_backends(rep) -> list:
    """(name, goals) of every backend that declares goals: the run's, then the other known ones."""
    out = []
    for name in dict.fromkeys([*rep["options"]["solvers"], *registry.available()]):
        try:
            g = registry.get(name).goals
        except Exception:  # noqa: BLE001 - a backend that cannot load has no goals to check
            continue
        if g:
            out.append((name, g))
    return out


def goals(rep) -> list[dict]:
    """The targets the backends declare (``Backend.goals``), checked against this run's figures
    (stated for paper / walk at K = 100)."""
    pr = rep["problem"]
    if pr["model"] == "paper" and pr["motion"] == "walk3":
        return walk3_goals(rep)
    applies = pr["model"] == "paper" and pr["motion"] == "walk" and pr["K"] == 100
    head = {r["solver"]: r for r in rep["head_to_head"]["summary"]}
    fits = rep["scaling"]["fits"]
    fam = {r["solver"]: r for r in (rep["family"] or {}).get("summary", [])} if rep["family"] else {}
    declared = _goal_backends(rep)
    out = []

    def add(text, measured, met):
        out.append({"goal": text, "measured": measured, "met": met, "applies": applies})

    def speed(s, key, limit_s, label):
        r = head.get(s)
        if r is None:
            return add(f"{s} {label} <= {limit_s * 1000:g} ms", "not run", None)
        v = r[key]
        if v is None:
            return add(f"{s} {label} <= {limit_s * 1000:g} ms", f"no time ({r['status']})", False)
        ok = v <= limit_s and bool(r["feasible"])
        add(f"{s} {label} <= {limit_s * 1000:g} ms", f"{_ms(v)} ms"
            + ("" if r["feasible"] else f" but not feasible ({r['status']})"), ok)

    for s, g in declared:
        if "solve_s" in g:
            speed(s, "solve_median_s", g["solve_s"], "solve")
        if "build_s" in g:
            speed(s, "build_s", g["build_s"], "build")
    for s, g in declared:
        if "faster_than" not in g:
            continue
        other, factor = g["faster_than"]
        text = f"{s} >= {factor:g}x faster than the {other} solve"
        a, b = head.get(s), head.get(other)
        if a and b and a["solve_median_s"] and b["solve_median_s"]:
            ratio = b["solve_median_s"] / a["solve_median_s"]
            add(text, f"{ratio:.2f}x", ratio >= factor)
        else:
            add(text, "not measured", None)
    for s, g in declared:
        if "scaling_p" not in g:
            continue
        limit = g["scaling_p"]
        f = fits.get(s)
        if f is None or f["p"] is None:
            add(f"{s} solve time grows no faster than K^{limit:g}", "not measured", None)
        else:
            bad = [r["K"] for r in rep["scaling"]["summary"]
                   if r["solver"] == s and r["feasible_runs"] != r["runs"]]
            note = f" but not feasible at K = {', '.join(map(str, bad))}" if bad else ""
            add(f"{s} solve time grows no faster than K^{limit:g}", f"p = {f['p']:.2f} over K = "
                f"{', '.join(map(str, f['sizes']))}{note}", f["p"] <= limit and not bad)
    pert = rep["family"]["perturb_deg"] if rep["family"] else None
    for s, g in declared:
        if "family_success" not in g:
            continue
        target = g["family_success"]
        text = f"{s} family success at ±5 deg >= {target:.0%}"
        r = fam.get(s)
        if r is None or pert != 5:
            add(text, "not measured" if r is None else f"family run at ±{pert:g} deg", None)
        else:
            add(text, f"{r['successes']}/{r['n']} = {r['success_rate']:.0%}", r["success_rate"] >= target)
    return out


WALK3_GOALS = (("iterative", 0.1), ("nlp", 0.3), ("qp", 0.3))   # s, paper / walk3 at dt = 10 ms


def walk3_goals(rep) -> list[dict]:
    """The walk's head-to-head targets (paper / walk3 at dt = 10 ms, K = 360): solve times of
    feasible answers."""
    pr = rep["problem"]
    applies = pr["K"] == 360
    head = {r["solver"]: r for r in rep["head_to_head"]["summary"]}
    out = []
    for s_, limit in WALK3_GOALS:
        text = f"walk3: {s_} solve <= {limit * 1000:g} ms"
        r = head.get(s_)
        if r is None:
            out.append({"goal": text, "measured": "not run", "met": None, "applies": applies})
        elif r["solve_median_s"] is None:
            out.append({"goal": text, "measured": f"no time ({r['status']})", "met": False, "applies": applies})
        else:
            v = r["solve_median_s"]
            out.append({"goal": text, "measured": f"{_ms(v)} ms" + ("" if r["feasible"] else
                        f" but not feasible ({r['status']})"), "met": v <= limit and bool(r["feasible"]),
                        "applies": applies})
    return out


# ---------------------------------------------------------------- text outputs

def _ms(v, digits=None):
    """Seconds as milliseconds: 1234, 56.7, 8.90, 0.123."""
    if v is None:
        return "—"
    ms = v * 1000
    if ms == 0:
        return "0"
    if ms >= 100:
        return f"{ms:.0f}"
    if ms >= 10:
        return f"{ms:.1f}"
    if ms >= 0.1:
        return f"{ms:.2f}"
    return f"{ms:.2g}"


def _g(v, fmt=".3g"):
    return "—" if v is None else format(v, fmt)


def _status(r):
    if len(r["statuses"]) == 1:
        return r["status"]
    return ", ".join(f"{k}×{n}" for k, n in r["statuses"].items())


def markdown(rep) -> str:
    pr, mach, ver, o = rep["problem"], rep["machine"], rep["versions"], rep["options"]
    L = []
    L.append(f"## snapopt bench: {pr['model']} / {pr['motion']}, K = {pr['K']} (dt = {pr['sample_time_s']:g} s)")
    L.append("")
    L.append(f"{rep['date']} · {mach['cpu']}, {mach['cores']} cores ({mach['usable_cores']} usable), "
             f"load average {mach['load_average_start']} at start · Python {ver['python']}, numpy {ver['numpy']}, "
             f"casadi {ver['casadi']}, Ipopt {ver['ipopt']}, osqp {ver['osqp']}")
    L.append(f"repeat {o['repeat']} after one warm-up{' (--quick)' if o['quick'] else ''}; times in ms; "
             "solve excludes build; each solver on its defaults"
             + ("" if not any(o["command_line_solver_options"].values())
                else f"; command-line options {_compact(o['command_line_solver_options'])}"))
    L.append("")
    L.append("### Head to head")
    L.append("")
    L.append("| solver | build | solve median | min | max | iterations | status | feasible | max ZMP viol. [mm] "
             "| max momentum viol. | RMS dev. [deg] | objective | RMS joint acc. [rad/s²] |")
    L.append("|---|---:|---:|---:|---:|---:|---|---|---:|---:|---:|---:|---:|")
    for r in rep["head_to_head"]["summary"]:
        feas = ("yes" if r["feasible"] else "no") if r["feasible_runs"] in (0, r["runs"]) else \
            f"{r['feasible_runs']}/{r['runs']}"
        zmp = None if r["max_zmp_violation_m"] is None else r["max_zmp_violation_m"] * 1000
        L.append(f"| {r['solver']} | {_ms(r['build_s'])} | {_ms(r['solve_median_s'])} | {_ms(r['solve_min_s'])} "
                 f"| {_ms(r['solve_max_s'])} | {_g(r['iterations'], 'd')} | {_status(r)} | {feas} | {_g(zmp)} "
                 f"| {_g(r['max_momentum_violation'])} | {_g(r['rms_deviation_deg'])} | {_g(r['objective'], '.4g')} "
                 f"| {_g(r['rms_joint_acceleration_rad_s2'])} |")
    notes = [f"{r['solver']}: {r['message']}" for r in rep["head_to_head"]["summary"] if r["message"]]
    L.extend([""] + [f"- {n}" for n in notes] if notes else [])
    # scaling
    sc = rep["scaling"]
    Ks = sorted({r["K"] for r in sc["summary"]})
    L += ["", "### Scaling: median solve time [ms] against K (build excluded; * = not feasible)", ""]
    L.append("| solver | " + " | ".join(f"K = {k}" for k in Ks)
             + " | p (time ∝ K^p, feasible sizes) | p of time per iteration | iterations at each K | build at each K |")
    L.append("|---|" + "---:|" * len(Ks) + "---:|---:|---|---|")
    for s in o["solvers"]:
        by = {r["K"]: r for r in sc["summary"] if r["solver"] == s}
        cells = [(_ms(by[k]["solve_median_s"]) + ("" if by[k]["feasible_runs"] == by[k]["runs"] else "*"))
                 for k in Ks]
        builds = ", ".join(_ms(by[k]["build_s"]) for k in Ks)
        its = ", ".join(_g(by[k]["iterations"], "d") for k in Ks)
        f = sc["fits"][s]
        L.append(f"| {s} | " + " | ".join(cells) + f" | {_g(f['p'], '.2f')} | {_g(f['per_iteration']['p'], '.2f')} "
                 f"| {its} | {builds} |")
    # family
    fam = rep["family"]
    if fam:
        L += ["", f"### Robustness family: {fam['n']} motions, every snapshot angle ±{fam['perturb_deg']:g} deg "
              f"(seed {fam['seed']}), clipped to the limits", ""]
        warned = [i for i in fam["instances"] if i.get("warnings")]
        if warned:
            first = warned[0]["warnings"][0].split(": snapshots: ", 1)[-1]
            L.append(f"{len(warned)} of the {fam['n']} instances warn when their Problem is made "
                     f"(e.g. instance {warned[0]['instance']}: {first}); they are solved like the others.")
            L.append("")
        if fam["rejected_draws"]:
            L.append(f"{len(fam['rejected_draws'])} further draw(s) were not valid problems and were drawn again "
                     f"(e.g. {fam['rejected_draws'][0]['reason'].split(': ', 1)[-1]}).")
            L.append("")
        L.append("| solver | success | success rate | median solve | median iterations | median objective "
                 "| median objective / NLP's (n) | statuses |")
        L.append("|---|---:|---:|---:|---:|---:|---:|---|")
        for r in fam["summary"]:
            rel = ("n/a (nlp not run)" if r["objective_vs_nlp_n"] is None
                   else f"{_g(r['objective_vs_nlp_median'], '.4g')} ({r['objective_vs_nlp_n']})")
            L.append(f"| {r['solver']} | {r['successes']}/{r['n']} | {r['success_rate']:.0%} "
                     f"| {_ms(r['solve_median_s'])} | {_g(r['iterations_median'], 'g')} "
                     f"| {_g(r['objective_median'], '.4g')} | {rel} "
                     f"| {', '.join(f'{k} {n}' for k, n in r['statuses'].items())} |")
        L += ["", "Success = feasible by the evaluator; the ratio is taken over instances where both this solver "
              "and the NLP are feasible (their count in brackets)."]
    if rep.get("online"):
        L += online_markdown(rep["online"])
    gl = rep["goals"]
    if gl and gl[0]["applies"]:
        which = ("paper / walk3, K = 360" if rep["problem"]["motion"] == "walk3" else "paper / walk, K = 100")
        L += ["", f"### Goals the numbers are held against ({which})", ""]
        if o["quick"] or o["repeat"] < 5 or len(rep["scaling"]["summary"]) < 4 * len(o["solvers"]):
            L += [f"Indicative only: repeat {o['repeat']}, {len(o['sample_times_s'])} sample time(s)"
                  f"{', family of ' + str(o['family']) if o['family'] else ', no family'}; "
                  "the goals are meant for the default run.", ""]
        for g in gl:
            if g["met"] is None:
                L.append(f"- {g['goal']}: not measured" + ("" if g["measured"] in ("not run", "not measured")
                                                           else f" ({g['measured']})"))
            else:
                L.append(f"- {g['goal']}: {'met' if g['met'] else 'MISSED'} ({g['measured']})")
    L.append("")
    return "\n".join(L) + "\n"


def _compact(d) -> str:
    return "; ".join(f"{s}: {', '.join(f'{k}={v}' for k, v in o.items())}" for s, o in d.items() if o)


def to_csv(rep) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_FIELDS)
    runs = rep["head_to_head"]["runs"] + rep["scaling"]["runs"] + (rep["family"]["runs"] if rep["family"] else [])
    for r in runs:
        row = []
        for k in CSV_FIELDS:
            v = r.get(k)
            if v is None:
                row.append("")
            elif isinstance(v, bool):
                row.append("true" if v else "false")
            elif isinstance(v, float):
                row.append(repr(v) if math.isfinite(v) else "")
            else:
                row.append(v)
        w.writerow(row)
    return buf.getvalue()


# ---------------------------------------------------------------- figures

def _null():
    from matplotlib.ticker import NullFormatter
    return NullFormatter()


def _log_ticks(axis):
    """Plain numbers (1, 2, 5, 10, ...) on a log axis instead of 10^x labels."""
    from matplotlib.ticker import FuncFormatter, LogLocator
    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(_null())


def _subtitle(rep) -> str:
    m = rep["machine"]
    return f"{rep['problem']['model']} / {rep['problem']['motion']} · {m['cpu']}, {m['cores']} cores · {rep['date'][:10]}"


def scaling_figure(rep, path: Path) -> Path:
    from .plot import _fig, _save
    """Log–log median solve time against K per solver, min–max bars, the fitted K^p dashed."""
    fig = _fig(6.4, 4.2)
    ax = fig.add_subplot()
    sc = rep["scaling"]
    for i, s in enumerate(rep["options"]["solvers"]):
        rows = sorted((r for r in sc["summary"] if r["solver"] == s), key=lambda r: r["K"])
        pts = [r for r in rows if r["solve_median_s"]]
        color = f"C{i}"
        f = sc["fits"][s]
        label = f"{s} (p = {f['p']:.2f})" if f["p"] is not None else f"{s} (no fit)"
        if not pts:
            ax.plot([], [], color=color, label=f"{s} (no successful timing)")
            continue
        K = np.array([r["K"] for r in pts], float)
        med = np.array([r["solve_median_s"] for r in pts]) * 1000
        lo = med - np.array([r["solve_min_s"] for r in pts]) * 1000
        hi = np.array([r["solve_max_s"] for r in pts]) * 1000 - med
        ax.errorbar(K, med, yerr=[lo, hi], color=color, marker="o", ms=4, lw=1.5, capsize=2, label=label)
        bad = [r for r in pts if r["feasible_runs"] < r["runs"]]
        if bad:
            ax.scatter([r["K"] for r in bad], [r["solve_median_s"] * 1000 for r in bad], s=70,
                       facecolors="none", edgecolors="C3", zorder=4)
        if f["p"] is not None:
            kk = np.geomspace(K.min(), K.max(), 20)
            ax.plot(kk, np.exp(f["log_c"]) * kk ** f["p"] * 1000, "--", color=color, lw=0.9, alpha=0.8)
    if any(r["feasible_runs"] < r["runs"] and r["solve_median_s"] for r in sc["summary"]):
        ax.scatter([], [], s=70, facecolors="none", edgecolors="C3", label="not feasible (some runs)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _log_ticks(ax.yaxis)
    Ks = sorted({r["K"] for r in sc["summary"]})
    ax.set_xticks(Ks, [str(k) for k in Ks])
    ax.xaxis.set_minor_formatter(_null())
    ax.set_xlabel("K (samples)")
    ax.set_ylabel("median solve time [ms] (build excluded)")
    ax.set_title(f"solve time against K, dashed: least-squares K^p\n{_subtitle(rep)}", fontsize=9)
    ax.grid(alpha=0.3, which="major")
    ax.legend(fontsize=8)
    return _save(fig, path)


def family_figure(rep, path: Path) -> Path:
    from .plot import _fig, _save
    """Success rate per solver (bars) and the distribution of solve times (dots; x = not feasible)."""
    fam = rep["family"]
    solvers = rep["options"]["solvers"]
    fig = _fig(8.5, 3.8)
    a1, a2 = fig.subplots(1, 2, width_ratios=[1, 1.6])
    summ = {r["solver"]: r for r in fam["summary"]}
    x = np.arange(len(solvers))
    rates = [100 * summ[s]["success_rate"] for s in solvers]
    a1.bar(x, rates, color=[f"C{i}" for i in range(len(solvers))])
    for i, s in enumerate(solvers):
        a1.text(i, rates[i] + 2, f"{summ[s]['successes']}/{summ[s]['n']}", ha="center", fontsize=8)
    a1.set_xticks(x, solvers)
    a1.set_ylim(0, 112)
    a1.set_ylabel("success rate [%] (feasible by the evaluator)")
    a1.set_title(f"{fam['n']} motions, ±{fam['perturb_deg']:g} deg, seed {fam['seed']}", fontsize=9)
    a1.grid(alpha=0.3, axis="y")
    rng = np.random.default_rng(0)  # horizontal jitter of the dots only
    any_bad = False
    for i, s in enumerate(solvers):
        rows = [r for r in fam["runs"] if r["solver"] == s and r["solve_s"]]
        if not rows:
            continue
        t = np.array([r["solve_s"] for r in rows]) * 1000
        ok = np.array([bool(r["feasible"]) for r in rows])
        jx = i + rng.uniform(-0.15, 0.15, len(rows))
        a2.scatter(jx[ok], t[ok], s=14, color=f"C{i}", alpha=0.8)
        if (~ok).any():
            any_bad = True
            a2.scatter(jx[~ok], t[~ok], s=22, marker="x", color="C3")
        a2.plot([i - 0.3, i + 0.3], [np.median(t)] * 2, color="k", lw=1.5)
    if any_bad:
        a2.scatter([], [], marker="x", color="C3", label="not feasible")
    a2.plot([], [], color="k", lw=1.5, label="median (all runs)")
    a2.legend(fontsize=8)
    a2.set_xticks(x, solvers)
    a2.set_xlim(-0.6, len(solvers) - 0.4)
    a2.set_yscale("log")
    _log_ticks(a2.yaxis)
    a2.set_ylabel("solve time [ms] (build excluded)")
    a2.set_title(_subtitle(rep), fontsize=9)
    a2.grid(alpha=0.3, which="major", axis="y")
    return _save(fig, path)
