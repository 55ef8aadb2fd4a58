"""The ``snapopt`` command: solve, list, check, plot, verify, bench, cache, import-urdf, sweep.

Exit codes: 0 feasible; 3 the solver ended without a feasible trajectory (files still
written); 2 bad input or usage (one line naming the file and field; nothing written);
1 internal error; 130 interrupted (Ctrl-C), with no partial files.
"""
from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

from .errors import InputError, one_line
from .atomic import publish, remove_stage, staging_dir
from .workflow import (flag_options, load_problem, make_problem, missing_dirs, prepare_out,
                       print_warnings, remove_empty, resolve_ref, solver_flags, write_solution)

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_INFEASIBLE, EXIT_INTERRUPT = 0, 1, 2, 3, 130


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        raise InputError(f"{self.prog}: {message}")


def _value(text: str):
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def _kv(pairs, flag) -> dict:
    out = {}
    for item in pairs or []:
        if "=" not in item:
            raise InputError(f"{flag} {item!r}: expected KEY=VALUE")
        k, v = item.split("=", 1)
        out[k.strip()] = _value(v.strip())
    return out


def _solver_names() -> list[str]:
    from .solvers.registry import usable
    return usable()


def _solver_help(names) -> str:
    from .solvers.registry import summary
    return "; ".join(f"{n}{' (default)' if n == 'iterative' else ''}: {summary(n)}" for n in names)


def add_solver_flags(p, flags) -> None:
    """One argument per option flag the backends declare (their options' metadata)."""
    for f in flags:
        md = f.field.metadata
        owners = " or ".join(f.owners)
        help_text = f"{owners}: {md['help']}"
        if f.kind is bool:
            p.add_argument(f.flag, dest=_dest(f.flag), action="store_true", default=None, help=help_text)
        elif f.kind is dict:
            p.add_argument(f.flag, dest=_dest(f.flag), action="append", metavar=md.get("metavar") or "KEY=VALUE",
                           help=help_text + " (repeatable)")
        elif md.get("choices") and f.kind is str:
            p.add_argument(f.flag, dest=_dest(f.flag), choices=md["choices"], default=None, help=help_text)
        else:
            conv = {int: int, float: float}.get(f.kind, str)
            choices = md.get("choices")
            p.add_argument(f.flag, dest=_dest(f.flag), type=conv, default=None,
                           metavar=md.get("metavar") or f.name.upper(), help=help_text + (f" ({' or '.join(choices)})" if choices else ""))


def _dest(flag: str) -> str:
    return "solver_flag_" + flag.lstrip("-").replace("-", "_")


