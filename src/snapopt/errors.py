"""The one exception type for bad input, and a collector that gathers every problem."""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field


class InputError(ValueError):
    """Bad input: a model, motion or option that cannot be used.

    ``str(err)`` is one line naming the file, the field and what is wrong.
    ``err.problems`` lists every problem found (``snapopt check`` prints them all).
    """

    def __init__(self, message: str, problems: list[str] | None = None):
        super().__init__(message)
        self.problems = list(problems) if problems else [message]


@dataclass
class Problems:
    """Collects validation problems for one source (a file or a dict)."""

    source: str
    items: list[str] = field(default_factory=list)

    def add(self, where: str, what: str) -> None:
        self.items.append(f"{self.source}: {where}: {what}" if where else f"{self.source}: {what}")

    def raise_if_any(self) -> None:
        if self.items:
            raise InputError(self.items[0], self.items)

    # ---- typed getters: return the value, or None after recording a problem ----
    def number(self, table: dict, key: str, where: str, *, required: bool = True,
               default=None, positive: bool = False, nonneg: bool = False):
        path = f"{where}.{key}" if where else key
        if key not in table:
            if required:
                self.add(path, "missing required field")
            return default
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.add(path, f"expected a number, got {type(v).__name__} {v!r}")
            return None
        v = float(v)
        if not math.isfinite(v):
            self.add(path, f"must be finite, got {v}")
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
            self.add(path, f"expected a string, got {type(v).__name__} {v!r}")
            return None
        if choices is not None and v not in choices:
            self.add(path, f"must be one of {', '.join(choices)}; got {v!r}{did_you_mean(v, choices)}")
            return None
        return v

    def table_list(self, table: dict, key: str, where: str = ""):
        path = f"{where}.{key}" if where else key
        if key not in table:
            self.add(path, "missing required field")
            return []
        v = table[key]
        if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
            self.add(path, f"expected an array of tables ([[{key}]]), got {type(v).__name__}")
            return []
        return v

    def unknown_keys(self, table: dict, allowed: tuple[str, ...], where: str) -> None:
        for k in table:
            if k not in allowed:
                path = f"{where}.{k}" if where else k
                self.add(path, f"unknown key{did_you_mean(k, allowed)}")


def did_you_mean(word: str, choices) -> str:
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""
