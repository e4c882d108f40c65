"""Small problems of the Maros–Meszaros convex QP test set, as dense `QP`s with their published optima.

The Maros–Meszaros collection (I. Maros, Cs. Meszaros, "A repository of convex quadratic programming
problems", Optimization Methods and Software 11–12, 1999; 138 problems, distributed with CUTEst as
QPS/SIF files) is the test set QP solver papers and benchmarks (OSQP, PIQP, ProxQP, qpbenchmark) are
measured on. No PyPI package ships its data (qpbenchmark, qpsolvers-benchmark and qpsolversbench were
checked: the data live in separate repositories), so the small problems below are transcribed from
their published algebraic definitions (Hock & Schittkowski, "Test examples for nonlinear programming
codes", 1981, for the HS problems; the QPS example of section 2 of the paper for QPTEST; the CUTE
SIF sources for GENHS28, TAME and ZECEVIC2). Each one agrees with the collection's size table
(rows M, variables N, nonzeros of A, quadratic variables, off-diagonals of Q), and its optimum is
checked against the list `OPT` of the collection's 00README.QP (BPMPD's values, 8 digits) and against
Clarabel in tests/test_qp_standard.py, so a transcription error shows up as a failing test.

Form (DESIGN.md §2 plus a constant)::

    min ½ xᵀPx + qᵀx + c0   s.t.   A x = b,   l ≤ C x ≤ u,   lb ≤ x ≤ ub

QPS row types map as E → a row of A; L, G (and ranges) → a row of C with an infinite other side.
`c0` is the objective constant of the QPS file (the negated RHS of the objective row): the published
optima include it, `solve_qp` does not see it.

`GENERATED` holds the collection's problems that are defined by a formula rather than by data, at the
sizes the collection uses: CVXQP1_S, CVXQP2_S, CVXQP3_S (N = 100, from Gould's SIF source CVXQP1.SIF and
its two variants, which differ only in the number of equality rows M = N/2, N/4, 3N/4) and KSIP (a
semi-infinite program discretized on 1001 points, N = 20). Their optima agree with OPT to 8 digits (so
the formulas are right, including the SIF rule that an index named twice in one group adds up); they
are too large for the padded vmap batch of the small problems and are solved one at a time. `MEDIUM`
holds the same family at the collection's next size, CVXQP1_M, CVXQP2_M, CVXQP3_M (N = 1000), whose
dense factors are 1000 × 1000.

Not included (their data are not known here exactly): DUALC1/2/5/8, LOTSCHD, QAFIRO and the larger
problems. GOULDQP2/3 are formula problems too, but the SIF sources at hand were rescaled after the
collection was made (GOULDQP3 from them is 2.0276 against OPT 2.0628), so they cannot be checked.
S268 is HS268 under another name.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from wbqp_jax.qp.problem import QP

INF = np.inf


@dataclasses.dataclass(frozen=True)
class Problem:
    name: str
    qp: QP                 # NumPy float64 fields; absent blocks are None
    c0: float              # objective constant
    opt: float             # published optimal objective (00README.QP, column OPT), c0 included
    x_opt: tuple | None = None   # a known exact minimizer, where the source gives one


def _qp(P, q, A=None, b=None, C=None, l=None, u=None, lb=None, ub=None) -> QP:
    arr = lambda v: None if v is None else np.asarray(v, np.float64)  # noqa: E731
    return QP(P=arr(P), q=arr(q), A=arr(A), b=arr(b), C=arr(C), l=arr(l), u=arr(u), lb=arr(lb), ub=arr(ub))


def hs21() -> Problem:
    # min 0.01 x1² + x2² − 100   s.t. 10 x1 − x2 ≥ 10,  2 ≤ x1 ≤ 50,  −50 ≤ x2 ≤ 50.   x* = (2, 0)
    return Problem("HS21", _qp(P=np.diag([0.02, 2.0]), q=[0.0, 0.0], C=[[10.0, -1.0]], l=[10.0], u=[INF],
                               lb=[2.0, -50.0], ub=[50.0, 50.0]), c0=-100.0, opt=-9.9960000e+01, x_opt=(2.0, 0.0))


def _hs35_qp(lb, ub) -> QP:
    # 9 − 8x1 − 6x2 − 4x3 + 2x1² + 2x2² + x3² + 2x1x2 + 2x1x3   s.t. x1 + x2 + 2x3 ≤ 3
    return _qp(P=[[4.0, 2.0, 2.0], [2.0, 4.0, 0.0], [2.0, 0.0, 2.0]], q=[-8.0, -6.0, -4.0],
               C=[[1.0, 1.0, 2.0]], l=[-INF], u=[3.0], lb=lb, ub=ub)


def hs35() -> Problem:
    # x ≥ 0; x* = (4/3, 7/9, 4/9), f* = 1/9
    return Problem("HS35", _hs35_qp([0.0, 0.0, 0.0], [INF, INF, INF]), c0=9.0, opt=1.1111111e-01,
                   x_opt=(4 / 3, 7 / 9, 4 / 9))


def hs35mod() -> Problem:
    # HS35 with x2 fixed at 0.5 (lb = ub: a fixed variable); f* = 1/4
    return Problem("HS35MOD", _hs35_qp([0.0, 0.5, 0.0], [INF, 0.5, INF]), c0=9.0, opt=2.5000000e-01)


def _hs5x_P_q(first: float):
    # (first·x1 − x2)² + (x2 + x3 − 2)² + (x4 − 1)² + (x5 − 1)², constant 4 + 1 + 1 = 6
    a = np.array([first, -1.0, 0.0, 0.0, 0.0])
    c = np.array([0.0, 1.0, 1.0, 0.0, 0.0])
    P = 2 * (np.outer(a, a) + np.outer(c, c))
    P[3, 3] += 2.0
    P[4, 4] += 2.0
    q = -4.0 * c + np.array([0.0, 0.0, 0.0, -2.0, -2.0])
    return P, q


_HS5X_A = [[1.0, 3.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0, -2.0], [0.0, 1.0, 0.0, 0.0, -1.0]]


def hs51() -> Problem:
    # x1 + 3x2 = 4, x3 + x4 − 2x5 = 0, x2 − x5 = 0; x* = (1, 1, 1, 1, 1), f* = 0
    P, q = _hs5x_P_q(1.0)
    return Problem("HS51", _qp(P, q, A=_HS5X_A, b=[4.0, 0.0, 0.0]), c0=6.0, opt=8.8817842e-16,
                   x_opt=(1.0, 1.0, 1.0, 1.0, 1.0))


def hs52() -> Problem:
    # (4x1 − x2)² + …; x1 + 3x2 = 0, …; f* = 1859/349
    P, q = _hs5x_P_q(4.0)
    return Problem("HS52", _qp(P, q, A=_HS5X_A, b=[0.0, 0.0, 0.0]), c0=6.0, opt=5.3266476e+00)


def hs53() -> Problem:
    # HS51's objective, HS52's constraints, −10 ≤ x ≤ 10; f* = 176/43
    P, q = _hs5x_P_q(1.0)
    return Problem("HS53", _qp(P, q, A=_HS5X_A, b=[0.0, 0.0, 0.0], lb=[-10.0] * 5, ub=[10.0] * 5),
                   c0=6.0, opt=4.0930233e+00)


def hs76() -> Problem:
    # x1² + ½x2² + x3² + ½x4² − x1x3 + x3x4 − x1 − 3x2 + x3 − x4
    # s.t. x1 + 2x2 + x3 + x4 ≤ 5, 3x1 + x2 + 2x3 − x4 ≤ 4, x2 + 4x3 ≥ 1.5, x ≥ 0;  f* = −103/22
    P = [[2.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 2.0, 1.0], [0.0, 0.0, 1.0, 1.0]]
    return Problem("HS76", _qp(P=P, q=[-1.0, -3.0, 1.0, -1.0],
                               C=[[1.0, 2.0, 1.0, 1.0], [3.0, 1.0, 2.0, -1.0], [0.0, 1.0, 4.0, 0.0]],
                               l=[-INF, -INF, 1.5], u=[5.0, 4.0, INF], lb=[0.0] * 4, ub=[INF] * 4),
                   c0=0.0, opt=-4.6818182e+00)


def hs118() -> Problem:
    # Σ_k 2.3 x_{3k+1} + 1e-4 x²_{3k+1} + 1.7 x_{3k+2} + 1e-4 x²_{3k+2} + 2.2 x_{3k+3} + 1.5e-4 x²_{3k+3}
    # s.t. −7 ≤ x_{3j+1} − x_{3j−2} ≤ 6, −7 ≤ x_{3j+2} − x_{3j−1} ≤ 7, −7 ≤ x_{3j+3} − x_{3j} ≤ 6
    #      (j = 1..4), the five sums x_{3k+1} + x_{3k+2} + x_{3k+3} ≥ 60, 50, 70, 85, 100, and the bounds below.
    n = 15
    P = np.diag(np.tile([2e-4, 2e-4, 3e-4], 5))
    q = np.tile([2.3, 1.7, 2.2], 5)
    C, l, u = [], [], []
    for j in range(1, 5):
        for off, hi in ((0, 6.0), (1, 7.0), (2, 6.0)):
            row = np.zeros(n)
            row[3 * j + off] = 1.0
            row[3 * (j - 1) + off] = -1.0
            C.append(row)
            l.append(-7.0)
            u.append(hi)
    for k, demand in enumerate((60.0, 50.0, 70.0, 85.0, 100.0)):
        row = np.zeros(n)
        row[3 * k:3 * k + 3] = 1.0
        C.append(row)
        l.append(demand)
        u.append(INF)
    lb = np.array([8.0, 43.0, 3.0] + [0.0] * 12)
    ub = np.array([21.0, 57.0, 16.0] + [90.0, 120.0, 60.0] * 4)
    return Problem("HS118", _qp(P, q, C=np.array(C), l=l, u=u, lb=lb, ub=ub), c0=0.0, opt=6.6482045e+02)


def hs268() -> Problem:
    # xᵀDx − 2dᵀx + 14463 s.t. five general inequalities; x* = (1, 2, −1, 3, −4), f* = 0 (BPMPD: 5.7e-7)
    D = np.array([[10197.0, -12454.0, -1013.0, 1948.0, 329.0],
                  [-12454.0, 20909.0, -1733.0, -4914.0, -186.0],
                  [-1013.0, -1733.0, 1755.0, 1089.0, -174.0],
                  [1948.0, -4914.0, 1089.0, 1515.0, -22.0],
                  [329.0, -186.0, -174.0, -22.0, 27.0]])
    d = np.array([-9170.0, 17099.0, -2271.0, -4336.0, -43.0])
    C = [[-1.0, -1.0, -1.0, -1.0, -1.0],
         [10.0, 10.0, -3.0, 5.0, 4.0],
         [-8.0, 1.0, -2.0, -5.0, 3.0],
         [8.0, -1.0, 2.0, 5.0, -3.0],
         [-4.0, -2.0, 3.0, -5.0, 1.0]]
    return Problem("HS268", _qp(2 * D, -2 * d, C=C, l=[-5.0, 20.0, -40.0, 11.0, -30.0], u=[INF] * 5),
                   c0=14463.0, opt=5.7310705e-07, x_opt=(1.0, 2.0, -1.0, 3.0, -4.0))


def genhs28() -> Problem:
    # Σ_{i=1}^{9} (x_i + x_{i+1})²  s.t.  x_i + 2x_{i+1} + 3x_{i+2} = 1 (i = 1..8), x free
    n = 10
    P = np.zeros((n, n))
    for i in range(n - 1):
        v = np.zeros(n)
        v[i] = v[i + 1] = 1.0
        P += 2 * np.outer(v, v)
    A = np.zeros((n - 2, n))
    for i in range(n - 2):
        A[i, i:i + 3] = [1.0, 2.0, 3.0]
    return Problem("GENHS28", _qp(P, np.zeros(n), A=A, b=np.ones(n - 2)), c0=0.0, opt=9.2717369e-01)


def qptest() -> Problem:
    # The QPS example of the paper: 1.5x1 − 2x2 + ½(8x1² + 4x1x2 + 10x2²)
    # s.t. 2x1 + x2 ≥ 2, −x1 + 2x2 ≤ 6, 0 ≤ x1 ≤ 20, x2 ≥ 0.  x* = (0.7625, 0.475), f* = 4.371875.
    # The example as printed carries an objective-row RHS of −4 (a constant +4); the published OPT is the
    # value without it (Clarabel: 4.371875 exactly), so c0 = 0 here.
    return Problem("QPTEST", _qp(P=[[8.0, 2.0], [2.0, 10.0]], q=[1.5, -2.0], C=[[2.0, 1.0], [-1.0, 2.0]],
                                 l=[2.0, -INF], u=[INF, 6.0], lb=[0.0, 0.0], ub=[20.0, INF]),
                   c0=0.0, opt=4.3718750e+00, x_opt=(0.7625, 0.475))


def tame() -> Problem:
    # (x − y)²  s.t.  x + y = 1, x, y ≥ 0;  x* = (½, ½), f* = 0
    return Problem("TAME", _qp(P=[[2.0, -2.0], [-2.0, 2.0]], q=[0.0, 0.0], A=[[1.0, 1.0]], b=[1.0],
                               lb=[0.0, 0.0], ub=[INF, INF]), c0=0.0, opt=0.0, x_opt=(0.5, 0.5))


def zecevic2() -> Problem:
    # −2x1 − 3x2 + 2x2²  s.t.  x1 + x2 ≤ 2, x1 + 4x2 ≤ 4, 0 ≤ x ≤ 10;  x* = (7/4, 1/4), f* = −33/8
    return Problem("ZECEVIC2", _qp(P=[[0.0, 0.0], [0.0, 4.0]], q=[-2.0, -3.0], C=[[1.0, 1.0], [1.0, 4.0]],
                                   l=[-INF, -INF], u=[2.0, 4.0], lb=[0.0, 0.0], ub=[10.0, 10.0]),
                   c0=0.0, opt=-4.1250000e+00, x_opt=(1.75, 0.25))


PROBLEMS = {p.name: p for p in (hs21(), hs35(), hs35mod(), hs51(), hs52(), hs53(), hs76(), hs118(), hs268(),
                                genhs28(), qptest(), tame(), zecevic2())}


def _cvxqp(name: str, n: int, m: int, opt: float) -> Problem:
    """CVXQP (Gould, CUTE): min Σᵢ (i/2)(x_i + x_j + x_k)² with j = (2i−1) mod n, k = (3i−1) mod n
    (1-based i, 0-based j, k), s.t. x_i + 2x_j' + 3x_k' = 6 for i ≤ m with j' = (4i−1) mod n,
    k' = (5i−1) mod n, and 0.1 ≤ x ≤ 10. Repeated indices add (x_i named twice counts twice)."""
    P = np.zeros((n, n))
    A = np.zeros((m, n))
    for i in range(1, n + 1):
        r = np.zeros(n)
        np.add.at(r, [i - 1, (2 * i - 1) % n, (3 * i - 1) % n], 1.0)
        P += i * np.outer(r, r)
        if i <= m:
            np.add.at(A[i - 1], [i - 1, (4 * i - 1) % n, (5 * i - 1) % n], [1.0, 2.0, 3.0])
    return Problem(name, _qp(P=P, q=np.zeros(n), A=A, b=np.full(m, 6.0), lb=np.full(n, 0.1),
                             ub=np.full(n, 10.0)), c0=0.0, opt=opt)


