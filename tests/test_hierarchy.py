"""The strict-priority hierarchy on the embedded humanoid (MJX terms and the library's tasks)."""

from __future__ import annotations

import dataclasses
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _hierarchy_fixtures import humanoid_cascade_inputs, humanoid_cascade_setup, humanoid_cascade_state, reference_solve
from wbqp_jax.formulation import Layout, Pinning, Regularization, residuals
from wbqp_jax.hierarchy import (Formulation, Stack, cold_start, level_problem, level_variables, solve_hierarchy,
                                solve_weighted)
from wbqp_jax.qp.problem import Status
from wbqp_jax.qp.solvers import InteriorPoint

DOUBLE, LEFT_ONLY, FLIGHT = (1.0, 1.0), (1.0, 0.0), (0.0, 0.0)


class Cascade:
    """The 4-level stack with compiled inputs / solve functions shared by the tests of this module."""

    def __init__(self):
        self.robot, self.tasks, self.levels = humanoid_cascade_setup()
        self.stack = Stack(self.levels)
        self.qpos0, self.qvel0, self.offsets = humanoid_cascade_state(self.robot)
        robot, tasks = self.robot, self.tasks
        self.inputs = jax.jit(
            lambda qpos, qvel, active, offsets: humanoid_cascade_inputs(robot, tasks, qpos, qvel, active, offsets)
        )
        self.solve = jax.jit(lambda terms, tt, w: solve_hierarchy(self.stack, terms, tt, w))
        self.weighted = jax.jit(lambda terms, tt, w: solve_weighted(self.stack, terms, tt, weights=w))
        self.traces = 0

    def centroidal(self):
        from mujoco import mjx

        from wbqp_jax import dynamics as dyn

        m = self.robot.m
        d = dyn.forward_terms(m, mjx.make_data(m).replace(qpos=self.qpos0, qvel=self.qvel0))
        return dyn.centroidal(self.robot, m, d)

    def problem(self, active, offsets=None):
        return self.inputs(self.qpos0, self.qvel0, jnp.asarray(active), self.offsets if offsets is None else offsets)


@pytest.fixture(scope="module")
def cascade():
    return Cascade()


def _check_physical(c: Cascade, terms, s, active):
    L = Layout.from_terms(terms)
    dyn, wrench = residuals(L, terms, s)
    assert float(jnp.max(jnp.abs(dyn))) < 1e-8 and float(jnp.max(jnp.abs(wrench))) < 1e-8
    assert float(s.dynamics_residual) < 1e-8
    assert np.all(np.asarray(s.tau) >= np.asarray(terms.tau_min) - 1e-7)
    assert np.all(np.asarray(s.tau) <= np.asarray(terms.tau_max) + 1e-7)
    assert np.all(np.asarray(s.lam) >= -1e-7)
    for i, a in enumerate(active):
        if a == 0.0:
            assert np.all(np.asarray(s.lam[i]) == 0.0) and np.all(np.asarray(s.F_s[i]) == 0.0)


@pytest.mark.parametrize("active", [DOUBLE, LEFT_ONLY, FLIGHT], ids=["double", "single", "flight"])
def test_contact_states_solve_and_are_physical(cascade, active):
    terms, tt, w = cascade.problem(active)
    s = cascade.solve(terms, tt, w)
    assert np.all(np.asarray(s.status) == Status.SOLVED), s.status
    assert not np.any(np.asarray(s.fallback))
    _check_physical(cascade, terms, s, active)
    # every level's achieved acceleration stays within the band of what it achieved itself (rows of
    # weight 0, e.g. the swing foot in double support, are not pinned)
    for k in range(4):
        live = _row_weights(cascade.stack.levels[k], tt, w) > 0
        drift = jnp.abs(s.achieved[k] - s.pinned[k])[live]
        assert float(jnp.max(drift, initial=0.0)) <= cascade.stack.resolve(np.float64).pin_tol + 1e-8
    if active == DOUBLE:
        # standing: the feet carry the weight (54.6 kg) and the contact level is essentially met
        assert 0.9 * 54.6 * 9.81 < float(jnp.sum(s.F_s[:, 5])) < 1.5 * 54.6 * 9.81
        assert bool(s.met[0])
    if active == FLIGHT:
        # no support: the COM falls at g whatever the COM task asks (it cannot be met) ...
        cen = cascade.centroidal()
        com_acc = np.asarray(s.achieved[1][:3] + cen.dJ_com_qd)
        np.testing.assert_allclose(com_acc, [0.0, 0.0, -9.81], atol=1e-6)
        assert not bool(s.met[1])
        # ... and the centroidal angular momentum rate is zero (no external moment about the COM)
        np.testing.assert_allclose(np.asarray(s.achieved[1][3:] + cen.dA_qd[:3]), 0.0, atol=1e-6)


