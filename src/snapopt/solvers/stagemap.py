"""The whole program's f, g and derivatives from the per-sample Functions, mapped over the samples.

``compiled.stage_functions`` gives sample k's (f_k, g_k), its gradient, Jacobian and
Lagrangian Hessian in v = (theta^{k-1}, theta^k, theta^{k+1}). Here they are ``map``-ped over
the K-1 interior samples and assembled into the global quantities (f = sum_k f_k,
g = [g_1; ...; g_{K-1}]): the Jacobian's and the Hessian's blocks are scattered into the
global sparse matrices by constant 0/1 sparse matrices (overlapping blocks add up), the
gradient's three sub-blocks are added at their samples. Nothing is differentiated over the
whole trajectory. The end postures theta^0, theta^K are parameters, not variables: their
entries are dropped.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.sparse as sps


def scatter(block: ca.Sparsity, nblocks: int, shape: tuple, rows, cols, upper: bool):
    """Global sparsity and the constant 0/1 matrix A with nz(global) = A @ nz(blocks).

    ``block`` is the sparsity of one sample's block; ``rows(k, r)`` and ``cols(k, c)`` give the
    global row/column of block k's local entries (-1 drops them: the fixed end postures).
    The blocks' nonzeros are those of the mapped output (horzcat of the blocks): block after
    block, each in its own column-major order.
    """
    r, c = (np.asarray(v) for v in block.get_triplet())
    nnz = len(r)
    k = np.repeat(np.arange(nblocks), nnz)
    gr, gc = rows(k, np.tile(r, nblocks)), cols(k, np.tile(c, nblocks))
    keep = (gr >= 0) & (gc >= 0)
    if upper:
        keep &= gr <= gc
    src = np.nonzero(keep)[0]
    key = gc[keep].astype(np.int64) * shape[0] + gr[keep]
    uniq, dest = np.unique(key, return_inverse=True)  # column-major = CasADi's nonzero order
    sp = ca.Sparsity.triplet(shape[0], shape[1], (uniq % shape[0]).tolist(), (uniq // shape[0]).tolist())
    A = sps.csc_matrix((np.ones(len(src)), (dest, src)), shape=(len(uniq), nblocks * nnz))
    A.sum_duplicates()
    A.sort_indices()
    return sp, ca.DM(ca.Sparsity(A.shape[0], A.shape[1], A.indptr.tolist(), A.indices.tolist()), A.data)


class StageMap:
    """MX expressions of the whole program in ``X`` (the variables) and ``P`` (the parameters).

    Attributes: ``X``, ``P``, ``SIG`` (the objective's factor) and ``LAM`` (the constraints'
    multipliers, ng of them); ``f``, ``g`` (from ``fg``), ``f_grad``, ``grad`` (from ``grad``),
    ``g_jac``, ``J`` (sparse, from ``jac``), ``H`` (triu of the Lagrangian's Hessian, from
    ``hess``). Each derivative comes from one mapped call, so a Function of (f, grad) or of
    (g, J) evaluates the samples once.
    """

    def __init__(self, F, fns: dict, ng_per: int, threads: int = 1):
        n, K, m = F.n, F.K, F.K - 1
        self.X, self.P = ca.MX.sym("x", F.nx), ca.MX.sym("p", F.n_p)
        self.SIG, self.LAM = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng_per * m)
        args = F.stage_args(self.X, self.P)
        par = ("thread", threads) if threads > 1 else ("serial",)

        fk, gk = fns["fg"].map(m, *par)(*args)
        self.f, self.g = ca.sum2(fk), ca.reshape(gk, -1, 1)

        fk2, gr = fns["grad"].map(m, *par)(*args)          # gr: [3n, m], column j = sample j+1
        gr = ca.densify(gr)
        zero = ca.MX.zeros(n, 1)
        # sample s = j+1 gets its own q-block, the q_prev block of sample s+1 and the q_next
        # block of sample s-1
        full = gr[n:2 * n, :] + ca.horzcat(gr[0:n, 1:], zero) + ca.horzcat(zero, gr[2 * n:, :-1]) \
            if m > 1 else gr[n:2 * n, :]
        self.f_grad, self.grad = ca.sum2(fk2), ca.reshape(full, -1, 1)

        var = _var(n, K)
        jac, hess = fns["jac"], fns["hess"]
        self.spJ, AJ = scatter(jac.sparsity_out(1), m, (ng_per * m, F.nx), lambda k, r: k * ng_per + r, var, False)
        self.spH, AH = scatter(hess.sparsity_out(0), m, (F.nx, F.nx), var, var, True)
        gk3, Jloc = jac.map(m, *par)(*args)
        self.g_jac = ca.reshape(gk3, -1, 1)
        self.Jnz = ca.mtimes(AJ, Jloc.nz[:])     # J's nonzeros, column-major (spJ's order)
        self.J = ca.MX(self.spJ, self.Jnz)
        Hloc = hess.map(m, *par)(*args, self.SIG, ca.reshape(self.LAM, ng_per, m))
        self.H = ca.MX(self.spH, ca.mtimes(AH, Hloc.nz[:]))


def _var(n, K):
    def var(k, c):  # column c of stage k (sample k+1) -> global variable, -1 at samples 0, K
        s = k + c // n
        return np.where((s >= 1) & (s <= K - 1), (s - 1) * n + c % n, -1)
    return var


def objective_hessian(F):
    """The constant Hessian of f (upper triangle) from the per-sample f_k: its sparsity and a
    Function (p) -> its nonzeros. f is quadratic (weighted deviation + lambda ||Δ²θ/dt²||²):
    a Hessian of f_k that depends on the variables is an error."""
    st = F.stage
    ins = [ca.SX.sym(st.name_in(i), st.sparsity_in(i)) for i in range(st.n_in())]
    fk, _ = st(*ins)
    v = ca.vertcat(*ins[:3])
    Hk = ca.triu(ca.hessian(fk, v)[0])
    if ca.depends_on(Hk, v):
        raise RuntimeError("the objective's Hessian depends on x; the SQP needs a quadratic f")
    hk = ca.Function("stage_hess_f", ins, [Hk])
    m = F.K - 1
    var = _var(F.n, F.K)
    sp, A = scatter(hk.sparsity_out(0), m, (F.nx, F.nx), var, var, True)
    P = ca.MX.sym("p", F.n_p)
    Hloc = hk.map(m)(*F.stage_args(ca.MX(F.nx, 1), P))
    return sp, ca.Function("qp_hess", [P], [ca.mtimes(A, Hloc.nz[:])])
