"""Batched factor-and-solve of the interior point's step matrices: `cholesky="xla"` against `"fused"`.

One call = factor a batch of SPD matrices (the sizes of the WBC levels' K_p and Schur matrices) and
solve with one vector and with an n × m right-hand side (X = K_p⁻¹Aᵀ in the Schur step), under
`jit(vmap)`. The fused kernel is also swept over Triton's `num_warps`. Reports the median time per
batch and per lane, and the worst relative error against a float64 NumPy solve.

    python benchmarks/cholesky.py --batch 4096 --sizes 68 110 --dtype float32 --out benchmarks/out/cholesky
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np


def parse():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--sizes", type=int, nargs="+", default=[40, 68, 110])
    ap.add_argument("--rhs", type=int, default=40, help="columns of the matrix right-hand side")
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    ap.add_argument("--warps", type=int, nargs="*", default=[4, 8, 16], help="num_warps of the fused kernel")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--out", default="benchmarks/out/cholesky", help="output prefix: PREFIX.json")
    return ap.parse_args()


def spd_batch(rng, batch, n, dtype, cond=1e4):
    """SPD matrices with eigenvalues log-spaced over `cond` (the step matrices' spread after boosting)."""
    Q, _ = np.linalg.qr(rng.standard_normal((batch, n, n)))
    ev = np.logspace(0, np.log10(cond), n)
    return ((Q * ev[None, None, :]) @ Q.transpose(0, 2, 1)).astype(dtype)


def timed(f, *args, repeats):
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(f(*args))
    compile_s = time.perf_counter() - t0
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t0)
    return compile_s, statistics.median(ts)


def main():
    args = parse()
    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from wbqp_jax.qp import cholesky

    dev = jax.devices()[0]
    print(f"# cholesky benchmark: {dev.device_kind} ({jax.default_backend()}), jax {jax.__version__}, "
          f"{args.dtype}, batch {args.batch}", flush=True)
    rng = np.random.default_rng(0)
    rows = []
    for n in args.sizes:
        M = spd_batch(rng, args.batch, n, args.dtype)
        r = rng.standard_normal((args.batch, n)).astype(args.dtype)
        R = rng.standard_normal((args.batch, n, args.rhs)).astype(args.dtype)
        ref = np.linalg.solve(M.astype(np.float64), R.astype(np.float64))
        Mj, rj, Rj = (jax.device_put(jnp.asarray(a), dev) for a in (M, r, R))
        # xla+inv: cuSOLVER's factor, one triangular inversion, then solves by products (isolates
        # what the batched triangular solves cost)
        variants = [("xla", None), ("xla+inv", None)] + [("fused", w) for w in args.warps]
        for method, warps in variants:
            def one(M, r, R, method=method, warps=warps):
                if method == "xla":
                    F = cholesky.factor(M, "xla")
                elif method == "xla+inv":
                    L = cholesky.factor(M, "xla").T
                    W = jax.scipy.linalg.solve_triangular(L, jnp.eye(n, dtype=M.dtype), lower=True)
                    F = cholesky.Factor(W, "fused")
                else:
                    F = cholesky.Factor(cholesky._inverse_factor(M, warps), "fused")
                return cholesky.solve(F, r), cholesky.solve(F, R)

            f = jax.jit(jax.vmap(one))
            try:
                compile_s, t = timed(f, Mj, rj, Rj, repeats=args.repeats)
                X = np.asarray(f(Mj, rj, Rj)[1], np.float64)
                err = float(np.max(np.abs(X - ref)) / np.max(np.abs(ref)))
            except Exception as e:  # a kernel that does not compile for this size is a result too
                print(f"n {n} {method} warps {warps}: failed: {type(e).__name__}: {str(e)[:300]}", flush=True)
                continue
            row = dict(n=n, method=method, warps=warps, compile_s=compile_s, ms=1e3 * t,
                       us_per_lane=1e6 * t / args.batch, rel_err=err)
            rows.append(row)
            print(f"n {n:4d} {method:7s} warps {str(warps):4s}  {1e3 * t:8.3f} ms  {1e6 * t / args.batch:7.3f} µs/lane  "
                  f"err {err:.1e}  (compile {compile_s:.1f} s)", flush=True)
    with open(args.out + ".json", "w") as fh:
        json.dump(dict(device=dev.device_kind, jax=jax.__version__, dtype=args.dtype, batch=args.batch,
                       rhs=args.rhs, rows=rows), fh, indent=1)


if __name__ == "__main__":
    main()
