"""The one exception type for bad input, and a collector that gathers every problem."""
from __future__ import annotations

import datetime
import difflib
import math
import numbers
from dataclasses import dataclass, field


class InputError(ValueError):
    """Bad input: a model, motion or option that cannot be used.

    ``str(err)`` is one line naming the file, the field and what is wrong.
    ``err.problems`` lists every problem found (``snapopt check`` prints them all).
    """

    def __init__(self, message: str, problems: list[str] | None = None):
        message = one_line(message)
        super().__init__(message)
        self.message = message
        self.problems = [one_line(p) for p in problems] if problems else [message]


def one_line(text) -> str:
    """Collapse ``text`` to one line (a message must never span lines)."""
    return " ".join(str(text).split())


def kind(v) -> str:
    """The TOML name of the type of a parsed value (for "expected X, got Y" messages)."""
    if isinstance(v, bool):
        return "boolean"
    if isinstance(v, numbers.Integral):
        return "integer"
    if isinstance(v, numbers.Real):
        return "float"
    if isinstance(v, str):
        return "string"
    if isinstance(v, (list, tuple)):
        return "array"
    if isinstance(v, dict):
        return "table"
    if isinstance(v, (datetime.datetime, datetime.date, datetime.time)):
        return "date/time"
    return type(v).__name__


def _short(v, limit: int = 40) -> str:
    if isinstance(v, bool):
        r = "true" if v else "false"
    elif isinstance(v, numbers.Integral):
        r = str(int(v))
    elif isinstance(v, numbers.Real):
        r = repr(float(v))
    else:
        r = repr(v)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def is_number(v) -> bool:
    """A real number (numpy scalars too), not a boolean."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


@dataclass
class Problems:
    """Collects validation problems for one source (a file or a dict).

    Every getter records a problem and returns None (or the default) instead of raising,
    so that validation goes on and ``snapopt check`` can list every problem in a file.
    """

    source: str
    items: list[str] = field(default_factory=list)

    def add(self, where: str, what: str) -> None:
        self.items.append(one_line(f"{self.source}: {where}: {what}" if where else f"{self.source}: {what}"))

    def extend(self, other: "Problems | InputError") -> None:
        self.items.extend(other.items if isinstance(other, Problems) else other.problems)

    def error(self) -> InputError | None:
        """The InputError for the problems so far (None if there are none)."""
        if not self.items:
            return None
        first = self.items[0]
        more = len(self.items) - 1
        if more:
            first += f" (and {more} more problem{'s' if more > 1 else ''})"
        return InputError(first, self.items)

    def raise_if_any(self) -> None:
        err = self.error()
        if err is not None:
            raise err

    # ---- typed getters: return the value, or None after recording a problem ----
    def number(self, table: dict, key: str, where: str, *, required: bool = True,
               default=None, positive: bool = False, nonneg: bool = False):
        path = f"{where}.{key}" if where else key
        if key not in table:
            if required:
                self.add(path, "missing required field")
            return default
        return self.value_number(table[key], path, positive=positive, nonneg=nonneg)

    def value_number(self, v, path: str, *, positive: bool = False, nonneg: bool = False):
        """Check one value that must be a finite number (optionally > 0 or >= 0)."""
        if not is_number(v):
            self.add(path, f"expected a number, got {kind(v)} {_short(v)}")
            return None
        try:
            v = float(v)
        except OverflowError:
            self.add(path, f"number too large: {_short(v)}")
            return None
        if not math.isfinite(v):
            self.add(path, f"must be a finite number, got {v}")
            return None
        if positive and v <= 0:
            self.add(path, f"must be > 0, got {v:g}")
            return None
        if nonneg and v < 0:
            self.add(path, f"must be >= 0, got {v:g}")
            return None
        return v

    def string(self, table: dict, key: str, where: str, *, required: bool = True,
               default=None, choices: tuple[str, ...] | None = None):
        path = f"{where}.{key}" if where else key
        if key not in table:
            if required:
                self.add(path, "missing required field")
            return default
        v = table[key]
        if not isinstance(v, str):
            self.add(path, f"expected a string, got {kind(v)} {_short(v)}")
            return None
        if not v.strip():
            self.add(path, "must not be empty")
            return None
        if choices is not None and v not in choices:
            self.add(path, f"must be one of {', '.join(choices)}; got {v!r}{did_you_mean(v, choices)}")
            return None
        return v

    def table(self, data: dict, key: str, where: str = "", *, required: bool = True, what: str = ""):
        """A sub-table ``[key]``: the dict, or None after recording a problem."""
        path = f"{where}.{key}" if where else key
        if key not in data:
            if required:
                self.add(path, f"missing required table{' ' + what if what else ''}")
            return None
        v = data[key]
        if not isinstance(v, dict):
            self.add(path, f"expected a table, got {kind(v)} {_short(v)}")
            return None
        return v

    def table_list(self, table: dict, key: str, where: str = "") -> list[dict]:
        """An array of tables ``[[key]]``: its tables (non-table items are reported and skipped)."""
        return [t for _, t in self.tables(table, key, where)]

    def tables(self, table: dict, key: str, where: str = "") -> list[tuple[int, dict]]:
        """An array of tables ``[[key]]`` as (index in the file, table) pairs."""
        path = f"{where}.{key}" if where else key
        if key not in table:
            self.add(path, f"missing required field (an array of tables [[{key}]])")
            return []
        v = table[key]
        if not isinstance(v, (list, tuple)):
            self.add(path, f"expected an array of tables ([[{key}]]), got {kind(v)} {_short(v)}")
            return []
        out = []
        for i, t in enumerate(v):
            if isinstance(t, dict):
                out.append((i, t))
            else:
                self.add(f"{path}[{i}]", f"expected a table, got {kind(t)} {_short(t)}")
        return out

    def unknown_keys(self, table: dict, allowed: tuple[str, ...], where: str) -> None:
        for k in table:
            if k not in allowed:
                path = f"{where}.{k}" if where else str(k)
                self.add(path, f"unknown key{did_you_mean(k, allowed) or '; allowed: ' + ', '.join(allowed)}")


def did_you_mean(word: str, choices) -> str:
    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.6)
    if not close:
        low = {str(c).lower(): str(c) for c in choices}
        if str(word).lower() in low:
            close = [low[str(word).lower()]]
    return f" (did you mean {close[0]!r}?)" if close else ""