def test_strict_priority_vs_weighted_leak(cascade):
    """Perturbing levels 2 and 3 leaves levels 0 and 1 within the band; the weighted sum leaks."""
    terms, tt, w = cascade.problem(LEFT_ONLY)
    off2 = dict(cascade.offsets)
    off2["pelvis"] = off2["pelvis"] + jnp.asarray([3.0, -2.0, 1.0])
    off2["swing"] = off2["swing"] + jnp.asarray([1.0, 0.0, -1.0, 2.0, -1.0, 3.0])
    off2["posture"] = off2["posture"] + 5.0
    terms2, tt2, w2 = cascade.problem(LEFT_ONLY, off2)
    a, b = cascade.solve(terms, tt, w), cascade.solve(terms2, tt2, w2)
    assert np.all(np.asarray(a.status) == Status.SOLVED) and np.all(np.asarray(b.status) == Status.SOLVED)
    eps = cascade.stack.resolve(np.float64).pin_tol
    for k in (0, 1):
        np.testing.assert_allclose(a.pinned[k], b.pinned[k], atol=1e-9)  # higher levels never see the change
        live = _row_weights(cascade.stack.levels[k], tt, w) > 0
        assert float(jnp.max(jnp.abs(a.achieved[k] - b.achieved[k])[live])) <= 2 * eps + 1e-8
    assert float(jnp.max(jnp.abs(a.achieved[3] - b.achieved[3]))) > 1.0  # the perturbation did act

    wa, wb = cascade.weighted(terms, tt, w), cascade.weighted(terms2, tt2, w2)
    assert np.all(np.asarray(wa.status) == Status.SOLVED) and np.all(np.asarray(wb.status) == Status.SOLVED)
    leak = max(
        float(jnp.max(jnp.abs(wa.achieved[k] - wb.achieved[k])[_row_weights(cascade.stack.levels[k], tt, w) > 0]))
        for k in (0, 1)
    )
    assert leak > 100 * eps, leak


def test_levels_match_independent_solves(cascade):
    """Each level's achieved b*_k equals J_k qdd of the same level QP solved by Clarabel, and the final
    solution equals Clarabel's solution of the last level (unique thanks to the regularization)."""
    terms, tt, w = cascade.problem(LEFT_ONLY)
    s = cascade.solve(terms, tt, w)
    stack = cascade.stack
    for k in range(stack.n_levels):
        level = stack.levels[k]
        J = jnp.concatenate([tt[_name(t)].J for t in level])
        b = jnp.concatenate([tt[_name(t)].b for t in level])
        wk = jnp.concatenate([jnp.broadcast_to(w.get(_name(t), 1.0), tt[_name(t)].b.shape) for t in level])
        qp = level_problem(stack, terms, tt, k, s.pinned[:k], w)
        v = level_variables(stack, terms, jnp.asarray(reference_solve(qp, "clarabel", tol=1e-10)))
        ref = J @ v.qdd
        # the same optimal task cost and the same achieved image J_k qdd
        cost = lambda a: float(0.5 * jnp.sum(wk * (a - b) ** 2))  # noqa: E731
        np.testing.assert_allclose(cost(s.pinned[k]), cost(ref), rtol=1e-4, atol=1e-8)
        np.testing.assert_allclose(s.pinned[k], ref, atol=1e-4 * max(1.0, float(jnp.max(jnp.abs(ref)))))
    np.testing.assert_allclose(s.tau, v.tau, atol=1e-3, rtol=1e-4)
    np.testing.assert_allclose(s.qdd, v.qdd, atol=1e-4, rtol=1e-4)
    np.testing.assert_allclose(s.F_s, v.F_s, atol=1e-3, rtol=1e-4)


