"""Random test problems with known structure (NumPy, float64): planted-KKT QPs and WBC-shaped levels.

Used by the tests, the benchmark and the demo; not part of the public API.

`planted(...)` builds a QP whose optimum (x*, y*, z*, z_box*) is chosen first and the data are then
fitted so that the KKT conditions hold exactly (the qpax test idea): strict complementarity with a
chosen number of active rows and bounds on each side.

`wbc_level(...)` builds one level of the whole-body controller of DESIGN.md §1 with random but
physically shaped terms: an SPD mass matrix, a floating base, two feet with four corner points and a
four-edge friction pyramid, torque bounds, higher-priority task rows and a task objective. A strictly
feasible point (λ > 0, |τ| < τ_max) is planted, and the task target is pushed away from it so that some
torque bounds and some λ ≥ 0 are active at the optimum. `form="full"` is the 110-variable
(τ, q̈, F_s, λ) problem with 48 + n_hpt equality rows, 30 two-sided torque bounds and 32 λ ≥ 0;
`form="reduced"` eliminates τ and F_s: 68 variables (q̈, λ), 6 + n_hpt equality rows, the torque bounds
as 30 general two-sided rows and λ ≥ 0 as bounds.
"""

from __future__ import annotations

import numpy as np

from wbqp_jax.qp.problem import QP

N_J, N_S, N_P, N_F = 30, 2, 4, 4
NV = N_J + 6


def planted(rng: np.random.Generator, n: int, m_eq: int, m_in: int, *, n_active_in: int = None,
            n_active_box: int = None, rank_P: int | None = None, redundant_eq: int = 0,
            dual_scale: float = 1.0):
    """A random QP with a planted optimum. Returns (QP of float64 arrays, dict of x, y, z, z_box).

    `rank_P < n` makes P singular PSD (the optimum stays unique through the active constraints only
    if enough are active; the returned x* is then *an* optimum and the tests compare objective and
    residuals). `redundant_eq` appends that many rows that are linear combinations of the others.
    `dual_scale` multiplies every planted dual, and so the linear term q against P (a cost dominated
    by its linear part: the duals of the optimum are of the size of q).
    """
    r = rank_P if rank_P is not None else n
    M = rng.standard_normal((n, r))
    P = M @ M.T / n + (1e-2 * np.eye(n) if rank_P is None else 0.0)
    x = rng.standard_normal(n)
    A = rng.standard_normal((m_eq, n))
    y = rng.standard_normal(m_eq)
    if redundant_eq:
        W = rng.standard_normal((redundant_eq, m_eq))
        A = np.vstack([A, W @ A])
        y = np.concatenate([y, np.zeros(redundant_eq)])
    b = A @ x
    C = rng.standard_normal((m_in, n))
    Cx = C @ x
    k_in = m_in // 3 if n_active_in is None else n_active_in
    k_box = n // 4 if n_active_box is None else n_active_box
    # Rows: first k_in/2 active at l, next k_in/2 active at u, the rest inactive with slack.
    z = np.zeros(m_in)
    l = Cx - rng.uniform(0.2, 1.0, m_in)
    u = Cx + rng.uniform(0.2, 1.0, m_in)
    h = k_in // 2
    l[:h], z[:h] = Cx[:h], -rng.uniform(0.5, 2.0, h)
    u[h:k_in], z[h:k_in] = Cx[h:k_in], rng.uniform(0.5, 2.0, k_in - h)
    u[-1:] = np.inf if m_in > k_in else u[-1:]  # one one-sided row
    lb = x - rng.uniform(0.2, 1.0, n)
    ub = x + rng.uniform(0.2, 1.0, n)
    z_box = np.zeros(n)
    hb = k_box // 2
    lb[:hb], z_box[:hb] = x[:hb], -rng.uniform(0.5, 2.0, hb)
    ub[hb:k_box], z_box[hb:k_box] = x[hb:k_box], rng.uniform(0.5, 2.0, k_box - hb)
    if n > k_box + 1:
        lb[-1], ub[-1] = -np.inf, np.inf  # one free variable
    y, z, z_box = dual_scale * y, dual_scale * z, dual_scale * z_box
    q = -(P @ x + A.T @ y + C.T @ z + z_box)
    qp = QP(P=P, q=q, A=A, b=b, C=C, l=l, u=u, lb=lb, ub=ub)
    return qp, dict(x=x, y=y, z=z, z_box=z_box)


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def friction_pyramid(mu: float = 0.7) -> np.ndarray:
    """V (3 × 4): unit edges normalize(n + μ(±t1 ± t2)/√2) of a pyramid in the contact frame (n = z)."""
    edges = []
    for k in range(N_F):
        th = 2 * np.pi * k / N_F + np.pi / N_F
        e = np.array([mu * np.cos(th), mu * np.sin(th), 1.0])
        edges.append(e / np.linalg.norm(e))
    return np.array(edges).T


