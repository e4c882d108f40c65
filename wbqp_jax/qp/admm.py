"""OSQP-style ADMM (Stellato, Banjac, Goulart, Bemporad, Boyd 2020), batched by `vmap`.

Problem: ``min ½xᵀPx + qᵀx  s.t.  l̃ ≤ Ãx ≤ ũ`` with the stacked rows Ã = [A; C; I],
l̃ = [b; l; lb], ũ = [b; u; ub]. The identity rows are never formed: they enter the step matrix as a
diagonal. Each iteration (OSQP Alg. 1, in the reduced form of its §3.1)::

    (P + σI + Ãᵀ R Ã) x̃ = σ x_k − q + Ãᵀ (R z_k − y_k),   z̃ = Ã x̃            (lines 3–4)
    x_{k+1} = α x̃ + (1 − α) x_k                                               (line 5)
    z_{k+1} = Π_[l̃,ũ](α z̃ + (1 − α) z_k + R⁻¹ y_k)                            (line 6)
    y_{k+1} = y_k + R (α z̃ + (1 − α) z_k − z_{k+1})                            (line 7)

with R = diag(ρ_i): ρ on inequality rows, 1e3 ρ on equality rows (l̃ = ũ; 10 ρ in float32,
`RHO_EQ_SCALE_F32`), 1e-6 on free rows.
The problem is Ruiz-equilibrated first (OSQP §5.1; box rows stay identity by scaling them with the
inverse column scaling); residuals and status are always evaluated on the original problem.

Iterations run in blocks of `check_every` that share one Cholesky factor; after each block the
termination test, OSQP's infeasibility certificates on (δx, δy) over the block, and (if
`adaptive_rho`) the ρ update ρ ← ρ √(r̂_prim / r̂_dual) (OSQP §5.2, scaled residuals) run, kept only when it
changes ρ by more than `RHO_ADAPT_TOL` (OSQP's `adaptive_rho_tolerance`), and the next block refactors.
Bounds that can never be met (l > u, lb > ub, a lower bound of +inf; only possible for traced inputs) are
PRIMAL_INFEASIBLE up front.
Converged lanes are frozen by the per-lane `while_loop` predicate under `vmap`, and the last unfinished
lanes finish in a smaller batch (`ADMM.compaction`, `batching.while_loop`).

A lane that ends at `max_iter` is polished (`ADMM.polish`, OSQP §4.2): rows with z − l̃ < −y or
ũ − z < y are taken as active, the QP with those rows as equalities is solved (one n × n Cholesky of
its δ-regularized normal form, refined against the exact KKT system), and the result replaces the
iterate as `SOLVED` only if it meets the tolerance with every dual on its side. ADMM's tail converges
linearly, so on LPs and on costs dominated by q this turns most capped lanes into exact solutions
(benchmarks/RESULTS.md). It fails, harmlessly, where the guess holds nearly dependent rows (KSIP of the
Maros–Meszaros set).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from wbqp_jax._pytree import pytree_dataclass
from wbqp_jax.qp import batching, kkt
from wbqp_jax.qp.kkt import Dense, mm
from wbqp_jax.qp.problem import Solution, Status
from wbqp_jax.qp.solvers import ADMM, _default_tol

RHO_MIN, RHO_MAX, RHO_EQ_SCALE = 1e-6, 1e6, 1e3
RHO_EQ_SCALE_F32 = 10.0
"""float32's ρ multiplier of equality rows. Each iteration adds ρ_eq (A x̃ − b) to y, so ρ_eq times
float32's round-off of A x̃ is noise in y that the residuals cannot fall below: with OSQP's 1e3 every
problem of `benchmarks/qp_robustness.py` but a few ended at MAX_ITER with residuals stuck near 5e-4
(also 2 of 7 OSQP-benchmark classes); with 10 they solve (benchmarks/RESULTS.md)."""
RHO_ADAPT_TOL = 5.0  # OSQP default: rho changes only by more than this factor
# polish: δ of the active rows' regularized normal form (float64, float32) and refinement steps
POLISH_DELTA, POLISH_DELTA_F32, POLISH_REFINE = 1e-7, 1e-3, 5


@pytree_dataclass
class ADMMState:
    x: jax.Array      # scaled
    z: jax.Array      # scaled stacked row values [A x; C x; x]
    y: jax.Array      # scaled stacked duals
    rho: jax.Array
    k: jax.Array
    status: jax.Array
    done: jax.Array


def solve(cfg: ADMM, d: Dense, warm: Solution | None):
    """Run ADMM on the canonical problem. Returns (Solution, s, z_groups) like the interior point."""
    dtype = d.q.dtype
    tol, rtol = _default_tol(dtype, cfg.tol, cfg.rtol)
    is64 = np.dtype(dtype) == np.float64
    eps_inf = cfg.infeasibility_tol if is64 else max(cfg.infeasibility_tol, 1e-4)
    ok_inputs = kkt.finite_inputs(d)
    # Crossed or infinite-the-wrong-way bounds: the projection onto [lo, hi] is undefined and OSQP's
    # certificate cannot prove a single crossed row infeasible.
    crossed = kkt.impossible_bounds(d)
    d = kkt.sanitize(d)
    if cfg.check_convexity:
        ok_inputs &= kkt.convex(d)
    ds, sc = kkt.ruiz(d)
    n, me, mi = d.n, d.m_eq, d.m_in
    lo = jnp.concatenate([ds.b, ds.l, ds.lb])
    hi = jnp.concatenate([ds.b, ds.u, ds.ub])
    is_eq = lo == hi
    free = ~jnp.isfinite(lo) & ~jnp.isfinite(hi)
    rho_eq = RHO_EQ_SCALE if is64 else RHO_EQ_SCALE_F32
    rho_scale = jnp.where(is_eq, rho_eq, jnp.where(free, RHO_MIN, 1.0)).astype(dtype)
    eye = jnp.eye(n, dtype=dtype)
    sigma = jnp.asarray(cfg.sigma, dtype)
    alpha = jnp.asarray(cfg.alpha, dtype)

    def At(x):
        return jnp.concatenate([mm(ds.A, x), mm(ds.C, x), x])

    def AtT(v):
        return mm(ds.A.T, v[:me]) + mm(ds.C.T, v[me:me + mi]) + v[me + mi:]

    def factor(Rv):
        # P + σI + Ãᵀ diag(Rv) Ã, the box rows (Ã's identity block) on the diagonal
        K = ds.P + sigma * eye + mm(ds.A.T * Rv[None, :me], ds.A) + mm(ds.C.T * Rv[None, me:me + mi], ds.C)
        return kkt.chol_factor(K + jnp.diag(Rv[me + mi:]))

    def unscale(x, y):
        return (sc.D * x, *kkt.unscale_duals(sc, y[:me], y[me:me + mi], y[me + mi:]))

    def iterate(L, rho, x, z, y):
        Rv = rho * rho_scale
        xt = kkt.chol_solve(L, sigma * x - ds.q + AtT(Rv * z - y))
        zt = At(xt)
        x_new = alpha * xt + (1 - alpha) * x
        zr = alpha * zt + (1 - alpha) * z
        z_new = jnp.clip(zr + y / Rv, lo, hi)
        y_new = y + Rv * (zr - z_new)
        return x_new, z_new, y_new

    def polish(x, z, y):
        """OSQP's polish (§4.2): guess the active rows from (z, y), solve the equality-constrained QP
        they define, and keep it only if it meets the tolerance with every dual on its side. ADMM's
        tail converges linearly; this ends it in one factorization. The KKT system [P, Ãᵀ; Ã, 0] of the
        active rows is solved through its δ-regularized normal form (P + σI + ÃᵀÃ/δ, one n × n Cholesky
        like an ADMM refactor; under vmap it is paid by every lane) and refined against the exact one."""
        lower = (z - lo < -y) | is_eq
        upper = (hi - z < y) & ~is_eq
        act = (lower | upper).astype(dtype)
        t = act * jnp.where(upper, hi, lo)
        delta = jnp.asarray(POLISH_DELTA if is64 else POLISH_DELTA_F32, dtype)
        L = factor(act / delta)
        xp, yp = jnp.zeros_like(x), jnp.zeros_like(y)
        for _ in range(POLISH_REFINE):
            r1 = -ds.q - mm(ds.P, xp) - AtT(act * yp)
            r2 = act * (t - At(xp))
            dx = kkt.chol_solve(L, r1 + AtT(r2 / delta))
            xp, yp = xp + dx, yp + act * (At(dx) - r2) / delta
        # a dual on the wrong side means the guess was wrong: clip it, and let the residuals decide
        yp = jnp.where(is_eq, yp, jnp.where(upper, jnp.maximum(yp, 0.0), jnp.minimum(yp, 0.0)))
        ok = kkt.converged(kkt.residuals(d, *unscale(xp, yp)), tol, rtol, kkt.ROUNDOFF_FIRST_ORDER)
        ok &= jnp.all(jnp.isfinite(xp)) & jnp.all(jnp.isfinite(yp))
        return xp, yp, ok

    # --- start ---------------------------------------------------------------------------------
    if warm is None:
        x0 = jnp.zeros(n, dtype)
        y0 = jnp.zeros(me + mi + n, dtype)
        keep = False
    else:
        xw, yw, zw, zbw = kkt.warm_point(warm, dtype)
        # an absurd warm point (kkt.warm_plausible), or one marked unusable (kkt.warm_usable), is dropped
        # for the cold start x = y = 0
        keep = kkt.warm_usable(warm) & kkt.warm_plausible(d, kkt.residuals(d, xw, yw, zw, zbw))
        x0 = jnp.where(keep, xw / sc.D, 0.0)
        y0 = jnp.where(keep, jnp.concatenate(kkt.scale_duals(sc, yw, zw, zbw)), 0.0)
    z0 = jnp.clip(At(x0), lo, hi)
    r0 = kkt.residuals(d, *unscale(x0, y0))
    conv0 = kkt.converged(r0, tol, rtol, kkt.ROUNDOFF_FIRST_ORDER) & keep  # a warm point may already be a solution
    state = ADMMState(
        x=x0, z=z0, y=y0, rho=jnp.asarray(cfg.rho, dtype), k=jnp.zeros((), jnp.int32),
        status=jnp.select([~ok_inputs, crossed, conv0],
                          [Status.NUMERICAL_ERROR, Status.PRIMAL_INFEASIBLE, Status.SOLVED],
                          Status.MAX_ITER).astype(jnp.int32),
        done=~ok_inputs | crossed | conv0,
    )
    bnd = kkt.bounds(d)
    n_blocks = max(1, -(-cfg.max_iter // cfg.check_every))

    def block(st):
        L = factor(st.rho * rho_scale)
        x, z, y = jax.lax.fori_loop(
            0, cfg.check_every, lambda _, c: iterate(L, st.rho, *c), (st.x, st.z, st.y))
        finite = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(z))
        xu, yu, zu, zbu = unscale(x, y)
        r = kkt.residuals(d, xu, yu, zu, zbu)
        conv = kkt.converged(r, tol, rtol, kkt.ROUNDOFF_FIRST_ORDER)
        # OSQP §3.4 certificates on the change over the block, in the original units.
        dxu, dyu, dzu, dzbu = unscale(x - st.x, y - st.y)
        pinf = kkt.primal_infeasible(d, bnd.mask, bnd.h, dyu, bnd.mask * kkt.group_duals(d, dzu, dzbu), eps_inf,
                                     x=xu)
        pinf &= ~(r.primal <= tol + rtol * r.primal_scale)
        dinf = kkt.dual_infeasible(d, bnd.mask, dxu, eps_inf, iterate=(xu, yu, bnd.mask * kkt.group_duals(d, zu, zbu)))
        dinf &= ~(r.dual <= tol + rtol * r.dual_scale)
        status = jnp.select(
            [~finite, conv, pinf, dinf],
            [Status.NUMERICAL_ERROR, Status.SOLVED, Status.PRIMAL_INFEASIBLE, Status.DUAL_INFEASIBLE],
            Status.MAX_ITER,
        ).astype(jnp.int32)
        rho = st.rho
        if cfg.adaptive_rho:
            # OSQP §5.2: balance the scaled primal and dual residuals.
            Ax = At(x)
            rp = kkt.inf_norm(Ax - z) / jnp.maximum(jnp.maximum(kkt.inf_norm(Ax), kkt.inf_norm(z)), 1e-10)
            Aty = AtT(y)
            rd = kkt.inf_norm(mm(ds.P, x) + ds.q + Aty) / jnp.maximum(
                jnp.maximum(jnp.maximum(kkt.inf_norm(mm(ds.P, x)), kkt.inf_norm(Aty)), kkt.inf_norm(ds.q)), 1e-10)
            rho = jnp.clip(st.rho * jnp.sqrt(rp / jnp.maximum(rd, 1e-10)), RHO_MIN, RHO_MAX)
            rho = jnp.where(jnp.isfinite(rho), rho, st.rho)
            # OSQP's adaptive_rho_tolerance: refactor only for a 5x change; smaller updates every block
            # let rho cycle and the residuals stall (HS118 of the Maros-Meszaros set).
            rho = jnp.where((rho > RHO_ADAPT_TOL * st.rho) | (rho < st.rho / RHO_ADAPT_TOL), rho, st.rho)
        new = ADMMState(x=x, z=z, y=y, rho=rho, k=st.k + cfg.check_every, status=status,
                        done=~finite | conv | pinf | dinf)
        keep = jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), new, st)
        return keep.replace(k=new.k, status=status, done=new.done)

    if cfg.fixed_iterations:
        # Constant cost (RL loops): exactly n_blocks blocks, the last block's verdict is the status.
        def fixed_body(_, st):
            nxt = block(st)
            # a lane that already failed numerically keeps its last finite iterate, and one with crossed
            # bounds its up-front PRIMAL_INFEASIBLE (no block can certify it: it ended MAX_ITER)
            stop = (st.status == Status.NUMERICAL_ERROR) | crossed
            return jax.tree_util.tree_map(lambda a, b: jnp.where(stop, b, a), nxt, st)

        st = jax.lax.fori_loop(0, n_blocks, fixed_body, state)
    else:
        st = batching.while_loop(lambda st: ~st.done & (st.k < cfg.max_iter), block, state, keep=cfg.compaction)

    x, y = st.x, st.y
    if cfg.polish:
        # Only a lane that ran out of iterations is polished; under vmap both branches run.
        xp, yp, ok = jax.lax.cond(st.status == Status.MAX_ITER, polish, lambda *_: (x, y, jnp.asarray(False)),
                                  x, st.z, y)
        x, y = jnp.where(ok, xp, x), jnp.where(ok, yp, y)
        st = st.replace(status=jnp.where(ok, Status.SOLVED, st.status).astype(jnp.int32))
    x, y, z, z_box = unscale(x, y)
    x = jnp.where(ok_inputs, x, 0.0)
    zg = bnd.mask * kkt.group_duals(d, z, z_box)
    s = jnp.where(bnd.mask > 0, jnp.maximum(bnd.mask * (kkt.J_apply(x, mm(d.C, x)) - bnd.h), 0.0), 1.0)
    sol = kkt.solution_from(d, x, y, zg, st.status, st.k)
    return sol, s, zg
