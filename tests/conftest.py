import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# compiled derivatives go to a cache folder of this test run, not the user's
if "SNAPOPT_CACHE_DIR" not in os.environ:
    import tempfile
    os.environ["SNAPOPT_CACHE_DIR"] = tempfile.mkdtemp(prefix="snapopt-test-cache-")


@pytest.fixture(scope="session")
def walk_problem():
    import snapopt
    return snapopt.Problem("paper", "walk")


@pytest.fixture(scope="session")
def walk_iterative(walk_problem):
    import snapopt
    return snapopt.solve(walk_problem, solver="iterative")
