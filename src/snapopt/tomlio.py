"""Reading TOML files and resolving bundled names, with parse errors as InputError."""
from __future__ import annotations

import math
import os
import sys
from importlib import resources
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .errors import InputError, did_you_mean


def bundled_names(kind: str) -> list[str]:
    """Names of the bundled files of ``kind`` ("models" or "motions")."""
    folder = resources.files("snapopt") / "data" / kind
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def resolve(name_or_path: str | Path, kind: str) -> Path:
    """A bundled name (``"walk"``) or a path to a TOML file."""
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise InputError(f"expected a {kind[:-1]} (a {kind[:-1].capitalize()}, a bundled name or a path to a "
                         f"TOML file), got {type(name_or_path).__name__}"
                         + (" (are the model and the motion swapped?)" if type(name_or_path).__name__
                            in ("Model", "Motion") else ""))
    s = str(name_or_path)
    p = Path(s)
    if p.suffix == ".toml" or p.exists() or "/" in s or "\\" in s:
        if p.is_dir():
            raise InputError(f"{s}: is a folder, not a {kind[:-1]} file")
        if not p.is_file():
            raise InputError(f"{s}: file not found")
        return p
    names = bundled_names(kind)
    if s not in names:
        raise InputError(f"{s}: no bundled {kind[:-1]} of that name (bundled: {', '.join(names)})"
                         f"{did_you_mean(s, names)}")
    return Path(str(resources.files("snapopt") / "data" / kind / f"{s}.toml"))


def read_toml(path: Path) -> dict:
    """Parse a TOML file; a syntax error becomes a one-line InputError with the line number."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: cannot read file: not UTF-8 text ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read file: {e.strerror or e}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: TOML syntax error: {str(e).splitlines()[0]}") from None


def as_written_degrees(rad: float, written) -> float:
    """``rad`` in degrees: the number a file wrote (``written``, degrees) when it still is this
    angle, so that a saved table can be diffed against its file; else ``rad`` converted."""
    if written is not None and math.radians(written) == rad:
        return written
    return math.degrees(rad)
