import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def walk_problem():
    import snapopt
    return snapopt.Problem("paper", "walk")


@pytest.fixture(scope="session")
def walk_iterative(walk_problem):
    import snapopt
    return snapopt.solve(walk_problem, solver="iterative")