def given_solver_flags(args, flags) -> dict:
    """flag -> value from the parsed command line (None where not given); KEY=VALUE lists as dicts."""
    given = {"--max-iter": args.max_iter}
    for f in flags:
        v = getattr(args, _dest(f.flag), None)
        if f.kind is dict and v is not None:
            v = _kv(v, f.flag) or None
        given[f.flag] = v
    return given


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="snapopt", description="Balanced humanoid trajectories from posture snapshots.")
    sub = ap.add_subparsers(dest="command", parser_class=_Parser)
    names = _solver_names()
    flags = solver_flags(names)

    s = sub.add_parser("solve", help="solve a model + motion and write the solution and figures")
    s.add_argument("--solver", default="iterative", help=_solver_help(names))
    s.add_argument("--model", default=None,
                   help="bundled model name or a model TOML file (default: the motion's model, else paper)")
    s.add_argument("--motion", default=None,
                   help="bundled motion name or a motion TOML file (default: the model's default_motion)")
    s.add_argument("--sample-time", type=float, default=None, help="override the motion's sample_time [s]")
    s.add_argument("--max-iter", type=int, default=None, help="iteration limit of the solver")
    add_solver_flags(s, flags)
    s.add_argument("--online", action="store_true",
                   help="receding horizon: re-solve a window every --commit s and stitch the committed parts")
    s.add_argument("--window", type=float, default=None, help="--online: window length [s] (default 0.6)")
    s.add_argument("--commit", type=float, default=None, help="--online: committed per solve [s] (default 0.1)")
    s.add_argument("--perturb", action="append", metavar="T:JOINT:DEG",
                   help="--online: push JOINT by DEG degrees at T s (repeatable; T:JOINT:DEG:velocity for a velocity kick)")
    s.add_argument("--out", default="snapopt-out", help="output folder (default ./snapopt-out)")
    s.add_argument("--no-plots", action="store_true", help="write solution.json and trajectory.csv only")
    s.add_argument("--animate", action="store_true", help="also write animation.gif")
    s.add_argument("--show", action="store_true", help="open the figures in a window")
    _verbosity(s)

    sub.add_parser("list", help="list the bundled models and motions, and the solvers")

    c = sub.add_parser("check", help="validate a model or motion file and say what it holds")
    c.add_argument("file")
    c.add_argument("--model", default=None, help="check a motion against this model (name or file)")
    c.add_argument("--against", default=None, metavar="ROBOT.urdf",
                   help="compare an imported model with Pinocchio on the URDF (needs snapopt[urdf])")
    c.add_argument("--postures", type=int, default=20, help="with --against: random postures to compare (default 20)")

    u = sub.add_parser("import-urdf", help="write a planar model TOML from a URDF (needs snapopt[urdf])")
    u.add_argument("urdf", metavar="ROBOT.urdf")
    u.add_argument("--out", required=True, metavar="MODEL.toml", help="the model file to write")
    u.add_argument("--stance-sole", default="left_sole_link", metavar="FRAME",
                   help="frame on the stance foot's sole (default left_sole_link)")
    u.add_argument("--swing-sole", default="right_sole_link", metavar="FRAME",
                   help="frame on the swing foot's sole (default right_sole_link)")
    u.add_argument("--up", default="+z", metavar="AXIS", help="up axis of the stance sole frame (default +z)")
    u.add_argument("--forward", default="+x", metavar="AXIS", help="forward axis of the stance sole frame (default +x)")
    u.add_argument("--axis-tol", type=float, default=0.05, metavar="DEG",
                   help="a joint whose axis is within DEG of +-y is kept (default 0.05)")
    u.add_argument("--srdf", default=None, metavar="FILE", help="SRDF with the reference posture of the locked joints")
    u.add_argument("--state", default=None, metavar="NAME", help="the SRDF state to lock the joints at (default: neutral)")
    u.add_argument("--foot-length", default=None, metavar="HEEL,TOE",
                   help="m behind and ahead of the ankle (default: from the stance foot's collision geometry)")
    u.add_argument("--height", type=float, default=None, metavar="H", help="stature in m (default: from the geometry)")
    u.add_argument("--name", default=None, help="model name (default: the URDF's file name)")
    u.add_argument("--default-motion", default=None, metavar="MOTION", help="default_motion of the model")
    u.add_argument("--package-dir", action="append", default=[], metavar="DIR",
                   help="where package:// meshes are found (repeatable; the URDF's parent folders are searched)")

    pl = sub.add_parser("plot", help="draw the figures again from a saved solution.json")
    pl.add_argument("solution")
    pl.add_argument("--out", default=None, help="output folder (default: the solution's folder)")
    pl.add_argument("--animate", action="store_true")
    pl.add_argument("--show", action="store_true")

    vf = sub.add_parser("verify", help="check a solution's physics in MuJoCo: on the samples, between them, "
                                       "and in a simulation (needs snapopt[sim])")
    vf.add_argument("solution")
    vf.add_argument("--rate", type=float, default=1000.0, help="playback rate between the samples [Hz] (default 1000)")
    vf.add_argument("--simulate", action="store_true", help="also simulate the trajectory on a real foot")
    vf.add_argument("--reference", action="store_true", help="check the file's interpolated trajectory q_ref instead")
    vf.add_argument("--playback", default="snapopt", choices=("snapopt", "spline"),
                    help="interpolation between the samples: snapopt's documented playback (default) "
                         "or a not-a-knot cubic spline")
    vf.add_argument("--out", default=None, help="output folder (default: the solution's folder)")


    _bench_arguments(sub.add_parser("bench", help="compare solvers side by side"), names, flags)


    ca = sub.add_parser("cache", help="the compiled-derivatives cache: where it is, what it holds; clear it")
    ca.add_argument("action", choices=("info", "clear"), help="info: folder, libraries, size; clear: remove them")

    sw = sub.add_parser("sweep", help="run a parameter study (a study TOML file) on Dask")
    sw.add_argument("study", help="the study file (docs/formats.md, \"Study file\")")
    sw.add_argument("--out", default=None, help="output folder (default ./sweep-NAME)")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="a running Dask scheduler, tcp://host:port (default: a LocalCluster on this machine)")
    sw.add_argument("--workers", type=int, default=None,
                    help="LocalCluster worker processes, one thread each (default: one per usable core)")
    sw.add_argument("--resume", action="store_true", help="solve only the points not yet in --out/results.csv")
    _verbosity(sw)
    return ap