def wbc_level(rng: np.random.Generator, form: str = "full", n_hpt: int = 12, n_task: int = 12,
              reg: float = 1e-4, push: float = 3.0) -> QP:
    """One random WBC level (module docstring). float64 NumPy arrays."""
    if form not in ("full", "reduced"):
        raise ValueError(f"form must be 'full' or 'reduced', got {form!r}")
    # Mass matrix: SPD, cond ~ 1e2–1e3, heavy base block (robot mass ~ 60 kg).
    G = rng.standard_normal((NV, NV)) * 0.3
    H = G @ G.T + np.diag(np.concatenate([np.full(3, 60.0), np.full(3, 8.0), rng.uniform(0.05, 2.0, N_J)]))
    S = np.hstack([np.zeros((N_J, 6)), np.eye(N_J)])
    V = friction_pyramid(0.7)
    corners = np.array([[0.1, 0.05, 0], [0.1, -0.05, 0], [-0.1, 0.05, 0], [-0.1, -0.05, 0]])
    Js, Xs = [], []
    for i in range(N_S):
        o = np.array([0.0, 0.1 if i == 0 else -0.1, 0.0])
        base = np.eye(6)
        base[:3, 3:] = 0.0
        base[3:, :3] = _skew(-o + rng.standard_normal(3) * 0.05)  # v(o) = v_base + ω × r
        Jj = rng.standard_normal((6, N_J)) * 0.4
        Js.append(np.hstack([base, Jj]))
        Xs.append(np.stack([np.vstack([_skew(p), np.eye(3)]) for p in corners]))  # (N_P, 6, 3)
    # Planted strictly feasible point.
    lam0 = rng.uniform(5.0, 40.0, (N_S, N_P, N_F))
    F0 = np.stack([sum(Xs[i][j] @ V @ lam0[i, j] for j in range(N_P)) for i in range(N_S)])
    qdd0 = rng.standard_normal(NV) * 0.5
    tau_max = rng.uniform(40.0, 150.0, N_J)
    tau0 = rng.uniform(-0.6, 0.6, N_J) * tau_max
    bias = S.T @ tau0 + sum(Js[i].T @ F0[i] for i in range(N_S)) - H @ qdd0
    J_c = rng.standard_normal((n_hpt, NV))
    b_c = J_c @ qdd0
    J_t = rng.standard_normal((n_task, NV))
    b_t = J_t @ qdd0 + push * rng.standard_normal(n_task) * np.linalg.norm(J_t, axis=1)
    if form == "full":
        return _full(H, S, Js, Xs, V, bias, J_c, b_c, J_t, b_t, tau_max, reg)
    return _reduced(H, S, Js, Xs, V, bias, J_c, b_c, J_t, b_t, tau_max, reg)


def _lam_map(Xs, V):
    """F_s = W λ: (6 N_S) × (N_S N_P N_F) block map."""
    W = np.zeros((6 * N_S, N_S * N_P * N_F))
    for i in range(N_S):
        for j in range(N_P):
            c = i * N_P * N_F + j * N_F
            W[6 * i:6 * i + 6, c:c + N_F] = Xs[i][j] @ V
    return W


