"""Atomic file writes: a temporary file in the same folder, then a rename.

A reader (or a run that is killed midway) sees either the earlier file, whole, or the new
one, whole; never a half-written file. Temporary names are unique (``tempfile.mkstemp``),
so runs writing at the same time, even into the same folder, do not collide.
"""
from __future__ import annotations

import os
import shutil
import signal
import tempfile
from contextlib import contextmanager
from pathlib import Path


def _read_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# Read once at import: os.umask() can only be read by setting it, and setting it while
# other threads create files would race.
_UMASK = _read_umask()


def _fsync_dir(folder: Path) -> None:
    """Make the rename durable (best effort: not every platform can open a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success rename it over ``path``, else remove it.

    Whatever happens inside the block (an exception, Ctrl-C), ``path`` is left as it was
    and the temporary file is removed.
    """
    path = Path(path)
    # the real suffix comes last: some writers (Pillow) choose the format from it
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    _fsync_dir(path.parent)


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (flushed to disk before the rename)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    return Path(path)


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (flushed to disk before the rename)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def missing_dirs(path) -> list[Path]:
    """The folders of ``path`` that do not exist yet, deepest first (to remove them after a failure)."""
    out, missing = Path(path).absolute(), []
    while not out.exists() and out != out.parent:
        missing.append(out)
        out = out.parent
    return missing


def remove_empty(dirs) -> None:
    """Remove the folders a run created (``missing_dirs``), if they are still empty."""
    for d in dirs:
        try:
            d.rmdir()
        except OSError:
            break


def publish(files, out: Path) -> list[Path]:
    """Move the finished files from the staging folder into ``out`` (renames; Ctrl-C held back)."""
    block = hasattr(signal, "pthread_sigmask")
    if block:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        final = []
        for f in files:
            os.replace(f, out / f.name)
            final.append(out / f.name)
        return final
    finally:
        if block:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


STAGE_PREFIX = ".snapopt-"
_LOCK = ".lock"
_STAGE_LOCKS: dict = {}      # staging folder -> the open, locked file that marks it as in use

try:                         # POSIX advisory locks; elsewhere stale folders are left alone
    import fcntl
except ImportError:          # pragma: no cover - Windows
    fcntl = None


def staging_dir(out: Path, kind: str = "") -> Path:
    """A private staging folder inside ``out`` (``.snapopt-[KIND-]PID-XXXX``), locked by this
    process for as long as it exists (``remove_stage``), so that a later run can tell a dead
    run's leftovers from a live one's (``remove_dead_stages``)."""
    d = Path(tempfile.mkdtemp(prefix=f"{STAGE_PREFIX}{kind + '-' if kind else ''}{os.getpid()}-", dir=out))
    if fcntl is not None:
        f = open(d / _LOCK, "w")
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:      # a file system without locks: no lock, never removed by others
            f.close()
        else:
            _STAGE_LOCKS[d] = f
    return d


def remove_stage(stage: Path) -> None:
    """Remove a staging folder of this process and release its lock."""
    shutil.rmtree(stage, ignore_errors=True)
    f = _STAGE_LOCKS.pop(Path(stage), None)
    if f is not None:
        f.close()


def remove_dead_stages(out: Path) -> list[Path]:
    """Remove the staging folders in ``out`` whose run has ended without cleaning up (killed
    with SIGKILL, or the machine went down), and return them.

    A folder counts as dead only if its lock file can be locked: the run that made it holds
    that lock until it removes the folder, and the system releases it when the process dies,
    whatever its PID namespace or host. A folder without a lock file (being created right
    now, made by an older version, or not ours) is left alone, and so is everything where
    locks are not available.
    """
    removed = []
    if fcntl is None:
        return removed
    try:
        entries = [d for d in Path(out).iterdir() if d.name.startswith(STAGE_PREFIX)]
    except OSError:
        return removed
    for d in entries:
        if d in _STAGE_LOCKS:
            continue
        try:
            f = open(d / _LOCK, "r+")
        except OSError:      # no lock file, or not a folder: not ours to judge
            continue
        try:
            try:
                fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:  # held: its run is alive
                continue
            shutil.rmtree(d, ignore_errors=True)
            if not d.exists():
                removed.append(d)
        finally:
            f.close()
    return removed
