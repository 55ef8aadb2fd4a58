"""The ``snapopt`` command: solve, list, check, plot, bench.

Exit codes: 0 feasible; 3 the solver ended without a feasible trajectory (files still
written); 2 bad input or usage (one line naming the file and field; nothing written);
1 internal error; 130 interrupted (Ctrl-C), with no partial files.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

from .atomic import missing_dirs, publish, remove_dead_stages, remove_empty, remove_stage, staging_dir
from .errors import InputError, one_line

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_INFEASIBLE, EXIT_INTERRUPT = 0, 1, 2, 3, 130

# CLI flag -> (option keyword, solvers that take it)
SOLVER_FLAGS = {
    "paper_exact": ("--paper-exact", ("iterative",)),
    "momentum_step": ("--momentum-step", ("iterative",)),
    "warm_start": ("--warm-start", ("nlp",)),
    "ipopt_options": ("--ipopt-option", ("nlp",)),
    "osqp_options": ("--osqp-option", ("qp",)),
}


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


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="snapopt", description="Balanced humanoid trajectories from posture snapshots.")
    sub = ap.add_subparsers(dest="command", parser_class=_Parser)

    s = sub.add_parser("solve", help="solve a model + motion and write the solution and figures")
    s.add_argument("--solver", default="iterative", help="iterative (default), nlp or qp")
    s.add_argument("--model", default=None,
                   help="bundled model name or a model TOML file (default: the motion's model, else paper)")
    s.add_argument("--motion", default=None,
                   help="bundled motion name or a motion TOML file (default: the model's default_motion)")
    s.add_argument("--sample-time", type=float, default=None, help="override the motion's sample_time [s]")
    s.add_argument("--max-iter", type=int, default=None, help="iteration limit of the solver")
    s.add_argument("--paper-exact", action="store_true",
                   help="iterative: the paper's raw theta += J^+ dx (no swing-ankle task, no limits, no step cap)")
    s.add_argument("--momentum-step", choices=("smooth", "paper"), default=None,
                   help="iterative: smooth (default) or paper, the momentum step of eqs. 34-40 as written")
    s.add_argument("--warm-start", default=None, help="nlp: reference (default) or iterative")
    s.add_argument("--ipopt-option", action="append", metavar="KEY=VALUE", help="nlp: an Ipopt option (repeatable)")
    s.add_argument("--osqp-option", action="append", metavar="KEY=VALUE", help="qp: an OSQP setting (repeatable)")
    s.add_argument("--out", default="snapopt-out", help="output folder (default ./snapopt-out)")
    s.add_argument("--no-plots", action="store_true", help="write solution.json and trajectory.csv only")
    s.add_argument("--animate", action="store_true", help="also write animation.gif")
    s.add_argument("--show", action="store_true", help="open the figures in a window")
    _verbosity(s)

    sub.add_parser("list", help="list the bundled models and motions")

    c = sub.add_parser("check", help="validate a model or motion file and say what it holds")
    c.add_argument("file")
    c.add_argument("--model", default=None, help="check a motion against this model (name or file)")

    pl = sub.add_parser("plot", help="draw the figures again from a saved solution.json")
    pl.add_argument("solution")
    pl.add_argument("--out", default=None, help="output folder (default: the solution's folder)")
    pl.add_argument("--animate", action="store_true")
    pl.add_argument("--show", action="store_true")

    from . import bench
    bench.add_arguments(sub.add_parser("bench", help="compare solvers side by side"))
    return ap


def _verbosity(p):
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true", help="print errors only")
    g.add_argument("-v", "--verbose", action="store_true", help="print the solver's own output")


def prepare_out(path) -> Path:
    """Create the output folder and prove it is writable (InputError otherwise)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: exists and is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as e:
        raise InputError(f"--out {out}: cannot write there: {e.strerror or e}") from None
    return out


def flag_options(args) -> dict:
    """The solver options the command line gives (keyword -> value), ``--max-iter`` checked."""
    given = {"paper_exact": args.paper_exact or None, "momentum_step": getattr(args, "momentum_step", None),
             "warm_start": args.warm_start,
             "ipopt_options": _kv(args.ipopt_option, "--ipopt-option") or None,
             "osqp_options": _kv(args.osqp_option, "--osqp-option") or None}
    out = {k: v for k, v in given.items() if v is not None}
    if args.max_iter is not None:
        if args.max_iter < 0:
            raise InputError(f"--max-iter: must be >= 0, got {args.max_iter}")
        out["max_iter"] = args.max_iter
    return out


def solver_options(args) -> dict:
    """The keyword options for ``snapopt.solve`` from the command line, checked against the solver."""
    from .solvers.registry import get_solver
    get_solver(args.solver)
    opts = flag_options(args)
    for key in opts:
        if key in SOLVER_FLAGS and args.solver not in SOLVER_FLAGS[key][1]:
            flag, solvers = SOLVER_FLAGS[key]
            raise InputError(f"{flag}: applies to --solver {' or '.join(solvers)}, not {args.solver!r}")
    if args.verbose:
        opts["verbose"] = True
    return opts


