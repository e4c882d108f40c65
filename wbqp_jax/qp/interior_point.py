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
rows diagonal. The step goes τ = max(0.99, 1 − μ) of the way to the boundary; ρ, δ shrink by
(1 − α) per step down to their floor. In float32 the default is the Schur form instead (`InteriorPoint.kkt`): with K_p = P + ρI + Jᵀ W⁻¹ J and X = K_p⁻¹ Aᵀ ::

    (A X + δI) dy = A K_p⁻¹ f₁ − f₂,     dx = K_p⁻¹ f₁ − X dy

which never adds AᵀA/δ (≥ 1e3 ‖A‖² at the float32 floor of δ) to P's small eigenvalues. K_p is
augmented by γAᵀA at A's own scale (`InteriorPoint.augment`; S gets the factor 1 − γδ), so that the
directions fixed by the equalities alone are not left to ρ. Refinement steps (float32) correct both
block equations against the unboosted matrices.

Batching: the loop's condition is per-lane "not done"; under `vmap` the body runs while any lane is
active and done lanes keep their state unchanged (select by the per-lane predicate), which is what keeps a
converged float32 lane from drifting. Once few lanes are left (`InteriorPoint.compaction`) they finish
in a smaller batch (`batching.while_loop`), so the done lanes stop costing iterations. A step that produces a
non-finite value is rejected and ends that lane with `NUMERICAL_ERROR`, unless δ's floor had been lowered
(`DELTA_STALL_F64`): then the lane goes back to its last finite iterate at δ_min and goes on; a later stall
lowers the floor less far (`STALL_BACKOFF`).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from wbqp_jax._pytree import pytree_dataclass, static_field
from wbqp_jax.qp import batching, kkt
from wbqp_jax.qp.kkt import Dense, mm
from wbqp_jax.qp.problem import Solution, Status
from wbqp_jax.qp.solvers import InteriorPoint, _default_refine, _default_tol


@pytree_dataclass
class IPState:
    x: jax.Array
    y: jax.Array
    s: jax.Array        # slacks of the stacked one-sided groups (1 where masked)
    z: jax.Array        # their nonnegative duals (0 where masked)
    rho: jax.Array
    delta: jax.Array
    delta_floor: jax.Array  # current floor of δ: prm.delta_min, lowered while the primal residual stalls
    primal: jax.Array       # primal residual of the iterate (contract units), for the stall test
    stalls: jax.Array       # consecutive iterations of that stall
    stall_floor: jax.Array  # the floor a stall lowers δ's to (raised STALL_BACKOFF× after a failed factor there)
    k: jax.Array
    status: jax.Array
    done: jax.Array
    pr: kkt.Products    # products of (x, y, z) with the scaled problem's matrices (residuals, check)


@pytree_dataclass
class _Params:
    """Numerical parameters of one run, fixed per dtype (see `InteriorPoint`)."""

    tol: float = static_field()
    rtol: float = static_field()
    rho_min: float = static_field()
    delta_min: float = static_field()
    delta_stall: float = static_field()  # lowest δ floor when the primal residual stalls (= delta_min: off)
    boost: float = static_field()     # relative diagonal boost of the factor (float32 pivots)
    refine: int = static_field()      # refinement steps of each Newton solve against the unboosted matrix
    refine_predictor: int = static_field()  # the same for the predictor's (affine) solve
    floor: float = static_field()     # floor on slacks and duals
    eps_inf: float = static_field()
    schur: bool = static_field()      # factor the equality block by its Schur complement
    ruiz_iters: int = static_field()  # Ruiz equilibration sweeps
    cholesky: str = static_field()    # factorization method (wbqp_jax.qp.cholesky)
    cost_ratio: float = static_field()  # largest ‖q‖∞ / ‖P‖ kept by the cost scaling (kkt.ruiz)
    ds_compl: bool = static_field()   # slack step of near-active rows from the complementarity row
    augment: float = static_field()   # augmented-Lagrangian weight of the Schur form (0: off)