def _name(t):
    return t if isinstance(t, str) else t.name


def _row_weights(level, tt, w):
    return np.concatenate([np.broadcast_to(np.asarray(w.get(_name(t), 1.0)), tt[_name(t)].b.shape) for t in level])


def test_full_formulation_gives_same_answer(cascade):
    terms, tt, w = cascade.problem(DOUBLE)
    full = Stack(cascade.levels, formulation=Formulation.FULL)
    sf = jax.jit(lambda t, x, y: solve_hierarchy(full, t, x, y))(terms, tt, w)
    sr = cascade.solve(terms, tt, w)
    assert np.all(np.asarray(sf.status) == Status.SOLVED)
    np.testing.assert_allclose(sf.tau, sr.tau, atol=1e-3, rtol=1e-4)
    np.testing.assert_allclose(sf.qdd, sr.qdd, atol=1e-4, rtol=1e-4)
    for k in range(4):
        np.testing.assert_allclose(sf.achieved[k], sr.achieved[k], atol=1e-4)


def test_vmapped_mixed_contact_states(cascade):
    actives = jnp.asarray([DOUBLE, LEFT_ONLY, FLIGHT, (0.0, 1.0)])
    qpos = jnp.broadcast_to(cascade.qpos0, (4, cascade.qpos0.shape[0]))
    qvel = jnp.broadcast_to(cascade.qvel0, (4, cascade.qvel0.shape[0]))
    batched = jax.jit(jax.vmap(lambda q, v, a: cascade.solve(*humanoid_cascade_inputs(
        cascade.robot, cascade.tasks, q, v, a, cascade.offsets))))
    sb = batched(qpos, qvel, actives)
    assert sb.tau.shape == (4, 30) and sb.status.shape == (4, 4)
    for i in range(4):
        terms, tt, w = cascade.problem(tuple(np.asarray(actives[i])))
        s1 = cascade.solve(terms, tt, w)
        np.testing.assert_allclose(sb.tau[i], s1.tau, atol=1e-6)
        np.testing.assert_array_equal(sb.status[i], s1.status)
        lane = jax.tree_util.tree_map(lambda a: a[i], sb)
        _check_physical(cascade, terms, lane, tuple(np.asarray(actives[i])))


def _to_f32(tree):
    return jax.tree_util.tree_map(
        lambda a: a.astype(jnp.float32) if jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating) else a, tree)


def _solve_batch(stack, problems):
    return jax.jit(jax.vmap(lambda t, tt, w: solve_hierarchy(stack, t, tt, w)))(*problems)


def _tau_error(tau, ref):
    """Per state: max |τ − τ_ref| relative to 1 + max |τ_ref|."""
    tau, ref = np.asarray(tau, np.float64), np.asarray(ref)
    return np.max(np.abs(tau - ref), axis=1) / (1.0 + np.max(np.abs(ref), axis=1))


