"""The per-sample derivatives of the program, compiled to C once per (model, weights, lambda).

``Formulation.stage`` is sample k's objective term f_k and six constraints g_k (seven in a
walk, the sole pitch) as a function of (theta^{k-1}, theta^k, theta^{k+1}) and sample k's
parameters. It does not depend on K or
on dt (dt is an input), so one set of derivative Functions serves every K of a model:

- ``fg``   (stage inputs) -> (f_k, g_k)
- ``grad`` (stage inputs) -> (f_k, d f_k / d v)               v = (theta^{k-1}, theta^k, theta^{k+1})
- ``jac``  (stage inputs) -> (g_k, d g_k / d v)
- ``hess`` (stage inputs, sigma, lam[6]) -> triu of the Hessian of sigma f_k + lam' g_k in v

They are differentiated with CasADi's SX AD and, when a C compiler works, turned into C
(``casadi.CodeGenerator``), compiled with ``-O1`` into a shared library kept in the user
cache directory (``cache_dir()``) and loaded with ``casadi.external``: the SX virtual
machine runs the exact Hessian ~10x slower than the compiled code. The library's name is a
hash of what the functions are made of (the model table, the weights, lambda, the CasADi
version and the source of the modules that define the program), so a changed model or a
changed formulation compiles anew and a stale library is never loaded.

Writing is atomic: each compile works in its own temporary folder and renames the finished
library into place, so two processes compiling the same library at once both end with a
whole file (the last rename wins; the two are the same code). Without a working compiler
(``$CC``, else ``cc``) the SX Functions are used as they are, with a one-line note.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import casadi as ca

COMPILE_COUNT = 0          # C compilations in this process (a test hook: a cache hit does not compile)
CFLAGS = ["-O1", "-fPIC", "-shared"]
COMPILE_TIMEOUT_S = 120
_NAMES = ("fg", "grad", "jac", "hess")
_LOADED: dict = {}          # library path -> loaded Functions (one dlopen per process)
_LOCK = threading.Lock()
_TMP_PREFIX = ".compile-"   # a compile's own temporary folder in the cache folder
# the modules whose source defines the program: a change in any of them is another library
_SOURCES = ("formulation.py", "constraints.py", "physics.py", "rooting.py", "model.py", "solvers/compiled.py")


def cache_dir() -> Path:
    """``$SNAPOPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/snapopt``, else ``~/.cache/snapopt``."""
    d = os.environ.get("SNAPOPT_CACHE_DIR")
    if d:
        return Path(d).expanduser()
    x = os.environ.get("XDG_CACHE_HOME")
    if x:
        return Path(x).expanduser() / "snapopt"
    return Path.home() / ".cache" / "snapopt"


def enabled() -> bool:
    """Compilation is on unless ``SNAPOPT_COMPILE=0``."""
    return os.environ.get("SNAPOPT_COMPILE", "1").strip().lower() not in ("0", "no", "false", "off")


def _source_digest() -> str:
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for name in _SOURCES:
        h.update(name.encode())
        h.update((root / name).read_bytes())
    return h.hexdigest()


_SRC_DIGEST = None


def key_of(problem) -> str:
    """The library's name: a hash of the model, the weights, lambda, whether it is a walk (whose
    stage takes the roots, footprints and pitch target), CasADi and the program's source."""
    global _SRC_DIGEST
    if _SRC_DIGEST is None:
        _SRC_DIGEST = _source_digest()
    what = json.dumps([problem.model.to_dict(), [float(w) for w in problem.weights], float(problem.smoothness),
                       bool(getattr(problem, "contacts", None)), ca.__version__, _SRC_DIGEST], sort_keys=True, default=repr)
    return hashlib.sha256(what.encode()).hexdigest()[:24]


def stage_derivatives(stage: ca.Function, ng: int, prefix: str = "stage") -> dict:
    """The four per-sample SX Functions (see the module docstring) of ``stage``."""
    ins = [ca.SX.sym(stage.name_in(i), stage.sparsity_in(i)) for i in range(stage.n_in())]
    names = [stage.name_in(i) for i in range(stage.n_in())]
    fk, gk = stage(*ins)
    v = ca.vertcat(*ins[:3])
    sigma, lam = ca.SX.sym("sigma"), ca.SX.sym("lam", ng)
    # upper triangle only: the local order of v is the global order of the variables, so the
    # local upper triangle lands in the global one
    Hk = ca.triu(ca.hessian(sigma * fk + ca.dot(lam, gk), v)[0])
    o = {"cse": True}
    return {
        "fg": ca.Function(f"{prefix}_fg", ins, [fk, gk], names, ["f", "g"], o),
        "grad": ca.Function(f"{prefix}_grad", ins, [fk, ca.gradient(fk, v)], names, ["f", "grad"], o),
        "jac": ca.Function(f"{prefix}_jac", ins, [gk, ca.jacobian(gk, v)], names, ["g", "jac"], o),
        "hess": ca.Function(f"{prefix}_hess", ins + [sigma, lam], [Hk], names + ["sigma", "lam"], ["hess"], o),
    }