def _resolve_ref(value, kind: str, owner: str, field: str) -> Path:
    """A model or motion named inside another file (``model``, ``default_motion``).

    A relative path is looked up beside ``owner`` first; a bad name is reported as that
    file's field.
    """
    from .tomlio import resolve
    text = str(value)
    if owner and not owner.startswith("<") and not Path(text).is_absolute():
        beside = Path(owner).parent / text
        if beside.is_file():
            return beside
    try:
        return resolve(text, kind)
    except InputError as e:
        raise InputError(f"{owner}: {field}: {e}") from None


def check_sample_time(sample_time, motion) -> None:
    """The --sample-time override against the motion it applies to."""
    if sample_time is not None:
        from .problem import check_sample_time as check
        check(sample_time, motion.duration, "--sample-time", f" of motion {motion.name!r}")


def load_problem(model_arg, motion_arg, sample_time=None):
    """The Problem for ``--model`` and ``--motion``.

    Without ``--model`` the motion's own ``model`` field is used (else ``paper``); without
    ``--motion`` the model's ``default_motion`` (else ``walk``).
    """
    from .model import load_model
    from .motion import load_motion
    motion = load_motion(motion_arg) if motion_arg is not None else None
    if model_arg is not None:
        model = load_model(model_arg)
    elif motion is not None and motion.model:
        model = load_model(_resolve_ref(motion.model, "models", motion.source, "model"))
    else:
        model = load_model("paper")
    if motion is None:
        name = model.default_motion or "walk"
        motion = load_motion(_resolve_ref(name, "motions", model.source, "default_motion")
                             if model.default_motion else name)
    check_sample_time(sample_time, motion)
    return make_problem(model, motion, sample_time=sample_time)


def make_problem(model, motion, sample_time=None):
    """``Problem(model, motion)`` with its warnings kept in ``problem.warnings`` only (the
    command prints each as one ``warning:`` line, after all input is validated)."""
    from .problem import Problem
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return Problem(model, motion, sample_time=sample_time)


def print_warnings(problem) -> None:
    for w in getattr(problem, "warnings", []):
        print(f"warning: {w}", file=sys.stderr)


OUTPUTS = ("solution.json", "trajectory.csv", "zmp.png", "momentum.png", "convergence.png",
           "stick.png", "animation.gif")


def cmd_solve(args) -> int:
    """Validate everything, solve, then write every file into a staging folder inside ``--out``
    and move them in at the end: an interrupted or failed run leaves no partial files."""
    import snapopt
    problem = load_problem(args.model, args.motion, args.sample_time)
    opts = solver_options(args)
    created = missing_dirs(args.out)
    out = prepare_out(args.out)
    remove_dead_stages(out)     # a killed run's staging folder (nothing else could remove it)
    if not args.quiet:
        print_warnings(problem)
    stage = None
    try:
        with warnings.catch_warnings():
            if not args.verbose:  # a hard problem's overflow warnings say nothing the status does not
                warnings.simplefilter("ignore", RuntimeWarning)
            sol = snapopt.solve(problem, solver=args.solver, **opts)
        stage = staging_dir(out)
        files = sol.save(stage)
        if not args.no_plots:
            files += snapopt.plot.report(sol, stage, animate=args.animate)
        files = publish(files, out)
        stale = [out / n for n in OUTPUTS if n not in {f.name for f in files} and (out / n).exists()]
        for f in stale:   # an earlier run's figures must not pass for this run's
            f.unlink()
    except BaseException:
        if stage is not None:
            remove_stage(stage)
        remove_empty(created)
        raise
    remove_stage(stage)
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
    from .solvers.registry import available
    print("  " + ", ".join(available()))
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
    data = read_toml(path)
    kind = file_kind(data, path)
    try:
        if kind == "model":
            m = model_from_dict(data, source=str(path))
            extra = ""
            if m.default_motion:        # what `snapopt solve --model FILE` would run
                ref = _resolve_ref(m.default_motion, "motions", str(path), "default_motion")
                mo = load_motion(ref)
                mo.check_against(m)
                extra = f", default motion {mo.name!r} (checked)"
            print(f"{path}: model {m.name!r}: {len(m.links)} links, {m.n_joints} joints "
                  f"({', '.join(m.joints)}), {len(m.masses)} masses, {m.total_mass:g} kg, H {m.H:g} m, "
                  f"foot [{-m.heel:g}, {m.toe:g}] m, swing ankle at the end of {m.swing_ankle!r}{extra}")
        else:
            pr = Problems(str(path))
            model = None
            if args.model:
                model = load_model(args.model)
            elif isinstance(data.get("model"), str) and data["model"].strip():
                try:
                    model = load_model(_resolve_ref(data["model"], "models", str(path), "model"))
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


def cmd_plot(args) -> int:
    import snapopt
    sol = snapopt.load_solution(args.solution)
    src = Path(args.solution)
    out = prepare_out(args.out or (src if src.is_dir() else src.parent))
    files = snapopt.plot.report(sol, out, animate=args.animate, show=args.show)
    print(f"wrote {', '.join(f.name for f in files)} to {out}")
    return EXIT_OK


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command is None:
            build_parser().print_help()
            return EXIT_INPUT
        if args.command == "bench":
            from . import bench
            return bench.run(args)
        return {"solve": cmd_solve, "list": cmd_list, "check": cmd_check, "plot": cmd_plot}[args.command](args)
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
