"""Grasp quality: the Ferrari–Canny L1 ε of the grasp wrench space (the paper's μ_GWS), GraspIt!'s normalisation.

:func:`epsilon_l1` takes contact positions and unit normals (object frame, normals pointing into the
object), the centre of mass, the object's max radius ρ (m) and μ, and returns ε ≥ 0: unit normal
forces, ``DEFAULT_EDGES``-edge friction cones, torques divided by ρ; 0 without force closure. ε is
invariant under rigid motions and reflections of the contact set and under permutations of it.
Degenerate sets never raise (invalid contacts are dropped; < 2 contacts, a wrench set that does not
span R⁶ or a Qhull failure give 0); bad parameters (μ < 0, ρ ≤ 0, edges < 3) raise ``ValueError``.
The normalisation, the tangent basis and the friction default: docs/simulation.md.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from kamlog import fixed

try:  # the Qhull run behind ConvexHull, without the volume and area ConvexHull computes on top
    from scipy.spatial._qhull import _Qhull
except ImportError:  # a SciPy that moved its private Qhull wrapper (tests/test_quality_qhull.py)
    _Qhull = None

DEFAULT_MU = 1.0
DEFAULT_EDGES = 8
# Relative tolerance below which the centred wrench matrix is considered rank deficient.
_RANK_TOL = 1e-9


def tangent_basis(normals: np.ndarray, lever: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Right-handed tangents (t₁, t₂) per contact: t₁ along the tangential part of ``lever``.

    Args:
        normals: (N, 3) unit normals.
        lever: (N, 3) vectors p − c.

    Returns:
        (t1, t2), each (N, 3), with t2 = n × t1.
    """
    t1 = lever - fixed.rowwise_dot(lever, normals)[:, None] * normals  # not einsum: SIMD-width sums
    length = np.linalg.norm(t1, axis=1)
    scale = np.maximum(np.linalg.norm(lever, axis=1), 1.0)
    parallel = length <= 1e-9 * scale
    if parallel.any():
        # p − c along n (e.g. a sphere's centre): use the coordinate axis least aligned with n.
        n = normals[parallel]
        axis = np.eye(3)[np.argmin(np.abs(n), axis=1)]
        t1[parallel] = np.cross(n, axis)
        length[parallel] = np.linalg.norm(t1[parallel], axis=1)
    t1 = t1 / length[:, None]
    return t1, np.cross(normals, t1)


def contact_wrenches(
    positions: np.ndarray,
    normals: np.ndarray,
    com: np.ndarray,
    max_radius: float,
    mu: float = DEFAULT_MU,
    edges: int = DEFAULT_EDGES,
    normal_forces: np.ndarray | None = None,
    torsion: float = 0.0,
) -> np.ndarray:
    """The friction-cone edge wrenches [f, τ/ρ] of every valid contact, (N_valid · edges, 6).

    With ``torsion`` > 0 each contact is a soft finger (GraspIt!'s ``SoftContact``, Dex-Net's
    soft-finger wrenches): it also resists torque about its normal up to ``torsion`` × its normal
    force (MuJoCo's torsional friction, a length), and contributes two more wrenches, [n, (lever × n
    ± torsion·n)/ρ], after its edges ((N_valid · (edges + 2), 6) rows). These are the two pure-torsion
    vertices of the soft contact's limit surface; with the 8 pure-friction edges they span an inner
    approximation of it, so the ε they give is conservative.

    Args:
        positions: (N, 3) contact points (object frame).
        normals: (N, 3) normals pointing into the object (need not be unit; zero ones are dropped).
        com: (3,) centre of mass.
        max_radius: ρ, the torque scale.
        mu: friction coefficient.
        edges: number of cone edges.
        normal_forces: optional (N,) measured normal forces. None (the pinned metric) gives every
            contact unit normal force; otherwise each cone is scaled by its force over the largest
            force and contacts with a non-positive force are dropped.

    Returns:
        The wrench rows, contact by contact, edge j = 0 … edges − 1.
    """
    if not (np.isfinite(mu) and mu >= 0):
        raise ValueError(f"mu must be a finite number ≥ 0 (got {mu})")
    if not (np.isfinite(max_radius) and max_radius > 0):
        raise ValueError(f"max_radius must be positive (got {max_radius})")
    if edges < 3:
        raise ValueError(f"edges must be ≥ 3 (got {edges})")
    if not (np.isfinite(torsion) and torsion >= 0):
        raise ValueError(f"torsion must be a finite number ≥ 0 (got {torsion})")
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    c = np.asarray(com, dtype=np.float64).reshape(3)
    if len(p) != len(n):
        raise ValueError(f"{len(p)} positions but {len(n)} normals")
    norm = np.linalg.norm(n, axis=1)
    valid = np.isfinite(p).all(axis=1) & np.isfinite(norm) & (norm > 1e-12)
    weights = np.ones(len(p))
    if normal_forces is not None:
        forces = np.asarray(normal_forces, dtype=np.float64).reshape(-1)
        if len(forces) != len(p):
            raise ValueError(f"{len(p)} contacts but {len(forces)} normal forces")
        valid &= np.isfinite(forces) & (forces > 0)
        if valid.any():
            weights = forces / forces[valid].max()
    p, n, weights = p[valid], n[valid] / norm[valid, None], weights[valid]
    if len(p) == 0:
        return np.zeros((0, 6))
    lever = p - c
    t1, t2 = tangent_basis(n, lever)
    angle = 2 * np.pi * np.arange(edges) / edges
    # f[i, j] = w_i (n_i + μ (cos θ_j t1_i + sin θ_j t2_i))
    f = n[:, None, :] + mu * (
        np.cos(angle)[None, :, None] * t1[:, None, :] + np.sin(angle)[None, :, None] * t2[:, None, :]
    )
    f *= weights[:, None, None]
    tau = np.cross(lever[:, None, :], f) / max_radius
    if torsion > 0:
        # f = n (unit normal force); τ = lever × n ± torsion·n, appended after the edges
        fn = np.repeat(n[:, None, :] * weights[:, None, None], 2, axis=1)
        spin = np.array([1.0, -1.0])[None, :, None] * (torsion * n)[:, None, :] * weights[:, None, None]
        tau_n = (np.cross(lever[:, None, :], fn) + spin) / max_radius
        f, tau = np.concatenate((f, fn), axis=1), np.concatenate((tau, tau_n), axis=1)
    return np.concatenate((f, tau), axis=2).reshape(-1, 6)


