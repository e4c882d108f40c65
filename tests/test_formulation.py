"""The level QP (DESIGN.md §1): sizes, index ranges, full vs reduced, physical consistency, mj_inverse."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _hierarchy_fixtures import (
    mujoco_model,
    mujoco_state,
    mujoco_terms,
    reference_solve,
    synthetic_terms,
)
from wbqp_jax.formulation import (
    Layout,
    Objective,
    Pinning,
    Pins,
    Regularization,
    full_level_qp,
    full_variables,
    recover,
    reduce_terms,
    reduced_level_qp,
    residuals,
)

REG = Regularization(tau=1e-4, qdd=1e-4, lam=1e-4)


def _objective(seed: int, n_v: int, m: int = 6, scale: float = 1.0) -> Objective:
    rng = np.random.default_rng(seed)
    return Objective(
        J=jnp.asarray(rng.standard_normal((m, n_v))),
        b=jnp.asarray(rng.standard_normal(m) * scale),
        w=jnp.ones(m),
    )


def _pins(seed: int, n_v: int, k: int = 3, tol: float = 1e-6) -> Pins:
    rng = np.random.default_rng(seed + 100)
    return Pins(J=jnp.asarray(rng.standard_normal((k, n_v))), b=jnp.asarray(rng.standard_normal(k)), tol=jnp.full(k, tol))


# ----------------------------------------------------------------------------------------------------------
# Sizes and index ranges
# ----------------------------------------------------------------------------------------------------------


def test_nominal_sizes_and_seed_ranges():
    L = Layout.create(n_j=30, n_s=2, n_p=4, n_f=4)
    assert (L.n_var, L.n_var_reduced, L.n_eq(0), L.n_eq(12)) == (110, 68, 48, 60)
    NJ, NS, NP, NF = 30, 2, 4, 4
    r = L.seed_ranges(n_hpt=12)
    # The seed's table, 0-based inclusive.
    assert r["tau"] == (0, NJ - 1)
    assert r["qdd"] == (NJ, 2 * NJ + 5)
    assert r["F_s"] == (2 * NJ + 6, 2 * NJ + 5 + 6 * NS)
    assert r["lambda"] == (2 * NJ + 6 + 6 * NS, 2 * NJ + 5 + 6 * NS + NS * NP * NF)
    for i in range(NS):
        assert r[f"F_s[{i}]"] == (2 * NJ + 6 + 6 * i, 2 * NJ + 11 + 6 * i)
        assert r[f"lambda[{i}]"] == (2 * NJ + 6 + 6 * NS + i * NP * NF, 2 * NJ + 5 + 6 * NS + (i + 1) * NP * NF)
        for j in range(NP):
            o = 2 * NJ + 6 + 6 * NS + i * NP * NF + j * NF
            assert r[f"lambda[{i},{j}]"] == (o, o + NF - 1)
    assert r["rows:dynamics"] == (0, NJ + 5)
    assert r["rows:contact_forces"] == (NJ + 6, NJ + 5 + 6 * NS)
    assert r["rows:higher_priority_tasks"] == (NJ + 6 + 6 * NS, NJ + 5 + 6 * NS + 12)
    assert r["lambda"][1] == L.n_var - 1
    with pytest.raises(IndexError):
        L.F_s_i(2)
    with pytest.raises(IndexError):
        L.lam_ij(0, 4)


def test_layout_rejects_bad_structure():
    with pytest.raises(ValueError, match="actuated"):
        Layout(n_j=3, n_v=9, n_s=1, n_p=4, n_f=4, actuated=(6, 7))
    with pytest.raises(ValueError, match="distinct"):
        Layout(n_j=2, n_v=8, n_s=1, n_p=4, n_f=4, actuated=(6, 6))
    t = synthetic_terms(0, n_j=4)
    bad = t.replace(S=t.S.at[:, 6].set(0.0))
    with pytest.raises(ValueError, match="S acts on"):
        Layout.from_terms(bad)


def test_qp_shapes_match_layout():
    t = synthetic_terms(1, n_j=30)
    L = Layout.from_terms(t)
    assert L.actuated == tuple(range(6, 36)) and L.diagonal_S
    obj = _objective(0, L.n_v)
    pins = _pins(0, L.n_v, k=12)
    full_eq = full_level_qp(L, t, obj, pins, REG, Pinning.EQUALITY)
    assert full_eq.P.shape == (110, 110) and full_eq.A.shape == (60, 110) and full_eq.C is None
    full_band = full_level_qp(L, t, obj, pins, REG, Pinning.BAND)
    assert full_band.A.shape == (48, 110) and full_band.C.shape == (12, 110)
    red = reduced_level_qp(L, reduce_terms(L, t), obj, pins, REG, Pinning.BAND)
    assert red.P.shape == (68, 68) and red.A.shape == (6, 68) and red.C.shape == (30 + 12, 68)
    red_eq = reduced_level_qp(L, reduce_terms(L, t), obj, pins, REG, Pinning.EQUALITY)
    assert red_eq.A.shape == (18, 68) and red_eq.C.shape == (30, 68)
    # Rows of the full form in the seed's order: dynamics rows carry H in the qdd block, wrench rows I on F_s.
    np.testing.assert_array_equal(full_eq.A[L.dyn_rows, L.qdd], t.H)
    np.testing.assert_array_equal(full_eq.A[L.wrench_rows, L.F_s], np.eye(12))
    np.testing.assert_array_equal(full_eq.A[L.hpt_rows(12), L.qdd], pins.J)


def test_bad_shapes_raise():
    t = synthetic_terms(2, n_j=4)
    L = Layout.from_terms(t)
    with pytest.raises(ValueError, match="Objective.J"):
        full_level_qp(L, t, Objective(J=jnp.zeros((3, 5)), b=jnp.zeros(3), w=jnp.ones(3)))
    with pytest.raises(ValueError, match="terms.H"):
        full_level_qp(L, t.replace(H=t.H[:-1]), _objective(0, L.n_v))


# ----------------------------------------------------------------------------------------------------------
# Solved levels: physical consistency, full == reduced
# ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("active", [(1.0, 1.0), (1.0, 0.0), (0.0, 0.0)])
@pytest.mark.parametrize("pinning", [Pinning.BAND, Pinning.EQUALITY])
def test_full_and_reduced_agree_and_satisfy_rows(active, pinning):
    t = synthetic_terms(3, n_j=8, active=active)
    L = Layout.from_terms(t)
    obj = _objective(1, L.n_v, m=8, scale=5.0)
    # Pins consistent with a physically feasible point: achieved accelerations of a first level.
    first = full_variables(L, reference_solve(full_level_qp(L, t, _objective(7, L.n_v, 4), None, REG)))
    Jc = jnp.asarray(np.random.default_rng(9).standard_normal((4, L.n_v)))
    pins = Pins(J=Jc, b=Jc @ first.qdd, tol=jnp.array([1e-6, 1e-6, 1e-6, jnp.inf]))

    vf = full_variables(L, reference_solve(full_level_qp(L, t, obj, pins, REG, pinning)))
    rt = reduce_terms(L, t)
    vr = recover(L, rt, reference_solve(reduced_level_qp(L, rt, obj, pins, REG, pinning)))

    for v in (vf, vr):
        dyn, wr = residuals(L, t, v)
        assert np.max(np.abs(dyn)) < 1e-8
        assert np.max(np.abs(wr)) < 1e-8
        assert np.all(v.tau >= t.tau_min - 1e-8) and np.all(v.tau <= t.tau_max + 1e-8)
        assert np.all(v.lam >= -1e-8)
        inactive = np.asarray(active) == 0.0
        assert np.all(np.abs(np.asarray(v.lam)[inactive]) < 1e-8)
        pin_err = np.abs(Jc @ v.qdd - pins.b)[:3]
        assert np.all(pin_err <= (1e-6 if pinning is Pinning.BAND else 0.0) + 1e-8)

    for name in ("tau", "qdd", "F_s", "lam"):
        np.testing.assert_allclose(getattr(vr, name), getattr(vf, name), atol=1e-5, rtol=1e-6, err_msg=name)


def test_regularization_gives_same_objective_in_both_forms():
    """Evaluate both objectives at one feasible point: they differ only by a constant-free identity."""
    t = synthetic_terms(4, n_j=6)
    L = Layout.from_terms(t)
    obj = _objective(2, L.n_v)
    qf = full_level_qp(L, t, obj, None, REG)
    rt = reduce_terms(L, t)
    qr = reduced_level_qp(L, rt, obj, None, REG)
    xr = jnp.asarray(np.random.default_rng(0).standard_normal(L.n_var_reduced))
    v = recover(L, rt, xr)
    xf = jnp.concatenate([v.tau, v.qdd, v.F_s.reshape(-1), v.lam.reshape(-1)])
    ff = 0.5 * xf @ qf.P @ xf + qf.q @ xf
    fr = 0.5 * xr @ qr.P @ xr + qr.q @ xr + 0.5 * REG.tau * rt.t0 @ rt.t0
    np.testing.assert_allclose(ff, fr, rtol=1e-12)
    # recover() satisfies the actuated dynamics rows and the wrench rows at any x; the floating-base
    # rows' residual is exactly the reduced form's equality residual A_fb x − b_fb.
    res = np.asarray(qf.A @ xf - qf.b)
    np.testing.assert_allclose(res[L.n_v :], 0.0, atol=1e-9)
    np.testing.assert_allclose(res[np.asarray(L.actuated)], 0.0, atol=1e-9)
    np.testing.assert_allclose(res[np.asarray(L.unactuated)], qr.A @ xr - qr.b, atol=1e-9)


def test_general_S_reduced_matches_full():
    """A non-diagonal actuation (coupled joints, gear) exercises the D⁻ᵀ path."""
    t = synthetic_terms(5, n_j=5)
    rng = np.random.default_rng(1)
    D = np.eye(5) * 2.0 + 0.3 * rng.standard_normal((5, 5))
    S = np.concatenate([np.zeros((5, 6)), D], axis=1)
    t = t.replace(S=jnp.asarray(S))
    L = Layout.from_terms(t)
    assert not L.diagonal_S
    obj = _objective(3, L.n_v, m=5, scale=3.0)
    vf = full_variables(L, reference_solve(full_level_qp(L, t, obj, None, REG)))
    rt = reduce_terms(L, t)
    vr = recover(L, rt, reference_solve(reduced_level_qp(L, rt, obj, None, REG)))
    for name in ("tau", "qdd", "F_s", "lam"):
        np.testing.assert_allclose(getattr(vr, name), getattr(vf, name), atol=1e-5, rtol=1e-6, err_msg=name)


def test_builders_jit_and_vmap():
    ts = [synthetic_terms(s, n_j=6, active=a) for s, a in ((0, (1, 1)), (1, (1, 0)))]
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *ts)
    L = Layout.from_terms(ts[0])
    obj = _objective(0, L.n_v)

    @jax.jit
    @jax.vmap
    def build(t):
        return reduced_level_qp(L, reduce_terms(L, t), obj, None, REG)

    qps = build(batch)
    for k in range(2):
        one = reduced_level_qp(L, reduce_terms(L, ts[k]), obj, None, REG)
        np.testing.assert_allclose(qps.P[k], one.P, rtol=1e-13)
        np.testing.assert_array_equal(qps.ub[k], one.ub)
    assert np.all(qps.ub[1, L.r_lam][L.n_p * L.n_f :] == 0.0)


# ----------------------------------------------------------------------------------------------------------
# Against C MuJoCo inverse dynamics
# ----------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def humanoid():
    return mujoco_model()


@pytest.mark.parametrize("active", [(1.0, 1.0), (0.0, 1.0)])
def test_consistent_with_mj_inverse(humanoid, active):
    """Solve a level on the real humanoid, then hand MuJoCo its qdd: with constraints disabled, mj_inverse
    returns qfrc_inverse = M qacc + qfrc_bias − qfrc_passive, which must equal Sᵀ tau + Σ_i J_siᵀ F_si —
    row by row: actuated rows give the torques, the floating-base rows the contact wrench alone."""
    import mujoco

    m = humanoid
    d = mujoco_state(m, seed=11)
    t = mujoco_terms(m, d, active=active)
    L = Layout.from_terms(t)
    assert (L.n_var, L.n_eq(0)) == (110, 48)
    # Task: hold the pelvis and feet still-ish plus a COM-like push; any level with contacts will do.
    obj = Objective(J=t.J_s.reshape(-1, L.n_v)[:6], b=jnp.asarray([0.0, 0.0, 0.0, 0.3, -0.2, 0.5]), w=jnp.ones(6))
    rt = reduce_terms(L, t)
    v = recover(L, rt, reference_solve(reduced_level_qp(L, rt, obj, None, REG)))
    assert float(jnp.sum(v.F_s[:, 5])) > 100.0  # the feet carry the robot's weight (54.6 kg)

    m2 = mujoco.MjModel.from_xml_path(humanoid_xml_path())
    m2.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    d2 = mujoco.MjData(m2)
    d2.qpos[:], d2.qvel[:] = d.qpos, d.qvel
    d2.qacc[:] = np.asarray(v.qdd)
    mujoco.mj_inverse(m2, d2)
    contact = np.einsum("iav,ia->v", np.asarray(t.J_s), np.asarray(v.F_s))
    act = np.asarray(L.actuated)
    np.testing.assert_allclose(d2.qfrc_inverse, np.asarray(t.S).T @ np.asarray(v.tau) + contact, atol=1e-7)
    np.testing.assert_allclose((d2.qfrc_inverse - contact)[act] / m.actuator_gear[:, 0], v.tau, atol=1e-7)
    np.testing.assert_allclose(d2.qfrc_inverse[:6], contact[:6], atol=1e-7)


def humanoid_xml_path():
    from _hierarchy_fixtures import HUMANOID_XML

    return HUMANOID_XML
