"""A study file: the base model and motion, the axes to sweep, and what to record.

``load_study(path)`` validates the whole file (one InputError naming the file and the field)
and ``Study.points()`` expands it into points, in a fixed order and with stable ids, so that
the same file and seed always give the same points. ``point_problem`` turns one point into a
Problem; it works on plain tables (the parsed model and motion files), so a worker process
on another host needs neither the study file nor the base files. The format is in
docs/formats.md ("Study file").
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError, Problems, did_you_mean, is_number, kind
from .tomlio import read_toml, resolve

_TOP_KEYS = ("study", "axes", "perturb", "solver_options", "record", "summary")
_STUDY_KEYS = ("name", "description", "model", "motion", "seed")
_AXIS_KEYS = ("field", "values", "start", "stop", "num", "mode")
_PERTURB_KEYS = ("deg", "count")
_RECORD_KEYS = ("metrics",)
_SUMMARY_KEYS = ("map",)
MODES = ("set", "add", "scale")

# Numeric motion and model fields an axis may set (name -> unit, for the docs and messages).
MOTION_FIELDS = {"V": "m/s", "duration": "s", "sample_time": "s", "band": "1", "band_absolute": "kg m^2/s"}
STRING_MOTION_FIELDS = {"interpolation": ("cubic", "pchip", "linear"), "height": ("stature", "cm")}
MODEL_FIELDS = {"H": "m", "foot.heel": "m", "foot.toe": "m", "foot_length": "m"}
DERIVED_FIELDS = {"step_length": "m"}
SNAPSHOT_FIELD = re.compile(r"^snapshots\[(\d+)\]\.([A-Za-z_][A-Za-z0-9_]*)$")

# sol.metrics keys recorded unless [record] metrics says otherwise
DEFAULT_METRICS = ("max_zmp_violation_m", "max_momentum_violation", "objective", "rms_deviation_deg")
METRIC_NAMES = ("max_zmp_violation_m", "max_momentum_violation", "rms_deviation_deg",
                "max_swing_ankle_error_m", "max_limit_violation_deg", "objective",
                "rms_joint_acceleration_rad_s2", "max_abs_momentum", "min_normal_force_N")
MAX_POINTS = 10_000_000
MAX_REDRAWS = 20   # a perturbed draw whose Problem is invalid is drawn again, this many times at most


@dataclass(frozen=True)
class Axis:
    field: str
    values: tuple
    mode: str = "set"


@dataclass(frozen=True)
class Point:
    """One solve of a study: ``values`` maps each axis field to its value (in file units),
    ``sample`` is the perturbation draw (None without [perturb]); ``id`` is a hash of both
    (and of the seed), stable across runs and machines."""

    index: int
    id: str
    values: dict
    sample: int | None = None


@dataclass
class Study:
    name: str
    source: str
    model_table: dict
    motion_table: dict
    axes: tuple[Axis, ...]
    seed: int | None = None
    perturb_deg: float | None = None
    perturb_count: int | None = None
    solver_options: dict = field(default_factory=dict)
    metrics: tuple[str, ...] = DEFAULT_METRICS
    map_axes: tuple[str, ...] | None = None
    description: str = ""

    @property
    def n_points(self) -> int:
        return math.prod(len(a.values) for a in self.axes) * (self.perturb_count or 1)

    @property
    def solvers(self) -> list[str]:
        for a in self.axes:
            if a.field == "solver":
                return list(a.values)
        return ["iterative"]

    def points(self) -> list[Point]:
        """Every point: the product of the axes in file order (the last axis fastest), then the
        perturbation samples."""
        samples = range(self.perturb_count) if self.perturb_count else [None]
        out = []
        for combo in itertools.product(*(a.values for a in self.axes)):
            values = {a.field: v for a, v in zip(self.axes, combo)}
            for s in samples:
                out.append(Point(index=len(out), id=point_id(values, s, self.seed), values=values, sample=s))
        return out

    def fingerprint(self) -> str:
        """A hash of everything that decides the points and their solves (``--resume`` checks it)."""
        d = {"model": self.model_table, "motion": self.motion_table,
             "axes": [[a.field, list(a.values), a.mode] for a in self.axes], "seed": self.seed,
             "perturb": [self.perturb_deg, self.perturb_count], "solver_options": self.solver_options,
             "metrics": list(self.metrics)}
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def to_dict(self) -> dict:
        return {"name": self.name, "source": self.source, "description": self.description,
                "axes": [{"field": a.field, "values": list(a.values), "mode": a.mode} for a in self.axes],
                "seed": self.seed, "perturb": {"deg": self.perturb_deg, "count": self.perturb_count}
                if self.perturb_count else None, "solver_options": self.solver_options,
                "metrics": list(self.metrics), "map": list(self.map_axes) if self.map_axes else None,
                "n_points": self.n_points, "fingerprint": self.fingerprint()}


def point_id(values: dict, sample, seed) -> str:
    key = json.dumps({"v": values, "s": sample, "seed": seed if sample is not None else None},
                     sort_keys=True)
    return hashlib.sha1(key.encode()).hexdigest()[:12]


# ---------------------------------------------------------------- reading

def load_study(path) -> Study:
    """Read and validate a study file; InputError (one line naming the file and field) if bad."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{p}: is a folder, not a study file")
    if not p.is_file():
        raise InputError(f"{p}: file not found")
    return study_from_dict(read_toml(p), source=str(p), base_dir=p.parent)