@pytest.fixture(scope="module")
def perturbed(cascade):
    """8 perturbed states (double, left, right, double support ×2) with random targets, and their float64
    solves with float64's defaults."""
    rng = np.random.default_rng(3)
    n = 8
    qpos = np.tile(np.asarray(cascade.qpos0), (n, 1))
    qpos[:, 7:] += 0.03 * rng.standard_normal((n, qpos.shape[1] - 7))
    qvel = 0.1 * rng.standard_normal((n, qpos.shape[1] - 1))
    actives = np.asarray([DOUBLE, LEFT_ONLY, (0.0, 1.0), DOUBLE] * 2)
    offsets = {k: 0.3 * rng.standard_normal((n,) + v.shape) for k, v in cascade.offsets.items()}
    problems = jax.jit(jax.vmap(cascade.inputs))(jnp.asarray(qpos), jnp.asarray(qvel), jnp.asarray(actives),
                                                  jax.tree_util.tree_map(jnp.asarray, offsets))
    return problems, jax.jit(jax.vmap(cascade.solve))(*problems)


def test_float32_cascade_solves_every_lane_near_float64(cascade, perturbed):
    """float32 defaults (`Stack.resolve`): on perturbed states in every contact mode all levels SOLVE in a
    few iterations (float64's regularization with the former 1e-5 factor boost, or the solver's generic
    δ floor, stalled the pinned levels at MAX_ITER), and the torques agree with float64's defaults to a
    few percent (the wider float32 pin band) and with a float64 solve of the same settings to float32
    rounding."""
    problems, s64 = perturbed
    same = dataclasses.replace(cascade.stack.resolve(np.float32), solver=cascade.stack.solver)
    s64_same = _solve_batch(same, problems)
    s32 = _solve_batch(cascade.stack, _to_f32(problems))
    assert s32.tau.dtype == jnp.float32
    assert np.all(np.asarray(s32.status) == Status.SOLVED), np.asarray(s32.status)
    assert not np.any(np.asarray(s32.fallback))
    assert int(np.max(np.asarray(s32.iterations))) <= 20, np.asarray(s32.iterations)
    assert np.all(np.asarray(s64.status) == Status.SOLVED) and np.all(np.asarray(s64_same.status) == Status.SOLVED)
    for ref, bound in ((s64_same.tau, 0.02), (s64.tau, 0.03)):
        err = _tau_error(s32.tau, ref)
        assert np.all(err <= bound), (bound, err)


def test_former_float32_regularization_moved_the_torques(cascade, perturbed):
    """Why the regularization is float64's in float32 too (docs/float32.md): it is in physical units, and
    the former float32 default (1e-3 / 1e-2) moved the torques by tens of percent against float64 (it
    made the float32 controller fall to 15 N·s pushes), against a few percent with the default now."""
    problems, s64 = perturbed
    R = Regularization
    wide = dataclasses.replace(cascade.stack, reg=R(1e-3, 1e-3, 1e-3), reg_final=R(1e-2, 1e-2, 1e-2))
    s_wide = _solve_batch(wide, _to_f32(problems))
    assert np.all(np.asarray(s_wide.status) == Status.SOLVED)
    err = _tau_error(s_wide.tau, s64.tau)
    assert np.median(err) > 0.1, err


def test_stack_defaults_resolve_per_dtype():
    st = Stack((("a",), ("b",)))
    s64, s32 = st.resolve(np.float64), st.resolve(np.float32)
    assert (s64.pin_tol, s32.pin_tol) == (1e-5, 1e-2)
    assert s64.reg == s32.reg == Regularization(1e-5, 1e-5, 1e-5)  # physical units: the same in both precisions
    assert s64.reg_final == s32.reg_final == Regularization(1e-4, 1e-4, 1e-4)
    assert s64.solver.delta_min is None and s32.solver.delta_min == 1e-5
    assert not s64.warm_start and not s32.warm_start  # off by default (Stack.resolve docstring)
    # the stack's levels refine the predictor like the corrector; the solver alone does not
    assert (s64.solver.refine_predictor, s32.solver.refine_predictor) == (0, 2)
    assert InteriorPoint().refine_predictor is None
    from wbqp_jax.qp.interior_point import _params
    assert (_params(InteriorPoint(), np.float32).refine_predictor, _params(InteriorPoint(), np.float32).refine) == (0, 2)
    explicit = Stack((("a",),), pin_tol=3e-3, solver=InteriorPoint(delta_min=1e-4)).resolve(np.float32)
    assert explicit.pin_tol == 3e-3 and explicit.solver.delta_min == 1e-4  # set fields are kept