def _compiler() -> list:
    return (os.environ.get("CC") or "cc").split()


def _compile(fns: dict, lib: Path) -> None:
    """Generate C for ``fns`` and compile it into ``lib`` (atomically). Raises on failure."""
    global COMPILE_COUNT
    lib.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=_TMP_PREFIX, dir=lib.parent))
    try:
        cg = ca.CodeGenerator("stage.c", {"with_header": False})
        for name in _NAMES:
            cg.add(fns[name])
        cg.generate(str(work) + os.sep)
        tmp = work / lib.name
        cmd = _compiler() + CFLAGS + ["-o", str(tmp), str(work / "stage.c"), "-lm"]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
        if r.returncode != 0 or not tmp.exists():
            first = next((ln for ln in (r.stderr or "").splitlines() if ln.strip()), f"exit {r.returncode}")
            raise RuntimeError(f"{cmd[0]} failed: {first.strip()}")
        COMPILE_COUNT += 1
        os.chmod(tmp, 0o644)
        os.replace(tmp, lib)          # atomic: a reader sees no library or a whole one
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _load(lib: Path, prefix: str) -> dict:
    with _LOCK:
        got = _LOADED.get(str(lib))
        if got is None:
            got = {n: ca.external(f"{prefix}_{n}", str(lib)) for n in _NAMES}
            _LOADED[str(lib)] = got
        return got


def stage_functions(problem, stage: ca.Function, ng: int) -> tuple[dict, dict]:
    """The per-sample derivative Functions of ``problem``'s shape family, and a report.

    Returns (fns, report): fns maps "fg", "grad", "jac", "hess" to Functions (compiled
    externals when a C compiler works, else CasADi's SX Functions); report has "mode"
    ("compiled" or "sx"), "library" (the path or None), "compiled_now" (whether this call
    ran the compiler), "seconds" and, for "sx", "note" (why, one line).
    """
    t0 = time.perf_counter()
    key = key_of(problem)
    prefix = f"snapopt_{key}"
    lib = cache_dir() / f"{prefix}.so"
    report = {"mode": "sx", "library": None, "compiled_now": False, "note": None}
    if not enabled():
        report["note"] = "SNAPOPT_COMPILE=0: derivatives on CasADi's SX virtual machine"
        fns = stage_derivatives(stage, ng, prefix)
    elif lib.exists():
        try:
            fns = _load(lib, prefix)
            report.update(mode="compiled", library=str(lib))
        except RuntimeError as e:   # a damaged library: compile it again
            fns = None
            report["note"] = f"cached library unusable ({str(e).splitlines()[0]})"
        if fns is None:
            fns, report = _compile_or_sx(stage, ng, prefix, lib, report)
    else:
        fns, report = _compile_or_sx(stage, ng, prefix, lib, report)
    report["seconds"] = time.perf_counter() - t0
    return fns, report


def _compile_or_sx(stage, ng, prefix, lib, report):
    sx = stage_derivatives(stage, ng, prefix)
    try:
        _compile(sx, lib)
        with _LOCK:
            _LOADED.pop(str(lib), None)
        fns = _load(lib, prefix)
        report.update(mode="compiled", library=str(lib), compiled_now=True, note=None)
        return fns, report
    except (OSError, RuntimeError, subprocess.SubprocessError) as e:
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        report.update(mode="sx", note=f"no compiled derivatives: C compilation failed ({why}); "
                                      f"using CasADi's SX virtual machine (slower)")
        return sx, report


# ---- the cache folder (``snapopt cache info|clear``) ----

def cache_entries() -> list[Path]:
    d = cache_dir()
    if not d.is_dir():
        return []
    return sorted(p for p in d.glob("snapopt_*.so") if p.is_file())


def cache_info() -> dict:
    """The cache folder, its libraries and their total size in bytes."""
    files = cache_entries()
    return {"dir": str(cache_dir()), "libraries": len(files), "bytes": sum(p.stat().st_size for p in files),
            "compiler": " ".join(_compiler()), "enabled": enabled()}


def cache_clear() -> int:
    """Remove every compiled library (and leftover temporary folders); returns how many libraries."""
    d = cache_dir()
    n = 0
    for p in cache_entries():
        try:
            p.unlink()
            n += 1
        except FileNotFoundError:
            pass
    if d.is_dir():
        # temporary folders of compiles that died; a live one (younger) is left alone
        old = time.time() - 2 * COMPILE_TIMEOUT_S
        for p in d.glob(_TMP_PREFIX + "*"):
            try:
                if p.is_dir() and p.stat().st_mtime < old:
                    shutil.rmtree(p, ignore_errors=True)
            except FileNotFoundError:
                pass
    with _LOCK:
        _LOADED.clear()
    return n
