"""jit / vmap / no-retrace / warm start for the interior point."""

import jax
import jax.numpy as jnp
import numpy as np

from _qp_fixtures import TRACES, counted_solver, planted, stack, wbc_level
from wbqp_jax import QP, Status
from wbqp_jax.qp import InteriorPoint, solve_qp

solve = counted_solver("ipm", solver=InteriorPoint())


def test_no_retrace_when_only_data_change():
    rng = np.random.default_rng(31)
    qps = [planted(rng, 8, 2, 3)[0] for _ in range(3)]
    before = TRACES["ipm"]
    for qp in qps:
        assert int(solve(jax.tree_util.tree_map(jnp.asarray, qp)).status) == Status.SOLVED
    assert TRACES["ipm"] - before == 1
    # same shapes, new values, also as NumPy input: still no retrace
    solve(jax.tree_util.tree_map(jnp.asarray, qps[0].replace(q=qps[0].q + 1.0)))
    assert TRACES["ipm"] - before == 1
    # a new shape is a new program
    solve(jax.tree_util.tree_map(jnp.asarray, planted(rng, 9, 2, 3)[0]))
    assert TRACES["ipm"] - before == 2


def test_vmap_matches_loop_and_freezes_converged_lanes():
    rng = np.random.default_rng(32)
    # well-conditioned problems (x determined to ~1e-12), so batched vs unbatched rounding cannot matter
    qps = [planted(rng, 20, 5, 8)[0] for _ in range(4)]
    qps[1] = qps[1].replace(q=qps[1].q * 30.0)  # a harder lane: more iterations than the others
    batched = jax.jit(jax.vmap(solve_qp))(jax.tree_util.tree_map(jnp.asarray, stack(qps)))
    iters = []
    for i, qp in enumerate(qps):
        single = solve(jax.tree_util.tree_map(jnp.asarray, qp))
        # a lane that converged early must return exactly its own unbatched result: it was frozen
        np.testing.assert_allclose(batched.x[i], single.x, rtol=0, atol=1e-9)
        assert int(batched.iterations[i]) == int(single.iterations)
        iters.append(int(single.iterations))
    assert np.all(np.asarray(batched.status) == Status.SOLVED)
    assert len(set(iters)) > 1  # lanes did stop at different iterations


def test_warm_start_cuts_iterations():
    rng = np.random.default_rng(33)
    for form in ("full", "reduced"):
        qp = wbc_level(rng, form)
        sol = solve(qp)
        pert = qp.replace(q=qp.q * (1 + 1e-4 * rng.standard_normal(qp.q.shape)),
                          b=qp.b * (1 + 1e-4 * rng.standard_normal(qp.b.shape)))
        cold = solve(pert)
        warm = solve(pert, sol)
        assert int(cold.status) == Status.SOLVED and int(warm.status) == Status.SOLVED
        assert int(warm.iterations) < int(cold.iterations), (form, int(warm.iterations), int(cold.iterations))
        np.testing.assert_allclose(warm.x, cold.x, atol=1e-5 * max(1.0, np.abs(np.asarray(cold.x)).max()))
    # warm start from the exact solution of the same problem: no step needed
    same = solve(qp, sol)
    assert int(same.iterations) <= 1 and int(same.status) == Status.SOLVED


def test_non_finite_warm_starts_are_ignored_entrywise():
    """±inf and NaN entries of a warm start count as 0 for both solvers (±inf became ±max float, whose
    first products overflowed: NUMERICAL_ERROR on a solvable problem), also where a float64 warm start
    overflows in its cast to a float32 problem."""
    from wbqp_jax.qp import ADMM

    qp, _ = planted(np.random.default_rng(3), 6, 2, 3)
    for cfg in (InteriorPoint(), ADMM()):
        f = jax.jit(lambda p, w, cfg=cfg: solve_qp(p, cfg, warm_start=w))
        cold = jax.jit(lambda p, cfg=cfg: solve_qp(p, cfg))(qp)
        for v in (np.inf, -np.inf, np.nan):
            bad = jax.tree_util.tree_map(lambda a: jnp.full_like(a, v), cold)
            warm = f(qp, cold.replace(x=bad.x, y=bad.y, z=bad.z, z_box=bad.z_box))
            assert int(warm.status) == Status.SOLVED, (cfg, v, int(warm.status))
            np.testing.assert_allclose(warm.x, cold.x, atol=1e-6)
        qp32 = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), qp)
        cold32 = solve_qp(qp32, cfg)
        warm = solve_qp(qp32, cfg, warm_start=cold.replace(x=jnp.full_like(cold.x, 1e300)))
        assert int(warm.status) == Status.SOLVED, (cfg, int(warm.status))
        np.testing.assert_allclose(warm.x, cold32.x, atol=3e-3)