def ksip() -> Problem:
    """KSIP: min Σⱼ x_j²/(2j) + x_j/j (j = 1..20) s.t. Σⱼ t^(j−1) x_j ≥ sin t on t = 0, 1/1000, …, 1.
    The rows are those of a Vandermonde matrix: badly conditioned (columns t^18, t^19 nearly parallel)."""
    n = 20
    t = np.arange(1001) / 1000.0
    j = np.arange(1, n + 1, dtype=np.float64)
    return Problem("KSIP", _qp(P=np.diag(1.0 / j), q=1.0 / j, C=t[:, None] ** np.arange(n)[None, :],
                               l=np.sin(t), u=np.full(t.size, INF)), c0=0.0, opt=5.7579794e-01)


GENERATED = {p.name: p for p in (_cvxqp("CVXQP1_S", 100, 50, 1.1590718e+04),
                                 _cvxqp("CVXQP2_S", 100, 25, 8.1209405e+03),
                                 _cvxqp("CVXQP3_S", 100, 75, 1.1943432e+04), ksip())}
MEDIUM = {p.name: p for p in (_cvxqp("CVXQP1_M", 1000, 500, 1.0875116e+06),
                              _cvxqp("CVXQP2_M", 1000, 250, 8.2015543e+05),
                              _cvxqp("CVXQP3_M", 1000, 750, 1.3628287e+06))}