def _ref(pr: Problems, value, kind_: str, where: str, base_dir: Path | None):
    """A model or motion named in the study: a path beside the study file, else a bundled name or path."""
    if value is None:
        return None
    if base_dir is not None and not Path(value).is_absolute() and (base_dir / value).is_file():
        return base_dir / value
    try:
        return resolve(value, kind_)
    except InputError as e:
        pr.add(where, str(e))
        return None


def study_from_dict(data: dict, source: str = "<dict>", base_dir: Path | None = None) -> Study:
    from .model import load_model
    from .motion import load_motion
    from .solvers.registry import available
    pr = Problems(source)
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a table at top level, got {kind(data)}")
    pr.unknown_keys(data, _TOP_KEYS, "")
    st = pr.table(data, "study", what="[study] with model and motion") or {}
    pr.unknown_keys(st, _STUDY_KEYS, "study")
    stem = Path(source).stem
    name = pr.string(st, "name", "study", required=False,
                     default=stem if re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+-]*", stem) else "study")
    if name is not None and not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+-]*", name):
        pr.add("study.name", f"{name!r}: use letters, digits and _ . + - only (it names the folder sweep-NAME)")
    description = pr.string(st, "description", "study", required=False, default="")
    model_ref = _ref(pr, pr.string(st, "model", "study", required=False, default="paper"),
                     "models", "study.model", base_dir)
    motion_name = pr.string(st, "motion", "study", required=False)
    seed = None
    if "seed" in st:
        s = st["seed"]
        if isinstance(s, bool) or not isinstance(s, int) or s < 0 or s >= 2**63:
            pr.add("study.seed", f"must be an integer in [0, 2^63), got {kind(s)} {s!r}")
        else:
            seed = int(s)
    model = motion = None
    if model_ref is not None:
        try:
            model = load_model(model_ref)
        except InputError as e:
            pr.add("study.model", str(e))
    if motion_name is None and model is not None:
        motion_name = model.default_motion or "walk"
    motion_ref = _ref(pr, motion_name, "motions", "study.motion", base_dir)
    if motion_ref is not None:
        try:
            motion = load_motion(motion_ref)
            if model is not None:
                motion.check_against(model)
        except InputError as e:
            pr.add("study.motion", str(e))
            motion = None

    axes = []
    for i, a in pr.tables(data, "axes") if "axes" in data else []:
        ax = _axis(pr, a, f"axes[{i}]", model, motion, available())
        if ax is not None:
            axes.append(ax)
    fields = [a.field for a in axes]
    for f in set(fields):
        if fields.count(f) > 1:
            pr.add("axes", f"field {f!r} is swept by {fields.count(f)} axes; give it once")
    timing = [f for f in fields if f in ("V", "duration", "step_length")]
    if len(timing) == 3:
        pr.add("axes", "V, duration and step_length cannot all be swept: step_length = V * duration, "
               "so two of them fix the third")
    if motion is not None and any(f in ("V", "step_length") for f in fields) and motion.V <= 0:
        pr.add("axes", f"sweeping V or step_length needs a walk: the base motion {motion.name!r} has V = 0")

    deg = count = None
    if "perturb" in data:
        pt = pr.table(data, "perturb") or {}
        pr.unknown_keys(pt, _PERTURB_KEYS, "perturb")
        deg = pr.number(pt, "deg", "perturb", positive=True)
        c = pt.get("count")
        if "count" not in pt:
            pr.add("perturb.count", "missing required field")
        elif isinstance(c, bool) or not isinstance(c, int) or c < 1:
            pr.add("perturb.count", f"must be an integer >= 1, got {kind(c)} {c!r}")
        else:
            count = int(c)
        if "seed" not in st:
            pr.add("study.seed", "missing: [perturb] needs a seed (an integer >= 0), so that the draws can be repeated")

    opts = {}
    if "solver_options" in data:
        so = pr.table(data, "solver_options") or {}
        solvers = next((list(a.values) for a in axes if a.field == "solver"), ["iterative"])
        for k, v in so.items():
            if k not in solvers:
                pr.add(f"solver_options.{k}", f"not a solver of this study ({', '.join(solvers)})"
                       f"{did_you_mean(k, solvers)}")
            elif not isinstance(v, dict):
                pr.add(f"solver_options.{k}", f"expected a table of options, got {kind(v)}")
            else:
                opts[k] = dict(v)

    metrics = DEFAULT_METRICS
    if "record" in data:
        rec = pr.table(data, "record") or {}
        pr.unknown_keys(rec, _RECORD_KEYS, "record")
        if "metrics" in rec:
            m = rec["metrics"]
            if not isinstance(m, list) or not all(isinstance(x, str) for x in m):
                pr.add("record.metrics", f"expected an array of metric names, got {kind(m)}")
            else:
                bad = [x for x in m if x not in METRIC_NAMES]
                for x in bad:
                    pr.add("record.metrics", f"unknown metric {x!r}{did_you_mean(x, METRIC_NAMES)}; "
                           f"known: {', '.join(METRIC_NAMES)}")
                if not bad:
                    metrics = tuple(dict.fromkeys(m))

    map_axes = None
    if "summary" in data:
        sm = pr.table(data, "summary") or {}
        pr.unknown_keys(sm, _SUMMARY_KEYS, "summary")
        if "map" in sm:
            m = sm["map"]
            numeric = [a.field for a in axes if a.field != "solver" and all(is_number(v) for v in a.values)]
            if not (isinstance(m, list) and len(m) == 2 and all(isinstance(x, str) for x in m) and m[0] != m[1]):
                pr.add("summary.map", f"expected two different axis fields, got {m!r}")
            else:
                for x in m:
                    if x not in numeric:
                        pr.add("summary.map", f"{x!r} is not a numeric axis of this study"
                               f" (numeric axes: {', '.join(numeric) or 'none'})")
                map_axes = tuple(m)
    pr.raise_if_any()
    study = Study(name=name, source=source, model_table=model.to_dict(), motion_table=_motion_table(motion),
                  axes=tuple(axes), seed=seed, perturb_deg=deg, perturb_count=count,
                  solver_options=opts, metrics=metrics, map_axes=map_axes, description=description or "")
    if study.n_points > MAX_POINTS:
        raise InputError(f"{source}: axes: the study has {study.n_points} points; at most {MAX_POINTS} are allowed")
    return study


