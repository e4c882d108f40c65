"""Random test problems with known structure (NumPy, float64): planted-KKT QPs, WBC-shaped levels and the
problem classes of the OSQP benchmark suite.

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

`OSQP_CLASSES` holds generators of the seven problem classes of the OSQP benchmarks (Stellato et al. 2020,
§7), dense and small: structure the WBC levels lack (P singular on most variables, equality rows tying
free variables together, many more rows than variables).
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


# --- the OSQP benchmark suite's problem classes (Stellato et al. 2020, §7), dense ------------------------


def _sprandn(rng, m, n, density):
    return rng.normal(size=(m, n)) * (rng.uniform(size=(m, n)) < density)


def random_qp(rng: np.random.Generator, n: int = 40) -> QP:
    """P = MMᵀ + 1e-2 I, m = 10 n two-sided rows l ≤ Cx ≤ u (random QP class)."""
    M, C = _sprandn(rng, n, n, 0.15), _sprandn(rng, 10 * n, n, 0.15)
    return QP(P=M @ M.T + 1e-2 * np.eye(n), q=rng.normal(size=n), C=C,
              l=-rng.uniform(size=10 * n), u=rng.uniform(size=10 * n))


def eq_qp(rng: np.random.Generator, n: int = 40) -> QP:
    """Equality-constrained QP, n/2 rows (Eq QP class)."""
    M, A = _sprandn(rng, n, n, 0.15), _sprandn(rng, n // 2, n, 0.15)
    return QP(P=M @ M.T + 1e-2 * np.eye(n), q=rng.normal(size=n), A=A, b=A @ rng.normal(size=n))


def portfolio(rng: np.random.Generator, k: int = 5) -> QP:
    """min xᵀDx + yᵀy − μᵀx  s.t. y = Fᵀx, 1ᵀx = 1, x ≥ 0 (n = 10 k assets, k factors)."""
    n = 10 * k
    F, D, mu = _sprandn(rng, n, k, 0.5), rng.uniform(size=n) * np.sqrt(k), rng.normal(size=n)
    A = np.zeros((k + 1, n + k))
    A[:k, :n], A[:k, n:], A[k, :n] = F.T, -np.eye(k), 1.0
    return QP(P=np.diag(np.concatenate([2 * D, 2 * np.ones(k)])), q=np.concatenate([-mu, np.zeros(k)]),
              A=A, b=np.concatenate([np.zeros(k), [1.0]]),
              lb=np.concatenate([np.zeros(n), np.full(k, -np.inf)]), ub=np.full(n + k, np.inf))


def mpc(rng: np.random.Generator, nx: int = 6, T: int = 8) -> QP:
    """Linear MPC (Control class). Variables z = (x_0 … x_T, u_0 … u_{T−1}), nu = nx/2; the dynamics
    x_{t+1} = A_d x_t + B_d u_t and x_0 = x̄₀ are equality rows, states and inputs are boxed, and about
    30 % of the state weights are zero, so P is singular in directions that only the dynamics fix."""
    nu = nx // 2
    Ad, Bd = np.eye(nx) + 0.1 * _sprandn(rng, nx, nx, 0.5), _sprandn(rng, nx, nu, 0.5)
    x_init = rng.uniform(-0.5, 0.5, nx)
    Q = np.diag(rng.uniform(0, 10, nx) * (rng.uniform(size=nx) < 0.7))
    nz, off = (T + 1) * nx + T * nu, (T + 1) * nx
    P = np.zeros((nz, nz))
    for t in range(T + 1):
        P[t * nx:(t + 1) * nx, t * nx:(t + 1) * nx] = 2 * (Q if t < T else 10 * Q + np.eye(nx))
    P[off:, off:] = 0.2 * np.eye(T * nu)
    A, b = np.zeros(((T + 1) * nx, nz)), np.zeros((T + 1) * nx)
    A[:nx, :nx], b[:nx] = np.eye(nx), x_init
    for t in range(T):
        r = slice((t + 1) * nx, (t + 2) * nx)
        A[r, (t + 1) * nx:(t + 2) * nx] = -np.eye(nx)
        A[r, t * nx:(t + 1) * nx] = Ad
        A[r, off + t * nu:off + (t + 1) * nu] = Bd
    ub = np.concatenate([np.tile(rng.uniform(1, 2, nx), T + 1), np.tile(rng.uniform(0.5, 1, nu), T)])
    return QP(P=P, q=np.zeros(nz), A=A, b=b, lb=-ub, ub=ub)


def huber(rng: np.random.Generator, n: int = 10) -> QP:
    """min ½uᵀu + 2·1ᵀ(r + s)  s.t. A x − u − r + s = b, r, s ≥ 0 (m = 10 n points, 5 % outliers)."""
    m = 10 * n
    Ad = _sprandn(rng, m, n, 0.5)
    b = Ad @ (rng.normal(size=n) / n) + np.where(rng.uniform(size=m) < 0.95, 0.1 * rng.normal(size=m),
                                                 10 * rng.uniform(size=m))
    N = n + 3 * m
    P = np.zeros((N, N))
    P[n:n + m, n:n + m] = np.eye(m)
    return QP(P=P, q=np.concatenate([np.zeros(n + m), 2 * np.ones(2 * m)]),
              A=np.hstack([Ad, -np.eye(m), -np.eye(m), np.eye(m)]), b=b,
              lb=np.concatenate([np.full(n + m, -np.inf), np.zeros(2 * m)]), ub=np.full(N, np.inf))


def svm(rng: np.random.Generator, n: int = 10) -> QP:
    """min xᵀx + 1ᵀt  s.t. t ≥ diag(b) A x + 1, t ≥ 0 (m = 10 n points of two classes)."""
    m, h = 10 * n, 5 * n
    Ad = np.vstack([rng.normal(1 / n, 1 / n, (h, n)) * (rng.uniform(size=(h, n)) < 0.5),
                    rng.normal(-1 / n, 1 / n, (m - h, n)) * (rng.uniform(size=(m - h, n)) < 0.5)])
    bv = np.concatenate([np.ones(h), -np.ones(m - h)])
    P = np.zeros((n + m, n + m))
    P[:n, :n] = 2 * np.eye(n)
    return QP(P=P, q=np.concatenate([np.zeros(n), np.ones(m)]), C=np.hstack([bv[:, None] * Ad, -np.eye(m)]),
              l=np.full(m, -np.inf), u=-np.ones(m),
              lb=np.concatenate([np.full(n, -np.inf), np.zeros(m)]), ub=np.full(n + m, np.inf))


def lasso(rng: np.random.Generator, n: int = 10) -> QP:
    """min yᵀy + λ1ᵀt  s.t. y = A x − b, −t ≤ x ≤ t (m = 10 n, λ = ‖Aᵀb‖∞ / 5)."""
    m = 10 * n
    Ad = _sprandn(rng, m, n, 0.5)
    xt = np.where(rng.uniform(size=n) < 0.5, 0, rng.normal(size=n) / np.sqrt(n))
    b = Ad @ xt + rng.normal(size=m)
    lam = 0.2 * np.linalg.norm(Ad.T @ b, np.inf)
    N = 2 * n + m
    P = np.zeros((N, N))
    P[n:n + m, n:n + m] = 2 * np.eye(m)
    I, Z = np.eye(n), np.zeros((n, m))
    return QP(P=P, q=np.concatenate([np.zeros(n + m), lam * np.ones(n)]),
              A=np.hstack([Ad, -np.eye(m), np.zeros((m, n))]), b=b,
              C=np.vstack([np.hstack([I, Z, -I]), np.hstack([I, Z, I])]),
              l=np.concatenate([np.full(n, -np.inf), np.zeros(n)]), u=np.concatenate([np.zeros(n), np.full(n, np.inf)]))


OSQP_CLASSES = dict(random_qp=random_qp, eq_qp=eq_qp, portfolio=portfolio, control=mpc, huber=huber, svm=svm,
                    lasso=lasso)
