"""`wbqp_jax.qp.batching.while_loop`: under vmap the last unfinished lanes finish in a smaller batch.

Checked: lane by lane the same result as `lax.while_loop` (plain and nested vmap, batched and unbatched
closures, inside jit and scan, forward mode), the compacted program really gathers (a sort in its jaxpr),
and both solvers give the same solutions and iteration counts with compaction on and off.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from tests import _qp_fixtures as fx
from wbqp_jax.qp import ADMM, InteriorPoint, Status, batching, solve_qp


def _iterate(loop, a, lim, w):
    """Per lane: x ← a x + w/100 from 1 until x ≥ lim or 100 steps (uneven counts: 5 to 100)."""
    return loop(lambda s: (s[0] < lim) & (s[1] < 100), lambda s: (s[0] * a + 0.01 * w, s[1] + 1),
                (jnp.ones((), a.dtype), jnp.zeros((), jnp.int32)))


compacting = lambda a, lim, w: _iterate(batching.while_loop, a, lim, w)  # noqa: E731
plain = lambda a, lim, w: _iterate(lax.while_loop, a, lim, w)  # noqa: E731


@pytest.fixture(scope="module")
def rates():
    return jnp.asarray(1.0 + np.random.default_rng(0).exponential(0.1, 600))


def _same(r1, r2):
    """Equal counts; equal values up to the round-off of differently fused programs."""
    (x1, k1), (x2, k2) = r1, r2
    np.testing.assert_array_equal(np.asarray(k1), np.asarray(k2))
    np.testing.assert_allclose(np.asarray(x1), np.asarray(x2), rtol=1e-13)


def test_equals_the_plain_loop_lane_by_lane(rates):
    lim = jnp.asarray(10.0)
    got = jax.jit(jax.vmap(compacting, in_axes=(0, None, None)))(rates, lim, 1.0)
    want = jax.jit(jax.vmap(plain, in_axes=(0, None, None)))(rates, lim, 1.0)
    _same(got, want)
    counts = np.asarray(want[1])
    assert counts.min() < 10 and counts.max() == 100  # a long tail: what compaction is for
    # a batched closure value (the limit) with an unbatched rate, and a nested vmap
    lims = jnp.linspace(2.0, 50.0, rates.size)
    _same(jax.vmap(compacting, in_axes=(None, 0, None))(jnp.asarray(1.1), lims, 1.0),
          jax.vmap(plain, in_axes=(None, 0, None))(jnp.asarray(1.1), lims, 1.0))
    nested = jax.jit(jax.vmap(jax.vmap(compacting, in_axes=(0, None, None)), in_axes=(0, None, None)))
    _same(jax.tree_util.tree_map(lambda a: a.reshape(-1), nested(rates.reshape(6, 100), lim, 1.0)), want)
    # without vmap it is the plain loop
    _same(jax.jit(compacting)(rates[0], lim, 1.0), plain(rates[0], lim, 1.0))


def test_inside_scan_and_under_forward_mode(rates):
    def cascade(loop):
        def run(a):
            def level(total, lim):  # one loop per scan step, as the hierarchy's levels
                x, k = loop(a, lim, 1.0)
                return total + k, x

            total, xs = lax.scan(level, 0, jnp.array([5.0, 20.0]))
            return xs, total

        return run

    _same(jax.jit(jax.vmap(cascade(compacting)))(rates), jax.jit(jax.vmap(cascade(plain)))(rates))
    tangent = lambda loop: jax.vmap(  # noqa: E731
        lambda a: jax.jvp(lambda w: _iterate(loop, a, 10.0, w)[0], (1.0,), (1.0,)))(rates)
    np.testing.assert_allclose(tangent(batching.while_loop)[1], tangent(lax.while_loop)[1], rtol=1e-12)


def test_the_vmapped_program_gathers_and_small_batches_do_not(rates):
    def prims(n):
        jaxpr = jax.make_jaxpr(jax.vmap(compacting, in_axes=(0, None, None)))(rates[:n], 10.0, 1.0)
        return str(jaxpr)

    assert "sort" in prims(600)  # the unfinished lanes are picked by a stable sort
    assert "sort" not in prims(batching.MIN_LANES)
    assert "sort" in prims(57)  # a sub-batch of ceil(57 / 8) = 8 lanes
    assert "sort" not in prims(56)  # it would have 7 < MIN_LANES
    off = jax.vmap(lambda a: batching.while_loop(lambda s: s < a, lambda s: s + 1.0, 0.0, keep=0.0))
    assert "sort" not in str(jax.make_jaxpr(off)(rates))
    # keep near 1 on few lanes: 20 lanes compact to 19, whose sub-batch would be no smaller, so the plain
    # loop runs there (it used to recurse without end)
    near_one = jax.vmap(lambda a: _iterate(lambda c, b, i: batching.while_loop(c, b, i, keep=0.95), a, 10.0, 1.0))
    _same(near_one(rates[:20]), jax.vmap(plain, in_axes=(0, None, None))(rates[:20], 10.0, 1.0))
    with pytest.raises(ValueError, match=r"keep must be in \[0, 1\)"):
        batching.while_loop(lambda s: s < 1, lambda s: s + 1, 0, keep=1.0)


@pytest.mark.parametrize("solver", [InteriorPoint(tol=1e-8), ADMM(tol=1e-6)], ids=["ipm", "admm"])
def test_solvers_agree_with_and_without_compaction(solver):
    rng = np.random.default_rng(3)
    qps = [fx.wbc_level(rng, "reduced") for _ in range(96)]  # compacted to 12 lanes
    batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *qps)

    def solve(compaction):
        s = dataclasses.replace(solver, compaction=compaction)
        return jax.jit(jax.vmap(lambda qp: solve_qp(qp, s)))(batch)

    on, off = solve(0.125), solve(0.0)
    assert np.all(np.asarray(off.status) == Status.SOLVED)
    its = np.asarray(off.iterations)
    assert its.max() > np.median(its)  # uneven lanes, so the compacted path is taken
    np.testing.assert_array_equal(np.asarray(on.status), np.asarray(off.status))
    np.testing.assert_array_equal(np.asarray(on.iterations), its)
    for name in ("x", "y", "z", "z_box"):
        np.testing.assert_allclose(np.asarray(getattr(on, name)), np.asarray(getattr(off, name)), rtol=1e-9, atol=1e-9)


def test_gradients_through_a_compacted_batch():
    rng = np.random.default_rng(4)
    qps = [fx.wbc_level(rng, "reduced") for _ in range(72)]  # compacted to 9 lanes
    batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *qps)

    def grad_q(compaction):
        s = InteriorPoint(tol=1e-9, compaction=compaction)
        return jax.jit(jax.vmap(jax.grad(lambda qp: jnp.sum(solve_qp(qp, s).x ** 2))))(batch).q

    np.testing.assert_allclose(np.asarray(grad_q(0.125)), np.asarray(grad_q(0.0)), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("bad", [1.0, -0.1, "yes"])
def test_compaction_setting_is_checked(bad):
    for cls in (InteriorPoint, ADMM):
        with pytest.raises(ValueError, match="compaction"):
            cls(compaction=bad)


def test_partly_batched_problems_and_warm_starts():
    # only q batched (P, A, C shared: unbatched constants of the loop), then only the warm start
    qp = fx.wbc_level(np.random.default_rng(5), "reduced")
    qs = jnp.asarray(qp.q) + 0.5 * jax.random.normal(jax.random.key(0), (96, qp.q.shape[0]))
    starts = jax.jit(jax.vmap(lambda q: solve_qp(qp.replace(q=q))))(qs)
    for run in (lambda s: jax.vmap(lambda q: solve_qp(qp.replace(q=q), s))(qs),
                lambda s: jax.vmap(lambda w: solve_qp(qp, s, warm_start=w))(starts)):
        on, off = (jax.jit(run, static_argnums=0)(InteriorPoint(compaction=c)) for c in (0.125, 0.0))
        assert np.ptp(np.asarray(off.iterations)) > 0
        np.testing.assert_array_equal(np.asarray(on.iterations), np.asarray(off.iterations))
        np.testing.assert_allclose(np.asarray(on.x), np.asarray(off.x), rtol=1e-9, atol=1e-9)
