"""`solve_qp`: the one entry point of the QP solvers."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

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
      solver: `InteriorPoint()` (default) or `ADMM()`; static settings, never traced.
      warm_start: a previous `Solution` of a problem of the same shape (x, y, z, z_box are used).
      diff: how reverse-mode derivatives are taken: `Implicit()` (exact, default) or `Relaxed(mu)`.

    Returns:
      A `Solution` with per-problem `status` (a `Status` code), residuals and iteration count.
      Jittable, vmappable, and differentiable in reverse mode with respect to every array field of `qp`
      (gradients through `x`, `y`, `z`, `z_box`; `warm_start` receives zero gradient). Reverse mode only
      (`jax.grad`, `jax.vjp`, `jax.jacrev`): the derivative is a custom VJP, so `jax.jvp` / `jax.jacfwd`
      raise; for a Jacobian use `jax.jacrev`.

    Raises:
      ValueError: shapes are inconsistent, or a concrete (non-traced) input holds NaN, l > u, lb > ub.
    """
    solver = InteriorPoint() if solver is None else solver
    diff = Implicit() if diff is None else diff
    if not isinstance(solver, (InteriorPoint, ADMM)):
        raise TypeError(f"solver must be InteriorPoint(...) or ADMM(...), got {solver!r}.")
    if not isinstance(diff, (Implicit, Relaxed)):
        raise TypeError(f"diff must be Implicit(...) or Relaxed(...), got {diff!r}.")
    d = kkt.canonicalize(qp)
    warm = None if warm_start is None else _check_warm(warm_start, d)
    return _solve(solver, diff, d, warm)


def _check_warm(ws: Solution, d: Dense) -> Solution:
    if not isinstance(ws, Solution):
        raise TypeError(f"warm_start must be a Solution from a previous solve_qp, got {type(ws).__name__}.")
    expect = {"x": d.n, "y": d.m_eq, "z": d.m_in, "z_box": d.n}
    for name, size in expect.items():
        shape = tuple(getattr(ws, name).shape)
        if shape != (size,):
            raise ValueError(
                f"warm_start.{name} has shape {shape} but this problem needs ({size},): "
                "warm-start from a solution of a problem with the same dimensions."
            )
    return jax.tree_util.tree_map(lambda a: jax.lax.stop_gradient(a), ws)


def _run(solver, d: Dense, warm):
    if isinstance(solver, InteriorPoint):
        return interior_point.solve(solver, d, warm)
    return admm.solve(solver, d, warm)


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1))
def _solve(solver, diff, d: Dense, warm):
    return _run(solver, d, warm)[0]


def _solve_fwd(solver, diff, d, warm):
    sol, s, zg = _run(solver, d, warm)
    return sol, (d, sol, s, zg, warm)


def _solve_bwd(solver, diff, res, ct):
    d, sol, s, zg, warm = res
    d_bar = diff_mod.vjp(diff, d, sol, s, zg, ct)
    warm_bar = None if warm is None else jax.tree_util.tree_map(jnp.zeros_like, warm)
    return d_bar, warm_bar


_solve.defvjp(_solve_fwd, _solve_bwd)
