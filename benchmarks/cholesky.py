"""Batched factor-and-solve of the interior point's step matrices: `cholesky="xla"`, `"fused"`, `"triton"`.

Three timings per method under `jit(vmap)`, each the median of `--repeats` calls: factor a batch of SPD
matrices (the sizes of the WBC levels' K_p and Schur matrices), one vector solve (from `--chain` dependent
solves in one call, as refinement makes them), and one solve with an n × m right-hand side (X = K_p⁻¹Aᵀ
in the Schur step). Methods: xla (cuSOLVER/cuBLAS), xla+inv and fused+mm (solves by products after
either factor), fused (the solve kernel for vectors) swept over Triton's `num_warps`, and triton
(cuSOLVER's factor, the row-sweep kernels for vectors) swept over rows-per-load × `num_warps`. The
errors are the worst relative ones of the matrix and of one vector solve against float64 NumPy.

    python benchmarks/cholesky.py --batch 4096 --sizes 68 110 --dtype float32 --out benchmarks/out/cholesky
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from hierarchy import timed  # this folder is on the path when the script runs


def parse():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 68, 110])
    ap.add_argument("--rhs", type=int, default=6, help="columns of the matrix right-hand side (m_eq of the WBC levels: 6)")
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    ap.add_argument("--warps", type=int, nargs="*", default=[4, 8, 16], help="num_warps of the fused kernel")
    ap.add_argument("--sweep", type=str, nargs="*", default=["8x1", "4x1", "16x1", "8x2"],
                    help="BLOCKxWARPS of the triton row-sweep kernel (rows loaded at once, num_warps)")
    ap.add_argument("--forward-rhs", type=int, nargs="*", default=[6, 48],
                    help="columns of L⁻¹R timed alone (Y = L⁻¹Aᵀ: m_eq of the reduced and full levels)")
    ap.add_argument("--forward-columns", type=int, nargs="*", default=[4, 8, 16],
                    help="columns per program of the triton column-block kernel")
    ap.add_argument("--chain", type=int, default=8, help="dependent vector solves per timed call")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--out", default="benchmarks/out/cholesky", help="output prefix: PREFIX.json")
    return ap.parse_args()


def spd_batch(rng, batch, n, dtype, cond=1e4):
    """SPD matrices with eigenvalues log-spaced over `cond` (the step matrices' spread after boosting)."""
    Q, _ = np.linalg.qr(rng.standard_normal((batch, n, n)))
    ev = np.logspace(0, np.log10(cond), n)
    return ((Q * ev[None, None, :]) @ Q.transpose(0, 2, 1)).astype(dtype)


def make_factor(cholesky, M, method, warps):
    import jax
    import jax.numpy as jnp

    if method == "xla":
        return cholesky.factor(M, "xla")
    if method == "xla+inv":
        L = cholesky.factor(M, "xla").T
        W = jax.scipy.linalg.solve_triangular(L, jnp.eye(M.shape[-1], dtype=M.dtype), lower=True)
        return cholesky.Factor(W, "fused", M.shape[-1])
    if method == "fused+mm":
        return cholesky.factor(M, "fused")
    if method == "triton":
        return cholesky.factor(M, "triton")
    return cholesky.Factor(cholesky._inverse_factor(M, warps), "fused", M.shape[-1])  # fused, num_warps


def solver_of(cholesky, method, warps=None):
    if method == "triton" and warps is not None:
        block, num_warps = warps

        def sweep_solve(F, r):
            if r.ndim > 1:
                return cholesky.solve(F, r)
            kw = dict(block=block, num_warps=num_warps, interpret=cholesky._interpret())
            return cholesky.sweep_kernel("backward", F.T, cholesky.sweep_kernel("forward", F.T, r, **kw), **kw)

        return sweep_solve
    return cholesky.product_solve if method in ("xla+inv", "fused+mm") else cholesky.solve


def chained_solves(cholesky, F, r, method, chain, warps=None):
    """`chain` dependent vector solves (as refinement makes them), so one call times many."""
    solve = solver_of(cholesky, method, warps)
    x = solve(F, r)
    for _ in range(chain - 1):
        x = solve(F, r + 1e-3 * x)
    return x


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
        ref_v = np.linalg.solve(M.astype(np.float64), r.astype(np.float64)[..., None])[..., 0]
        Mj, rj, Rj = (jax.device_put(jnp.asarray(a), dev) for a in (M, r, R))
        # xla+inv: cuSOLVER's factor, one triangular inversion, then solves by products (isolates
        # what the batched triangular solves cost)
        # fused+mm: the fused factor with the vector solved by products instead of the solve kernel
        variants = ([("xla", None), ("xla+inv", None), ("fused+mm", None)]
                    + [("fused", w) for w in args.warps]
                    + [("triton", tuple(int(v) for v in bw.split("x"))) for bw in args.sweep])
        for method, warps in variants:
            fac = jax.jit(jax.vmap(lambda M, method=method, warps=warps: make_factor(cholesky, M, method, warps)))
            vsolve = jax.jit(jax.vmap(lambda F, r, method=method, warps=warps:
                                      chained_solves(cholesky, F, r, method, args.chain, warps)))
            msolve = jax.jit(jax.vmap(lambda F, R, method=method, warps=warps: solver_of(cholesky, method, warps)(F, R)))
            try:
                c_f, t_f, F = timed(fac, (Mj,), args.repeats)
                c_v, t_v, _ = timed(vsolve, (F, rj), args.repeats)
                c_m, t_m, X = timed(msolve, (F, Rj), args.repeats)
                X = np.asarray(X, np.float64)
                err = float(np.max(np.abs(X - ref)) / np.max(np.abs(ref)))
                x1 = np.asarray(jax.jit(jax.vmap(lambda F, r, method=method, warps=warps:
                                                 solver_of(cholesky, method, warps)(F, r)))(F, rj), np.float64)
                err_v = float(np.max(np.abs(x1 - ref_v)) / np.max(np.abs(ref_v)))
            except Exception as e:  # a kernel that does not compile for this size is a result too
                print(f"n {n} {method} warps {warps}: failed: {type(e).__name__}: {str(e)[:300]}", flush=True)
                continue
            row = dict(n=n, method=method, warps=warps, factor_ms=t_f, vector_solve_ms=t_v / args.chain,
                       matrix_solve_ms=t_m, rel_err=err, vector_rel_err=err_v, compile_s=c_f + c_v + c_m)
            rows.append(row)
            print(f"n {n:4d} {method:8s} warps {str(warps):4s}  factor {t_f:7.3f} ms  "
                  f"vector solve {t_v / args.chain:7.3f} ms  {args.rhs}-column solve {t_m:7.3f} ms  "
                  f"err {err:.1e} / {err_v:.1e}  (compile {c_f + c_v + c_m:.1f} s)", flush=True)
    rows += forward_matrix_rows(args, cholesky, rng, dev)
    with open(args.out + ".json", "w") as fh:
        json.dump(dict(device=dev.device_kind, jax=jax.__version__, dtype=args.dtype, batch=args.batch,
                       rhs=args.rhs, rows=rows), fh, indent=1)


def forward_matrix_rows(args, cholesky, rng, dev):
    """L⁻¹R alone (the Schur step's Y = L⁻¹Aᵀ): XLA's triangular solve (cuBLAS' trsm on a GPU) against
    the column-block row sweep at several block widths."""
    import jax
    import jax.numpy as jnp

    rows = []
    for n in args.sizes:
        L = np.linalg.cholesky(spd_batch(rng, args.batch, n, "float64")).astype(args.dtype)
        Lj = jax.device_put(jnp.asarray(L), dev)
        for m in args.forward_rhs:
            R = rng.standard_normal((args.batch, n, m)).astype(args.dtype)
            ref = np.linalg.solve(L.astype(np.float64), R.astype(np.float64))
            Rj = jax.device_put(jnp.asarray(R), dev)
            variants = [("xla", None)] + [("triton", c) for c in args.forward_columns]
            for method, c in variants:
                if method == "xla":
                    f = jax.jit(jax.vmap(lambda L, R: jax.scipy.linalg.solve_triangular(L, R, lower=True)))
                else:
                    f = jax.jit(jax.vmap(lambda L, R, c=c: cholesky.sweep_columns_kernel(
                        L, R, columns=c, interpret=cholesky._interpret())))
                try:
                    c_t, t, X = timed(f, (Lj, Rj), args.repeats)
                except Exception as e:
                    print(f"n {n} L⁻¹R m {m} {method} {c}: failed: {type(e).__name__}: {str(e)[:300]}", flush=True)
                    continue
                err = float(np.max(np.abs(np.asarray(X, np.float64) - ref)) / np.max(np.abs(ref)))
                rows.append(dict(n=n, kind="forward_matrix", rhs=m, method=method, columns=c, ms=t, rel_err=err,
                                 compile_s=c_t))
                print(f"n {n:4d} L⁻¹R with {m:3d} columns  {method:6s} columns/program {str(c):4s}  {t:7.3f} ms  "
                      f"err {err:.1e}", flush=True)
    return rows


if __name__ == "__main__":
    main()