# The collection's size table (00README.QP): rows M of the constraint matrix, variables N, nonzeros NZ
# of the constraint matrix, quadratic variables QN, off-diagonal nonzeros QNZ of the lower triangle of Q.
SIZES = {
    "HS21": (1, 2, 2, 2, 0), "HS35": (1, 3, 3, 3, 2), "HS35MOD": (1, 3, 3, 3, 2),
    "HS51": (3, 5, 7, 5, 2), "HS52": (3, 5, 7, 5, 2), "HS53": (3, 5, 7, 5, 2), "HS76": (3, 4, 10, 4, 2),
    "HS118": (17, 15, 39, 15, 0), "HS268": (5, 5, 25, 5, 10), "GENHS28": (8, 10, 24, 10, 9),
    "QPTEST": (2, 2, 4, 2, 1), "TAME": (1, 2, 2, 2, 1), "ZECEVIC2": (2, 2, 4, 1, 0),
}


def sizes(qp: QP) -> tuple[int, int, int, int, int]:
    """(M, N, NZ, QN, QNZ) of `qp`, counted as the size table counts them."""
    rows = [M for M in (qp.A, qp.C) if M is not None]
    K = np.vstack(rows) if rows else np.zeros((0, qp.P.shape[0]))
    P = qp.P
    return (K.shape[0], P.shape[0], int(np.count_nonzero(K)), int(np.count_nonzero(np.abs(P).sum(axis=0))),
            int(np.count_nonzero(np.tril(P, -1))))

