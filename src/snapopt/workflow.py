"""What the command line and the benchmark share, below both: loading a problem from
``--model``/``--motion``, preparing an output folder, the solver options a set of flags
gives, and writing a solution's files through a staging folder."""
from __future__ import annotations

import dataclasses
import sys
import tempfile
import warnings
from pathlib import Path

from .atomic import missing_dirs, publish, remove_dead_stages, remove_empty, remove_stage, staging_dir
from .errors import InputError

OUTPUTS = ("solution.json", "trajectory.csv", "zmp.png", "momentum.png", "convergence.png",
           "stick.png", "animation.gif", "online.png")
# snapopt verify's reports about a solution in the same folder: stale once it is solved again
VERIFY_OUTPUTS = tuple(f"{stem}{ext}" for stem in ("verify", "verify-reference")
                       for ext in (".json", ".md", "_zmp.png", "_sim.gif"))


def prepare_out(path, flag: str = "--out") -> Path:
    """Create the output folder and prove it is writable (InputError otherwise)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError(f"{flag} {out}: exists and is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as e:
        raise InputError(f"{flag} {out}: cannot write there: {e.strerror or e}") from None
    return out


def resolve_ref(value, kind: str, owner: str, field: str) -> Path:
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


def check_sample_time(sample_time, motion, flag: str = "--sample-time") -> None:
    """A sample-time override against the motion it applies to."""
    if sample_time is not None:
        from .problem import check_sample_time as check
        check(sample_time, motion.duration, flag, f" of motion {motion.name!r}")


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
        model = load_model(resolve_ref(motion.model, "models", motion.source, "model"))
    else:
        model = load_model("paper")
    if motion is None:
        name = model.default_motion or "walk"
        motion = load_motion(resolve_ref(name, "motions", model.source, "default_motion")
                             if model.default_motion else name)
    check_sample_time(sample_time, motion)
    return make_problem(model, motion, sample_time=sample_time)


def make_problem(model, motion, sample_time=None, sample_time_name="--sample-time"):
    """``Problem(model, motion)`` with its warnings kept in ``problem.warnings`` only (the
    command prints each as one ``warning:`` line, after all input is validated)."""
    from .problem import Problem
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return Problem(model, motion, sample_time=sample_time, sample_time_name=sample_time_name)


def print_warnings(problem) -> None:
    for w in getattr(problem, "warnings", []):
        print(f"warning: {w}", file=sys.stderr)


# ---------------------------------------------------------------- solver flags

@dataclasses.dataclass(frozen=True)
class SolverFlag:
    """A command-line flag that sets option ``name`` of the backends ``owners``."""

    flag: str
    name: str
    owners: tuple
    field: dataclasses.Field
    kind: type          # bool, int, float, str, dict or object (base.type_of)


def solver_flags(names) -> list[SolverFlag]:
    """The flags the options of the backends ``names`` declare (metadata ``flag``), in order;
    the common ``--max-iter`` and ``-v`` are not among them. Read from the registry."""
    from .solvers.base import COMMON_OPTIONS, type_of
    from .solvers.registry import get
    found: dict = {}
    for n in names:
        try:
            backend = get(n)
        except InputError:
            raise
        except Exception:  # noqa: BLE001 - a backend that cannot load declares no flags
            continue
        for f in dataclasses.fields(backend.options):
            flag = f.metadata.get("flag")
            if not flag or f.name in COMMON_OPTIONS:
                continue
            if flag in found:
                old = found[flag]
                found[flag] = dataclasses.replace(old, owners=old.owners + (n,))
            else:
                found[flag] = SolverFlag(flag, f.name, (n,), f, type_of(backend.options, f.name))
    return list(found.values())


def flag_options(given: dict, solvers, flags=None, context: str = "--solver") -> dict:
    """Per solver in ``solvers``, the options that ``given`` (flag -> value, None = not given)
    sets. A flag given for a solver that does not take it is an InputError naming the flag."""
    flags = {f.flag: f for f in (flags if flags is not None else solver_flags(solvers))}
    out = {s: {} for s in solvers}
    for flag, value in given.items():
        if value is None:
            continue
        if flag == "--max-iter":
            if value < 0:
                raise InputError(f"--max-iter: must be >= 0, got {value}")
            for s in solvers:
                out[s]["max_iter"] = value
            continue
        f = flags[flag]
        hit = [s for s in solvers if s in f.owners]
        if not hit:
            owners = " or ".join(f.owners)
            if context == "--solver":
                raise InputError(f"{flag}: applies to --solver {owners}, not {solvers[0]!r}")
            raise InputError(f"{flag}: applies to solver {owners}, which is not in --solvers {','.join(solvers)}")
        for s in hit:
            out[s][f.name] = value
    return out


# ---------------------------------------------------------------- writing a solution

def write_solution(sol, out: Path, plots: bool = True, animate: bool = False, figures=()):
    """Write the solution's files (and figures) into a staging folder inside ``out``, then move
    them in together; an earlier run's outputs that this run does not write are removed.
    ``figures``: more figure writers ``f(sol, folder) -> Path`` (e.g. the online figure).
    Returns (files, stale). An interrupted or failed run leaves no partial files."""
    remove_dead_stages(out)     # a killed run's staging folder (nothing else could remove it)
    stage = None
    try:
        stage = staging_dir(out)
        files = sol.save(stage)
        if plots:
            from . import plot
            files += plot.report(sol, stage, animate=animate)
            files += [f(sol, stage) for f in figures]
        files = publish(files, out)
        stale = [out / n for n in OUTPUTS + VERIFY_OUTPUTS
                 if n not in {f.name for f in files} and (out / n).exists()]
        for f in stale:   # an earlier run's figures must not pass for this run's
            f.unlink()
    except BaseException:
        if stage is not None:
            remove_stage(stage)
        raise
    remove_stage(stage)
    return files, stale


__all__ = ["OUTPUTS", "VERIFY_OUTPUTS", "SolverFlag", "check_sample_time", "flag_options", "load_problem", "make_problem",
           "missing_dirs", "prepare_out", "print_warnings", "remove_empty", "resolve_ref", "solver_flags",
           "write_solution"]