def _motion_table(motion) -> dict:
    """The motion as a motion-file table (degrees), without its source."""
    from .motion import _MOTION_KEYS
    d = dict(motion.to_dict())
    return {k: v for k, v in d.items() if v is not None and k in _MOTION_KEYS}


def _axis(pr: Problems, a: dict, where: str, model, motion, solvers) -> Axis | None:
    pr.unknown_keys(a, _AXIS_KEYS, where)
    f = pr.string(a, "field", where)
    if f is None:
        return None
    mode = pr.string(a, "mode", where, required=False, default="set", choices=MODES)
    snap = SNAPSHOT_FIELD.match(f)
    known = ["solver", *MOTION_FIELDS, *STRING_MOTION_FIELDS, *MODEL_FIELDS, *DERIVED_FIELDS]
    if f == "solver" or f in STRING_MOTION_FIELDS:
        choices = tuple(solvers) if f == "solver" else STRING_MOTION_FIELDS[f]
        vals = _values(pr, a, where, strings=True)
        if vals is None:
            return None
        for v in vals:
            if v not in choices:
                pr.add(f"{where}.values", f"unknown {f} {v!r}; available: {', '.join(choices)}"
                       f"{did_you_mean(v, choices)}")
                return None
        if mode != "set":
            pr.add(f"{where}.mode", f"{f} takes mode = \"set\" only")
        return Axis(f, tuple(vals), "set")
    if snap:
        i, joint = int(snap.group(1)), snap.group(2)
        if motion is not None and i >= len(motion.snapshots):
            pr.add(f"{where}.field", f"{f!r}: the base motion has {len(motion.snapshots)} snapshots "
                   f"(indices 0..{len(motion.snapshots) - 1})")
            return None
        if model is not None and joint not in model.joints:
            pr.add(f"{where}.field", f"{f!r}: model {model.name!r} has no joint {joint!r}"
                   f"{did_you_mean(joint, model.joints)}")
            return None
    elif f not in MOTION_FIELDS and f not in MODEL_FIELDS and f not in DERIVED_FIELDS:
        pr.add(f"{where}.field", f"unknown axis {f!r}{did_you_mean(f, known)}; known: "
               f"{', '.join(known)}, or snapshots[i].JOINT")
        return None
    vals = _values(pr, a, where, strings=False)
    if vals is None:
        return None
    if f in DERIVED_FIELDS and mode != "set":
        pr.add(f"{where}.mode", f"{f} takes mode = \"set\" only")
        return None
    if motion is not None and f == "band_absolute" and motion.band_kind != "absolute" and mode != "set":
        pr.add(f"{where}.mode", "the base motion has a normalised band: band_absolute takes mode = \"set\" only")
        return None
    if motion is not None and f == "band" and motion.band_kind != "normalized" and mode != "set":
        pr.add(f"{where}.mode", "the base motion has an absolute band: band takes mode = \"set\" only")
        return None
    if mode in ("set", "scale") and not snap and any(v <= 0 for v in vals):
        pr.add(f"{where}.values", f"{f} must be > 0 (mode {mode}); got {min(vals):g}")
        return None
    return Axis(f, tuple(vals), mode)


