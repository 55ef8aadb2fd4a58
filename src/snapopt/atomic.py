"""Atomic file writes: a temporary file in the same folder, then a rename.

A reader (or a run that is killed midway) sees either the earlier file, whole, or the new
one, whole; never a half-written file. Temporary names are unique (``tempfile.mkstemp``),
so runs writing at the same time, even into the same folder, do not collide.
"""
from __future__ import annotations

import os
import re
import shutil
import signal
import socket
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


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9]", "_", socket.gethostname())[:40] or "host"


def staging_dir(out: Path, kind: str = "") -> Path:
    """A private staging folder inside ``out``, named after this host and process
    (``.snapopt-[KIND-]HOST-PID-XXXX``) so that a later run can tell a dead run's leftovers."""
    return Path(tempfile.mkdtemp(prefix=f"{STAGE_PREFIX}{kind + '-' if kind else ''}{_host()}-{os.getpid()}-",
                                 dir=out))


def remove_dead_stages(out: Path) -> list[Path]:
    """Remove the staging folders in ``out`` left by runs of this host that are no longer
    running (killed with SIGKILL, or the machine went down: nothing could clean up). A folder
    of a live process, of another host, or not named by ``staging_dir`` is left alone."""
    pattern = re.compile(rf"^{re.escape(STAGE_PREFIX)}(?:[a-z]+-)?{re.escape(_host())}-(\d+)-")
    removed = []
    try:
        entries = list(Path(out).iterdir())
    except OSError:
        return removed
    for d in entries:
        m = pattern.match(d.name)
        if not m or not d.is_dir():
            continue
        pid = int(m.group(1))
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
            continue                      # alive (or not ours to signal): leave it
        except ProcessLookupError:
            pass
        except (PermissionError, OSError):
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed.append(d)
    return removed

