"""PIQP (a proximal interior-point QP solver) behind the calls the SQP makes of OSQP.

The SQP (qp.py) states each step's QP in OSQP's form, ``min 1/2 z'Pz + q'z`` subject to
``l <= A z <= u`` with ``A = [J sigma; I 0; 0 I]``, P the upper triangle. PIQP's form is
``l_G <= G z <= u_G`` and ``x_l <= z <= x_u``: the first ``ng`` rows of A are G, the identity
rows below are the variable bounds. ``PiqpQP`` takes the OSQP-form data, hands PIQP the
split, and returns a result in OSQP's terms: ``x``, ``y`` over A's rows with OSQP's sign
(``y = z_u - z_l``: > 0 at an active upper bound), ``info.iter``, ``info.status`` as OSQP
names it (``solved``, ``maximum iterations reached``, ...) and ``info.status_polish`` 1 (an
interior-point answer needs no polishing). PIQP has no warm start; ``warm_start`` is a no-op.

PIQP is an optional dependency (``pip install 'snapopt[piqp]'``), imported lazily.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import scipy.sparse as sp

from ..errors import InputError

# PIQP's settings for the SQP's QPs (PIQP's defaults are eps_abs 1e-8, eps_rel 1e-9)
PIQP_DEFAULTS = {"eps_abs": 1e-6, "eps_rel": 1e-7, "max_iter": 250}

# PIQP status name -> OSQP's name for the same outcome (qp.py compares OSQP's names)
_STATUS = {"PIQP_SOLVED": "solved", "PIQP_MAX_ITER_REACHED": "maximum iterations reached",
           "PIQP_PRIMAL_INFEASIBLE": "primal infeasible", "PIQP_DUAL_INFEASIBLE": "dual infeasible",
           "PIQP_NUMERICS": "numerical problems (PIQP)", "PIQP_UNSOLVED": "unsolved",
           "PIQP_INVALID_SETTINGS": "invalid settings"}


def import_piqp():
    """The piqp module, or an InputError saying how to install it."""
    try:
        import piqp
    except ImportError:
        raise InputError("qp: qp_solver='piqp' needs the piqp package: pip install 'snapopt[piqp]'") from None
    return piqp


class PiqpQP:
    """One PIQP instance, set up once per SQP solve; ``ng`` general rows lead A."""

    def __init__(self, ng: int):
        self.piqp = import_piqp()
        self.ng = ng
        self.solver = self.piqp.SparseSolver()
        self._A = None

    def setup(self, P, q, A, l, u, **settings):
        s = self.solver.settings
        s.verbose = bool(settings.pop("verbose", False))
        for k, v in settings.items():
            setattr(s, k, v)
        self._A = A.tocsc(copy=True)
        self._A.sort_indices()
        G, xl, xu = self._split(l, u)
        self.solver.setup(P, np.asarray(q, float), None, None, G, l[:self.ng], u[:self.ng], xl, xu)
        self._new_G = False

    def _split(self, l, u):
        A = self._A
        n = A.shape[1]
        top = A.indices < self.ng           # the entries of G, in A's column-major order
        low = ~top
        # the rows below ng must be the identity (the bounds on z): checked, not assumed
        if A.shape[0] - self.ng != n or int(low.sum()) != n or \
                not np.array_equal(A.indices[low], self.ng + np.arange(n)) or not np.all(A.data[low] == 1.0):
            raise RuntimeError("qp: PIQP needs A = [G; I]")
        self._top = top
        indptr = np.concatenate([[0], np.cumsum(top, dtype=np.int64)])[A.indptr]   # G's entries per column
        self._G = (A.indices[top], indptr)
        return self._G_of(A.data), np.asarray(l[self.ng:], float), np.asarray(u[self.ng:], float)

    def _G_of(self, data):
        idx, ptr = self._G
        return sp.csc_matrix((np.asarray(data, float)[self._top], idx, ptr), shape=(self.ng, self._A.shape[1]))

    def update(self, q=None, l=None, u=None, Ax=None):
        kw = {}
        if Ax is not None:
            kw["G"] = self._G_of(Ax)
        if q is not None:
            kw["c"] = np.asarray(q, float)
        if l is not None:
            kw.update(h_l=np.asarray(l[:self.ng], float), h_u=np.asarray(u[:self.ng], float),
                      x_l=np.asarray(l[self.ng:], float), x_u=np.asarray(u[self.ng:], float))
        if kw:
            self.solver.update(**kw)

    def update_settings(self, **settings):
        for k, v in settings.items():
            setattr(self.solver.settings, k, v)

    def warm_start(self, x=None, y=None):
        """PIQP starts every solve from its own interior point."""

    def solve(self, raise_error=False):
        st = self.solver.solve()
        r = self.solver.result
        name = getattr(st, "name", str(st).split(".")[-1])
        y = np.concatenate([np.asarray(r.z_u) - np.asarray(r.z_l), np.asarray(r.z_bu) - np.asarray(r.z_bl)])
        info = SimpleNamespace(iter=int(r.info.iter), status=_STATUS.get(name, name), status_polish=1)
        return SimpleNamespace(x=np.array(r.x), y=y, info=info)
