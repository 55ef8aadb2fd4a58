"""The solver registry: every backend by name (``snapopt.solve``, in solving.py, asks it).

A backend is a :class:`~snapopt.solvers.base.Backend`. The built-in ones are one line each
in ``BUILTIN`` (imported on first use); user code adds one in-process with ``register``;
an installed package adds one through the entry-point group ``snapopt.backends`` (each
entry point names a Backend object, e.g. ``toy = "mypkg.toy:BACKEND"``), loaded lazily the
first time the registry is asked; a plugin that fails to load is a one-line warning.
"""
from __future__ import annotations

import importlib
import threading
import warnings

from ..errors import InputError, did_you_mean
from .base import Backend

ENTRY_POINT_GROUP = "snapopt.backends"

# name -> "module:attribute" of its Backend
BUILTIN = {
    "iterative": "snapopt.solvers.iterative:BACKEND",
    "nlp": "snapopt.solvers.nlp:BACKEND",
    "qp": "snapopt.solvers.qp:BACKEND",
}

# The backend whose objective bench's robustness family compares the others with.
REFERENCE = "nlp"

_REGISTERED: dict = {}        # name -> Backend (register(), or loaded)
_PLUGINS: dict = {}           # name -> importlib.metadata.EntryPoint, not loaded yet
_scanned = False
_lock = threading.Lock()


class PluginWarning(UserWarning):
    """A backend installed through the ``snapopt.backends`` entry point could not be loaded."""


def register(name: str, backend: Backend) -> None:
    """Add (or replace) ``backend`` under ``name`` in this process; ``snapopt.solve`` and
    everything that reads the registry (bench, the CLI in this process) see it."""
    if not isinstance(backend, Backend):
        raise TypeError(f"register({name!r}, ...): expected a snapopt.solvers.base.Backend, "
                        f"got {type(backend).__name__}")
    if not isinstance(name, str) or not name.strip():
        raise TypeError(f"register: the name must be a non-empty string, got {name!r}")
    _REGISTERED[name] = backend


def unregister(name: str) -> None:
    """Remove a backend added with ``register`` (a built-in name falls back to the built-in)."""
    _REGISTERED.pop(name, None)


def _scan_plugins() -> None:
    global _scanned
    with _lock:
        if _scanned:
            return
        _scanned = True
        try:
            from importlib.metadata import entry_points
            eps = entry_points(group=ENTRY_POINT_GROUP)
        except Exception as e:  # noqa: BLE001 - a broken environment must not stop the built-ins
            warnings.warn(f"{ENTRY_POINT_GROUP}: cannot list the installed backends: {e}", PluginWarning)
            return
        for ep in eps:
            if ep.name not in BUILTIN:
                _PLUGINS.setdefault(ep.name, ep)


def available() -> list[str]:
    """Every backend name: the built-ins, then the registered and installed ones."""
    _scan_plugins()
    return list(dict.fromkeys([*BUILTIN, *_REGISTERED, *_PLUGINS]))


def _load_plugin(name: str):
    ep = _PLUGINS[name]
    try:
        backend = ep.load()
        if not isinstance(backend, Backend):
            raise TypeError(f"{ep.value} is a {type(backend).__name__}, not a Backend")
    except Exception as e:  # noqa: BLE001 - a broken plugin is a warning, not a crash
        _PLUGINS.pop(name, None)
        msg = f"{ENTRY_POINT_GROUP}: backend {name!r} ({ep.value}) cannot be loaded: " \
              f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
        warnings.warn(msg, PluginWarning, stacklevel=3)
        return None
    _REGISTERED.setdefault(name, backend)
    return _REGISTERED[name]


def get(name: str) -> Backend:
    """The Backend named ``name`` (InputError with the available names otherwise)."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name in BUILTIN:
        mod, attr = BUILTIN[name].split(":")
        return getattr(importlib.import_module(mod), attr)
    _scan_plugins()
    if name in _PLUGINS:
        backend = _load_plugin(name)
        if backend is not None:
            return backend
    names = available()
    raise InputError(f"solver: unknown solver {name!r}; available: {', '.join(names)}"
                     f"{did_you_mean(name, names)}")


def usable() -> list[str]:
    """The names in ``available()`` whose backend loads (a broken plugin is warned about once
    and left out)."""
    out = []
    for name in available():
        try:
            get(name)
        except InputError:        # a plugin that failed to load just now
            continue
        out.append(name)
    return out


def summary(name: str) -> str:
    """The backend's one line, or why it cannot be loaded."""
    try:
        return get(name).summary
    except InputError:
        raise
    except Exception as e:  # noqa: BLE001 - `snapopt list` shows a broken backend, it does not crash
        return f"(cannot be loaded: {type(e).__name__}: {e})"
