"""Concrete (eager) calls of solve_qp run one cached program, and a process near its memory-map cap frees
compiled programs instead of aborting (wbqp_jax/_eager.py, wbqp_jax/compile_cache.py)."""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wbqp_jax import compile_cache
from wbqp_jax.qp import solve as solve_mod
from wbqp_jax.qp.problem import QP, Status
from wbqp_jax.qp.solve import solve_qp

linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/maps")


def _qp(n: int, seed: int) -> QP:
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((n, n))
    return QP(P=M @ M.T + np.eye(n), q=rng.standard_normal(n), A=np.ones((1, n)), b=np.ones(1),
              lb=-np.ones(n), ub=np.ones(n))


def _maps() -> int:
    return compile_cache.map_usage()[0]


@linux
def test_repeated_concrete_solves_compile_once():
    """Op by op, the solver's while_loop compiled on every call (0.8 s and ~200 memory maps a call)."""
    first = solve_qp(_qp(5, 0))
    size, maps = solve_mod._program._cache_size(), _maps()
    for seed in (1, 2, 3):
        sol = solve_qp(_qp(5, seed))
        assert int(sol.status) == Status.SOLVED
    assert solve_mod._program._cache_size() == size
    assert _maps() - maps < 50
    np.testing.assert_allclose(solve_qp(_qp(5, 0)).x, first.x, rtol=0, atol=0)


@linux
def test_eager_vmap_and_grad_do_not_recompile():
    qps = [_qp(4, s) for s in range(3)]
    batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *qps)
    loss = lambda q, p: solve_qp(p.replace(q=q)).x.sum()  # noqa: E731

    def once():
        jax.block_until_ready((jax.vmap(solve_qp)(batch), jax.grad(loss)(jnp.asarray(qps[0].q), qps[0])))

    once()
    maps = _maps()
    once()
    once()
    assert _maps() - maps < 50
    x = jax.vmap(solve_qp)(batch).x
    for i, p in enumerate(qps):
        np.testing.assert_allclose(x[i], solve_qp(p).x, atol=1e-9)


def _near_cap(monkeypatch):
    monkeypatch.setattr(compile_cache, "map_usage", lambda: (60_000, 65_530))
    monkeypatch.setattr(compile_cache, "_warned", set())
    monkeypatch.setattr(compile_cache, "_last_check", [0.0])


def test_concrete_solve_near_the_map_cap_frees_programs(monkeypatch):
    _near_cap(monkeypatch)
    with pytest.warns(RuntimeWarning, match="freed JAX's compiled programs"):
        sol = solve_qp(_qp(7, 0))  # a new shape: compiles, then frees
    assert int(sol.status) == Status.SOLVED
    assert solve_mod._program._cache_size() == 0
    assert compile_cache.relieve_maps()  # again, silently (one warning per process)


def test_traced_solve_near_the_map_cap_frees_programs(monkeypatch):
    """A caller's jit over many shapes frees compiled programs mid-trace; its own program still compiles
    and solves, and earlier programs recompile when called again."""
    qp = _qp(6, 0)
    before = solve_qp(qp)  # a concrete call caches a program of ours
    assert solve_mod._program._cache_size() > 0
    _near_cap(monkeypatch)
    jitted = jax.jit(solve_qp)
    with pytest.warns(RuntimeWarning, match="freed JAX's compiled programs"):
        sol = jitted(qp)
    assert solve_mod._program._cache_size() == 0  # freed during the trace
    assert int(sol.status) == Status.SOLVED
    np.testing.assert_allclose(sol.x, before.x, atol=1e-9)
    np.testing.assert_allclose(solve_qp(qp).x, before.x, atol=1e-9)  # recompiles
    # JAX does not cache a program whose trace saw the clear: the next call traces it once more, then caches
    np.testing.assert_allclose(jitted(qp).x, before.x, atol=1e-9)
    jitted(qp)
    assert jitted._cache_size() == 1


def test_traced_checks_are_throttled(monkeypatch):
    _near_cap(monkeypatch)
    with pytest.warns(RuntimeWarning):
        assert compile_cache.relieve_maps(every=60.0)
    assert not compile_cache.relieve_maps(every=60.0)  # read again only after a minute
    assert compile_cache.relieve_maps()  # concrete calls always read


def test_far_from_the_cap_nothing_is_freed(monkeypatch):
    monkeypatch.setattr(compile_cache, "map_usage", lambda: (1_000, 65_530))
    solve_qp(_qp(3, 0))
    assert not compile_cache.relieve_maps()
    assert solve_mod._program._cache_size() > 0


def test_map_usage_reads_this_process():
    usage = compile_cache.map_usage()
    if not sys.platform.startswith("linux"):
        assert usage is None
        return
    used, cap = usage
    assert 0 < used < cap


def test_unhashable_static_arguments_are_detected():
    """solve_hierarchy runs inline when its stack cannot key a compiled program (a spec holding an array)."""
    from wbqp_jax import _eager

    assert _eager.hashable(("com",), None)
    assert not _eager.hashable((np.ones(2),), None)
    assert _eager.concrete({"a": np.ones(2), "b": jnp.zeros(1), "c": 1.0})
    assert not _eager.concrete({"a": object()})
    assert not jax.jit(lambda x: jnp.asarray(_eager.concrete(x)))(jnp.ones(2))  # traced


def test_committed_and_uncommitted_inputs_share_one_program():
    """jit compiles separately for committed arrays (a compiled program's outputs) and uncommitted ones
    (NumPy): a loop feeding a solve's outputs back compiled each program twice (+1.7 s, ~400 maps)."""
    qp = _qp(9, 2)
    before = solve_qp(qp)  # NumPy: uncommitted
    size = solve_mod._program._cache_size()
    committed = jax.device_put(qp, jax.devices()[0])
    assert all(v.committed for v in jax.tree_util.tree_leaves(committed))
    sol = solve_qp(committed)
    solve_qp(jax.tree_util.tree_map(jnp.asarray, qp))
    assert solve_mod._program._cache_size() == size
    np.testing.assert_array_equal(sol.x, before.x)
    warm = solve_qp(qp, warm_start=before)  # a new program (the warm start's structure), compiled once
    solve_qp(committed, warm_start=warm)
    assert solve_mod._program._cache_size() == size + 1
