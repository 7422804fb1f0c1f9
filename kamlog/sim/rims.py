"""Rim points of a surface point cloud: the paper's s(o) = ‖Σ_{‖p_i − o‖ ≤ r} (p_i − o)‖² > ζ (Sec. III-C).

:func:`detect_rims` takes an (n, 3) cloud (metres) and returns an (n,) bool mask of s(o) > ζ (all False
below 2 points). r and ζ may be given; by default r is the median distance to the ``DEFAULT_NEIGHBOURS``-th
nearest neighbour and ζ = (``DEFAULT_KAPPA`` · k̄ · r)², k̄ the median neighbourhood size at r, so that
the test means the same whatever the cloud's scale and density (r ≈ 22 mm on the catalogue's 5 mm
clouds). A cloud not of shape (n, 3), or :func:`default_radius` on fewer than 2 points, raises
``ValueError``. What κ selects on edges, walls, folds and handles, noise and density: docs/simulation.md.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from kamlog import fixed

DEFAULT_NEIGHBOURS = 120
DEFAULT_KAPPA = 0.18


def _as_cloud(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be an (n, 3) array, got shape {points.shape}")
    return points


def _pair_sums(points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Σ_{i∈N(o)} (p_i − o) and |N(o)| (o itself excluded) for every point o."""
    n = len(points)
    # Each unordered pair (i, j) within r adds p_j − p_i to o = p_i and p_i − p_j to o = p_j; the
    # point itself contributes 0. Summing over pairs with bincount keeps this in C.
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    diff = points[j] - points[i]
    sums = np.empty((n, 3))
    for axis in range(3):
        sums[:, axis] = np.bincount(i, diff[:, axis], minlength=n) - np.bincount(j, diff[:, axis], minlength=n)
    counts = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    return sums, counts


def rim_scores(points: np.ndarray, radius: float) -> np.ndarray:
    """The paper's rim score s(o) = ‖Σ_{i∈N(o)} (p_i − o)‖² for every point.

    Args:
        points: (n, 3) surface points.
        radius: neighbourhood radius r (same unit as the points).

    Returns:
        (n,) scores, in squared point units.
    """
    points = _as_cloud(points)
    if len(points) == 0:
        return np.zeros(0)
    sums, _ = _pair_sums(points, float(radius))
    return fixed.rowwise_dot(sums, sums)  # not einsum, whose sums follow the SIMD width


def default_radius(points: np.ndarray, neighbours: int = DEFAULT_NEIGHBOURS) -> float:
    """Default r: the median distance from a point to its ``neighbours``-th nearest neighbour."""
    points = _as_cloud(points)
    k = min(neighbours, len(points) - 1)
    if k < 1:
        raise ValueError("need at least 2 points to choose a rim radius")
    distances, _ = cKDTree(points).query(points, k=k + 1)
    return float(np.median(distances[:, k]))


def default_zeta(radius: float, neighbours: float = DEFAULT_NEIGHBOURS, kappa: float = DEFAULT_KAPPA) -> float:
    """ζ = (κ · k · r)² for a typical neighbourhood of k points: rim when ‖Σ (p_i − o)‖ > κ k r."""
    return float((kappa * neighbours * radius) ** 2)


def rim_parameters(points: np.ndarray, radius: float | None = None, zeta: float | None = None) -> tuple[float, float]:
    """Resolve (r, ζ): r defaults to :func:`default_radius`; ζ to :func:`default_zeta` with k the
    cloud's median neighbourhood size at that r (≈ ``DEFAULT_NEIGHBOURS`` when r is the default),
    so a given r, whatever the density, gets a consistent threshold."""
    points = _as_cloud(points)
    r = default_radius(points) if radius is None else float(radius)
    if zeta is None:
        _, counts = _pair_sums(points, r)
        zeta = default_zeta(r, float(np.median(counts)))
    return r, float(zeta)


def detect_rims(points: np.ndarray, radius: float | None = None, zeta: float | None = None) -> np.ndarray:
    """Mask of the rim points: s(o) > ζ (the paper's test).

    Args:
        points: (n, 3) surface points.
        radius: r; None = :func:`default_radius`.
        zeta: ζ; None = the default for that r (see :func:`rim_parameters`).

    Returns:
        (n,) bool mask, True for rim points.
    """
    points = _as_cloud(points)
    if len(points) < 2:
        return np.zeros(len(points), dtype=bool)
    r, z = rim_parameters(points, radius, zeta)
    return rim_scores(points, r) > z
