"""Solve hooks for tests/test_sweep.py, run inside Dask workers (pickled by value).

Each hook has the signature of ``snapopt.solve(problem, solver, **options)`` and logs the
point it was given (from the Problem's motion source, ``point ID motion``) to a file named
by an environment variable, one line per attempt, so that a test can count the attempts
across worker processes.
"""
import os
import threading
import _thread

import snapopt

LOG = "SNAPOPT_TEST_SWEEP_LOG"
INTERRUPT_AT = "SNAPOPT_TEST_SWEEP_INTERRUPT_AT"   # an index: from there on, Ctrl-C the main thread
KILL_ONCE = "SNAPOPT_TEST_SWEEP_KILL_ONCE"         # a point id: its worker dies at the first attempt
KILL_ALWAYS = "SNAPOPT_TEST_SWEEP_KILL_ALWAYS"     # a point id: its worker dies at every attempt
RELEASE = threading.Event()


def point_of(problem) -> str:
    return problem.motion.source.split()[1]


def _log(pid: str) -> int:
    """Append ``pid`` to the log; return how many attempts of it the log held before."""
    path = os.environ[LOG]
    before = 0
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            before = sum(line.strip() == pid for line in f)
    with open(path, "a", encoding="utf-8") as f:
        f.write(pid + "\n")
        f.flush()
        os.fsync(f.fileno())
    return before


def logged_solve(problem, solver, **options):
    _log(point_of(problem))
    return snapopt.solve(problem, solver, **options)


def interrupting_solve(problem, solver, **options):
    """Solve; the point whose index is INTERRUPT_AT sends Ctrl-C to the main thread and waits."""
    pid = point_of(problem)
    if pid == os.environ.get(INTERRUPT_AT):
        _thread.interrupt_main()
        RELEASE.wait(10)
        raise RuntimeError("interrupted by the test")
    _log(pid)
    return snapopt.solve(problem, solver, **options)


def dying_solve(problem, solver, **options):
    """The worker process dies (os._exit, as in a segfault) while solving the chosen points."""
    pid = point_of(problem)
    before = _log(pid)
    if pid == os.environ.get(KILL_ALWAYS) or (pid == os.environ.get(KILL_ONCE) and before == 0):
        os._exit(1)
    return snapopt.solve(problem, solver, **options)
