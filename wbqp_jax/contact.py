"""Contact model of the level QP: friction pyramid `V`, point-to-support wrench maps `X_ij`, on/off masks.

Frames (docs/architecture.md): everything is world-aligned. A support i has its origin `o_i` at
the support body's frame origin; its contact points `p_ij` (j = 1..N_P) are world positions.

- Point force at `p_ij`: `f_ij = V λ_ij`, `λ_ij ≥ 0` (N_F,), exerted by the ground on the robot.
- Support wrench: `F_si = Σ_j X_ij f_ij` with `X_ij = [[p_ij − o_i]_×; I_3]` (6 × 3), i.e. the
  wrench `[moment about o_i; force]`.
- `V` (3 × N_F): unit edges `v_k = normalize(n + μ (cos θ_k t1 + sin θ_k t2))`,
  `θ_k = 2π k / N_F + π / N_F`. The polygon through the edge tips is inscribed in the friction
  circle of radius μ, so `V λ` is an inner (conservative) approximation of the Coulomb cone
  `‖f_t‖ ≤ μ f_n`; for N_F = 4 the edges are the diagonals of the square pyramid aligned with
  (t1, t2), so the tangential force in each tangent direction stays within `μ/√2` of `f_n`.
- Supports switch on and off as traced data of fixed shape: `active` (N_S,) holds 1.0 / 0.0 and an
  inactive support keeps its λ columns with the upper bound 0 (`lambda_upper_bound`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def tangent_basis(normal: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Orthonormal (t1, t2) with (t1, t2, n) right-handed, continuous around n = e_z (t1 = e_x then).

    t1 is e_x projected onto the plane ⟂ n (e_y if n is nearly parallel to e_x).
    """
    n = normal / jnp.linalg.norm(normal)
    ex = jnp.array([1.0, 0.0, 0.0], dtype=n.dtype)
    ey = jnp.array([0.0, 1.0, 0.0], dtype=n.dtype)
    a = jnp.where(jnp.abs(n[0]) < 0.9, ex, ey)
    t1 = a - jnp.dot(a, n) * n
    t1 = t1 / jnp.linalg.norm(t1)
    t2 = jnp.cross(n, t1)
    return t1, t2


def friction_pyramid(mu, n_faces: int, normal=None, dtype=None) -> jax.Array:
    """V (3, N_F): unit edge directions of the linearized friction cone (module docstring).

    `mu` may be traced (a scalar); `n_faces` (N_F ≥ 3) is static; `normal` defaults to world +z.
    """
    n_faces = int(n_faces)
    if n_faces < 3:
        raise ValueError(f"a friction pyramid needs n_faces >= 3, got {n_faces}")
    dtype = dtype or jnp.result_type(float)
    mu = jnp.asarray(mu, dtype=dtype)
    n = jnp.array([0.0, 0.0, 1.0], dtype=dtype) if normal is None else jnp.asarray(normal, dtype=dtype)
    n = n / jnp.linalg.norm(n)
    t1, t2 = tangent_basis(n)
    theta = 2.0 * jnp.pi * jnp.arange(n_faces, dtype=dtype) / n_faces + jnp.pi / n_faces
    edges = n[:, None] + mu * (jnp.cos(theta)[None, :] * t1[:, None] + jnp.sin(theta)[None, :] * t2[:, None])
    return edges / jnp.linalg.norm(edges, axis=0, keepdims=True)


def skew(r: jax.Array) -> jax.Array:
    """[r]_× with [r]_× f = r × f; batched over leading axes."""
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    zero = jnp.zeros_like(x)
    return jnp.stack(
        [
            jnp.stack([zero, -z, y], axis=-1),
            jnp.stack([z, zero, -x], axis=-1),
            jnp.stack([-y, x, zero], axis=-1),
        ],
        axis=-2,
    )


def wrench_maps(p: jax.Array, o: jax.Array) -> jax.Array:
    """X (N_S, N_P, 6, 3): point force f at p_ij ↦ wrench [(p_ij − o_i) × f; f] about o_i.

    p: (N_S, N_P, 3) contact points (world); o: (N_S, 3) support origins (world).
    """
    r = p - o[:, None, :]
    eye = jnp.broadcast_to(jnp.eye(3, dtype=p.dtype), r.shape[:-1] + (3, 3))
    return jnp.concatenate([skew(r), eye], axis=-2)


def support_wrenches(X: jax.Array, V: jax.Array, lam: jax.Array) -> jax.Array:
    """F_s (N_S, 6) = Σ_j X_ij V λ_ij for λ of shape (N_S, N_P, N_F) or flat (N_S·N_P·N_F,)."""
    n_s, n_p = X.shape[:2]
    lam = lam.reshape(n_s, n_p, V.shape[-1])
    f = jnp.einsum("ak,ijk->ija", V, lam)
    return jnp.einsum("ijab,ijb->ia", X, f)


def contact_map(X: jax.Array, V: jax.Array) -> jax.Array:
    """The wrench rows' matrix W (6 N_S, N_S N_P N_F): vec(F_s) = W λ, block-diagonal over supports.

    Support i occupies rows 6i..6i+5 and columns i·N_P·N_F .. (i+1)·N_P·N_F − 1 (DESIGN.md §1 order).
    """
    n_s, n_p = X.shape[:2]
    n_f = V.shape[-1]
    XV = jnp.einsum("ijab,bk->iajk", X, V).reshape(n_s, 6, n_p * n_f)  # per support (6, N_P N_F)
    eye = jnp.eye(n_s, dtype=X.dtype)
    W = eye[:, None, :, None] * XV[:, :, None, :]  # (N_S, 6, N_S, N_P N_F)
    return W.reshape(6 * n_s, n_s * n_p * n_f)


def lambda_upper_bound(active: jax.Array, n_points: int, n_faces: int) -> jax.Array:
    """Upper bounds on λ (N_S·N_P·N_F,): +inf for an active support, 0 for an inactive one."""
    active = jnp.asarray(active)
    ub = jnp.where(active > 0.5, jnp.inf, 0.0)
    return jnp.repeat(ub, int(n_points) * int(n_faces))