def test_warm_start_marked_numerical_error_starts_cold():
    """A lane whose warm start has status NUMERICAL_ERROR starts cold (`kkt.warm_usable`): the same
    iterations as no warm start, while the same point marked SOLVED is used; under vmap each lane
    decides for itself."""
    from wbqp_jax.qp import ADMM

    qp, _ = planted(np.random.default_rng(4), 6, 2, 3)
    for cfg in (InteriorPoint(), ADMM()):
        cold = jax.jit(lambda p, cfg=cfg: solve_qp(p, cfg))(qp)
        f = jax.jit(jax.vmap(lambda p, w, cfg=cfg: solve_qp(p, cfg, warm_start=w), in_axes=(None, 0)))
        status = jnp.asarray([Status.SOLVED, Status.NUMERICAL_ERROR, Status.MAX_ITER], jnp.int32)
        warm = f(qp, jax.vmap(lambda st: cold.replace(status=st))(status))
        its = np.asarray(warm.iterations)
        assert np.all(np.asarray(warm.status) == Status.SOLVED), (cfg, warm.status)
        assert its[1] == int(cold.iterations) and its[0] == its[2] < its[1], (cfg, its, int(cold.iterations))
        np.testing.assert_allclose(warm.x[1], cold.x, atol=1e-9)


def test_absurd_finite_warm_starts_fall_back_to_the_cold_start():
    """A finite warm start far from any solution (|x|, |y|, |z| from 1e6 to 1e30) kept the iterates at
    a magnitude whose round-off exceeds the tolerance: MAX_ITER (float32 1e15: NUMERICAL_ERROR with
    the warm x returned) on problems solved cold in 5 steps. `kkt.warm_plausible` drops it; under vmap
    a lane's fallback leaves its neighbour's good warm start in use."""
    from wbqp_jax.qp import ADMM

    qp64, _ = planted(np.random.default_rng(35), 6, 2, 3)
    for dtype, atol in ((jnp.float64, 1e-6), (jnp.float32, 3e-3)):
        qp = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), qp64)
        for cfg in (InteriorPoint(), ADMM()):
            f = jax.jit(jax.vmap(lambda p, w, cfg=cfg: solve_qp(p, cfg, warm_start=w), in_axes=(None, 0)))
            cold = jax.jit(lambda p, cfg=cfg: solve_qp(p, cfg))(qp)
            scales = jnp.asarray([0.0, 1e6, 1e12, 1e30], dtype)
            warm = jax.vmap(lambda c: cold.replace(x=cold.x + c, y=cold.y + c, z=cold.z + c,
                                                   z_box=cold.z_box + c))(scales)
            out = f(qp, warm)
            assert np.all(np.asarray(out.status) == Status.SOLVED), (dtype, cfg, out.status)
            np.testing.assert_allclose(out.x, np.broadcast_to(cold.x, out.x.shape), atol=atol)
            # lane 0 starts at its own solution: no step needed, the fallback of the others aside
            assert int(out.iterations[0]) < int(cold.iterations), (dtype, cfg, out.iterations)


def test_warm_start_shape_is_validated():
    qp, _ = planted(np.random.default_rng(34), 5, 1, 2)
    sol = solve_qp(qp)
    other, _ = planted(np.random.default_rng(34), 6, 1, 2)
    try:
        solve_qp(other, warm_start=sol)
    except ValueError as e:
        assert "warm_start.x" in str(e)
    else:
        raise AssertionError("mismatched warm start accepted")


def test_grad_under_jit_of_vmap_traced_nan_is_status():
    # NaN inside a traced batch: NUMERICAL_ERROR for that lane only, finite x everywhere
    P = np.eye(2)
    good = QP(P=P, q=np.array([1.0, -1.0]), lb=-np.ones(2), ub=np.ones(2))
    bad = good.replace(q=np.array([np.nan, 1.0]))
    sols = jax.jit(jax.vmap(solve_qp))(jax.tree_util.tree_map(jnp.asarray, stack([good, bad])))
    assert list(np.asarray(sols.status)) == [Status.SOLVED, Status.NUMERICAL_ERROR]
    assert np.all(np.isfinite(np.asarray(sols.x)))
    # under jit (traced, no concrete check) a NaN also becomes a status, not an exception
    s = jax.jit(solve_qp)(jax.tree_util.tree_map(jnp.asarray, bad))
    assert int(s.status) == Status.NUMERICAL_ERROR
