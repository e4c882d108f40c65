"""Shared helpers for the QP tests: reference solvers, generators, a jitted solve that counts traces."""

from __future__ import annotations

import jax
import numpy as np
import scipy.sparse as sp

from wbqp_jax.qp.problem import QP
from wbqp_jax.qp.problems import mpc, planted, stack, wbc_batch, wbc_level  # noqa: F401  (re-exported)
from wbqp_jax.qp.solve import solve_qp

TRACES: dict = {}


def counted_solver(name: str, **kw):
    """`jax.jit(solve_qp(qp, **kw))` that counts how many times it is traced, in TRACES[name]."""
    TRACES[name] = 0

    def f(qp, warm_start=None):
        TRACES[name] += 1
        return solve_qp(qp, warm_start=warm_start, **kw)

    return jax.jit(f)


def as_numpy(qp: QP) -> QP:
    return QP(**{k: None if getattr(qp, k) is None else np.asarray(getattr(qp, k), np.float64)
                 for k in ("P", "q", "A", "b", "C", "l", "u", "lb", "ub")})


def clarabel_solve(qp: QP, tol: float = 1e-12):
    """Reference solution from Clarabel (interior point, independent code base).

    Returns (x, objective, status string). Clarabel's form is ``A x + s = b, s ∈ K``: equalities in
    the zero cone, every finite one-sided bound a row of the nonnegative cone.
    """
    import clarabel

    qp = as_numpy(qp)
    n = next(getattr(qp, k).shape[-1] for k in ("q", "P", "A", "C", "lb", "ub") if getattr(qp, k) is not None)
    P = np.zeros((n, n)) if qp.P is None else qp.P
    q = np.zeros(n) if qp.q is None else qp.q
    rows, rhs = [], []
    n_zero = 0
    if qp.A is not None and qp.A.shape[0]:
        rows.append(qp.A)
        rhs.append(qp.b)
        n_zero = qp.A.shape[0]
    if qp.C is not None and qp.C.shape[0]:
        for M, v in ((qp.C, qp.u), (-qp.C, None if qp.l is None else -qp.l)):
            if v is None:
                continue
            f = np.isfinite(v)
            rows.append(M[f])
            rhs.append(v[f])
    I = np.eye(n)
    for M, v in ((I, qp.ub), (-I, None if qp.lb is None else -qp.lb)):
        if v is None:
            continue
        f = np.isfinite(v)
        rows.append(M[f])
        rhs.append(v[f])
    G = np.vstack(rows) if rows else np.zeros((0, n))
    h = np.concatenate(rhs) if rhs else np.zeros(0)
    cones = []
    if n_zero:
        cones.append(clarabel.ZeroConeT(n_zero))
    if len(h) > n_zero:
        cones.append(clarabel.NonnegativeConeT(len(h) - n_zero))
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = tol
    s.tol_ktratio = 1e-10
    s.max_iter = 200
    res = clarabel.DefaultSolver(sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(G), h, cones, s).solve()
    return np.asarray(res.x), res.obj_val, str(res.status)


def objective(qp: QP, x):
    qp = as_numpy(qp)
    x = np.asarray(x, np.float64)
    val = 0.0
    if qp.P is not None:
        val += 0.5 * x @ qp.P @ x
    if qp.q is not None:
        val += qp.q @ x
    return val


def kkt_residuals(qp: QP, sol):
    """Independent NumPy check of the contract's stationarity and feasibility at `sol`."""
    qp = as_numpy(qp)
    x = np.asarray(sol.x, np.float64)
    n = x.shape[0]
    r = (np.zeros(n) if qp.P is None else qp.P @ x) + (np.zeros(n) if qp.q is None else qp.q)
    prim = 0.0
    if qp.A is not None:
        r += qp.A.T @ np.asarray(sol.y)
        prim = max(prim, np.abs(qp.A @ x - qp.b).max(initial=0.0))
    if qp.C is not None:
        r += qp.C.T @ np.asarray(sol.z)
        Cx = qp.C @ x
        lo = -np.inf if qp.l is None else qp.l
        hi = np.inf if qp.u is None else qp.u
        prim = max(prim, np.maximum(np.maximum(lo - Cx, Cx - hi), 0).max(initial=0.0))
    r += np.asarray(sol.z_box)
    lo = -np.inf if qp.lb is None else qp.lb
    hi = np.inf if qp.ub is None else qp.ub
    prim = max(prim, np.maximum(np.maximum(lo - x, x - hi), 0).max(initial=0.0))
    return prim, np.abs(r).max(initial=0.0)
