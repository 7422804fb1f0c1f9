"""Fixed-order arithmetic: the sampler's small linear algebra with one result on every machine.

BLAS, LAPACK and numpy's SIMD dispatch sum in an order chosen at run time by the CPU (or
``OPENBLAS_CORETYPE``), so their last bit, and with it an MCMC chain, depends on the machine. Here
every result is built from correctly rounded IEEE 754 operations (``+ − × ÷ √``, ``rint``, ``ldexp``)
in an order fixed by the code, or from ``math.fsum``, so one input gives one output whatever the
kernel, thread count or SIMD level (docs/reproduce.md, "One seed, one run").
"""

from __future__ import annotations

import math

import numpy as np

# exp: x = n·ln 2 + r with |r| ≤ ln 2 / 2, ln 2 split in two (fdlibm's e_exp.c) so that n·LN2_HI is exact
# for |n| < 2**20; e^r by its Taylor series to r¹³/13! (truncation below 5e-18 relative), then 2ⁿ exactly.
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_EXP_COEFFICIENTS = tuple(1.0 / math.factorial(k) for k in range(13, -1, -1))  # 1/13!, 1/12!, ..., 1
_EXP_LOW = -746.0  # e^x rounds to 0 below (and n stays an int32)
_EXP_HIGH = 710.0  # e^x overflows to inf above


def exp(x: np.ndarray) -> np.ndarray:
    """e^x element by element, within 2 ulp of the exact value (a new array; NaN stays NaN)."""
    x = np.clip(x, _EXP_LOW, _EXP_HIGH)
    n = np.rint(x * _INV_LN2)
    r = x - n * _LN2_HI
    r -= n * _LN2_LO
    p = np.full_like(r, _EXP_COEFFICIENTS[0])
    for c in _EXP_COEFFICIENTS[1:]:
        p *= r
        p += c
    with np.errstate(over="ignore"):  # x ≥ 709.79 gives inf, as exp does
        return np.ldexp(p, np.nan_to_num(n).astype(np.int32))


def sum_rows(a: np.ndarray) -> np.ndarray:
    """Σ_i a[i] over the first axis, by a fixed pairwise tree of element-wise additions."""
    while a.shape[0] > 1:
        half = a.shape[0] // 2
        summed = a[:half] + a[half : 2 * half]
        a = np.concatenate((summed, a[2 * half :])) if a.shape[0] % 2 else summed
    return a[0].copy() if a.shape[0] else np.zeros(a.shape[1:])


def dot(a: np.ndarray, b: np.ndarray) -> float:
    """aᵀb of two 1-D vectors: the correctly rounded sum of the rounded products."""
    return math.fsum((a * b).tolist())


def norm(a: np.ndarray) -> float:
    """‖a‖ of a 1-D vector: √(aᵀa) with :func:`dot`."""
    return math.sqrt(dot(a, a))


def cholesky(a: np.ndarray) -> np.ndarray | None:
    """The lower Cholesky factor L of a symmetric matrix (LLᵀ = a), or None when a is not positive
    definite (or not finite). Row by row (Cholesky–Banachiewicz), each sum in column order."""
    rows = a.tolist()
    d = len(rows)
    chol = [[0.0] * d for _ in range(d)]
    for i in range(d):
        row_i, chol_i = rows[i], chol[i]
        for j in range(i + 1):
            chol_j = chol[j]
            s = row_i[j]
            for k in range(j):
                s -= chol_i[k] * chol_j[k]
            if i == j:
                if not 0.0 < s < math.inf:
                    return None
                chol_i[i] = math.sqrt(s)
            else:
                chol_i[j] = s / chol_j[j]
    return np.array(chol)


def lower_matvec(chol: list[list[float]], v: list[float]) -> list[float]:
    """Lv for a lower-triangular L given as rows (each sum in column order)."""
    out = []
    for i, row in enumerate(chol):
        s = 0.0
        for k in range(i + 1):
            s += row[k] * v[k]
        out.append(s)
    return out


def solve_lower(chol: list[list[float]], b: list[float]) -> list[float]:
    """w with Lw = b for a lower-triangular L given as rows (forward substitution)."""
    w: list[float] = []
    for i, row in enumerate(chol):
        s = b[i]
        for k in range(i):
            s -= row[k] * w[k]
        w.append(s / row[i])
    return w


def pairwise_distances(x: np.ndarray) -> np.ndarray:
    """The Euclidean distances ‖x_i − x_j‖ of the rows i < j of x (m × d), in ``scipy.spatial.distance.pdist``'s
    order; each squared distance summed over the coordinates in order."""
    m = x.shape[0]
    i, j = np.triu_indices(m, 1)
    squared = np.zeros(i.shape[0])
    for column in x.T:
        delta = column[i] - column[j]
        delta *= delta
        squared += delta
    return np.sqrt(squared)


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for small operands (vector or matrix on either side; two vectors give a 0-d array, see
    :func:`dot`), each sum over the shared index in order.

    Costs one element-wise multiply-add per shared index: meant for 3-D poses and contact sets (shared
    index of 3 to 7), where ``@`` would call BLAS.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim == 1:
        out = a[0] * b[0]
        for k in range(1, a.shape[0]):
            out = out + a[k] * b[k]
        return np.asarray(out)
    columns = a.T
    out = columns[0][:, None] * b[0] if b.ndim > 1 else columns[0] * b[0]
    for k in range(1, columns.shape[0]):
        out = out + (columns[k][:, None] * b[k] if b.ndim > 1 else columns[k] * b[k])
    return out


def rowwise_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Σ_k a[:, k]·b[:, k] for each row (``np.einsum("ij,ij->i", a, b)``), the sum over k in order."""
    out = a[:, 0] * b[:, 0]
    for k in range(1, a.shape[1]):
        out = out + a[:, k] * b[:, k]
    return out