# ----------------------------------------------------------------------------------------------
# Variants that have no optimum (built from the problems above; not part of the collection).


def infeasible() -> dict[str, QP]:
    """Primal-infeasible variants, each infeasible for a different reason."""
    h35 = hs35().qp
    h118 = hs118().qp
    t = tame().qp
    return {
        # x ≥ 0 but x1 + x2 + 2x3 ≤ −1: a general row against the bounds
        "HS35-row": h35.replace(u=np.array([-1.0])),
        # first-period demand 100 but x1 + x2 + x3 ≤ 21 + 57 + 16 = 94
        "HS118-demand": h118.replace(l=np.where(np.arange(17) == 12, 100.0, h118.l)),
        # two contradictory equalities x + y = 1 and x + y = 2 (A rank deficient and inconsistent)
        "TAME-eq": t.replace(A=np.array([[1.0, 1.0], [1.0, 1.0]]), b=np.array([1.0, 2.0])),
    }


def contradictory_bounds() -> QP:
    """HS21 with 2 ≤ x1 ≤ 1. Concrete input is rejected with ValueError; traced input must give a status."""
    h21 = hs21().qp
    return h21.replace(ub=np.array([1.0, 50.0]))


def unbounded() -> dict[str, QP]:
    """Dual-infeasible (unbounded below) variants."""
    z = zecevic2().qp
    g = genhs28().qp
    # ZECEVIC2 with x1's cost reversed (+2x1) and its lower bound dropped: x1 → −∞ stays feasible
    zec = z.replace(q=np.array([2.0, -3.0]), lb=np.array([-INF, 0.0]))
    # GENHS28 without its equalities, with a cost along null(P) = span{(1, −1, 1, …, −1)}
    v = np.array([(-1.0) ** i for i in range(10)])
    gen = g.replace(q=-v, A=None, b=None)
    return {"ZECEVIC2-free": zec, "GENHS28-ray": gen}