def _bench_arguments(p, names, flags) -> None:
    """The ``snapopt bench`` flags on the sub-parser ``p``."""
    from .bench import DEFAULTS, QUICK
    p.description = ("Run every chosen solver on the same problems in one process: head to head, "
                     "scaling in K and a robustness family. Writes bench.json, bench.csv, bench.md, "
                     "bench_scaling.png and bench_family.png.")
    p.add_argument("--solvers", default=",".join(names),
                   help=f"comma-separated solver names (default {','.join(names)})")
    p.add_argument("--model", default=None,
                   help="bundled model name or a model TOML file (default: the motion's model, else paper)")
    p.add_argument("--motion", default=None,
                   help="bundled motion name or a motion TOML file (default: the model's default_motion)")
    p.add_argument("--repeat", type=_int, default=None,
                   help=f"timed solves after one warm-up, per solver and size (default {DEFAULTS['repeat']})")
    p.add_argument("--sample-times", default=None, metavar="DT,DT,...",
                   help="sample times [s] of the scaling part (default "
                        f"{','.join(f'{v:g}' for v in DEFAULTS['sample_times'])})")
    p.add_argument("--family", type=_int, default=None, metavar="N",
                   help=f"number of perturbed motions, 0 to skip (default {DEFAULTS['family']})")
    p.add_argument("--perturb", type=_float, default=None, metavar="DEG",
                   help=f"uniform perturbation of every snapshot angle, ±DEG (default {DEFAULTS['perturb']:g})")
    p.add_argument("--seed", type=_int, default=None,
                   help=f"seed of the family's numpy Generator (default {DEFAULTS['seed']})")
    p.add_argument("--out", default="snapopt-bench", help="output folder (default ./snapopt-bench)")
    p.add_argument("--quick", action="store_true",
                   help=f"small configuration for tests and CI: repeat {QUICK['repeat']}, sample times "
                        f"{','.join(f'{v:g}' for v in QUICK['sample_times'])}, family of {QUICK['family']} "
                        "(flags given explicitly still win)")
    p.add_argument("--max-iter", type=_int, default=None, help="iteration limit, for every solver")
    add_solver_flags(p, flags)
    p.add_argument("--online", action="store_true",
                   help="add the online row: each solver as a receding horizon (0.6 s window, 0.1 s commit)")
    p.add_argument("--warm-resolve", type=_int, default=None, metavar="N",
                   help="nlp: N perturbed motions at ±0.5° and at ±2°, solved cold and warm (default 5, "
                        "--quick 2, 0 skips)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the robustness family on this Dask scheduler, tcp://host:port (see snapopt sweep)")
    p.add_argument("--workers", type=_int, default=None, metavar="N",
                   help="run the robustness family on a Dask LocalCluster of N single-threaded workers")
    p.add_argument("--scaling-to", type=_int, default=None, metavar="K",
                   help="also solve K = 100, 300, 1000, 3000, 10000 up to K, one process per size, "
                        "with the peak memory of each")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bar and no closing 'wrote' line (the table is still printed)")


