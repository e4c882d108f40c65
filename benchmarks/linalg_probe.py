"""What one interior-point iteration's linear algebra costs, batched, on this device.

The batched level QP spends its time in a handful of dense ops per iteration: a Cholesky factorization
of the (n × n) reduced KKT matrix, triangular solves with it, and the products that form it. This
script times each op alone under `jit(vmap)` at the QP's sizes (n = 68 reduced, 110 full), so the
per-iteration cost of `benchmarks/qp.py` can be split into "the library's linear algebra" and "ours".
It reports the median over repeats of a `block_until_ready` call, per batch and per matrix, and the
achieved GFLOP/s (nominal flop counts: n³/3 for Cholesky, 2n² per solve, 2mn² per product).

    python benchmarks/linalg_probe.py --batches 1 1024 4096 --dtype float32 --out benchmarks/out/linalg
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time


def parse():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024])
    ap.add_argument("--sizes", type=int, nargs="+", default=[68, 110])
    ap.add_argument("--rows", type=int, default=60, help="rows m of the product Mᵀ M that forms the KKT matrix")
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float64")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--out", default="benchmarks/out/linalg_probe", help="writes PREFIX.json and PREFIX.md")
    return ap.parse_args()


def _median_s(f, *args, repeats):
    f(*args).block_until_ready()                       # compile + warm
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(*args).block_until_ready()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def ops(jax, jnp, m_rows):
    hi = jax.lax.Precision.HIGHEST

    def chol(K, r, M):
        return jnp.linalg.cholesky(K, symmetrize_input=False)

    def chol_solve(K, r, M):
        L = jnp.linalg.cholesky(K, symmetrize_input=False)
        return jax.scipy.linalg.cho_solve((L, True), r)

    def trsv_pair(K, r, M):                          # K stands in for a factor here
        L = jnp.tril(K)
        y = jax.scipy.linalg.solve_triangular(L, r, lower=True)
        return jax.scipy.linalg.solve_triangular(L, y, lower=True, trans="T")

    def gram(K, r, M):                               # Mᵀ D M, the product that forms the KKT matrix
        return jnp.matmul(M.T * r[None, :m_rows], M, precision=hi)

    def matvec(K, r, M):
        return jnp.matmul(K, r, precision=hi)

    # The same products written as elementwise multiply + reduction: XLA fuses these into one
    # bandwidth-bound kernel instead of a (batched) BLAS call; they show what the library calls cost.
    def matvec_fused(K, r, M):
        return jnp.sum(K * r[None, :], axis=-1)

    def gram_fused(K, r, M):
        return jnp.sum((M * r[:m_rows, None])[:, :, None] * M[:, None, :], axis=0)

    def inv_then_matvecs(K, r, M):                   # solve by an explicit inverse factor: L⁻¹ once, 2 products
        L = jnp.linalg.cholesky(K, symmetrize_input=False)
        Li = jax.scipy.linalg.solve_triangular(L, jnp.eye(K.shape[0], dtype=K.dtype), lower=True)
        y = jnp.sum(Li * r[None, :], axis=-1)
        return jnp.sum(Li * y[:, None], axis=0)

    flops = {
        "cholesky": lambda n: n ** 3 / 3,
        "cholesky+solve": lambda n: n ** 3 / 3 + 4 * n ** 2,
        "2 triangular solves": lambda n: 2 * n ** 2,
        "gram MᵀDM": lambda n: 2 * m_rows * n ** 2,
        "matvec": lambda n: 2 * n ** 2,
        "matvec (mul+sum)": lambda n: 2 * n ** 2,
        "gram (mul+sum)": lambda n: 2 * m_rows * n ** 2,
        "cholesky+L⁻¹+2 matvecs": lambda n: n ** 3 / 3 + n ** 3 / 3 + 4 * n ** 2,
    }
    fns = {"cholesky": chol, "cholesky+solve": chol_solve, "2 triangular solves": trsv_pair,
           "gram MᵀDM": gram, "matvec": matvec,
           "matvec (mul+sum)": matvec_fused, "gram (mul+sum)": gram_fused, "cholesky+L⁻¹+2 matvecs": inv_then_matvecs}
    return fns, flops


def main():
    args = parse()
    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    dev = jax.devices()[0]
    hw = {"platform": dev.platform, "device": dev.device_kind, "cpu": platform.processor() or platform.machine(),
          "jax": jax.__version__, "dtype": args.dtype}
    print(f"# linalg probe: {hw}", flush=True)
    fns, flops = ops(jax, jnp, args.rows)
    rng = np.random.default_rng(0)
    rows = []
    for n in args.sizes:
        for batch in args.batches:
            M = rng.standard_normal((batch, args.rows, n))
            K = np.einsum("bmi,bmj->bij", M, M) + n * np.eye(n)
            r = rng.standard_normal((batch, n)) + 1.0
            data = [jnp.asarray(a, args.dtype) for a in (K, r, M)]
            for name, f in fns.items():
                g = jax.jit(jax.vmap(f))
                s = _median_s(g, *data, repeats=args.repeats)
                row = {"n": n, "batch": batch, "op": name, "ms": 1e3 * s, "us_per_matrix": 1e6 * s / batch,
                       "gflops": flops[name](n) * batch / s / 1e9}
                rows.append(row)
                print(json.dumps(row), flush=True)
    with open(args.out + ".json", "w") as fh:
        json.dump({"hardware": hw, "rows": rows}, fh, indent=1)
    lines = [f"Hardware: {hw['device']} ({hw['platform']}), jax {hw['jax']}, {args.dtype}", "",
             "| n | batch | op | ms / call | µs / matrix | GFLOP/s |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['n']} | {r['batch']} | {r['op']} | {r['ms']:.3f} | {r['us_per_matrix']:.2f} | {r['gflops']:.1f} |"
              for r in rows]
    with open(args.out + ".md", "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
