"""How fast can an XLA:CPU interior point be at batch 1? A lower bound, next to the peers.

    taskset -c 0 python benchmarks/results/cpu_qp/floor_1220.py [ROUNDS]

For each WBC level shape (full, reduced) this times, in one process, median µs per solve:
  proxqp / piqp  setup + solve (as benchmarks/qp.py runs them), tol 1e-6;
  ours           solve_qp(InteriorPoint(tol=1e-6)), jitted;
  floor          a jitted lax.while_loop of the same iteration count that does *only* the linear algebra of
                 one Mehrotra iteration of the solver's float64 (normal) form: K = P + ρI + Cᵀdiag(w)C +
                 diag(w_box) + AᵀA/δ, its Cholesky (LAPACK, as in the solver), the product with [P; A; C]
                 for the residuals, then two Newton solves (predictor, corrector), each one product
                 with [A; C]ᵀ, one pair of triangular solves and one product with [A; C]. No residual
                 norms, no step length, no status, no scaling, no initial point;
  floor/1        the same loop with one iteration: the fixed cost of a jitted call with a loop.
If `floor` alone is above 0.5× the faster peer, issue 2's batch-1 target cannot be met by any XLA:CPU
interior point of this form, however few kernels it launches.
"""
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

jax.config.update("jax_enable_x64", True)
sys.path.insert(0, "benchmarks")
import qp as bench  # noqa: E402  (benchmarks/qp.py: the peers exactly as the benchmark runs them)
from wbqp_jax.qp import InteriorPoint, solve_qp  # noqa: E402
from wbqp_jax.qp.problems import wbc_level  # noqa: E402

HI = lax.Precision.HIGHEST


def timeit(f, reps=40, rounds=7):
    f()
    ts = []
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(reps):
            f()
        ts.append((time.perf_counter() - t) / reps * 1e6)
    return float(np.median(ts))


def floor_loop(iters):
    def run(P, q, A, b, C, lo, hi):
        n, me, mi = P.shape[0], A.shape[0], C.shape[0]
        M = jnp.concatenate([P, A, C])
        G = jnp.concatenate([A, C])
        ATA = jnp.matmul(A.T, A, precision=HI)
        delta = 1e-6

        def newton(L, r_d, r_eq, g):
            # the unrefined normal-form step of the solver: one product Gᵀ(·), one solve, one product G dx
            dx = jax.scipy.linalg.cho_solve((L, True), -r_d + jnp.matmul(G.T, jnp.concatenate([-r_eq / delta, g]),
                                                                         precision=HI))
            Gdx = jnp.matmul(G, dx, precision=HI)
            return dx, (Gdx[:me] + r_eq) / delta, Gdx[me:]

        def body(st):
            k, x, y, w, wb = st
            K = P + 1e-6 * jnp.eye(n) + jnp.matmul(C.T * w, C, precision=HI) + jnp.diag(wb) + ATA / delta
            L = jnp.linalg.cholesky(K)
            Mx = jnp.matmul(M, x, precision=HI)
            r_d = Mx[:n] + q + jnp.matmul(G.T, jnp.concatenate([y, w]), precision=HI)
            r_eq = Mx[n:n + me] - b
            dx1, dy1, Cdx1 = newton(L, r_d, r_eq, w)
            dx2, dy2, Cdx2 = newton(L, r_d + 1e-3 * dx1, r_eq, w + 1e-3 * Cdx1)
            return (k + 1, x + 0.5 * dx2, y + 0.5 * dy2, w * (1.0 + 1e-3 * jnp.tanh(Cdx2)), wb * 1.01)

        st = (0, jnp.zeros(n), jnp.zeros(me), jnp.ones(mi), jnp.ones(n))
        return lax.while_loop(lambda s: s[0] < iters, body, st)[1]
    return jax.jit(run)


def main(rounds=7):
    print(f"# jax {jax.__version__}, devices {jax.devices()}, affinity {sorted(__import__('os').sched_getaffinity(0))}")
    for form in ("full", "reduced"):
        qp = wbc_level(np.random.default_rng(0), form)
        g = {k: (None if getattr(qp, k) is None else np.asarray(getattr(qp, k))) for k in
             ("P", "q", "A", "b", "C", "l", "u", "lb", "ub")}
        n = g["q"].shape[0]
        for k, fill in (("lb", -np.inf), ("ub", np.inf)):
            if g[k] is None:
                g[k] = np.full(n, fill)
        if g["C"] is None:
            g["C"], g["l"], g["u"] = np.zeros((0, n)), np.zeros(0), np.zeros(0)
        if g["A"] is None:
            g["A"], g["b"] = np.zeros((0, n)), np.zeros(0)
        ours = jax.jit(lambda qp: solve_qp(qp, InteriorPoint(tol=1e-6)))
        sol = jax.block_until_ready(ours(qp))
        iters = int(sol.iterations)
        args = [jnp.asarray(g[k]) for k in ("P", "q", "A", "b", "C", "l", "u")]
        fl, f1 = floor_loop(iters), floor_loop(1)
        row = {
            "proxqp": timeit(lambda: bench._proxqp(g, 1e-6), rounds=rounds),
            "piqp": timeit(lambda: bench._piqp(g, 1e-6), rounds=rounds),
            "ours": timeit(lambda: jax.block_until_ready(ours(qp)), rounds=rounds),
            "floor": timeit(lambda: jax.block_until_ready(fl(*args)), rounds=rounds),
            "floor/1": timeit(lambda: jax.block_until_ready(f1(*args)), rounds=rounds),
        }
        peer = min(row["proxqp"], row["piqp"])
        print(f"{form:8s} n={n} iters={iters}  " + "  ".join(f"{k} {v:7.0f}" for k, v in row.items())
              + f"   floor/peer {row['floor'] / peer:.2f}  ours/peer {row['ours'] / peer:.2f}", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 7)