def _int(text):
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def cmd_bench(args) -> int:
    """Parse the bench flags into a BenchConfig, run it, write the files, print the table."""
    from . import bench
    from .bench import BenchConfig, parse_sample_times, parse_solvers
    solvers = parse_solvers(args.solvers)
    flags = solver_flags(list(dict.fromkeys(solvers + _solver_names())))
    config = BenchConfig(
        solvers=tuple(solvers), model=args.model, motion=args.motion, repeat=args.repeat,
        sample_times=None if args.sample_times is None else tuple(parse_sample_times(args.sample_times)),
        family=args.family, perturb=args.perturb, seed=args.seed, quick=args.quick,
        solver_options={s: o for s, o in flag_options(given_solver_flags(args, flags), solvers, flags,
                                                      context="--solvers").items() if o},
        progress=not args.quiet, warn=not args.quiet, online=args.online,
        warm_resolve=args.warm_resolve, scaling_to=args.scaling_to, scheduler=args.scheduler,
        workers=args.workers)
    bench.resolve_config(config)              # every value checked before --out is made
    created = missing_dirs(args.out)
    out = prepare_out(args.out)
    try:
        report = bench.run(config)
        files = bench.write(report, out)
    except BaseException:
        remove_empty(created)
        raise
    print(bench.markdown(report) + bench.benchspeed.markdown(report.get("warm_resolve"), report.get("scaling_to")), end="")
    if not args.quiet:
        print(f"wrote {', '.join(f.name for f in files)} to {out}", file=sys.stderr)
    return EXIT_OK


def _verbosity(p):
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true", help="print errors only")
    g.add_argument("-v", "--verbose", action="store_true", help="print the solver's own output")


def solver_options(args) -> dict:
    """The keyword options for ``snapopt.solve`` from the command line, checked against the solver."""
    from .solvers.registry import get
    get(args.solver)
    flags = solver_flags([args.solver] + [n for n in _solver_names() if n != args.solver])
    opts = flag_options(given_solver_flags(args, flags), [args.solver], flags)[args.solver]
    if args.verbose:
        opts["verbose"] = True
    return opts


def online_args(args, problem):
    """The --online flags checked: (Planner keywords, Perturbations), or None without --online."""
    if not args.online:
        for flag, v in (("--window", args.window), ("--commit", args.commit), ("--perturb", args.perturb)):
            if v is not None:
                raise InputError(f"{flag}: applies to --online only")
        return None
    from .online import COMMIT_S, WINDOW_S, check_perturbation, horizon_samples, parse_perturb
    kw = {"window": WINDOW_S if args.window is None else args.window,
          "commit": COMMIT_S if args.commit is None else args.commit}
    horizon_samples(problem, kw["window"], kw["commit"], ("--window", "--commit"))
    pushes = [check_perturbation(problem, parse_perturb(t), "--perturb") for t in args.perturb or []]
    return kw, pushes


def cmd_solve(args) -> int:
    """Validate everything, solve, then write every file into a staging folder inside ``--out``
    and move them in at the end: an interrupted or failed run leaves no partial files."""
    import snapopt
    problem = load_problem(args.model, args.motion, args.sample_time)
    opts = solver_options(args)
    online = online_args(args, problem)
    created = missing_dirs(args.out)
    out = prepare_out(args.out)
    if not args.quiet:
        print_warnings(problem)
    try:
        with warnings.catch_warnings():
            if not args.verbose:  # a hard problem's overflow warnings say nothing the status does not
                warnings.simplefilter("ignore", RuntimeWarning)
            if online is None:
                sol = snapopt.solve(problem, solver=args.solver, **opts)
            else:
                from .online import Planner
                sol = Planner(problem, solver=args.solver, **online[0], **opts).run(online[1])
        figures = ()
        if online is not None:
            from .online_plot import save_online_figure
            figures = (save_online_figure,)
        files, stale = write_solution(sol, out, plots=not args.no_plots, animate=args.animate, figures=figures)
    except BaseException:
        remove_empty(created)
        raise
    if not args.quiet:
        print(sol.summary())
        if sol.message:
            print(f"note: {sol.message}")
        print(f"wrote {', '.join(f.name for f in files)} to {out}"
              + (f"; removed {', '.join(f.name for f in stale)} of an earlier run" if stale else ""))
    if args.show and not args.no_plots:
        snapopt.plot._show([f for f in files if f.suffix == ".png"])
    return EXIT_OK if sol.feasible else EXIT_INFEASIBLE


def cmd_list(args) -> int:
    from .model import load_model
    from .motion import load_motion
    from .tomlio import bundled_names
    print("models:")
    for name in bundled_names("models"):
        m = load_model(name)
        print(f"  {name:10s} {m.n_joints} joints, {len(m.masses)} masses, {m.total_mass:g} kg, "
              f"H {m.H:g} m; default motion {m.default_motion or '-'}")
    print("motions:")
    for name in bundled_names("motions"):
        m = load_motion(name)
        print(f"  {name:10s} {len(m.snapshots)} snapshots over {m.duration:g} s, dt {m.sample_time:g} s, "
              f"V {m.V:g} m/s, band {m.band:g} ({m.band_kind}); for model {m.model or '-'}")
    print("solvers:")
    from .solvers.registry import summary
    for name in _solver_names():
        print(f"  {name:10s} {summary(name)}")
    return EXIT_OK