def _values(pr: Problems, a: dict, where: str, strings: bool) -> list | None:
    """An axis's values: ``values = [...]``, or ``start``, ``stop``, ``num`` (numpy.linspace)."""
    if "values" in a:
        if any(k in a for k in ("start", "stop", "num")):
            pr.add(where, "give either values or start/stop/num, not both")
            return None
        v = a["values"]
        if not isinstance(v, list):
            pr.add(f"{where}.values", f"expected an array, got {kind(v)}")
            return None
        if not v:
            pr.add(f"{where}.values", "empty: an axis needs at least one value")
            return None
        if strings:
            if not all(isinstance(x, str) for x in v):
                pr.add(f"{where}.values", "expected an array of strings")
                return None
            out = list(v)
        else:
            out = []
            for j, x in enumerate(v):
                x = pr.value_number(x, f"{where}.values[{j}]")
                if x is None:
                    return None
                out.append(x)
        if len(set(out)) != len(out):
            pr.add(f"{where}.values", "repeated values (each point would be solved twice)")
            return None
        return out
    if strings:
        pr.add(f"{where}.values", "missing required field (an array of names)")
        return None
    missing = [k for k in ("start", "stop", "num") if k not in a]
    if missing:
        pr.add(where, f"missing {', '.join(missing)}: give values = [...] or start, stop and num")
        return None
    lo = pr.number(a, "start", where)
    hi = pr.number(a, "stop", where)
    n = a["num"]
    if isinstance(n, bool) or not isinstance(n, int):
        pr.add(f"{where}.num", f"expected an integer, got {kind(n)} {n!r}")
        return None
    if n < 1:
        pr.add(f"{where}.num", f"empty range: num must be >= 1, got {n}")
        return None
    if lo is None or hi is None:
        return None
    if n > 1 and lo == hi:
        pr.add(f"{where}.stop", f"empty range: start = stop = {lo:g} with num = {n}")
        return None
    return [float(x) for x in np.linspace(lo, hi, n)]


# ---------------------------------------------------------------- a point -> a Problem