RUIZ_ITERS_F64 = 4
DELTA_STALL_F64 = 1e-12
"""Float64: the lowest floor of δ once the primal residual stalls at δ_min. The proximal step moves each
dual by about r_p/δ per iteration, so an optimum whose duals are ~1e7 (pins nearly dependent on each
other: the two feet of an ankle-less humanoid, straight legs) was out of reach at δ_min = 1e-8 (primal
residual stuck at 1e-5, MAX_ITER; PIQP declared it infeasible); with the floor dropped to this value after
a stall it solves in 71 iterations (benchmarks/RESULTS.md, "Other robots"). At 1e-14 the normal form's
AᵀA/δ lost that factor (NUMERICAL_ERROR). It can be lost at 1e-12 too (36 equality rows of rank 18, an
`Pinning.EQUALITY` level with a repeated task row): a non-finite step at a lowered floor sends the lane back
to δ_min (tests/test_qp_solve.py::test_failed_factor_at_a_lowered_delta_floor_goes_back), and a later
stall tries a floor STALL_BACKOFF× higher."""
STALL_BACKOFF = 100.0
"""After a non-finite step at a lowered floor, the next stall lowers δ's floor only to this many times the
floor that failed (1e-12 → 1e-10 → δ_min: off). Gymnasium's ant standing on four point feet pins 12 foot
rows and 3 COM rows over 14 dofs (rank 13). Its posture level (`hierarchy.level_problem`) stalls at a primal
residual of 7e-8, the factor at 1e-12 fails, and with the floor left at δ_min for good it needed 67
iterations; lowered to 1e-10 after the failure it solves in 23. In the hierarchy's own variable scaling
the factor at 1e-12 does not fail but loses the dual residual (2e-8 → 3e-4): still MAX_ITER at 50, the
case `Stack.orthogonal_pins` is for (tests/test_other_robots.py::test_ant_row_pins_are_exactly_dependent).
A rule that retreated on such growth broke the thin-band tests (tests/test_qp_solve.py), so there is none."""
STALL_STEPS = 3
"""Iterations in a row with δ at its floor that count as a stall: the primal residual above STUCK_RATE× its
last value, or (before convergence) a full step (α ≥ SLOW_ALPHA) that cut it by less than SLOW_RATE. With 1,
ordinary runs of the WBC cascade changed too (one more iteration on some levels)."""
STUCK_RATE = 0.9
"""A residual that keeps more than this share of its last value, whatever the step, is stuck."""
SLOW_ALPHA = 0.9
SLOW_RATE = 0.5
"""A full step at δ_min that leaves more than half of the primal residual is the proximal method's linear
rate ≈ δ/(δ + σ) along a direction of the equality/active rows with curvature σ ~ δ: nearly dependent pins.
The duality gap then falls at the same rate (gap ≈ y·r_p with large y): a quadruped's posture level on two
diagonal feet needed 53 iterations at δ_min (both residuals falling ×0.56 per step with α = 1 and μ at
1e-20), 20 with the floor lowered (tests/test_other_robots.py::test_batched_contact_states_on_the_quadruped)."""
FLOAT32_BOOST = 1e-6
"""Relative diagonal boost of the float32 factors (≈ 8 unit roundoffs). Refinement is a fixed-point
iteration with the boosted factor, so it contracts slowly along directions whose curvature is below
boost · K_ii (small P next to barrier-heavy rows): with 1e-5, pinned WBC levels regularized by 1e-5
stalled at MAX_ITER (Newton directions off, the gap stuck near 1e-3), with 1e-6 they solve in
6-12 iterations (benchmarks/RESULTS.md, 2026-12-17 evening)."""


FLOAT32_DELTA_MIN_NORMAL = 1e-3
"""Float32 floor of δ in the normal form, whose factor holds AᵀA/δ next to P: below ~1e-3 that term
swamps P's small directions in float32."""
FLOAT32_DELTA_MIN_SCHUR = 1e-5
"""Float32 floor of δ in the Schur form (the float32 default), which never adds AᵀA/δ to P (S = A K_p⁻¹ Aᵀ
+ δI is factored apart). The proximal method converges only linearly, at rate ≈ δ/(δ + σ), along
directions of curvature σ ~ δ: at 1e-3 the Maros–Meszaros CVXQP1_M (N = 1000) in float32 ended MAX_ITER at
100 iterations (solved at 212), at 1e-5 it solves in 9; on the robustness sweep every status stays right,
the infeasible families reach their certificates in 5–6 iterations instead of 9–10, and the largest
objective errors fall (big_q 5.4e-3 → 2.1e-4; benchmarks/RESULTS.md "Float32 δ floor"). The stack's
levels have used 1e-5 in float32 since 2026-12-16 (`Stack.resolve`)."""


def _params(cfg: InteriorPoint, dtype) -> _Params:
    is64 = np.dtype(dtype) == np.float64
    tol, rtol = _default_tol(dtype, cfg.tol, cfg.rtol)
    schur = (cfg.kkt == "schur") if cfg.kkt is not None else not is64
    delta_min = cfg.delta_min if cfg.delta_min is not None else (
        1e-8 if is64 else (FLOAT32_DELTA_MIN_SCHUR if schur else FLOAT32_DELTA_MIN_NORMAL))
    # float32's normal form holds AᵀA/δ (δ ≥ 1e-3) next to P: a cost scaled below P's size loses
    # P's small directions there (every full WBC level of tests/test_qp_float32.py at MAX_ITER)
    cost_ratio = 100.0 if is64 else (10.0 if schur else math.inf)
    refine = _default_refine(dtype, cfg.refine)
    return _Params(
        tol=tol, rtol=rtol,
        rho_min=cfg.rho_min if cfg.rho_min is not None else (1e-8 if is64 else 1e-6),
        delta_min=delta_min,
        delta_stall=min(DELTA_STALL_F64, delta_min) if is64 else delta_min,
        boost=0.0 if is64 else FLOAT32_BOOST,
        refine=refine,
        refine_predictor=cfg.refine_predictor if cfg.refine_predictor is not None else 0,
        floor=1e-30 if is64 else 1e-18,
        eps_inf=cfg.infeasibility_tol if is64 else max(cfg.infeasibility_tol, 1e-4),
        schur=schur,
        # Each sweep costs ~30 µs at batch 1 on XLA:CPU; in float64 on the WBC levels 3-4 sweeps
        # left the iteration counts of 10 unchanged (benchmarks/RESULTS.md). float32 keeps 10.
        ruiz_iters=RUIZ_ITERS_F64 if is64 else 10,
        cholesky=cfg.cholesky,
        cost_ratio=cfg.cost_ratio if cfg.cost_ratio is not None else cost_ratio,
        ds_compl=not is64,
        augment=(cfg.augment if cfg.augment is not None else 1.0) if schur else 0.0,
    )


