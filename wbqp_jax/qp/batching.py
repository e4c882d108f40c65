"""`while_loop`: `lax.while_loop` that, under `vmap`, finishes its last lanes in a smaller batch.

A vmapped `lax.while_loop` runs its body on every lane until the slowest lane stops; finished lanes are
carried along by a select. On the WBC cascade in float32 the iteration counts of one level have a median
of 7–9 and a tail to the cap of 20 (2–3 % of the lanes), so most of a batched solve is spent on lanes that
are already done. Under `vmap` this loop runs the whole batch only while more than a fraction `keep` of
the lanes are unfinished; then it gathers the unfinished lanes (padded with finished ones, which stay
unchanged) into a batch of that fixed size, continues there, recursively, and scatters them back. Each
lane runs the same iterations as in the plain loop. The sub-batch is a separately compiled program, so
its round-off can differ in the last bits: on the float32 WBC cascade 4 of 512 lanes moved by ≤ 2.3e-4
N·m and one level took one iteration more, and float32 ADMM, whose adaptive ρ follows the residuals
closely, ended a few lanes at other iteration counts (benchmarks/RESULTS.md, "Compaction"). Shapes
stay static: the sub-batch size is `ceil(keep · batch)`; with fewer than `min_lanes` lanes in it, or
no fewer than the batch, the plain loop runs.

Without `vmap` it is `lax.while_loop`. Forward-mode derivatives (`jax.jvp` through the loop, used by
nested differentiation of the solvers) are those of the plain loop.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import lax
from jax.extend import core as jax_core

KEEP = 0.125
"""Default fraction of a batch below which the unfinished lanes continue in a batch of that size."""
MIN_LANES = 8
"""The smallest sub-batch: a batch whose compacted size would be smaller runs the plain vmapped loop."""


def while_loop(cond, body, init, *, keep: float = KEEP, min_lanes: int = MIN_LANES):
    """`lax.while_loop(cond, body, init)`, compacting unfinished lanes under `vmap` (module docstring).

    `keep` = 0 gives the plain loop under `vmap` as well. `cond` and `body` may close over traced values.
    """
    if not 0.0 <= keep < 1.0:
        raise ValueError(f"keep must be in [0, 1), got {keep}")
    if keep == 0.0:
        return lax.while_loop(cond, body, init)
    body_c, body_consts = _closure_convert(body, init)
    cond_c, cond_consts = _closure_convert(cond, init)
    loop = _compacting_loop(cond_c, body_c, float(keep), int(min_lanes))
    return loop(tuple(cond_consts), tuple(body_consts), init)


def _closure_convert(fun, example):
    """`fun(s)` as `fun_c(s, *consts)`, with every value it closes over (traced or not) in `consts`.

    (`jax.closure_convert` keeps batched tracers in the closure: it hoists only values that may carry a
    tangent, and a custom_vmap function must not close over a batched value.)
    """
    closed, out_shape = jax.make_jaxpr(fun, return_shape=True)(example)
    out_tree = jax.tree_util.tree_structure(out_shape)

    def fun_c(s, *consts):
        out = jax_core.jaxpr_as_fun(jax_core.ClosedJaxpr(closed.jaxpr, list(consts)))(*jax.tree_util.tree_leaves(s))
        return jax.tree_util.tree_unflatten(out_tree, out)

    return fun_c, closed.consts


def _compacting_loop(cond_c, body_c, keep, min_lanes):
    def plain(cc, bc, st):
        return lax.while_loop(lambda s: cond_c(s, *cc), lambda s: body_c(s, *bc), st)

    @jax.custom_jvp
    @jax.custom_batching.custom_vmap
    def loop(cc, bc, st):
        return plain(cc, bc, st)

    @loop.defjvp
    def loop_jvp(primals, tangents):
        # the plain loop's forward mode (custom_vmap has no derivative rule of its own)
        return jax.jvp(plain, primals, tangents)

    @loop.fun.def_vmap
    def loop_vmap(n, in_batched, cc, bc, st):
        cc_b, bc_b, st_b = in_batched
        st = jax.tree_util.tree_map(lambda a, b: a if b else jnp.broadcast_to(a, (n, *jnp.shape(a))), st, st_b)
        axes = lambda flags: jax.tree_util.tree_map(lambda b: 0 if b else None, flags)  # noqa: E731
        vcond = jax.vmap(lambda s, c: cond_c(s, *c), in_axes=(0, axes(cc_b)))
        vbody = jax.vmap(lambda s, c: body_c(s, *c), in_axes=(0, axes(bc_b)))

        def step(carry):  # one iteration of the lanes still running; the others keep their state
            s, run = carry
            new = vbody(s, bc)
            s = jax.tree_util.tree_map(lambda a, b: jnp.where(_lanes(run, a), a, b), new, s)
            return s, vcond(s, cc)

        all_batched = lambda tree: jax.tree_util.tree_map(lambda _: True, tree)  # noqa: E731
        carry = (st, vcond(st, cc))
        sub = math.ceil(keep * n)
        if sub < min_lanes or sub >= n:  # too small to gain, or no smaller (keep near 1 on few lanes)
            out, _ = lax.while_loop(lambda c: jnp.any(c[1]), step, carry)
            return out, all_batched(out)

        out, run = lax.while_loop(lambda c: jnp.sum(c[1]) > sub, step, carry)

        def finish(s):
            # the unfinished lanes first (a stable sort), padded with finished ones, which stay put
            idx = jnp.argsort(~run, stable=True)[:sub]
            take = lambda tree, flags: jax.tree_util.tree_map(  # noqa: E731
                lambda a, b: a[idx] if b else a, tree, flags)
            done = jax.vmap(loop, in_axes=(axes(cc_b), axes(bc_b), 0))(take(cc, cc_b), take(bc, bc_b),
                                                                         jax.tree_util.tree_map(lambda a: a[idx], s))
            return jax.tree_util.tree_map(lambda a, d: a.at[idx].set(d), s, done)

        out = lax.cond(jnp.any(run), finish, lambda s: s, out)
        return out, all_batched(out)

    return loop


def _lanes(run, a):
    """`run` (n,) broadcast against a batched leaf `a` (n, ...)."""
    return run.reshape(run.shape + (1,) * (a.ndim - 1))