def _full(H, S, Js, Xs, V, bias, J_c, b_c, J_t, b_t, tau_max, reg):
    n_lam = N_S * N_P * N_F
    n = N_J + NV + 6 * N_S + n_lam
    it, iq, iF, il = 0, N_J, N_J + NV, N_J + NV + 6 * N_S
    Jst = np.vstack(Js)  # (6 N_S, nv)
    W = _lam_map(Xs, V)
    n_hpt = J_c.shape[0]
    A = np.zeros((NV + 6 * N_S + n_hpt, n))
    b = np.zeros(A.shape[0])
    # 1. dynamics  H q̈ − Sᵀτ − Σ J_sᵀ F_s = −bias
    A[:NV, iq:iF] = H
    A[:NV, it:iq] = -S.T
    A[:NV, iF:il] = -Jst.T
    b[:NV] = -bias
    # 2. wrenches  F_s − W λ = 0
    A[NV:NV + 6 * N_S, iF:il] = np.eye(6 * N_S)
    A[NV:NV + 6 * N_S, il:] = -W
    # 3. higher-priority tasks  J_c q̈ = b_c
    A[NV + 6 * N_S:, iq:iF] = J_c
    b[NV + 6 * N_S:] = b_c
    P = np.zeros((n, n))
    P[iq:iF, iq:iF] = J_t.T @ J_t
    P += reg * np.eye(n)
    q = np.zeros(n)
    q[iq:iF] = -J_t.T @ b_t
    lb = np.full(n, -np.inf)
    ub = np.full(n, np.inf)
    lb[it:iq], ub[it:iq] = -tau_max, tau_max
    lb[il:] = 0.0
    return QP(P=P, q=q, A=A, b=b, lb=lb, ub=ub)


def _reduced(H, S, Js, Xs, V, bias, J_c, b_c, J_t, b_t, tau_max, reg):
    """τ = (actuated rows of) H q̈ + bias − Σ J_sᵀ W λ, since S = [0 I]; variables (q̈, λ)."""
    W = _lam_map(Xs, V)
    Jst = np.vstack(Js)
    G = np.hstack([H, -Jst.T @ W])       # nv × (nv + n_lam): H q̈ − Jᵀ W λ
    n = G.shape[1]
    n_hpt = J_c.shape[0]
    A = np.vstack([G[:6], np.hstack([J_c, np.zeros((n_hpt, n - NV))])])
    b = np.concatenate([-bias[:6], b_c])
    C = G[6:]
    l = -tau_max - bias[6:]
    u = tau_max - bias[6:]
    P = np.zeros((n, n))
    P[:NV, :NV] = J_t.T @ J_t
    P += reg * np.eye(n)
    # Regularize τ = C x + bias_a as the full form does (its reg·I covers τ).
    P += reg * C.T @ C
    q = np.zeros(n)
    q[:NV] = -J_t.T @ b_t
    q += reg * C.T @ bias[6:]
    lb = np.full(n, -np.inf)
    lb[NV:] = 0.0
    return QP(P=P, q=q, A=A, b=b, C=C, l=l, u=u, lb=lb, ub=np.full(n, np.inf))


def stack(qps) -> QP:
    """Stack QPs of equal shapes along a new leading axis (for `jax.vmap`)."""
    fields = {}
    for name in ("P", "q", "A", "b", "C", "l", "u", "lb", "ub"):
        vals = [getattr(p, name) for p in qps]
        fields[name] = None if vals[0] is None else np.stack(vals)
    return QP(**fields)


def wbc_batch(seed: int, batch: int, form: str = "full", **kw) -> QP:
    """`batch` independent WBC levels stacked along axis 0."""
    rng = np.random.default_rng(seed)
    return stack([wbc_level(rng, form, **kw) for _ in range(batch)])