_MODEL_MARKS = ("links", "masses", "foot", "swing_ankle", "H", "default_motion")
_MOTION_MARKS = ("snapshots", "duration", "sample_time", "V", "band", "band_absolute", "interpolation")


def file_kind(data: dict, path) -> str:
    """"model" or "motion", from the keys a parsed file has."""
    if "links" in data:
        return "model"
    if "snapshots" in data:
        return "motion"
    m = sum(k in data for k in _MODEL_MARKS)
    n = sum(k in data for k in _MOTION_MARKS)
    if m == n == 0:
        raise InputError(f"{path}: neither a model (links, masses, foot) nor a motion "
                         "(snapshots, duration): nothing to check")
    return "model" if m > n else "motion"


def cmd_check(args) -> int:
    """Print what a model or motion file holds, or every problem in it (one per line, exit 2)."""
    from .errors import Problems
    from .model import load_model, model_from_dict
    from .motion import load_motion, motion_from_dict
    from .tomlio import read_toml
    path = Path(args.file)
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a model or motion file")
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    if args.against:
        return check_against(path, args.against, args.postures)
    data = read_toml(path)
    kind = file_kind(data, path)
    try:
        if kind == "model":
            m = model_from_dict(data, source=str(path))
            extra = ""
            if m.default_motion:        # what `snapopt solve --model FILE` would run
                ref = resolve_ref(m.default_motion, "motions", str(path), "default_motion")
                mo = load_motion(ref)
                mo.check_against(m)
                extra = f", default motion {mo.name!r} (checked)"
            print(f"{path}: model {m.name!r}: {len(m.links)} links, {m.n_joints} joints "
                  f"({', '.join(m.joints)}), {len(m.masses)} masses, {m.total_mass:g} kg, H {m.H:g} m, "
                  f"foot [{-m.heel:g}, {m.toe:g}] m"
                  + (f", ankle {m.ankle_height:g} m above the ground" if m.ankle_height else "")
                  + (f", rotational inertia on {int((m.inertia_vector > 0).sum())} masses"
                     if m.inertia_vector.any() else "")
                  + f", swing ankle at the end of {m.swing_ankle!r}{extra}")
        else:
            pr = Problems(str(path))
            model = None
            if args.model:
                model = load_model(args.model)
            elif isinstance(data.get("model"), str) and data["model"].strip():
                try:
                    model = load_model(resolve_ref(data["model"], "models", str(path), "model"))
                except InputError as e:
                    pr.extend(e)
            try:
                mo = motion_from_dict(data, source=str(path), model=model)
            except InputError as e:
                pr.extend(e)
            pr.raise_if_any()
            msg = (f"{path}: motion {mo.name!r}: {len(mo.snapshots)} snapshots over {mo.duration:g} s, "
                   f"dt {mo.sample_time:g} s, V {mo.V:g} m/s, band {mo.band:g} ({mo.band_kind}), "
                   f"{mo.interpolation} interpolation")
            if model is not None:
                p = make_problem(model, mo)
                print_warnings(p)
                msg += f"; valid for model {p.model.name!r} (K = {p.K}, grid dt {p.dt:.6g} s)"
                if p.contacts:   # a walk: say what the supports make of it
                    both = p.plan.contact.sum(axis=1) > 1
                    msg += (f"; a walk of {len(p.contacts)} contacts, footprints from "
                            f"{min(c.x for c in p.contacts):g} to {max(c.x for c in p.contacts):g} m, "
                            f"double support at {int(both.sum())} of {p.K + 1} samples")
            else:
                msg += "; no model given (use --model, or a model field) so the joints were not checked"
            print(msg)
    except InputError as e:
        for line in e.problems:
            print(f"error: {line}", file=sys.stderr)
        return EXIT_INPUT
    return EXIT_OK