def _max_step(v, dv):
    """Largest α ∈ (0, 1] with v + α dv ≥ 0 (v > 0)."""
    if v.size == 0:
        return jnp.ones((), v.dtype)
    ratio = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio))


def _mean_compl(s, z, mask, m=None):
    m = jnp.maximum(jnp.sum(mask), 1.0) if m is None else m
    return jnp.sum(mask * s * z) / m


@pytree_dataclass
class _Elimination:
    """x = x_p + Z w with A Z = 0, A x_p = b, from an LU with partial pivoting of Âᵀ.

    Â = diag(e) A, b̂ = e ∘ b have rows of unit norm (same solutions). With Âᵀ[perm] = L U,
    L = [L1; L2] (unit lower, |L| ≤ 1), the permuted x̃ = x[perm] satisfies
    Â x = Uᵀ (L1ᵀ x̃₁ + L2ᵀ x̃₂), so Z̃ = [−L1⁻ᵀ L2ᵀ; I] and x̃_p = [L1⁻ᵀ U⁻ᵀ b̂; 0].
    """

    Z: jax.Array        # (n, n − m_eq)
    x_p: jax.Array      # (n,)
    L_AAt: jax.Array    # Cholesky factor of Â Âᵀ (Â = diag(e) A): y from stationarity by least squares
    e: jax.Array        # (m_eq,) row scaling of A: y = e ∘ ŷ
    perm: jax.Array     # x̃ = x[perm]; w = x̃[m_eq:] since Z̃'s lower block is I
    full_rank: jax.Array


def _unit_upper_solve(U, R):
    """X with U X = R for unit upper-triangular U (m × m), without a triangular solve.

    U = I + N with N strictly upper, hence nilpotent: U⁻¹ = (I − N)(I + N²)(I + N⁴)···, ⌈log₂ m⌉
    factors, so the solve is ~2 log₂ m matrix products plus one refinement step. XLA:CPU's
    triangular solve with a matrix right-hand side is pathologically slow under `vmap`
    (≈10 ms per 60 × 50 solve); matrix products batch well on CPU and GPU.
    """
    m = U.shape[0]
    N = jnp.triu(U, 1)

    def apply_inv(V):
        V = V - mm(N, V)
        Nk = mm(N, N)
        for _ in range(max(0, int(np.ceil(np.log2(max(m, 2)))) - 1)):
            V = V + mm(Nk, V)
            Nk = mm(Nk, Nk)
        return V

    X = apply_inv(R)
    return X + apply_inv(R - X - mm(N, X))


def _eliminate(d0: Dense, dtype):
    n, m = d0.n, d0.m_eq
    # Rows scaled to unit norm (E A x = E b has the same Z and x_p): the rank test compares pivots
    # with the largest one, and A Aᵀ gets a regularization relative to its largest diagonal, so rows
    # of different units (norms 1e-3 and 1e3) were taken for dependent or left y's small rows
    # wrong (dual residual stuck at 2e-8, MAX_ITER).
    e = jnp.sqrt(jnp.sum(d0.A * d0.A, axis=1))
    e = 1.0 / jnp.where(e > 0, e, 1.0)
    A, b = e[:, None] * d0.A, e * d0.b
    lu, _, perm = jax.lax.linalg.lu(A.T)
    L = jnp.tril(lu[:, :m], -1) + jnp.eye(n, m, dtype=dtype)
    U = jnp.triu(lu[:m, :m])
    L1, L2 = L[:m], L[m:]
    X = _unit_upper_solve(L1.T, L2.T)
    Zt = jnp.concatenate([-X, jnp.eye(n - m, dtype=dtype)])
    t = jax.scipy.linalg.solve_triangular(U.T, b, lower=True)
    xt1 = jax.scipy.linalg.solve_triangular(L1.T, t, lower=False, unit_diagonal=True)
    xt = jnp.concatenate([xt1, jnp.zeros(n - m, dtype)])
    Z = jnp.zeros((n, n - m), dtype).at[perm].set(Zt)
    x_p = jnp.zeros(n, dtype).at[perm].set(xt)
    du = jnp.abs(jnp.diag(U))
    thr = (1e-10 if np.dtype(dtype) == np.float64 else 1e-5) * jnp.maximum(jnp.max(du), 1e-30)
    AAt = mm(A, A.T)
    L_AAt = kkt.chol_factor(AAt + jnp.eye(m, dtype=dtype) * 1e-14 * jnp.max(jnp.abs(jnp.diag(AAt))))
    el = _Elimination(Z=Z, x_p=x_p, L_AAt=L_AAt, e=e, perm=perm, full_rank=jnp.all(du > thr))
    inf = jnp.full((n - m,), jnp.inf, dtype)
    CZ, Cxp = mm(d0.C, Z), mm(d0.C, x_p)
    red = Dense(
        P=mm(mm(Z.T, d0.P), Z),
        q=mm(Z.T, mm(d0.P, x_p) + d0.q),
        A=jnp.zeros((0, n - m), dtype), b=jnp.zeros((0,), dtype),
        C=jnp.concatenate([CZ, Z]),
        l=jnp.concatenate([d0.l - Cxp, d0.lb - x_p]),
        u=jnp.concatenate([d0.u - Cxp, d0.ub - x_p]),
        lb=-inf, ub=inf,
    )
    return red, el


def solve(cfg: InteriorPoint, d: Dense, warm: Solution | None):
    """Run the interior point on the canonical problem. Returns (Solution, s, z_groups)."""
    dtype = d.q.dtype
    prm = _params(cfg, dtype)
    tol, rtol, floor = prm.tol, prm.rtol, prm.floor
    ok_inputs = kkt.finite_inputs(d)
    impossible = kkt.impossible_bounds(d)  # crossed bounds: no iteration can prove them (see kkt)
    d0 = kkt.sanitize(d)                   # original units: residuals, status, certificates
    if cfg.check_convexity:
        ok_inputs &= kkt.convex(d0)
    bnd0 = kkt.bounds(d0)
    n0, me0, mi0 = d0.n, d0.m_eq, d0.m_in
    # More rows than variables cannot all be independent and leave no null space to iterate in (the
    # LU's blocks have negative sizes): such a problem is solved without elimination.
    elim = cfg.eliminate_equalities and 0 < me0 <= n0
    if elim:
        d1, el = _eliminate(d0, dtype)
        ok_inputs &= el.full_rank
    else:
        d1, el = d0, None
    # iterate on d
    d, sc = (kkt.ruiz(d1, iters=prm.ruiz_iters, cost_ratio=prm.cost_ratio) if cfg.scaling
             else (d1, kkt.no_scaling(d1)))
    bnd = kkt.bounds(d)
    mask, h = bnd.mask, bnd.h
    n = d.n
    # group factors between d and d1: scaled dual = g_z · dual, scaled slack = g_s · slack
    g_z = jnp.concatenate([sc.c / sc.E_in, sc.c / sc.E_in, sc.c * sc.D, sc.c * sc.D])
    g_s = jnp.concatenate([sc.E_in, sc.E_in, 1.0 / sc.D, 1.0 / sc.D])
    me_it, mi_it = d.m_eq, d.m_in
    eye = jnp.eye(n, dtype=dtype)
    aug = bool(prm.schur and prm.augment and me_it)
    # fixed across iterations: the normal form scales it by 1/δ, the augmented Schur form by γ
    ATA = mm(d.A.T, d.A) if aug or not prm.schur else None
    if aug:
        # K_p + γAᵀA (γ in units of A's largest column), capped so that 1 − γδ ≥ ½ for every δ of
        # the run (δ never exceeds its start or its floor)
        gamma = jnp.minimum(prm.augment / jnp.maximum(jnp.max(jnp.diag(ATA)), jnp.finfo(dtype).tiny),
                            0.5 / max(cfg.delta_init, prm.delta_min))
    # Stacked blocks, so that an iteration needs few (larger) matrix products: XLA:CPU pays a fixed
    # overhead per operation that dominates the arithmetic at these sizes.
    G = jnp.concatenate([d.A, d.C])       # [A; C]
    GT = G.T
    M = jnp.concatenate([d.P, G])         # [P; A; C]
    n_bounds = jnp.maximum(jnp.sum(mask), 1.0)

    def to_groups0(v1):
        """Group vector of d1 → group vector of d0 (reorders the eliminated problem's box rows)."""
        if not elim:
            return v1
        m1 = d1.m_in  # = mi0 + n0 rows [C; I]
        l1, u1 = v1[:m1], v1[m1:2 * m1]
        return jnp.concatenate([l1[:mi0], u1[:mi0], l1[mi0:], u1[mi0:]])

    def y_from_stationarity(x, z0g, with_q=True):
        # least-squares y of Aᵀy = −(P x + q − Jᵀz)
        g = mm(d0.P, x) + (d0.q if with_q else 0.0) - kkt.JT_apply(d0, z0g)
        return -el.e * kkt.chol_solve(el.L_AAt, el.e * mm(d0.A, g))

    def lift(x, y, z, affine=True):
        """Iterate of d → (x, y, group duals) of d0; `affine=False` for differences of iterates."""
        x1, y1, z1 = sc.D * x, y * sc.E_eq / sc.c, z / g_z
        if not elim:
            return x1, y1, z1
        z0g = to_groups0(z1)
        x0 = mm(el.Z, x1) + (el.x_p if affine else 0.0)
        return x0, y_from_stationarity(x0, z0g, with_q=affine), z0g

    def GT_apply(a, c):
        """Aᵀa + Cᵀc of d in one product."""
        return mm(GT, jnp.concatenate([a, c]))

    def prods(x, y, z):
        """P x, A x, C x, Aᵀy, Cᵀz_c of d at an iterate (z_c = z_u − z_l, the contract sign): two products."""
        Mx = mm(M, x)
        zl, zu, _, _ = kkt.split(z, mi_it, n)
        Y = jnp.zeros((me_it + mi_it, 2), dtype).at[:me_it, 0].set(y).at[me_it:, 1].set(zu - zl)
        T = mm(GT, Y)
        return kkt.Products(Px=Mx[:n], Ax=Mx[n:n + me_it], Cx=Mx[n + me_it:], ATy=T[:, 0], CTz=T[:, 1])

    def contract(x, y, z, pr):
        """Contract residuals (in d0's units) of the iterate of d, whose products are `pr`.

        Without elimination d0's point and products are those of d rescaled elementwise, so the
        check needs no matrix product; with it, the lifted point is multiplied out in d0.
        """
        if elim:
            xu, yu, zu = lift(x, y, z)
            zc, zb = kkt.contract_duals(d0, zu)
            return kkt.residuals(d0, xu, yu, zc, zb)
        cD = sc.c * sc.D
        zl, zu, zlb, zub = kkt.split(z, mi_it, n)
        return kkt.residuals(d0, sc.D * x, y * sc.E_eq / sc.c, (zu - zl) * sc.E_in / sc.c, (zub - zlb) / cD,
                             unscaled(pr))

    def unscaled(pr):
        """d0's products of the lifted point from d's products (no elimination: x₀ = D x, …)."""
        cD = sc.c * sc.D
        return kkt.Products(Px=pr.Px / cD, Ax=pr.Ax / sc.E_eq, Cx=pr.Cx / sc.E_in, ATy=pr.ATy / cD, CTz=pr.CTz / cD)

    def certificates(x, y, z, st):
        """(primal infeasible, dual infeasible) certificates on the step from `st` to (x, y, z)."""
        dx, dy, dz = x - st.x, y - st.y, kkt.net_split(z - st.z, mi_it, n, mask)
        dxu, dyu, dzu = lift(dx, dy, dz, affine=False)
        xu, yu, zgu = lift(x, y, z)  # the iterate in d0's units: how large a solution the certificates rule out
        zgu = bnd0.mask * zgu
        if elim:
            pinf = kkt.primal_infeasible(d0, bnd0.mask, bnd0.h, dyu, bnd0.mask * dzu, prm.eps_inf, x=xu)
            return pinf, kkt.dual_infeasible(d0, bnd0.mask, dxu, prm.eps_inf, iterate=(xu, yu, zgu))
        # the products of d0 from those of d, as in `contract`
        cD = sc.c * sc.D
        zl, zu, zlb, zub = kkt.split(dz, mi_it, n)
        res = (GT_apply(dy, zu - zl) - zlb + zub) / cD
        Mdx = mm(M, dx)
        pinf = kkt.primal_infeasible(d0, bnd0.mask, bnd0.h, dyu, bnd0.mask * dzu, prm.eps_inf, ATdy_JTdz=res,
                                     x=xu)
        dinf = kkt.dual_infeasible(d0, bnd0.mask, dxu, prm.eps_inf, Pdx=Mdx[:n] / cD,
                                   Adx=Mdx[n:n + me_it] / sc.E_eq, Cdx=Mdx[n + me_it:] / sc.E_in,
                                   iterate=(xu, yu, zgu))
        return pinf, dinf

    def swap_sides(v):
        """Each group entry's partner: the other side of the same two-sided row."""
        c, b = v[:2 * mi_it].reshape(2, mi_it), v[2 * mi_it:].reshape(2, n)
        return jnp.concatenate([c[::-1].reshape(-1), b[::-1].reshape(-1)])

    paired = mask * swap_sides(mask)  # both sides of the row are finite

    def consistent_slacks(s, c):
        """Slacks of a two-sided row lifted to the row's values where both sides collapsed together.

        The two slacks of a band l ≤ Jx ≤ u are separate iterates, and only the residuals
        r = Jx − h − s tie them to x. When the optimum needs huge duals on both sides (thin bands
        nearly dependent on each other), the proximal step lets both slacks fall to the floor while x
        stays inside the band: s_l + s_u ≈ 0 although c_l + c_u = u − l, μ → 0 while the residuals stay,
        and the duals only creep by r/δ per step (MAX_ITER with the gap stuck,
        benchmarks/results/certificates_2026-12-18/thin_bands_stall.py). Both sides cannot be active
        at once: where s_l + s_u < ½(u − l), each slack is raised to its side's value of x, which
        zeroes that residual. Ordinary runs seldom meet the condition: the residuals start ≤ 0
        (s₀ ≥ c(x₀)) and shrink by (1 − α) per step (on the WBC cascade, 4 of 128 benchmark states
        took one iteration fewer on one level; the robustness sweep kept every count).
        """
        collapsed = (paired > 0) & (s + swap_sides(s) < 0.5 * (c + swap_sides(c)))
        return jnp.where(collapsed, jnp.maximum(s, c), s)

    def c_of(x):
        return mask * (kkt.J_apply(x, mm(d.C, x)) - h)

    def Kp_apply(v, rho, w):
        return mm(d.P, v) + rho * v + kkt.JT_apply(d, w * kkt.J_apply(v, mm(d.C, v)))

    def factor(rho, delta, w):
        """Factor of the step matrix [K_p, Aᵀ; A, −δI] with K_p = P + ρI + Jᵀ diag(w) J.

        Normal form: Cholesky of K_p + AᵀA/δ (one n-square factor). Schur form: Cholesky L Lᵀ of
        K_p, Y = L⁻¹Aᵀ and Cholesky of S = YᵀY + δI (= A K_p⁻¹Aᵀ + δI). The normal form mixes AᵀA/δ
        into K_p, so in float32 (δ ≥ 1e-3) its factor loses every direction of null(A) where P is
        small; the Schur form never adds the two and resolves both blocks at their own scale.
        """
        Kp = d.P + rho * eye + kkt.JT_D_J(d, w)
        if not prm.schur:
            Kp = Kp + ATA / delta
        elif aug:
            Kp = Kp + gamma * ATA
        # Pivots of a Cholesky in precision eps fail below ~eps·K_ii; a diagonal boost of
        # boost·K_ii (≫ eps) keeps the factor defined, and `refine` steps against the unboosted
        # matrix recover the step. Like ρ and δ it changes only the step, never the fixed point.
        if prm.boost:
            Kp = Kp + jnp.diag(prm.boost * jnp.diag(Kp))
        L = kkt.chol_factor(Kp, prm.cholesky)
        if not prm.schur or me_it == 0:
            return L, None, None
        # One triangular solve with m_eq right-hand sides, not the two of X = K_p⁻¹Aᵀ: on a GPU
        # the batched multi-column trsm was the largest kernel of the cascade (RESULTS, "GPU
        # profile"), and YᵀY is symmetric positive semidefinite by construction.
        Y = kkt.chol_forward(L, d.A.T)
        S = mm(Y.T, Y)
        S = (1.0 - gamma * delta) * S if aug else S
        S = 0.5 * (S + S.T) + delta * jnp.eye(me_it, dtype=dtype)
        if prm.boost:
            S = S + jnp.diag(prm.boost * jnp.diag(S))
        return L, Y, kkt.chol_factor(S, prm.cholesky)

    def kkt_solve(F, delta, f1, f2):
        """(dx, dy) of K_p dx + Aᵀdy = f1, A dx − δ dy = f2 with the factor F."""
        L, Y, LS = F
        if LS is None:
            dx = kkt.chol_solve(L, f1 + mm(d.A.T, f2) / delta)
            return dx, (mm(d.A, dx) - f2) / delta
        # With u = K_p⁻¹f1 = L⁻ᵀt, t = L⁻¹f1: A u = Yᵀt, and dx = u − K_p⁻¹Aᵀdy = L⁻ᵀ(t − Y dy), so
        # a step costs the same two vector triangular solves with L as K_p⁻¹f1 alone.
        # With γ: (K_p + γAᵀA) dx + (1 − γδ) Aᵀdy = f1 + γAᵀf2 is the first block plus γAᵀ × the second.
        t = kkt.chol_forward(L, f1 + gamma * mm(d.A.T, f2) if aug else f1)
        dy = kkt.chol_solve(LS, mm(Y.T, t) - f2)
        Ydy = mm(Y, dy)
        return kkt.chol_backward(L, t - ((1.0 - gamma * delta) * Ydy if aug else Ydy)), dy

    def direction(F, st, r_d, r_eq, r_c, w, r_sz, refine):
        z_safe = jnp.where(mask > 0, st.z, 1.0)
        g = w * (-r_c + r_sz / z_safe)
        gl, gu, glb, gub = kkt.split(g, mi_it, n)
        if F[2] is None and refine == 0:
            # normal form, unrefined: Jᵀg + Aᵀ(−r_eq)/δ in one product, then A dx and C dx in one
            dx = kkt.chol_solve(F[0], -r_d + GT_apply(-r_eq / st.delta, gl - gu) + glb - gub)
            Gdx = mm(G, dx)
            dy = (Gdx[:me_it] + r_eq) / st.delta
            Cdx = Gdx[me_it:]
        else:
            f1 = -r_d + kkt.JT_apply(d, g)
            dx, dy = kkt_solve(F, st.delta, f1, -r_eq)
            # Refinement against the unboosted two-block system (both block equations, so that
            # the error of dy, which the normal form recovers as (A dx + r_eq)/δ, is corrected too).
            for _ in range(refine):
                e1 = f1 - Kp_apply(dx, st.rho, w) - mm(d.A.T, dy)
                e2 = -r_eq - mm(d.A, dx) + st.delta * dy
                ex, ey = kkt_solve(F, st.delta, e1, e2)
                dx, dy = dx + ex, dy + ey
            Cdx = mm(d.C, dx)
        Jdx = kkt.J_apply(dx, Cdx)
        dz = g - w * Jdx
        ds = mask * (Jdx + r_c + st.delta * dz)
        if prm.ds_compl:
            # float32: for rows near activity (s < z) take ds from S dz + Z ds = r_sz, which is relative
            # to s. The primal row above cancels to float32's absolute round-off (~1e-7 |J x|), so a
            # slack of 1e-12 got a step of -1e-7: the step length went to 0 with the slack at its floor
            # (infeasible problems stalled at MAX_ITER, benchmarks/RESULTS.md "Robustness sweep").
            ds = mask * jnp.where(st.s < st.z, (r_sz - st.s * dz) / z_safe, ds)
        return dx, dy, ds, dz

    # --- initial point -------------------------------------------------------------------------
    rho_c = jnp.asarray(cfg.rho_init, dtype)
    delta_c = jnp.asarray(cfg.delta_init, dtype)

    def cold_start():
        # argmin ½xᵀ(P + ρI)x + qᵀx + ‖Ax − b‖²/(2δ) + ½‖J x − h‖²: the equality-respecting point
        # nearest to every finite bound (midpoint of a two-sided box), as in PIQP's initialization.
        F0 = factor(rho_c, delta_c, mask)
        x0, y0 = kkt_solve(F0, delta_c, -d.q + kkt.JT_apply(d, mask * h), d.b)
        # A failed first factor (e.g. a traced indefinite P) leaves NaN here; start from 0 so the lane
        # that ends NUMERICAL_ERROR still returns a finite x, as ADMM does.
        ok0 = jnp.all(jnp.isfinite(x0)) & jnp.all(jnp.isfinite(y0))
        x0, y0 = jnp.where(ok0, x0, 0.0), jnp.where(ok0, y0, 0.0)
        s0 = jnp.where(mask > 0, jnp.maximum(c_of(x0), 1.0), 1.0)
        # z0 = sqrt(mean(s0) / s0): halfway (geometrically) between z = 1 and a perfectly centred
        # s0∘z0 = mean(s0). The WBC levels mix slacks of ~300 (torque bounds) with ~1 (λ ≥ 0);
        # z0 = 1 made the first steps short (α ≈ 0.5) and set the iteration tail.
        z0 = mask * jnp.sqrt(_mean_compl(s0, mask, mask) / s0)
        return x0, y0, s0, z0, rho_c, delta_c

    if warm is None:
        x0, y0, s0, z0, rho0, delta0 = cold_start()
    else:
        # Interior push of a previous solution: slacks and duals at least `margin` from 0.
        xw, yw, zc, zb = kkt.warm_point(warm, dtype)
        r_warm = kkt.residuals(d0, xw, yw, zc, zb)
        # A warm point that already meets the tolerance is returned as is (0 iterations).
        usable = kkt.warm_usable(warm)
        raw_ok = kkt.converged(r_warm, tol, rtol) & usable
        zg0 = kkt.group_duals(d0, zc, zb)
        if elim:
            # w of x_w: the free (non-pivot) coordinates; duals regrouped for the [C; I] rows
            w = (xw - el.x_p)[el.perm][me0:]
            zl, zu, zlb, zub = kkt.split(zg0, mi0, n0)
            zg1 = jnp.concatenate([zl, zlb, zu, zub, jnp.zeros(2 * n, dtype)])
            x1, y1 = w, jnp.zeros((0,), dtype)
        else:
            zg1, x1, y1 = zg0, xw, yw
        xw0, yw0 = x1 / sc.D, y1 * sc.c / sc.E_eq
        zg = g_z * zg1
        # 1e-4 in float64: with the balanced cold start, a 1e-3 push left a warm start (1e-4
        # relative change of q, b) no faster than a cold one (tests/test_qp_transforms.py)
        margin = jnp.asarray(1e-4 if np.dtype(dtype) == np.float64 else 1e-2, dtype)
        push = jnp.where(raw_ok, floor, margin)
        warm_init = (xw0, yw0, jnp.where(mask > 0, jnp.maximum(c_of(xw0), push), 1.0),
                     mask * jnp.maximum(zg, jnp.where(raw_ok, 0.0, margin)),
                     jnp.maximum(jnp.asarray(prm.rho_min, dtype), rho_c * 1e-2),
                     jnp.maximum(jnp.asarray(prm.delta_min, dtype), delta_c * 1e-2))
        # An absurd warm point (kkt.warm_plausible), or one marked unusable (kkt.warm_usable), is dropped
        # for the cold start; under vmap both
        # branches run, so warm-started lanes pay the cold start's one factorization.
        x0, y0, s0, z0, rho0, delta0 = jax.lax.cond(
            usable & (raw_ok | kkt.warm_plausible(d0, r_warm)), lambda: warm_init, cold_start)

    pr0 = prods(x0, y0, z0)
    r0 = contract(x0, y0, z0, pr0)
    conv0 = kkt.converged(r0, tol, rtol)
    status0 = jnp.select([~ok_inputs, impossible, conv0],
                         [Status.NUMERICAL_ERROR, Status.PRIMAL_INFEASIBLE, Status.SOLVED], Status.MAX_ITER)
    state = IPState(
        x=x0, y=y0, s=s0, z=z0, rho=rho0, delta=delta0, delta_floor=jnp.asarray(prm.delta_min, dtype),
        primal=r0.primal, stalls=jnp.zeros((), jnp.int32), stall_floor=jnp.asarray(prm.delta_stall, dtype),
        k=jnp.zeros((), jnp.int32),
        status=status0.astype(jnp.int32), done=(~ok_inputs) | impossible | conv0, pr=pr0,
    )

    def cond(st):
        return ~st.done & (st.k < cfg.max_iter)

    def body(st):
        # residuals of the iterate from the products carried over from the previous check
        zl, zu, zlb, zub = kkt.split(st.z, mi_it, n)
        r_d = st.pr.Px + d.q + st.pr.ATy + st.pr.CTz + zub - zlb
        r_eq = st.pr.Ax - d.b
        r_c = mask * (kkt.J_apply(st.x, st.pr.Cx) - h - st.s)
        z_safe = jnp.where(mask > 0, st.z, 1.0)
        w = mask / (st.s / z_safe + st.delta)
        F = factor(st.rho, st.delta, w)
        mu = _mean_compl(st.s, st.z, mask, n_bounds)
        sz_cur = jnp.concatenate([st.s, st.z])

        # Mehrotra predictor (affine scaling, σ = 0) ...
        sz = mask * st.s * st.z
        dxa, dya, dsa, dza = direction(F, st, r_d, r_eq, r_c, w, -sz, prm.refine_predictor)
        alpha_a = _max_step(sz_cur, jnp.concatenate([dsa, dza]))
        mu_a = _mean_compl(st.s + alpha_a * dsa, st.z + alpha_a * dza, mask, n_bounds)
        sigma = jnp.clip((mu_a / jnp.maximum(mu, floor)) ** 3, 0.0, 1.0)
        # ... and corrector, reusing the factor.
        r_sz = mask * (sigma * mu - st.s * st.z - dsa * dza)
        dx, dy, ds, dz = direction(F, st, r_d, r_eq, r_c, w, r_sz, prm.refine)
        # fraction to the boundary τ = max(0.99, 1 − μ) (LIPSOL): the fixed 0.99 caps every
        # residual's reduction at 100× per step, which dominated warm starts and the last steps
        tau = jnp.maximum(0.99, 1.0 - mu)
        # One step length for all of (x, y, s, z): separate primal/dual lengths (PIQP, LP codes)
        # cut the WBC tail a little more but stalled a degenerate flight-phase hierarchy level.
        alpha = jnp.minimum(1.0, tau * _max_step(sz_cur, jnp.concatenate([ds, dz])))

        x = st.x + alpha * dx
        y = st.y + alpha * dy
        s = jnp.where(mask > 0, jnp.maximum(st.s + alpha * ds, floor), 1.0)
        z = mask * jnp.maximum(st.z + alpha * dz, floor)
        rho = jnp.maximum(prm.rho_min, (1.0 - alpha) * st.rho)
        delta = jnp.maximum(st.delta_floor, (1.0 - alpha) * st.delta)

        pr = prods(x, y, z)
        s = consistent_slacks(s, kkt.J_apply(x, pr.Cx) - h)
        finite = jnp.all(jnp.isfinite(jnp.concatenate([x, y, s, z])))
        r = contract(x, y, z, pr)
        conv = kkt.converged(r, tol, rtol)
        pinf, dinf = certificates(x, y, z, st)
        pinf &= ~(r.primal <= tol + rtol * r.primal_scale)
        dinf &= ~(r.dual <= tol + rtol * r.dual_scale)
        k = st.k + 1
        # Stall of the primal residual with δ already at its floor: the duals cannot grow fast enough
        # (DELTA_STALL_F64), or full steps shrink it only linearly (SLOW_RATE). After STALL_STEPS such
        # iterations in a row, drop the floor to DELTA_STALL_F64 and take it at once. A no-op in float32;
        # on the WBC cascade (128 benchmark states, cascade_bits.py) no iterate changes.
        stuck = (r.primal > tol + rtol * r.primal_scale) & (r.primal > STUCK_RATE * st.primal)
        slow = ~conv & (alpha >= SLOW_ALPHA) & (r.primal > SLOW_RATE * st.primal)
        stalling = (stuck | slow) & (st.delta <= st.delta_floor) & (st.delta_floor > st.stall_floor)
        stalls = jnp.where(stalling, st.stalls + 1, 0)
        lower = stalls >= STALL_STEPS
        delta_floor = jnp.where(lower, st.stall_floor, st.delta_floor)
        delta = jnp.where(lower, delta_floor, delta)
        stalls = jnp.where(lower, 0, stalls)
        # A non-finite step from a factor at a lowered floor (rank-deficient A: AᵀA/δ lost P) is not
        # the end: the lane goes back to the last finite iterate and δ_min, and a later stall lowers the
        # floor only to STALL_BACKOFF× the one that failed (never again once that reaches δ_min).
        lowered = st.delta_floor < prm.delta_min
        retreat = ~finite & lowered
        failed = ~finite & ~retreat
        conv, pinf, dinf = conv & finite, pinf & finite, dinf & finite
        status = jnp.select(
            [failed, conv, pinf, dinf],
            [Status.NUMERICAL_ERROR, Status.SOLVED, Status.PRIMAL_INFEASIBLE, Status.DUAL_INFEASIBLE],
            Status.MAX_ITER,
        ).astype(jnp.int32)
        done = failed | conv | pinf | dinf
        new = IPState(x=x, y=y, s=s, z=z, rho=rho, delta=delta, delta_floor=delta_floor, primal=r.primal,
                      stalls=stalls, stall_floor=st.stall_floor, k=k, status=status, done=done, pr=pr)
        # A non-finite step is rejected: keep the last finite iterate (but count and flag it).
        keep = jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), new, st)
        delta_min = jnp.asarray(prm.delta_min, st.delta.dtype)
        back = keep.replace(delta_floor=delta_min, delta=jnp.maximum(st.delta, delta_min), stalls=jnp.zeros_like(stalls),
                            stall_floor=jnp.minimum(STALL_BACKOFF * st.delta_floor, delta_min))
        keep = jax.tree_util.tree_map(lambda a, b: jnp.where(retreat, a, b), back, keep)
        return keep.replace(k=k, status=status, done=done)

    st = batching.while_loop(cond, body, state, keep=cfg.compaction)
    x, y, z = lift(st.x, st.y, st.z)
    x = jnp.where(ok_inputs, x, 0.0)
    # the reported residuals reuse the last iterate's products (elementwise unscaled) unless lifted
    pr = None if elim else jax.tree_util.tree_map(lambda v: jnp.where(ok_inputs, v, 0.0), unscaled(st.pr))
    sol = kkt.solution_from(d0, x, y, z, st.status, st.k, pr)
    s = jnp.where(bnd0.mask > 0, to_groups0(st.s / g_s), 1.0)
    return sol, s, z