def hull_offsets(points: np.ndarray) -> np.ndarray:
    """Offsets b of the facets n·x + b ≤ 0 of ``ConvexHull(points, qhull_options="QJ")``.

    The same Qhull run as ConvexHull (mode "i", options QJ plus the Qt ConvexHull requires, then
    triangulated), hence the same facets bit for bit; it skips ConvexHull's volume and area (their share
    of the time: docs/benchmarks.md). Raises QhullError or ValueError as ConvexHull does.
    """
    if _Qhull is None:
        return ConvexHull(points, qhull_options="QJ").equations[:, -1]
    qhull = _Qhull(b"i", np.ascontiguousarray(points, dtype=np.float64), b"QJ", required_options=b"Qt")
    try:
        qhull.triangulate()
        return qhull.get_simplex_facet_array()[2][:, -1]
    finally:
        qhull.close()


def _forces_positively_span(forces: np.ndarray) -> bool:
    """Whether the 3-D force parts positively span R³ (a necessary condition for force closure).

    They do iff the origin is strictly inside their convex hull.
    """
    try:
        offsets = hull_offsets(forces)
    except (QhullError, ValueError):
        return False
    return bool(np.all(offsets < 0))


def epsilon_from_wrenches(wrenches: np.ndarray) -> float:
    """Distance from the origin to the boundary of conv(wrenches) if it lies inside, else 0.

    Args:
        wrenches: (M, d) points (d = 6 for grasp wrenches).

    Returns:
        ε ≥ 0; 0 for fewer than d + 1 points, a hull that is not full-dimensional, an origin on or
        outside the hull, or a Qhull failure.
    """
    w = np.asarray(wrenches, dtype=np.float64)
    if w.ndim != 2 or len(w) <= w.shape[1] or not np.isfinite(w).all():
        return 0.0
    centred = w - w.mean(axis=0)
    singular = np.linalg.svd(centred, compute_uv=False)
    if singular[-1] <= _RANK_TOL * max(singular[0], 1e-300):
        return 0.0  # flat hull: the origin cannot be strictly inside
    try:
        offsets = hull_offsets(w)
    except (QhullError, ValueError):
        return 0.0
    return float(max(0.0, np.min(-offsets)))


def epsilon_l1(
    positions: np.ndarray,
    normals: np.ndarray,
    com: np.ndarray,
    max_radius: float,
    mu: float = DEFAULT_MU,
    edges: int = DEFAULT_EDGES,
    normal_forces: np.ndarray | None = None,
    torsion: float = 0.0,
) -> float:
    """Ferrari–Canny L1 ε of a contact set (GraspIt! normalisation, see the module docstring).

    Args:
        positions: (N, 3) contact points in the object frame.
        normals: (N, 3) contact normals pointing into the object.
        com: (3,) the object's centre of mass.
        max_radius: ρ, the object's max distance from com to a vertex.
        mu: friction coefficient (default 1.0, the simulation's fingertip friction).
        edges: friction cone edges (default 8).
        normal_forces: None for unit normal forces (the pinned metric); see :func:`contact_wrenches`.
        torsion: soft-finger torsional friction (m); 0 for point contacts (see :func:`contact_wrenches`).

    Returns:
        ε ≥ 0; 0 when the contacts are not in force closure or the set is degenerate.
    """
    w = closure_candidate(positions, normals, com, max_radius, mu, edges, normal_forces, torsion)
    return 0.0 if w is None else epsilon_from_wrenches(w)


def closure_candidate(
    positions: np.ndarray,
    normals: np.ndarray,
    com: np.ndarray,
    max_radius: float,
    mu: float = DEFAULT_MU,
    edges: int = DEFAULT_EDGES,
    normal_forces: np.ndarray | None = None,
    torsion: float = 0.0,
) -> np.ndarray | None:
    """The cheap first part of :func:`epsilon_l1`: the edge wrenches, or None when ε is 0 already.

    None for fewer than 2 valid contacts or forces that do not positively span R³; otherwise
    ``epsilon_from_wrenches`` of the returned wrenches is :func:`epsilon_l1` (arguments as there).
    Split off so that a caller can run the 6-D hull elsewhere (``kamlog.sim.grasp`` overlaps it
    with the hold test).
    """
    w = contact_wrenches(positions, normals, com, max_radius, mu, edges, normal_forces, torsion)
    if len(w) < 2 * edges:  # fewer than 2 valid contacts
        return None
    if not _forces_positively_span(w[:, :3]):
        return None
    return w