def cmd_import_urdf(args) -> int:
    """Write the model TOML of a URDF (one line on success; exit 2 with one line otherwise)."""
    from .atomic import atomic_write_text
    from .urdf import ImportOptions, import_urdf
    foot = None
    if args.foot_length is not None:
        try:
            heel, toe = (float(v) for v in args.foot_length.split(","))
        except ValueError:
            raise InputError(f"--foot-length {args.foot_length!r}: expected HEEL,TOE in m, e.g. 0.1,0.12") from None
        foot = (heel, toe)
    if not (args.axis_tol >= 0 and args.axis_tol < 90):
        raise InputError(f"--axis-tol {args.axis_tol:g}: expected degrees in [0, 90)")
    out = Path(args.out)
    if out.is_dir():
        raise InputError(f"--out {out}: is a folder; give the model file to write, e.g. {out / 'robot.toml'}")
    opts = ImportOptions(stance_sole=args.stance_sole, swing_sole=args.swing_sole, up=args.up, forward=args.forward,
                         axis_tol_deg=args.axis_tol, srdf=args.srdf, state=args.state, foot_length=foot,
                         height=args.height, name=args.name, default_motion=args.default_motion,
                         package_dirs=tuple(args.package_dir))
    text, model = import_urdf(args.urdf, opts)
    if not out.parent.is_dir():
        raise InputError(f"--out {out}: folder {out.parent} does not exist")
    atomic_write_text(out, text)
    mass = sum(m["mass"] for m in model["masses"])
    joints = [l["joint"] for l in model["links"] if "joint" in l]
    print(f"wrote {out}: model {model['name']!r}, {len(joints)} joints kept ({', '.join(joints)}), "
          f"{len(model['urdf']['locked'])} locked, {len(model['masses'])} masses, {mass:.6g} kg, "
          f"foot [{-model['foot']['heel']:.4g}, {model['foot']['toe']:.4g}] m, ankle height "
          f"{model['foot']['ankle_height']:.4g} m")
    return EXIT_OK


def check_against(path, urdf, postures: int) -> int:
    """Compare the model file ``path`` with Pinocchio on ``urdf``: a table, exit 0 or 3."""
    from .model import load_model
    from .urdf import pinocchio
    pinocchio()
    if postures < 1:
        raise InputError(f"--postures {postures}: need at least 1")
    model = load_model(path)
    from .urdf_check import TOL, compare
    rows = compare(model, urdf, postures=postures)
    print(f"{path} against {urdf}: {postures} random postures of the {model.n_joints} kept joints "
          f"(tolerance {TOL:g})")
    import hashlib
    sha = (model.urdf or {}).get("sha256")
    if sha and Path(urdf).is_file() and hashlib.sha256(Path(urdf).read_bytes()).hexdigest() != sha:
        print(f"note: {urdf} is not the file the model was imported from (its sha256 differs from urdf.sha256)")
    print(f"{'quantity':<16} {'unit':<9} {'max |snapopt - pinocchio|':>26}  {'where':<34} verdict")
    for r in rows:
        print(f"{r['quantity']:<16} {r['unit']:<9} {r['max_difference']:>26.3e}  {r['where']:<34} "
              f"{'ok' if r['ok'] else 'DIFFERS'}")
    return EXIT_OK if all(r["ok"] for r in rows) else EXIT_INFEASIBLE


def cmd_plot(args) -> int:
    import snapopt
    sol = snapopt.load_solution(args.solution)
    src = Path(args.solution)
    out = prepare_out(args.out or (src if src.is_dir() else src.parent))
    files = snapopt.plot.report(sol, out, animate=args.animate, show=args.show)
    if "online" in sol.info:      # a stitched online solve: its segment-time figure too
        from .online_plot import save_online_figure
        files.append(save_online_figure(sol, out))
    print(f"wrote {', '.join(f.name for f in files)} to {out}")
    return EXIT_OK


def cmd_cache(args) -> int:
    from .solvers import compiled
    if args.action == "clear":
        n = compiled.cache_clear()
        print(f"removed {n} compiled librar{'y' if n == 1 else 'ies'} from {compiled.cache_dir()}")
        return EXIT_OK
    i = compiled.cache_info()
    print(f"cache folder: {i['dir']} ($SNAPOPT_CACHE_DIR, else $XDG_CACHE_HOME/snapopt, else ~/.cache/snapopt)")
    print(f"libraries: {i['libraries']}, {i['bytes'] / 1e6:.2f} MB")
    print(f"compiler: {i['compiler']} ($CC); compilation {'on' if i['enabled'] else 'off (SNAPOPT_COMPILE=0)'}")
    return EXIT_OK