def test_warm_started_levels_reach_the_cold_solution(cascade):
    """`Stack.warm_start=True` (levels 1.. start from the level above's solution; level 0 is solved cold
    outside the scan) ends where the default cold cascade does, and level 0 is the same solve."""
    terms, tt, w = cascade.problem(LEFT_ONLY)
    cold = cascade.solve(terms, tt, w)
    warm_stack = dataclasses.replace(cascade.stack, warm_start=True)
    warm = jax.jit(lambda terms, tt, w: solve_hierarchy(warm_stack, terms, tt, w))(terms, tt, w)
    assert np.all(np.asarray(warm.status) == Status.SOLVED), warm.status
    assert int(warm.iterations[0]) == int(cold.iterations[0])
    assert not np.array_equal(np.asarray(warm.iterations[1:]), np.asarray(cold.iterations[1:]))  # warm: another path
    np.testing.assert_allclose(warm.tau, cold.tau, atol=1e-3, rtol=1e-4)
    np.testing.assert_allclose(warm.qdd, cold.qdd, atol=1e-4, rtol=1e-4)
    _check_physical(cascade, terms, warm, LEFT_ONLY)


def test_warm_start_across_ticks(cascade):
    """`solve_hierarchy(warm_start=last.levels)`: the next tick (velocities and targets moved a little)
    starts every level from the last tick's level solutions. It ends where the cold cascade does; the
    unpinned level 0 takes fewer iterations (in float64 the lower levels need not: their 1e-5-wide pins
    move by more than their width between ticks, hierarchy module doc "Work reuse"); a re-solve of the
    same state needs almost none; `cold_start` marks every level cold, so its iterations are the cold
    cascade's."""
    rng = np.random.default_rng(11)
    active = jnp.asarray(DOUBLE)
    tick0 = cascade.inputs(cascade.qpos0, cascade.qvel0, active, cascade.offsets)
    qvel1 = cascade.qvel0 + 0.01 * rng.standard_normal(cascade.qvel0.shape)
    off1 = {k: v + 0.01 * rng.standard_normal(v.shape) for k, v in cascade.offsets.items()}
    tick1 = cascade.inputs(cascade.qpos0, qvel1, active, off1)
    warm_solve = jax.jit(lambda terms, tt, w, ws: solve_hierarchy(cascade.stack, terms, tt, w, warm_start=ws))
    last = cascade.solve(*tick0)
    assert last.levels.x.shape[0] == cascade.stack.n_levels
    assert np.all(np.asarray(last.levels.status) == np.asarray(last.status))
    cold = cascade.solve(*tick1)
    warm = warm_solve(*tick1, last.levels)
    assert np.all(np.asarray(warm.status) == Status.SOLVED), warm.status
    assert int(warm.iterations[0]) < int(cold.iterations[0]), (warm.iterations, cold.iterations)
    np.testing.assert_allclose(warm.tau, cold.tau, atol=1e-3, rtol=1e-4)
    np.testing.assert_allclose(warm.qdd, cold.qdd, atol=1e-4, rtol=1e-4)
    _check_physical(cascade, tick1[0], warm, DOUBLE)
    again = warm_solve(*tick1, warm.levels)
    assert np.all(np.asarray(again.iterations) <= 2), again.iterations
    marked = warm_solve(*tick1, cold_start(cascade.stack, *tick1))
    assert np.all(np.asarray(marked.iterations) == np.asarray(cold.iterations)), (marked.iterations, cold.iterations)
    np.testing.assert_allclose(marked.tau, cold.tau, atol=1e-6, rtol=1e-6)


def test_warm_start_across_ticks_is_validated(cascade):
    terms, tt, w = cascade.problem(DOUBLE)
    last = cascade.solve(terms, tt, w)
    with pytest.raises(TypeError, match="levels"):
        solve_hierarchy(cascade.stack, terms, tt, w, warm_start=last)
    three = jax.tree_util.tree_map(lambda a: a[:3], last.levels)
    with pytest.raises(ValueError, match=r"warm_start.x has shape \(3, "):
        solve_hierarchy(cascade.stack, terms, tt, w, warm_start=three)


def test_new_targets_do_not_retrace(cascade):
    count = {"n": 0}

    def f(terms, tt, w):
        count["n"] += 1
        return solve_hierarchy(cascade.stack, terms, tt, w)

    g = jax.jit(f)
    for scale in (1.0, 2.0, -1.0):
        off = {k: v * scale for k, v in cascade.offsets.items()}
        g(*cascade.problem(DOUBLE, off)).tau.block_until_ready()
    g(*cascade.problem(FLIGHT)).tau.block_until_ready()
    assert count["n"] == 1


def test_concrete_calls_compile_once(cascade):
    """Un-jitted, the cascade's scan compiled on every call (7.6 s and ~950 memory maps a call)."""
    from wbqp_jax import hierarchy

    program = hierarchy._hierarchy_program
    terms, tt, w = cascade.problem(DOUBLE)
    first = solve_hierarchy(cascade.stack, terms, tt, w)
    size = program._cache_size()
    for scale in (2.0, -1.0):
        off = {k: v * scale for k, v in cascade.offsets.items()}
        s = solve_hierarchy(cascade.stack, *cascade.problem(DOUBLE, off))
        assert np.all(np.asarray(s.status) == Status.SOLVED)
    assert program._cache_size() == size
    np.testing.assert_allclose(first.tau, cascade.solve(terms, tt, w).tau, atol=1e-9)


def test_failed_level_falls_back_without_nan(cascade):
    """A level whose inputs are NaN is rejected: flagged, the previous level's solution is kept, the
    other levels are unaffected, and nothing returned is NaN."""
    terms, tt, w = cascade.problem(DOUBLE)
    good = cascade.solve(terms, tt, w)
    bad_posture = {**tt, "posture": tt["posture"].replace(b=tt["posture"].b.at[3].set(jnp.nan))}
    s = cascade.solve(terms, bad_posture, w)
    np.testing.assert_array_equal(np.asarray(s.fallback), [False, False, False, True])
    assert int(s.status[3]) == Status.NUMERICAL_ERROR and not bool(s.ok)
    for k in range(3):
        np.testing.assert_allclose(s.pinned[k], good.pinned[k], atol=1e-9)
    # the final answer is level 2's solution: finite, consistent, and within the upper levels' bands
    assert np.all(np.isfinite(np.asarray(s.tau)))
    assert float(s.dynamics_residual) < 1e-8
    live = _row_weights(cascade.stack.levels[1], tt, w) > 0
    assert float(jnp.max(jnp.abs(s.achieved[1] - good.pinned[1])[live])) <= cascade.stack.resolve(np.float64).pin_tol + 1e-8

    # NaN in the level-0 task: every level still solves the remaining ones; level 0 is flagged
    bad_contact = {**tt, "contact_left": tt["contact_left"].replace(J=tt["contact_left"].J.at[0, 0].set(jnp.nan))}
    s = cascade.solve(terms, bad_contact, w)
    assert bool(s.fallback[0]) and np.all(np.isfinite(np.asarray(s.tau)))

    # a traced negative row weight makes the level's P indefinite: its solve's convexity check rejects it
    # (NUMERICAL_ERROR) instead of a saddle point, and the level falls back like the NaN one
    # (the swing foot's rows, level 2, weight 0 in double support)
    s = cascade.solve(terms, tt, {**w, "swing": -jnp.ones_like(w["swing"])})
    assert bool(s.fallback[2]) and int(s.status[2]) == Status.NUMERICAL_ERROR
    assert not np.any(np.asarray(s.fallback)[:2]) and np.all(np.isfinite(np.asarray(s.tau)))

    # NaN in the robot terms: zeros, flagged, never NaN
    bad = terms.replace(H=terms.H.at[0, 0].set(jnp.nan))
    s = cascade.solve(bad, tt, w)
    for name in ("tau", "qdd", "F_s", "lam"):
        assert np.all(np.isfinite(np.asarray(getattr(s, name)))), name
    assert np.all(np.asarray(s.status) == Status.NUMERICAL_ERROR)
    assert np.all(np.asarray(s.fallback))


def test_iteration_cap_is_reported(cascade):
    """With 2 iterations per level no level converges: each is either rejected (fallback) or accepted only
    as a feasible MAX_ITER point; the answer stays finite and dynamically consistent."""
    terms, tt, w = cascade.problem(DOUBLE)
    capped = Stack(cascade.levels, solver=InteriorPoint(max_iter=2))
    s = jax.jit(lambda t, x, y: solve_hierarchy(capped, t, x, y))(terms, tt, w)
    status, fb = np.asarray(s.status), np.asarray(s.fallback)
    assert np.all(status != Status.SOLVED)
    accepted = ~fb
    assert np.all(status[accepted] == Status.MAX_ITER)
    assert np.all(np.asarray(s.primal_residual)[accepted] <= capped.resolve(np.float64).pin_tol)
    # accepted MAX_ITER points satisfy the (row-scaled) constraints to pin_tol, not to solver tolerance
    assert np.all(np.isfinite(np.asarray(s.tau))) and float(s.dynamics_residual) < 1e-3


def test_bad_inputs_raise(cascade):
    terms, tt, w = cascade.problem(DOUBLE)
    missing = {k: v for k, v in tt.items() if k != "com"}
    with pytest.raises(KeyError, match="com"):
        solve_hierarchy(cascade.stack, terms, missing, w)
    with pytest.raises(KeyError, match="unknown tasks"):
        solve_hierarchy(cascade.stack, terms, tt, {"nope": 1.0})
    for bad_w in (-1.0, np.nan):
        with pytest.raises(ValueError, match="finite and >= 0"):
            solve_hierarchy(cascade.stack, terms, tt, {**w, "swing": bad_w})
    with pytest.raises(ValueError, match="unique"):
        Stack((("a", "b"), ("a",)))
    with pytest.raises(ValueError, match="J must be"):
        solve_hierarchy(cascade.stack, terms, {**tt, "com": tt["com"].replace(J=tt["com"].J[:, :-1])}, w)


def _live_drift(stack, s, tt, w):
    """Per pinned level: max |J_k qdd − b*_k| over its live rows, in units of ε."""
    eps = stack.resolve(np.float64).pin_tol
    return np.asarray([
        float(jnp.max(jnp.abs(s.achieved[k] - s.pinned[k])[_row_weights(stack.levels[k], tt, w) > 0], initial=0.0))
        for k in range(stack.n_levels - 1)]) / eps


def test_orthogonal_pins_keep_every_row_in_its_band(cascade):
    """`Stack.orthogonal_pins`: the rotated band |Uᵀ(J_c qdd − b*_c)| ≤ ε/√m_c lies inside the row band, so
    every original row stays within ε (row pins end on their band's edge, rotated ones inside it), and the
    answer is the row pins' one to within the bands' difference."""
    terms, tt, w = cascade.problem(LEFT_ONLY)
    rows = cascade.solve(terms, tt, w)
    stack = dataclasses.replace(cascade.stack, orthogonal_pins=True)
    orth = jax.jit(lambda t, x, y: solve_hierarchy(stack, t, x, y))(terms, tt, w)
    assert np.all(np.asarray(orth.status) == Status.SOLVED), orth.status
    drift_rows, drift_orth = _live_drift(cascade.stack, rows, tt, w), _live_drift(stack, orth, tt, w)
    assert np.all(drift_orth <= 1.0 + 1e-6), drift_orth
    assert np.all(drift_orth[1:] < 0.9) and np.all(drift_rows[1:] > 0.99), (drift_orth, drift_rows)
    _check_physical(cascade, terms, orth, LEFT_ONLY)
    np.testing.assert_allclose(orth.tau, rows.tau, atol=1e-2 * (1.0 + float(jnp.max(jnp.abs(rows.tau)))))
    np.testing.assert_allclose(orth.task_error, rows.task_error, rtol=1e-3, atol=1e-6)


def test_orthogonal_pins_on_nearly_dependent_rows(cascade):
    """A COM task repeated in its own level with its Jacobian moved by η: at η = 1e-4 the row pins fence the
    thin direction only through the rows' small difference and the last level needs ~1.5× the iterations;
    the SVD's rows fence it directly. At η = 0 (an exact duplicate) the rank-deficient direction is released
    and the level still solves. Both keep every original row within ε."""
    terms, tt, w = cascade.problem(LEFT_ONLY)
    levels = list(cascade.levels)
    levels[1] = levels[1] + ("com_dup",)
    rows_stack = Stack(tuple(levels))
    orth_stack = dataclasses.replace(rows_stack, orthogonal_pins=True)
    solve_rows = jax.jit(lambda t, x, y: solve_hierarchy(rows_stack, t, x, y))
    solve_orth = jax.jit(lambda t, x, y: solve_hierarchy(orth_stack, t, x, y))
    R = jnp.asarray(np.random.default_rng(1).standard_normal(tt["com"].J.shape))
    iters = {}
    for eta in (1e-4, 0.0):
        tt2 = {**tt, "com_dup": tt["com"].replace(J=tt["com"].J + eta * R)}
        for name, solve, stack in (("rows", solve_rows, rows_stack), ("orth", solve_orth, orth_stack)):
            s = solve(terms, tt2, w)
            assert np.all(np.asarray(s.status) == Status.SOLVED), (eta, name, s.status)
            assert np.all(_live_drift(stack, s, tt2, w) <= 1.0 + 1e-6), (eta, name)
            iters[eta, name] = np.asarray(s.iterations)
    assert iters[1e-4, "orth"][-1] < 0.8 * iters[1e-4, "rows"][-1], iters


def test_equality_pins_with_a_repeated_task_keep_every_level(cascade):
    """`Pinning.EQUALITY` with the COM task repeated exactly in its level: level 2's equality pins are
    rank-deficient (36 rows of rank 18). Its solve used to end NUMERICAL_ERROR when the δ floor, lowered
    after a stall of the primal residual, lost the factor, and the level was thrown away (the last level
    then hit MAX_ITER on the fallback). The interior point now goes back to δ_min: no level falls back,
    and every pinned row holds its b* (equalities: to the solver's residual)."""
    terms, tt, w = cascade.problem(LEFT_ONLY)
    levels = list(cascade.levels)
    levels[1] = levels[1] + ("com_dup",)
    stack = Stack(tuple(levels), pinning=Pinning.EQUALITY)
    tt2 = {**tt, "com_dup": tt["com"]}
    s = jax.jit(lambda t, x, y: solve_hierarchy(stack, t, x, y))(terms, tt2, w)
    assert not np.any(np.asarray(s.fallback)), (s.status, s.fallback)
    assert np.all(np.isin(np.asarray(s.status), [Status.SOLVED, Status.MAX_ITER])), s.status
    assert int(s.status[-1]) == Status.SOLVED
    for k in range(stack.n_levels - 1):
        live = _row_weights(stack.levels[k], tt2, w) > 0
        assert float(jnp.max(jnp.abs(s.achieved[k] - s.pinned[k])[live])) < 1e-6, k
    _check_physical(cascade, terms, s, LEFT_ONLY)
