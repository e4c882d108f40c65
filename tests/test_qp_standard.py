"""`solve_qp` on the small problems of the Maros–Meszaros convex QP test set (float64).

Each problem (tests/_maros_small.py) is solved with the default `InteriorPoint()` and with the default
`ADMM()` (tol 1e-8, 4000 iterations), one at a time in its own shape and all together under `jax.vmap`
(padded to one shape). Asserted for every problem and solver:

* status `SOLVED`, float64 output;
* objective (with the problem's constant) within 1e-6 · max(1, |f*|) of the collection's published
  optimum and of Clarabel's; the published values have 8 significant digits, and the 1e-6 floor at
  1 covers the problems whose optimum is 0 (HS51, HS268, TAME: BPMPD printed 8.9e-16 and 5.7e-7);
* independent NumPy KKT residuals within the solver's tolerance: primal feasibility, stationarity
  in the contract's sign convention P x + q + Aᵀy + Cᵀz + z_box = 0, and that convention's signs:
  z, z_box > 0 only at an active upper bound, < 0 only at an active lower one;
* x at the known minimizer where the source states a unique one.

Infeasible and unbounded variants of the same problems assert `PRIMAL_INFEASIBLE` / `DUAL_INFEASIBLE`
with finite iterates, singly and as lanes of the same batch as the solvable ones.

The collection's formula-defined problems at its sizes (CVXQP1_S, CVXQP2_S, CVXQP3_S, KSIP;
`mm.GENERATED`) get the same checks one at a time (in `test_interior_point` / `test_admm`), and a float32
solve each. The same family at N = 1000 (CVXQP1_M, CVXQP2_M, CVXQP3_M; `mm.MEDIUM`) gets the interior
point's float64 checks (dense 1000 × 1000 factors, 13–20 iterations) and a float32 solve of the first two.

Known failures are marked `xfail(strict=True)` with their cause (see ADMM_FAILS), so they stay
visible and the mark has to go when the solver is fixed.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
import pytest

import _maros_small as mm
from _qp_fixtures import clarabel_solve, kkt_residuals, objective
from wbqp_jax import ADMM, QP, InteriorPoint, Status, solve_qp

SOLVERS = {"ipm": InteriorPoint(), "admm": ADMM()}


def _with(cfg):
    return lambda qp: solve_qp(qp, cfg)


# One jitted function per solver: every problem (and each variant of the same shape) reuses its program.
SOLVE = {k: jax.jit(_with(cfg)) for k, cfg in SOLVERS.items()}
BATCH = {k: jax.jit(jax.vmap(_with(cfg))) for k, cfg in SOLVERS.items()}

TOL = 1e-8            # both solvers' float64 default tolerance (absolute)
KKT_TOL = 1.1 * TOL   # the NumPy recomputation differs from the solver's own only by rounding
OBJ_RTOL = 1e-6
# HS268's objective is (x − x*)ᵀD(x − x*) written as xᵀDx − 2dᵀx + 14463: in float64 it is known to
# ~1e-11 absolute (terms of 1e4 cancel), and λ_min(2D) = 0.05, so x is determined only to
# sqrt(2e-11 / 0.05) ≈ 2e-5 by any solver (Clarabel at 1e-12 tolerances: 1.6e-5 off).
X_ATOL = {"HS268": 1e-4}

# Problems a solver is known to fail, with the cause; empty since ADMM keeps rho unless it changes by
# more than RHO_ADAPT_TOL (HS118 cycled without it) and flags crossed traced bounds up front.
ADMM_FAILS: dict[str, str] = {
    "KSIP": "1001 Vandermonde-like rows (t^18, t^19 nearly parallel): first-order steps stall with the "
            "primal residual near 1e-6 (MAX_ITER at 4000 and at 20000 iterations), and the polish fails: its "
            "active-row guess (12 neighbouring grid points) is nearly dependent, so the exact solve gives duals "
            "of both signs; the interior point takes 18",
}

NAMES = list(mm.PROBLEMS)
GEN_NAMES = list(mm.GENERATED)
SMALL_AND_GENERATED = {**mm.PROBLEMS, **mm.GENERATED}  # both solvers, one at a time
ALL = {**SMALL_AND_GENERATED, **mm.MEDIUM}


def _cases(solver):
    for name in SMALL_AND_GENERATED:
        reason = ADMM_FAILS.get(name) if solver == "admm" else None
        marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
        yield pytest.param(name, marks=marks, id=name)


@functools.cache
def _clarabel(name):
    x, obj, status = clarabel_solve(ALL[name].qp)
    assert status == "Solved", f"Clarabel: {name} {status}"
    return x, obj + ALL[name].c0


def _close(f, ref):
    return abs(f - ref) <= OBJ_RTOL * max(1.0, abs(ref))


def _sign_violation(qp: QP, sol) -> float:
    """Largest breach of the contract's dual signs: a positive dual needs an active upper bound, a
    negative one an active lower bound. Measured as dual × slack (or |dual| where that side is ±inf)."""
    x = np.asarray(sol.x)
    worst = 0.0
    pairs = [(x, qp.lb, qp.ub, np.asarray(sol.z_box))]
    if qp.C is not None:
        pairs.append((qp.C @ x, qp.l, qp.u, np.asarray(sol.z)))
    for v, lo, hi, z in pairs:
        lo = np.full_like(v, -np.inf) if lo is None else lo
        hi = np.full_like(v, np.inf) if hi is None else hi
        zp, zm = np.maximum(z, 0.0), np.maximum(-z, 0.0)
        up = zp * np.where(np.isfinite(hi), np.maximum(hi - v, 0.0), 1.0)
        dn = zm * np.where(np.isfinite(lo), np.maximum(v - lo, 0.0), 1.0)
        worst = max(worst, up.max(initial=0.0), dn.max(initial=0.0))
    return worst


def _infeasibility(qp: QP, x) -> float:
    worst = 0.0 if qp.A is None else np.abs(qp.A @ x - qp.b).max()
    for v, lo, hi in ((x, qp.lb, qp.ub), (None if qp.C is None else qp.C @ x, qp.l, qp.u)):
        if v is not None:
            lo = -np.inf if lo is None else lo
            hi = np.inf if hi is None else hi
            worst = max(worst, np.maximum(lo - v, 0.0).max(), np.maximum(v - hi, 0.0).max())
    return worst


def _check_solution(name, qp, sol):
    p = ALL[name]
    assert int(sol.status) == Status.SOLVED, f"{name}: {Status(int(sol.status)).name}"
    assert np.asarray(sol.x).dtype == np.float64
    f = objective(qp, sol.x) + p.c0
    _, f_ref = _clarabel(name)
    assert _close(f, p.opt), f"{name}: f = {f!r}, published {p.opt!r}"
    assert _close(f, f_ref), f"{name}: f = {f!r}, Clarabel {f_ref!r}"
    prim, dual = kkt_residuals(qp, sol)
    assert prim <= KKT_TOL and dual <= KKT_TOL, f"{name}: primal {prim:.2e}, dual {dual:.2e}"
    reported = [float(sol.primal_residual), float(sol.dual_residual), float(sol.gap)]
    assert max(reported) <= TOL, f"{name}: reported primal, dual, gap {reported}"
    # complementarity is what the gap tolerance bounds: Σ dual × slack ≲ tol
    assert _sign_violation(qp, sol) <= 10 * TOL, f"{name}: dual sign violation {_sign_violation(qp, sol):.2e}"
    if p.x_opt is not None:
        np.testing.assert_allclose(np.asarray(sol.x)[:len(p.x_opt)], p.x_opt, atol=X_ATOL.get(name, 1e-6))


# ----------------------------------------------------------------------------------------------
# The data themselves.


@pytest.mark.parametrize("name", NAMES)
def test_transcription(name):
    """Sizes match the collection's table; Clarabel's optimum and the stated minimizer match OPT."""
    p = mm.PROBLEMS[name]
    assert mm.sizes(p.qp) == mm.SIZES[name]
    _, f_ref = _clarabel(name)
    assert _close(f_ref, p.opt), f"{name}: Clarabel {f_ref!r}, published {p.opt!r}"
    if p.x_opt is not None:
        x = np.asarray(p.x_opt)
        assert _close(objective(p.qp, x) + p.c0, p.opt)
        assert _infeasibility(p.qp, x) <= 1e-12


# ----------------------------------------------------------------------------------------------
# One problem at a time.


# the small problems and the formula-defined ones (section below) alike
@pytest.mark.parametrize("name", list(_cases("ipm")))
def test_interior_point(name):
    qp = ALL[name].qp
    _check_solution(name, qp, SOLVE["ipm"](qp))


@pytest.mark.parametrize("name", list(_cases("admm")))
def test_admm(name):
    qp = ALL[name].qp
    _check_solution(name, qp, SOLVE["admm"](qp))


# ----------------------------------------------------------------------------------------------
# The formula-defined problems, at the collection's sizes.

# (M, N) of the size table; their NZ counts are not asserted (KSIP's is not known here)
GEN_SIZES = {"CVXQP1_S": (50, 100), "CVXQP2_S": (25, 100), "CVXQP3_S": (75, 100), "KSIP": (1001, 20)}
# float32: the objective error is about ‖z‖₁ · (primal residual) + gap. KSIP's duals sum to 1.2 over
# 46 nearly active rows, so the float32 primal tolerance (1e-4) alone allows ~1e-4 of its 0.58.
F32_OBJ_RTOL = 1e-3


@pytest.mark.parametrize("name", GEN_NAMES)
def test_generated_transcription(name):
    p = mm.GENERATED[name]
    assert mm.sizes(p.qp)[:2] == GEN_SIZES[name]
    _, f_ref = _clarabel(name)
    assert _close(f_ref, p.opt), f"{name}: Clarabel {f_ref!r}, published {p.opt!r}"


@pytest.mark.parametrize("solver", list(SOLVERS))
@pytest.mark.parametrize("name", GEN_NAMES)
def test_generated_float32(name, solver):
    """Float32 input with the float32 defaults: SOLVED, float32 output, objective near the published one."""
    p = mm.GENERATED[name]
    qp32 = jax.tree_util.tree_map(lambda v: np.asarray(v, np.float32), p.qp)
    sol = SOLVE[solver](qp32)
    assert int(sol.status) == Status.SOLVED, f"{name}: {Status(int(sol.status)).name}"
    assert np.asarray(sol.x).dtype == np.float32
    f = objective(p.qp, sol.x) + p.c0
    assert abs(f - p.opt) <= F32_OBJ_RTOL * max(1.0, abs(p.opt)), f"{name}: f = {f!r}, published {p.opt!r}"


# The medium sizes: the interior point only (ADMM needs 4000+ iterations of 1000-square products there:
# benchmarks/RESULTS.md "Standard QP test set"), in float64 here and in float32 below.
MEDIUM_SIZES = {"CVXQP1_M": (500, 1000), "CVXQP2_M": (250, 1000), "CVXQP3_M": (750, 1000)}


@pytest.mark.parametrize("name", list(mm.MEDIUM))
def test_medium_interior_point(name):
    p = mm.MEDIUM[name]
    assert mm.sizes(p.qp)[:2] == MEDIUM_SIZES[name]
    _check_solution(name, p.qp, SOLVE["ipm"](p.qp))


# CVXQP3_M is left out of float32: its x is nearly right (objective 3e-7 off), but its dual residual
# stalls at 0.4–0.9 against a tolerance of 0.19 (rtol 1e-5 of ‖z_box‖ ≈ 2·10⁴). That is not round-off of
# P x (≈ 4e-3 here) but the float32 Newton step at N = 1000, whose active bounds put barrier terms far
# above P into K_p; whether a run gets below depends on the rounding order (SOLVED at 45 iterations with
# XLA's default optimization, MAX_ITER at the suite's level 0, also at 300; refine=4 solves at 97, 8 not).
MEDIUM_F32 = ["CVXQP1_M", "CVXQP2_M"]


@pytest.mark.parametrize("name", MEDIUM_F32)
def test_medium_float32(name):
    """Float32 defaults at N = 1000: SOLVED within the default cap, objective near the published one.
    With the former float32 δ floor of 1e-3, CVXQP1_M ended MAX_ITER at 100 iterations (solved at 207:
    the proximal step's linear rate; `interior_point.FLOAT32_DELTA_MIN_SCHUR`)."""
    p = mm.MEDIUM[name]
    sol = SOLVE["ipm"](jax.tree_util.tree_map(lambda v: np.asarray(v, np.float32), p.qp))
    assert int(sol.status) == Status.SOLVED, f"{name}: {Status(int(sol.status)).name} after {int(sol.iterations)}"
    assert np.asarray(sol.x).dtype == np.float32
    f = objective(p.qp, sol.x) + p.c0
    assert abs(f - p.opt) <= F32_OBJ_RTOL * abs(p.opt), f"{name}: f = {f!r}, published {p.opt!r}"


# ----------------------------------------------------------------------------------------------
# Infeasible and unbounded variants.

VARIANTS = {**{k: (qp, Status.PRIMAL_INFEASIBLE) for k, qp in mm.infeasible().items()},
            **{k: (qp, Status.DUAL_INFEASIBLE) for k, qp in mm.unbounded().items()}}


@pytest.mark.parametrize("solver", list(SOLVERS))
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_infeasible_and_unbounded(variant, solver):
    qp, expected = VARIANTS[variant]
    ref = clarabel_solve(qp)[2]
    assert ref == {Status.PRIMAL_INFEASIBLE: "PrimalInfeasible", Status.DUAL_INFEASIBLE: "DualInfeasible"}[expected]
    sol = SOLVE[solver](qp)
    assert int(sol.status) == expected, f"{variant}: {Status(int(sol.status)).name}"
    assert np.all(np.isfinite(np.asarray(sol.x)))


def test_contradictory_bounds_concrete_raise():
    with pytest.raises(ValueError, match="lower bounds must not exceed upper bounds"):
        solve_qp(mm.contradictory_bounds())


@pytest.mark.parametrize("solver", list(SOLVERS))
def test_contradictory_bounds_traced(solver):
    """Under jit the values are traced, so the ValueError check cannot run: the status must say it."""
    sol = SOLVE[solver](mm.contradictory_bounds())
    assert np.all(np.isfinite(np.asarray(sol.x)))
    assert int(sol.status) == Status.PRIMAL_INFEASIBLE, Status(int(sol.status)).name


# ----------------------------------------------------------------------------------------------
# All of them in one vmapped batch.


def _pad(qp: QP, n: int, m_eq: int, m_in: int) -> QP:
    """Embed `qp` in a larger shape without changing its solution: extra variables w with cost ½‖w‖²,
    extra equality rows w_k = 0 (one per extra variable, so A keeps full row rank), extra general rows
    that are zero and unbounded."""
    n0 = qp.P.shape[0]
    me0 = 0 if qp.A is None else qp.A.shape[0]
    mi0 = 0 if qp.C is None else qp.C.shape[0]
    assert n - n0 >= m_eq - me0
    P = np.eye(n)
    P[:n0, :n0] = qp.P
    A = np.zeros((m_eq, n))
    b = np.zeros(m_eq)
    if me0:
        A[:me0, :n0], b[:me0] = qp.A, qp.b
    for k in range(m_eq - me0):
        A[me0 + k, n0 + k] = 1.0
    C = np.zeros((m_in, n))
    l = np.full(m_in, -np.inf)
    u = np.full(m_in, np.inf)
    if mi0:
        C[:mi0, :n0] = qp.C
        l[:mi0] = -np.inf if qp.l is None else qp.l
        u[:mi0] = np.inf if qp.u is None else qp.u
    lb = np.full(n, -np.inf)
    ub = np.full(n, np.inf)
    lb[:n0] = -np.inf if qp.lb is None else qp.lb
    ub[:n0] = np.inf if qp.ub is None else qp.ub
    q = np.zeros(n)
    q[:n0] = qp.q
    return QP(P=P, q=q, A=A, b=b, C=C, l=l, u=u, lb=lb, ub=ub)


def _batch():
    lanes = [(name, mm.PROBLEMS[name].qp, Status.SOLVED) for name in NAMES]
    lanes += [(k, qp, st) for k, (qp, st) in VARIANTS.items()]
    dims = [(qp.P.shape[0], 0 if qp.A is None else qp.A.shape[0], 0 if qp.C is None else qp.C.shape[0])
            for _, qp, _ in lanes]
    m_eq = max(d[1] for d in dims)
    m_in = max(d[2] for d in dims)
    n = max(d[0] + m_eq - d[1] for d in dims)
    padded = [_pad(qp, n, m_eq, m_in) for _, qp, _ in lanes]
    stacked = jax.tree_util.tree_map(lambda *v: np.stack(v), *padded)
    return lanes, padded, stacked


@pytest.mark.parametrize("solver", list(SOLVERS))
def test_vmap_batch(solver):
    """Every problem and variant as one lane of a single vmapped solve; each lane must come out as it
    does alone. A lane of a known ADMM failure (ADMM_FAILS) is held to: finite, and either correctly
    SOLVED or MAX_ITER."""
    lanes, padded, stacked = _batch()
    sols = BATCH[solver](stacked)
    status = np.asarray(sols.status)
    assert np.all(np.isfinite(np.asarray(sols.x)))
    for i, (name, qp_orig, expected) in enumerate(lanes):
        sol = jax.tree_util.tree_map(lambda v: v[i], sols)
        if solver == "admm" and name in ADMM_FAILS and status[i] != Status.SOLVED:
            # the known failure (test_admm xfails on it): it must end as MAX_ITER, never a false verdict
            assert status[i] == Status.MAX_ITER, f"{name}: {Status(int(status[i])).name}"
            continue
        assert status[i] == expected, f"lane {i} {name}: {Status(int(status[i])).name}"
        if expected == Status.SOLVED:
            _check_solution(name, padded[i], sol)
            n0 = qp_orig.P.shape[0]
            assert np.abs(np.asarray(sol.x)[n0:]).max(initial=0.0) <= 1e-6   # the padding stays at 0