def cmd_sweep(args) -> int:
    """Validate the study and the folder, then run it (snapopt.sweep); exit 130 on Ctrl-C with
    every finished record kept."""
    from . import study as study_mod
    from . import sweep
    st = study_mod.load_study(args.study)
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers: must be >= 1, got {args.workers}")
    if args.workers is not None and args.scheduler:
        raise InputError("--workers: sets the size of a LocalCluster; an external --scheduler has its own workers")
    out_arg = args.out or f"sweep-{st.name}"
    created = missing_dirs(out_arg)
    out = prepare_out(out_arg)
    try:
        sweep.check_out(out, st, args.resume)
    except InputError:
        remove_empty(created)
        raise
    try:
        res = sweep.run_study(st, out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                              quiet=args.quiet, verbose=args.verbose)
    except KeyboardInterrupt as e:
        res = e.args[0] if e.args and isinstance(e.args[0], dict) else None
        kept = f"; {len(res['records'])} of {st.n_points} points kept in {out / sweep.RESULTS}" if res else ""
        print(f"interrupted (Ctrl-C): futures cancelled{kept}; --resume finishes the study", file=sys.stderr)
        return EXIT_INTERRUPT
    except InputError:
        remove_empty(created)
        raise
    if not args.quiet:
        recs = res["records"]
        ok = sum(bool(r["feasible"]) for r in recs)
        print(f"{st.name}: {len(recs)}/{st.n_points} points ({res['solved']} solved now, {res['skipped']} "
              f"from an earlier run), {ok} feasible, {res['errors']} errors, "
              + (f"{res['wall_s']:.1f} s on {res['workers']} workers" if res["solved"] else "nothing left to solve"))
        print(f"wrote {', '.join(f.name for f in res['files'])} to {out}")
    return EXIT_OK if res["complete"] and not res["errors"] else EXIT_INFEASIBLE


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    print(f"warning: {message}", file=sys.stderr if file is None else file)


def cmd_verify(args) -> int:
    """Every check of ``snapopt verify``; the report files are staged and moved in at the end."""
    from . import verify
    report = verify.run(args.solution, rate=args.rate, simulate=args.simulate, reference=args.reference,
                        playback=args.playback)
    src = Path(args.solution)
    created = missing_dirs(args.out) if args.out else []
    out = prepare_out(args.out or (src if src.is_dir() else src.parent))
    stage = staging_dir(out, "verify")
    try:
        files = publish(verify.write(report, stage, "verify-reference" if args.reference else "verify"), out)
    except BaseException:
        remove_stage(stage)
        remove_empty(created)
        raise
    remove_stage(stage)
    print(verify.summary(report))
    print(f"wrote {', '.join(f.name for f in files)} to {out}")
    return EXIT_OK if report["passed"] else EXIT_INFEASIBLE


def main(argv=None) -> int:
    shown = warnings.showwarning
    warnings.showwarning = _one_line_warning   # a library warning (e.g. a broken plugin) is one line
    try:
        return _main(argv)
    finally:
        warnings.showwarning = shown


def _main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command is None:
            build_parser().print_help()
            return EXIT_INPUT
        return {"solve": cmd_solve, "list": cmd_list, "check": cmd_check, "plot": cmd_plot,
                "bench": cmd_bench, "cache": cmd_cache, "import-urdf": cmd_import_urdf,
                "sweep": cmd_sweep, "verify": cmd_verify}[args.command](args)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("interrupted (Ctrl-C): stopped, no partial files written", file=sys.stderr)
        return EXIT_INTERRUPT
    except SystemExit as e:  # argparse --help
        return int(e.code or 0)
    except Exception as e:  # noqa: BLE001 - the one place that turns a bug into exit 1
        if {"-v", "--verbose"} & set(sys.argv[1:] if argv is None else argv):
            raise
        print(f"internal error: {type(e).__name__}: {one_line(e)} (run with -v for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL
