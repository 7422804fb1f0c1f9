"""Fixed-order arithmetic: the sampler's small linear algebra with one result on every machine.

BLAS, LAPACK and numpy's SIMD dispatch sum in an order chosen at run time by the CPU (or
``OPENBLAS_CORETYPE``), so their last bit, and with it an MCMC chain, depends on the machine. Here
every result is built from correctly rounded IEEE 754 operations (``+ − × ÷ √``, ``rint``, ``ldexp``)
in an order fixed by the code, or from ``math.fsum``, so one input gives one output whatever the
kernel, thread count or SIMD level (docs/reproduce.md, "One seed, one run").
"""

from __future__ import annotations

import math
import operator
from decimal import Decimal

import numpy as np

# exp: x = (64m + j)·ln 2/64 + r with |r| ≤ ln 2/128, ln 2/64 split in two (as fdlibm's e_exp.c splits ln 2)
# so that n·hi is exact for |n| < 2**25; e^x = 2^m · (t + t·(e^r − 1)) with t = 2^(j/64) from a table of the
# doubles nearest it, and e^r − 1 by its Taylor series to r⁵/5! (truncation below 4e-17 of the result).
_LN2_64_HI = 0.693147180369123816490 / 64
_LN2_64_LO = 1.90821492927058770002e-10 / 64
_INV_LN2_64 = 64 / 0.693147180559945309417232
_EXPM1_COEFFICIENTS = tuple(1.0 / math.factorial(k) for k in range(4, 0, -1))  # 1/4!, 1/3!, 1/2!, 1
_EXP_TABLE = np.array([float(Decimal(2) ** (Decimal(j) / 64)) for j in range(64)])  # in software, not libm
_EXP_LOW = -746.0  # e^x rounds to 0 below (and n stays an int32)
_EXP_HIGH = 710.0  # e^x overflows to inf above


def exp(x: np.ndarray) -> np.ndarray:
    """e^x element by element, within 1 ulp of glibc's ``exp`` (a new array; NaN stays NaN)."""
    with np.errstate(over="ignore", invalid="ignore"):  # x ≥ 709.79 gives inf, as exp does; NaN casts to any n
        x = np.minimum(np.maximum(x, _EXP_LOW), _EXP_HIGH)
        n = np.rint(x * _INV_LN2_64)
        r = x - n * _LN2_64_HI
        r -= n * _LN2_64_LO
        expm1 = r * (1.0 / 120.0)
        for c in _EXPM1_COEFFICIENTS:
            expm1 += c
            expm1 *= r
        whole = n.astype(np.int64)
        t = _EXP_TABLE[whole & 63]
        expm1 *= t
        expm1 += t
        return np.ldexp(expm1, whole >> 6)


def sum_rows(a: np.ndarray) -> np.ndarray:
    """Σ_i a[i] over the first axis, one row after another (a new array).

    numpy adds along a slow axis row by row with element-wise additions (its pairwise summation and
    SIMD reductions run only along the fast axis in memory), so a C-contiguous (n, k ≥ 2) view sums in
    the fixed order i = 0, 1, …; a 1-D input, whose only axis is the fast one, is summed in Python.
    """
    rows = a.shape[0]
    if rows == 0:
        return np.zeros(a.shape[1:])
    if a.ndim == 1:
        return np.asarray(_sequential(a.tolist()))
    flat = np.ascontiguousarray(a).reshape(rows, -1)
    if flat.shape[1] < 2:  # a single column is the fast axis: add it in Python
        return np.array([_sequential(flat[:, 0].tolist())]).reshape(a.shape[1:])
    return np.add.reduce(flat, axis=0).reshape(a.shape[1:])


def sum_columns(a: np.ndarray) -> np.ndarray:
    """Σ_k a[:, k] for each row of a 2-D array, the columns added in order (see :func:`sum_rows`)."""
    return sum_rows(np.ascontiguousarray(a.T))


def _sequential(values: list[float]) -> float:
    total = 0.0
    for v in values:
        total += v
    return total


def dot(a: np.ndarray, b: np.ndarray) -> float:
    """aᵀb of two 1-D vectors: the correctly rounded sum of the rounded products."""
    return math.fsum((a * b).tolist())


def norm(a: np.ndarray) -> float:
    """‖a‖ of a 1-D vector: √(aᵀa) with :func:`dot`."""
    return math.sqrt(dot(a, a))


def cholesky(a: np.ndarray) -> np.ndarray | None:
    """The lower Cholesky factor L of a symmetric matrix (LLᵀ = a), or None when a is not positive
    definite (or not finite). Row by row (Cholesky–Banachiewicz), each inner product summed in order."""
    rows = a.tolist()
    d = len(rows)
    chol = [[0.0] * d for _ in range(d)]
    for i in range(d):
        row_i, chol_i = rows[i], chol[i]
        for j in range(i):
            chol_j = chol[j]
            chol_i[j] = (row_i[j] - _inner(chol_i[:j], chol_j)) / chol_j[j]
        s = row_i[i] - _inner(chol_i[:i], chol_i)
        if not 0.0 < s < math.inf:
            return None
        chol_i[i] = math.sqrt(s)
    return np.array(chol)


def _inner(a: list[float], b: list[float]) -> float:
    """Σ_k a_k·b_k over the shorter list, in order (``sum`` of floats adds one after another in C)."""
    return sum(map(operator.mul, a, b), 0.0)


def lower_matvec(chol: list[list[float]], v: list[float]) -> list[float]:
    """Lv for a lower-triangular L given as rows (each sum in column order)."""
    return [_inner(row, v[: i + 1]) for i, row in enumerate(chol)]


def solve_lower(chol: list[list[float]], b: list[float]) -> list[float]:
    """w with Lw = b for a lower-triangular L given as rows (forward substitution)."""
    w: list[float] = []
    for i, row in enumerate(chol):
        w.append((b[i] - _inner(row, w)) / row[i])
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
