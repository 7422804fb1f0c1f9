"""Rim detection on a surface point cloud (Zech, Xiong, Piater, Sec. III-C, the rim heuristic).

The paper scores every point o of the object's point cloud by how lopsided its neighbourhood is::

    s(o) = ‖ Σ_{i ∈ N(o)} (p_i − o) ‖²,    N(o) = { i : ‖p_i − o‖ ≤ r },

and calls o a rim point when s(o) > ζ. On a flat or gently curved patch the neighbours surround o
and the sum nearly cancels; where the surface ends or folds back (the lip of a plate, the top edge
of a pitcher, a thin handle) all neighbours lie on one side and the sum is large.

Scale. ``Σ (p_i − o)`` has magnitude |N| · r · δ, where δ ∈ [0, 1] is the offset of the
neighbourhood's centroid from o in units of r. So s(o) grows with |N|² r², and a fixed ζ means
nothing without the point density. Both parameters are exposed; the defaults are derived from the
cloud itself so that they follow its scale and density:

* ``r``: the median, over all points, of the distance to the k-th nearest neighbour with
  k = ``DEFAULT_NEIGHBOURS`` (= 120). A typical neighbourhood then holds k points whatever the
  density or the object's size (the catalogue's clouds, 5 mm apart, give r ≈ 22 mm).
* ``ζ = (κ · k̄ · r)²`` with κ = ``DEFAULT_KAPPA`` (= 0.18) and k̄ the cloud's median
  neighbourhood size at r (= k for the default r): o is a rim point when ‖Σ‖ > κ k̄ r, i.e. roughly
  when its neighbours' centroid is off by more than κ·r. This keeps the paper's test s(o) > ζ
  literally and only chooses ζ; a user-given r gets the ζ that means the same at that r.

What κ = 0.18 selects (continuum limit; k = the count of a typical neighbourhood, which for a cloud
of a thin-walled object covers both faces of the wall, k/2 on each):

* The free boundary of a single sheet, at distance x = u·r inside it:
  δ = (2 / 3π)(1 − u²)^{3/2} = 0.212 (1 − u²)^{3/2} > 0.18 for u < 0.32 — a band 0.3 r wide along
  the boundary is rim, the rest of a flat disk is not.
* The edge of a thin wall (a plate's lip, a pitcher's open top): each face is a half-disc of k/4
  points, together again δ ≈ 0.212 (1 − u²)^{3/2} plus a little from the end face (the catalogue
  lips measure δ ≈ 0.21, 5–95 % range 0.18–0.25).
* The other face of a wall of thickness t < r pulls the centroid across: δ = (t / 2r)(1 − t²/r²)
  (0.09 for a 4 mm wall at r = 22 mm). Its maximum, 0.19 at t = r/√3, just exceeds κ: walls
  0.45 r–0.7 r thick (10–15 mm at the catalogue's r) would be rim everywhere.
* A fold where the surface turns by α: δ ≈ 0.424 sin(α/2), plus the thickness term when o is on
  the convex side. Sharp folds of more than about 25° (thick walls) to 50° (single sheets) within r
  are rim; filleting spreads a turn and lowers δ. The catalogue's plates turn ≤ 20° on large
  fillets, so their only rim is the lip; pans and pitchers turn 60–90° at their bottom edge, which
  is therefore rim as well as their lips and handles.
* A tube of radius a < r (a handle): δ ≈ 2 (a / r)² (≈ 0.3 for a 9–11 mm handle at r = 22 mm).
* A smoothly curved sheet of curvature radius R ≫ r: δ ≈ r / (4R), not rim (0.07 for the pitcher).

Noise. Random (i.i.d.) sampling adds a random centroid offset with per-component standard deviation
1/(2√k) (0.046 for k = 120): on a single flat sheet the rate of false rim points is
exp(−2 k κ²) = 4·10⁻⁴, but on a thin wall, whose thickness term already uses half the margin, it
rises to a few per cent. Evenly spaced clouds (what :mod:`kamlog.sim.objects` samples) have a much
smaller offset. For an i.i.d. or noisy user cloud raise k (the noise falls as 1/√k; r grows as √k)
or κ. Position noise σ along the normal adds about σ²/r to δ on average.

Density. With k fixed, a denser cloud gets a smaller r, and on a thin wall the thickness term
t/(2r) grows: the catalogue plate stays clean from 2500 to 6000 points (r = 30 … 19 mm) but at 9000
points (r = 16 mm, t/2r = 0.13) its underside bend turns rim. For dense clouds of thin-walled
objects keep r ≳ 5 t by passing ``radius`` (ζ then follows from the neighbourhood size at that r).
``tests/test_rims.py`` checks the boundary, density and noise statements numerically.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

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
    return np.einsum("ij,ij->i", sums, sums)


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
