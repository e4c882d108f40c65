"""Proximal primal-dual interior point method (PIQP-style), batched by `vmap`.

Problem (kkt.py notation): ``min ½xᵀPx + qᵀx  s.t.  Ax = b,  c(x) = Jx − h ≥ 0`` (the four one-sided
groups). Iterate (x, y, s, z) with s, z > 0 and residuals ::

    r_d  = P x + q + Aᵀ y − Jᵀ z          (dual)
    r_eq = A x − b                        (equality)
    r_c  = J x − h − s                    (inequality)

Each iteration is one Newton step on the proximal (primal ρ, dual δ) KKT system of Schwan et al. 2023,
Alg. 1, with the proximal centres equal to the current iterate::

    (P + ρI) dx + Aᵀ dy − Jᵀ dz = −r_d
    A dx − δ dy                 = −r_eq
    J dx − ds + δ dz            = −r_c
    Z ds + S dz                 = r_sz          (σμ − s∘z [− Δs_a∘Δz_a])

Eliminating ds, dz, dy leaves one n × n positive definite system per step (W = S Z⁻¹ + δ)::

    (P + ρI + Jᵀ W⁻¹ J + AᵀA/δ) dx = −r_d + Jᵀ W⁻¹ (−r_c + Z⁻¹ r_sz) − Aᵀ r_eq / δ

factored once and used twice (Mehrotra predictor with σ = 0, then corrector). Jᵀ W⁻¹ J keeps the box
rows diagonal. ρ, δ shrink by (1 − α) per step down to their floor.

Batching: the loop is a `lax.while_loop` whose condition is per-lane "not done"; under `vmap` JAX runs
the body while any lane is active and keeps done lanes' state unchanged (select by the per-lane
predicate), which is what keeps a converged float32 lane from drifting. A step that produces a
non-finite value is rejected and ends that lane with `NUMERICAL_ERROR`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from wbqp_jax._pytree import pytree_dataclass
from wbqp_jax.qp import kkt
from wbqp_jax.qp.kkt import Dense, mm
from wbqp_jax.qp.problem import Solution, Status
from wbqp_jax.qp.solvers import InteriorPoint, _default_tol


@pytree_dataclass
class IPState:
    x: jax.Array
    y: jax.Array
    s: jax.Array        # slacks of the stacked one-sided groups (1 where masked)
    z: jax.Array        # their nonnegative duals (0 where masked)
    rho: jax.Array
    delta: jax.Array
    k: jax.Array
    status: jax.Array
    done: jax.Array


def _dtype_defaults(cfg: InteriorPoint, dtype):
    is64 = np.dtype(dtype) == np.float64
    tol, rtol = _default_tol(dtype, cfg.tol, cfg.rtol)
    rho_min = cfg.reg_min if cfg.reg_min is not None else (1e-10 if is64 else 1e-6)
    delta_min = cfg.reg_min if cfg.reg_min is not None else (1e-10 if is64 else 1e-5)
    floor = 1e-30 if is64 else 1e-18
    eps_inf = cfg.infeasibility_tol if is64 else max(cfg.infeasibility_tol, 1e-4)
    return tol, rtol, rho_min, delta_min, floor, eps_inf


def _max_step(v, dv):
    """Largest α ∈ (0, 1] with v + α dv ≥ 0 (v > 0)."""
    if v.size == 0:
        return jnp.ones((), v.dtype)
    ratio = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio))


def _mean_compl(s, z, mask):
    m = jnp.sum(mask)
    return jnp.sum(mask * s * z) / jnp.maximum(m, 1.0)


def solve(cfg: InteriorPoint, d: Dense, warm: Solution | None):
    """Run the interior point on the canonical problem. Returns (Solution, s, z_groups)."""
    dtype = d.q.dtype
    tol, rtol, rho_min, delta_min, floor, eps_inf = _dtype_defaults(cfg, dtype)
    ok_inputs = kkt.finite_inputs(d)
    d = kkt.sanitize(d)
    bnd = kkt.bounds(d)
    mask, h = bnd.mask, bnd.h
    n, m_eq = d.n, d.m_eq
    eye = jnp.eye(n, dtype=dtype)
    ATA = mm(d.A.T, d.A)  # fixed across iterations; only 1/δ changes

    def c_of(x):
        return mask * (kkt.J_apply(x, mm(d.C, x)) - h)

    def factor(rho, delta, w):
        K = d.P + rho * eye + kkt.JT_D_J(d, w) + ATA / delta
        return kkt.chol_factor(K)

    def direction(L, st, r_d, r_eq, r_c, w, r_sz):
        z_safe = jnp.where(mask > 0, st.z, 1.0)
        g = w * (-r_c + r_sz / z_safe)
        rhs = -r_d + kkt.JT_apply(d, g) - mm(d.A.T, r_eq) / st.delta
        dx = kkt.chol_solve(L, rhs)
        dy = (mm(d.A, dx) + r_eq) / st.delta
        Jdx = kkt.J_apply(dx, mm(d.C, dx))
        dz = g - w * Jdx
        ds = mask * (Jdx + r_c + st.delta * dz)
        return dx, dy, ds, dz

    def contract(x, y, z):
        zc, zb = kkt.contract_duals(d, z)
        return kkt.residuals(d, x, y, zc, zb)

    # --- initial point -------------------------------------------------------------------------
    rho0 = jnp.asarray(cfg.rho_init, dtype)
    delta0 = jnp.asarray(cfg.delta_init, dtype)
    if warm is None:
        # argmin ½xᵀ(P + ρI)x + qᵀx + ‖Ax − b‖²/(2δ) + ½‖J x − h‖²: the equality-respecting point
        # nearest to every finite bound (midpoint of a two-sided box), as in PIQP's initialization.
        L0 = factor(rho0, delta0, mask)
        x0 = kkt.chol_solve(L0, -d.q + mm(d.A.T, d.b) / delta0 + kkt.JT_apply(d, mask * h))
        y0 = (mm(d.A, x0) - d.b) / delta0
        s0 = jnp.where(mask > 0, jnp.maximum(c_of(x0), 1.0), 1.0)
        z0 = mask * 1.0
    else:
        # Interior push of a previous solution: slacks and duals at least `margin` from 0.
        x0 = jnp.where(jnp.isfinite(warm.x), warm.x, 0.0).astype(dtype)
        y0 = jnp.where(jnp.isfinite(warm.y), warm.y, 0.0).astype(dtype)
        zc, zb = jnp.nan_to_num(warm.z).astype(dtype), jnp.nan_to_num(warm.z_box).astype(dtype)
        zg = kkt.group_duals(d, zc, zb)
        margin = jnp.asarray(1e-3 if np.dtype(dtype) == np.float64 else 1e-2, dtype)
        # A warm point that already meets the tolerance is returned as is (0 iterations).
        raw_ok = kkt.converged(kkt.residuals(d, x0, y0, zc, zb), tol, rtol)
        push = jnp.where(raw_ok, floor, margin)
        s0 = jnp.where(mask > 0, jnp.maximum(c_of(x0), push), 1.0)
        z0 = mask * jnp.maximum(zg, jnp.where(raw_ok, 0.0, margin))
        rho0 = jnp.maximum(jnp.asarray(rho_min, dtype), rho0 * 1e-2)
        delta0 = jnp.maximum(jnp.asarray(delta_min, dtype), delta0 * 1e-2)

    r0 = contract(x0, y0, z0)
    conv0 = kkt.converged(r0, tol, rtol)
    status0 = jnp.where(ok_inputs, jnp.where(conv0, Status.SOLVED, Status.MAX_ITER), Status.NUMERICAL_ERROR)
    x0 = jnp.where(ok_inputs, x0, 0.0)
    state = IPState(
        x=x0, y=y0, s=s0, z=z0, rho=rho0, delta=delta0, k=jnp.zeros((), jnp.int32),
        status=status0.astype(jnp.int32), done=(~ok_inputs) | conv0,
    )

    def cond(st):
        return ~st.done & (st.k < cfg.max_iter)

    def body(st):
        Px = mm(d.P, st.x)
        r_d = Px + d.q + mm(d.A.T, st.y) - kkt.JT_apply(d, mask * st.z)
        r_eq = mm(d.A, st.x) - d.b
        r_c = mask * (c_of(st.x) - st.s)
        z_safe = jnp.where(mask > 0, st.z, 1.0)
        w = mask / (st.s / z_safe + st.delta)
        L = factor(st.rho, st.delta, w)
        mu = _mean_compl(st.s, st.z, mask)

        # Mehrotra predictor (affine scaling, σ = 0) ...
        sz = mask * st.s * st.z
        dxa, dya, dsa, dza = direction(L, st, r_d, r_eq, r_c, w, -sz)
        alpha_a = jnp.minimum(_max_step(st.s, dsa), _max_step(st.z, dza))
        mu_a = _mean_compl(st.s + alpha_a * dsa, st.z + alpha_a * dza, mask)
        sigma = jnp.clip((mu_a / jnp.maximum(mu, floor)) ** 3, 0.0, 1.0)
        # ... and corrector, reusing the factor.
        r_sz = mask * (sigma * mu - st.s * st.z - dsa * dza)
        dx, dy, ds, dz = direction(L, st, r_d, r_eq, r_c, w, r_sz)
        alpha = jnp.minimum(1.0, 0.99 * jnp.minimum(_max_step(st.s, ds), _max_step(st.z, dz)))

        x = st.x + alpha * dx
        y = st.y + alpha * dy
        s = jnp.where(mask > 0, jnp.maximum(st.s + alpha * ds, floor), 1.0)
        z = mask * jnp.maximum(st.z + alpha * dz, floor)
        rho = jnp.maximum(rho_min, (1.0 - alpha) * st.rho)
        delta = jnp.maximum(delta_min, (1.0 - alpha) * st.delta)

        finite = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(s)) & jnp.all(jnp.isfinite(z))
        r = contract(x, y, z)
        conv = kkt.converged(r, tol, rtol)
        pinf = kkt.primal_infeasible(d, mask, h, y - st.y, mask * jnp.maximum(z - st.z, 0.0), eps_inf) & ~(r.primal <= tol + rtol * r.primal_scale)
        dinf = kkt.dual_infeasible(d, mask, x - st.x, eps_inf) & ~(r.dual <= tol + rtol * r.dual_scale)
        k = st.k + 1
        status = jnp.select(
            [~finite, conv, pinf, dinf],
            [Status.NUMERICAL_ERROR, Status.SOLVED, Status.PRIMAL_INFEASIBLE, Status.DUAL_INFEASIBLE],
            Status.MAX_ITER,
        ).astype(jnp.int32)
        done = ~finite | conv | pinf | dinf
        new = IPState(x=x, y=y, s=s, z=z, rho=rho, delta=delta, k=k, status=status, done=done)
        # A non-finite step is rejected: keep the last finite iterate (but count and flag it).
        keep = jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), new, st)
        return keep.replace(k=k, status=status, done=done)

    st = jax.lax.while_loop(cond, body, state)
    sol = kkt.solution_from(d, st.x, st.y, st.z, st.status, st.k)
    return sol, st.s, st.z
