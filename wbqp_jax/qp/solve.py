"""`solve_qp`: the one entry point of the QP solvers."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from wbqp_jax import _eager, compile_cache
from wbqp_jax.qp import admm, diff as diff_mod, interior_point, kkt
from wbqp_jax.qp.kkt import Dense
from wbqp_jax.qp.problem import QP, Solution
from wbqp_jax.qp.solvers import ADMM, Implicit, InteriorPoint, Relaxed


def solve_qp(
    qp: QP,
    solver: InteriorPoint | ADMM | None = None,
    warm_start: Solution | None = None,
    diff: Implicit | Relaxed | None = None,
) -> Solution:
    """Solve ``min ½xᵀPx + qᵀx  s.t.  Ax = b,  l ≤ Cx ≤ u,  lb ≤ x ≤ ub``.

    Args:
      qp: the problem (`wbqp_jax.QP`); absent blocks are `None`, ±inf bounds mean "no bound", and so do
        upper bounds ≥ 1e20 and lower bounds ≤ −1e20 (`kkt.INF_BOUND`: how QP formats spell infinity).
        scipy.sparse matrices are taken dense (the solvers are dense).
      solver: `InteriorPoint()` (default) or `ADMM()`; static settings, never traced.
      warm_start: a previous `Solution` of a problem of the same shape (x, y, z, z_box are used;
        non-finite entries count as 0, and a point whose primal or dual residual exceeds 1/√eps times
        that of x = y = z = 0 is ignored for the cold start, `kkt.warm_plausible`). A lane whose
        `warm_start.status` is `NUMERICAL_ERROR` starts cold: a failed solve's point is no start, and
        the same mark stands for "nothing to start from" in a batch (`kkt.warm_usable`).
      diff: how derivatives are taken (both modes): `Implicit()` (exact, default) or `Relaxed(mu)`.

    Returns:
      A `Solution` with per-problem `status` (a `Status` code), residuals and iteration count.
      Jittable, vmappable, and differentiable in forward and reverse mode (`jax.jvp`, `jax.jacfwd`,
      `jax.grad`, `jax.vjp`, `jax.jacrev`) with respect to every array field of `qp`, by implicit
      differentiation of the KKT conditions at the solution (derivatives of `x`, `y`, `z`, `z_box`;
      status, iterations and residuals have zero derivative; `warm_start` receives none). A lane whose
      status is neither SOLVED nor MAX_ITER has zero derivatives. Second order is forward over
      reverse (`jax.hessian`, `jax.jacfwd(jax.grad(f))`): the tangent rule is differentiated in forward
      mode through the solver's loop; reverse over reverse (`jax.grad` of `jax.grad`) raises JAX's
      "Reverse-mode differentiation does not work for lax.while_loop" error. Traced inputs that are invalid get a
      status instead of an error: NaN or inf coefficients and a P that is not positive semidefinite
      (`check_convexity`) give `NUMERICAL_ERROR` with x = 0, crossed bounds `PRIMAL_INFEASIBLE`.

    A concrete call (outside `jit`, `vmap` and `grad`) runs one compiled program per solver setting and
    shape, cached, so a Python loop of solves compiles once (wbqp_jax/_eager.py). Near the process's
    memory-map cap (XLA:CPU maps every compiled program's code; Linux caps the maps) a call, concrete or
    being traced, frees JAX's compiled programs first, with one warning (`compile_cache.relieve_maps`).

    Raises:
      ValueError: shapes are inconsistent; a concrete (non-traced) input holds NaN, l > u, lb > ub,
        an asymmetric or an indefinite P; or the problem cannot fit in memory as dense matrices (at
        least 4 n (n + m_eq + m_in) entries against the default device's memory, `kkt.WORKING_SET`).
    """
    solver = InteriorPoint() if solver is None else solver
    diff = Implicit() if diff is None else diff
    if not isinstance(solver, (InteriorPoint, ADMM)):
        raise TypeError(f"solver must be InteriorPoint(...) or ADMM(...), got {solver!r}.")
    if not isinstance(diff, (Implicit, Relaxed)):
        raise TypeError(f"diff must be Implicit(...) or Relaxed(...), got {diff!r}.")
    given, shape = kkt.validate(qp)
    warm = None if warm_start is None else _check_warm(warm_start, shape)
    if _eager.concrete((given, warm)):
        return _eager.run(_program, solver, diff, shape, given, warm)
    compile_cache.relieve_maps(every=1.0)  # traced: before the caller's program compiles
    return _program(solver, diff, shape, given, warm)


def _check_warm(ws: Solution, shape: kkt.Shape) -> Solution:
    if not isinstance(ws, Solution):
        raise TypeError(f"warm_start must be a Solution from a previous solve_qp, got {type(ws).__name__}.")
    expect = {"x": shape.n, "y": shape.m_eq, "z": shape.m_in, "z_box": shape.n}
    for name, size in expect.items():
        got = tuple(getattr(ws, name).shape)
        if got != (size,):
            raise ValueError(
                f"warm_start.{name} has shape {got} but this problem needs ({size},): "
                "warm-start from a solution of a problem with the same dimensions."
            )
    return jax.tree_util.tree_map(lambda a: jax.lax.stop_gradient(a), ws)


def _run(solver, d: Dense, warm):
    if isinstance(solver, InteriorPoint):
        return interior_point.solve(solver, d, warm)
    return admm.solve(solver, d, warm)


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _program(solver, diff, shape: kkt.Shape, given: dict, warm):
    """The whole solve as one program: canonical form, solver loop, derivative rule."""
    return _solve(solver, diff, kkt.build(given, shape), warm)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _solve(solver, diff, d: Dense, warm):
    return _run(solver, d, warm)[0]


@_solve.defjvp
def _solve_jvp(solver, diff, primals, tangents):
    # The tangent map is linear in the problem's tangent, so JAX transposes it for reverse mode: one
    # rule gives jvp, jacfwd, grad, vjp and jacrev. `warm` is stop-gradiented by `solve_qp`.
    d, warm = primals
    sol, s, zg = _run(solver, d, warm)
    return sol, diff_mod.jvp(diff, d, sol, s, zg, tangents[0])
