"""Differentiation of the QP solution map by the implicit function theorem, in both modes.

At a solution with one-sided groups c_k(x) = J_k x − h_k = s_k ≥ 0 and duals z_k ≥ 0, the KKT system

    P x + q + Aᵀy − Σ J_kᵀ z_k = 0,    A x = b,    z_k ∘ (J_k x − h_k) = 0 (smoothed: = μ)

linearizes, after eliminating dz_k = −D_k (J_k dx + dJ_k x − dh_k) with D_k = z_k / s_k, to

    [K  Aᵀ] [dx]   [−(dP x + dq + dAᵀy − Σ dJ_kᵀ z_k) − Σ J_kᵀ D_k (dJ_k x − dh_k)]
    [A  0 ] [dy] = [−(dA x − db)                                                  ],   K = P + Σ J_kᵀ D_k J_k.

The matrix is symmetric, so the vector-Jacobian product solves it once with the cotangents
(x̄ − Σ J_kᵀ D_k z̄_k, ȳ) as right-hand side, giving (u, v), and then, with t = C u − z̄, t_box = u − z̄_box:

    q̄ = −u,   P̄ = −½(u xᵀ + x uᵀ),   Ā = −(y uᵀ + v xᵀ),   b̄ = v,
    C̄ = −z uᵀ − ((D_l + D_u) t) xᵀ,   l̄ = D_l t,   ū = D_u t,   lb̄ = D_lb t_box,   ub̄ = D_ub t_box.

The solve keeps w = D_c (C u − z̄) as an unknown (so a huge D on an active row never multiplies a
cancelling difference) and takes one LU factor of the Ruiz-equilibrated (n + m_eq + m_in)-square
system with a ±ε quasi-definite shift (safe for redundant equalities and singular K), reused for
`refine` steps of iterative refinement towards ε = 0. The forward solver's factor is of the
*regularized* step matrix at the penultimate iterate, so it is not reused here. Lanes whose status is
not SOLVED or MAX_ITER, or whose linearization is not finite, get zero derivatives (their "solution" is not
a solution).

The pullback is linear in the cotangents and everything else in it depends on the solution only, so
`jax.linear_transpose` of it is the forward-mode tangent (`jvp`). `solve_qp` defines that tangent as its
custom JVP; JAX transposes it back for reverse mode, so jvp/jacfwd and grad/vjp/jacrev share one rule.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from wbqp_jax.qp import kkt
from wbqp_jax.qp.kkt import Dense, mm
from wbqp_jax.qp.problem import Solution, Status
from wbqp_jax.qp.solvers import Implicit, Relaxed


def _weights(diff, s, z, mask, dtype):
    """D_k = z_k / s_k at the solution (Implicit) or at the smoothed complementarity point (Relaxed)."""
    is64 = np.dtype(dtype) == np.float64
    d_max = 1e14 if is64 else 1e7
    if isinstance(diff, Relaxed):
        mu = jnp.asarray(diff.mu, dtype)
        r = s - z
        s_t = 0.5 * (r + jnp.sqrt(r * r + 4.0 * mu))
        D = mu / (s_t * s_t)  # z̃ / s̃ with z̃ = μ / s̃
    else:
        D = z / jnp.maximum(s, jnp.finfo(dtype).tiny)
    return mask * jnp.clip(D, 0.0, d_max)


def _pullback(diff, d: Dense, sol: Solution, s, zg):
    """The vector-Jacobian product as a function of the cotangents (x̄, ȳ, z̄, z̄_box), linear in them
    (the formulas of the module docstring).

    Everything that depends on the solution only (weights, the factored system, the validity mask) is
    computed here, once; the returned function is linear, so `jax.linear_transpose` turns it into the
    Jacobian-vector product (`jvp`).
    """
    dtype = d.q.dtype
    is64 = np.dtype(dtype) == np.float64
    bnd = kkt.bounds(d)
    D = _weights(diff, s, zg, bnd.mask, dtype)
    Dl, Du, Dlb, Dub = kkt.split(D, d.m_in, d.n)
    Dc, Db = Dl + Du, Dlb + Dub
    x, y, z = sol.x, sol.y, sol.z

    # Unknowns (u, v, w) with w = D_c (C u − z̄) kept explicit, so a huge D_c (active row) never
    # multiplies a cancelling difference; its row is written C u − w/D_c = z̄ when D_c ≥ 1 and
    # D_c C u − w = D_c z̄ otherwise, so every entry stays bounded.
    big = Dc >= 1.0
    Rw = jnp.where(big, 1.0, Dc)
    dw = jnp.where(big, 1.0 / jnp.where(big, Dc, 1.0), 1.0)
    n, me, mi = d.n, d.m_eq, d.m_in
    M = jnp.block([
        [d.P + jnp.diag(Db), d.A.T, d.C.T],
        [d.A, jnp.zeros((me, me), dtype), jnp.zeros((me, mi), dtype)],
        [Rw[:, None] * d.C, jnp.zeros((mi, me), dtype), -jnp.diag(dw)],
    ])
    factor = kkt.equilibrated_factor(M, n, eps=1e-11 if is64 else 1e-5)
    # A lane gets zero derivatives unless its solution is one (SOLVED or MAX_ITER) and every quantity
    # of the linearization is finite: the mask depends on the solution only, never on the cotangents,
    # which keeps the map linear.
    valid = (sol.status == Status.SOLVED) | (sol.status == Status.MAX_ITER)
    finite = [jnp.all(jnp.isfinite(a)) for a in (x, y, z, sol.z_box, D, M)]
    keep = valid & factor[-1] & functools.reduce(jnp.logical_and, finite)
    zero = jnp.zeros((), dtype)

    def pull(xb, yb, zb, zbb):
        rhs = jnp.concatenate([xb + Db * zbb, yb, Rw * zb])
        sol_vec = kkt.equilibrated_solve(factor, rhs, refine=diff.refine)
        u, v, w = sol_vec[:n], sol_vec[n:n + me], sol_vec[n + me:]
        # Db (u − z̄_box) from the first block row, free of the huge-Db cancellation.
        wb = xb - mm(d.P, u) - mm(d.A.T, v) - mm(d.C.T, w)

        def share(Dk, Dsum, wk):
            return jnp.where(Dsum > 0, Dk / jnp.where(Dsum > 0, Dsum, 1.0), 0.0) * wk

        grads = Dense(
            P=-0.5 * (jnp.outer(u, x) + jnp.outer(x, u)),
            q=-u,
            A=-(jnp.outer(y, u) + jnp.outer(v, x)),
            b=v,
            C=-jnp.outer(z, u) - jnp.outer(w, x),
            l=share(Dl, Dc, w),
            u=share(Du, Dc, w),
            lb=share(Dlb, Db, wb),
            ub=share(Dub, Db, wb),
        )
        return jax.tree_util.tree_map(lambda g: jnp.where(keep, g, zero), grads)

    return pull


def jvp(diff, d: Dense, sol: Solution, s, zg, dd: Dense) -> Solution:
    """Tangent of the solution given the tangent `dd` of the canonical problem: the transpose of the
    (linear) pullback, so forward and reverse mode are one linearization. Status, iteration count and
    residuals get zero tangents."""
    pull = _pullback(diff, d, sol, s, zg)
    dx, dy, dz, dzb = jax.linear_transpose(pull, sol.x, sol.y, sol.z, sol.z_box)(dd)

    def float0(a):
        return np.zeros(np.shape(a), jax.dtypes.float0)

    return Solution(
        x=dx, y=dy, z=dz, z_box=dzb,
        status=float0(sol.status), iterations=float0(sol.iterations),
        primal_residual=jnp.zeros_like(sol.primal_residual),
        dual_residual=jnp.zeros_like(sol.dual_residual), gap=jnp.zeros_like(sol.gap),
    )


__all__ = ["Implicit", "Relaxed", "jvp"]
