"""kamlog.fixed: each operation is the value its contract names, summed in the order it names.

The order is checked bit for bit against a plain Python loop (which is what "fixed order" means:
a library that summed pairwise or with SIMD lanes would differ in the last bit on these sizes).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from kamlog import fixed


def _sequential(rows):
    total = rows[0] * 0.0
    for row in rows:
        total = total + row
    return total


def test_exp_is_within_one_ulp_of_the_c_library_over_its_whole_range():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-708, 709, 100_000), rng.uniform(-1, 1, 50_000), rng.uniform(-1e-8, 1e-8, 1000)])
    got = fixed.exp(x)
    expected = np.array([math.exp(v) for v in x.tolist()])
    assert (np.abs(got - expected) <= np.spacing(expected)).all()
    special = fixed.exp(np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 800.0, -800.0, 709.7, -745.0]))
    assert special[:4].tolist() == [1.0, 1.0, math.inf, 0.0]
    assert math.isnan(special[4]) and special[5] == math.inf and special[6] == 0.0
    assert special[7] == pytest.approx(math.exp(709.7), rel=1e-15) and special[8] == 5e-324


@pytest.mark.parametrize("shape", [(200, 7), (200, 7, 7), (37, 2), (5, 1), (3,), (1, 4), (2, 3)])
def test_sum_rows_adds_the_rows_one_after_another(shape):
    a = np.random.default_rng(1).standard_normal(shape) * 10.0 ** np.random.default_rng(2).integers(-8, 8, shape)
    expected = _sequential(list(a))
    got = fixed.sum_rows(a)
    assert got.shape == a.shape[1:] and np.array_equal(got, expected)
    assert fixed.sum_rows(np.zeros((0, 3))).tolist() == [0.0, 0.0, 0.0]


def test_sum_columns_adds_the_columns_in_order():
    a = np.random.default_rng(3).standard_normal((500, 7)) * 1e3
    assert np.array_equal(fixed.sum_columns(a), _sequential(list(a.T)))


def test_cholesky_factorises_and_refuses_what_is_not_positive_definite():
    rng = np.random.default_rng(4)
    for _ in range(50):
        a = rng.standard_normal((7, 7))
        spd = a @ a.T + 1e-3 * np.eye(7)
        chol = fixed.cholesky(spd)
        assert chol is not None and np.allclose(chol, np.linalg.cholesky(spd), rtol=1e-9, atol=1e-12)
        assert np.array_equal(chol, np.tril(chol))
        b = rng.standard_normal(7)
        w = fixed.solve_lower(chol.tolist(), b.tolist())
        assert np.allclose(chol @ np.array(w), b, atol=1e-9)
        assert np.allclose(fixed.lower_matvec(chol.tolist(), b.tolist()), chol @ b, atol=1e-12)
    singular = np.ones((3, 3))
    assert fixed.cholesky(singular) is None
    assert fixed.cholesky(-np.eye(3)) is None
    assert fixed.cholesky(np.full((2, 2), np.nan)) is None
    assert fixed.cholesky(np.diag([1.0, np.inf])) is None


def test_inner_products_and_distances_sum_in_order():
    rng = np.random.default_rng(5)
    x = rng.standard_normal((60, 7))
    assert np.array_equal(fixed.pairwise_distances(x), pdist(x))  # pdist adds the coordinates in order too
    a, b = rng.standard_normal((40, 7)), rng.standard_normal((40, 7))
    assert np.array_equal(fixed.rowwise_dot(a, b), _sequential([a[:, k] * b[:, k] for k in range(7)]))
    assert fixed.dot(a[0], b[0]) == math.fsum((a[0] * b[0]).tolist())
    rotation = rng.standard_normal((3, 3))
    points = rng.standard_normal((3, 10))
    assert np.array_equal(
        fixed.matmul(rotation, points), _sequential([np.outer(rotation[:, k], points[k]) for k in range(3)])
    )