def point_tables(study: Study, point: Point) -> tuple[dict, dict]:
    """The model and motion tables (file units) of one point, before any perturbation.

    V, duration and step_length obey step_length = V * duration; the base motion gives
    L0 = V0 * T0. What is not swept is held: V alone keeps the step length (T = L0 / V),
    duration alone keeps it too (V = L0 / T), step_length alone keeps V (T = L / V0). A new
    step length scales every snapshot angle by L / L0; a new duration moves the snapshot times
    in proportion.
    """
    model = json.loads(json.dumps(study.model_table))
    motion = json.loads(json.dumps(study.motion_table))
    vals = {a.field: (a, point.values[a.field]) for a in study.axes}

    def apply(old, axis, v):
        return v if axis.mode == "set" else old + v if axis.mode == "add" else old * v

    V0, T0 = float(motion.get("V", 0.0)), float(motion["duration"])
    L0 = V0 * T0
    V, T, L = V0, T0, L0
    if "V" in vals:
        V = apply(V0, *vals["V"])
    if "duration" in vals:
        T = apply(T0, *vals["duration"])
    if "step_length" in vals:
        L = vals["step_length"][1]
    if L0 > 0:
        if "step_length" in vals and "V" in vals:
            T = L / V
        elif "step_length" in vals and "duration" in vals:
            V = L / T
        elif "step_length" in vals:
            T = L / V
        elif "V" in vals and "duration" in vals:
            L = V * T
        elif "V" in vals:
            T = L / V
        elif "duration" in vals:
            V = L / T
    motion["V"], motion["duration"] = V, T
    scale_t, scale_a = T / T0, (L / L0 if L0 > 0 else 1.0)
    for s in motion["snapshots"]:
        s["t"] = s["t"] * scale_t
        s["angles"] = {j: a * scale_a for j, a in s["angles"].items()}
    motion["snapshots"][-1]["t"] = T   # exactly the duration, whatever the rounding
    for f, (axis, v) in vals.items():
        if f in ("V", "duration", "step_length", "solver"):
            continue
        if f in MOTION_FIELDS:
            old = motion.get(f, 0.01 if f == "sample_time" else None)
            motion[f] = apply(old, axis, v) if old is not None else v
        elif f in STRING_MOTION_FIELDS:
            motion[f] = v
        elif f == "H":
            model["H"] = apply(model["H"], axis, v)
        elif f in ("foot.heel", "foot.toe"):
            k = f.split(".")[1]
            model["foot"][k] = apply(model["foot"][k], axis, v)
        elif f == "foot_length":
            # heel and toe scaled together: the ankle keeps its place along the foot
            total = model["foot"]["heel"] + model["foot"]["toe"]
            new = apply(total, axis, v)
            model["foot"] = {k: x * new / total for k, x in model["foot"].items()}
        else:
            m = SNAPSHOT_FIELD.match(f)
            i, joint = int(m.group(1)), m.group(2)
            ang = motion["snapshots"][i]["angles"]
            ang[joint] = apply(ang[joint], axis, v)
    if "band_absolute" in vals:
        motion.pop("band", None)
    elif "band" in vals:
        motion.pop("band_absolute", None)
    return model, motion


def point_problem(study: Study, point: Point):
    """The Problem of one point (InputError if that point's model or motion is invalid).

    With [perturb], every snapshot angle gets + U(-deg, deg) from a Generator seeded with
    (seed, sample) alone, clipped to the joint limits; a draw whose Problem is invalid is
    drawn again (up to MAX_REDRAWS times) from the same Generator. Warnings of the Problem
    are kept in ``problem.warnings``.
    """
    import warnings

    from .model import model_from_dict
    from .motion import motion_from_dict
    from .problem import Problem
    model_t, motion_t = point_tables(study, point)
    where = f"point {point.id}"
    model = model_from_dict(model_t, source=f"{where} model")
    if point.sample is None:
        draws = [motion_t]
    else:
        rng = np.random.default_rng([study.seed, point.sample])
        lim = {j: (math.degrees(lo), math.degrees(hi)) for j, (lo, hi) in zip(model.joints, model.limits)}

        def draw():
            t = json.loads(json.dumps(motion_t))
            for s in t["snapshots"]:
                for j in model.joints:   # a fixed order, so that a seed means the same draw
                    if j not in s["angles"]:
                        continue         # a foot's own ankle left out: splined to keep that sole flat
                    a = float(s["angles"][j]) + float(rng.uniform(-study.perturb_deg, study.perturb_deg))
                    s["angles"][j] = float(min(max(a, lim[j][0]), lim[j][1]))
            return t
        draws = (draw() for _ in range(MAX_REDRAWS))
    last = None
    for t in draws:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                return Problem(model, motion_from_dict(t, source=f"{where} motion", model=model))
        except InputError as e:
            last = e
    raise last
