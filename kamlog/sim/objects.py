"""Objects to grasp: the catalogue of DESIGN.md ("Objects") and users' meshes, as one ``ObjectModel``.

Catalogue objects are thin-walled solids of revolution in the canonical pose (object frame at the
centre of the base, z up, symmetry axis z, handle along +x). Each is built from a *centreline*
profile in the (r, z) half-plane — a polyline with rounded (filleted) bends — offset by half the
wall thickness to both sides. That gives

* a closed, counter-clockwise (r, z) wall polygon, revolved with ``trimesh.creation.revolve`` into a
  watertight visual mesh;
* convex collision pieces: the wall polygon is cut into bands of consecutive segments whose
  convex hull adds no sliver deeper than ``PIECE_TOLERANCE`` = 0.5 mm (a straight wall is one
  band, a fillet usually joins its neighbours); each band revolved over one of ``SECTORS`` = 32
  angular sectors gives one piece, the corners of the band at both sector angles (MuJoCo collides
  a mesh as its hull). A sector's chord lies inside the true surface by r·(1 − cos(π/32)) ≤ 0.63 mm
  at r = 0.13 m;
* a flat floor disc (the first centreline segment starts on the axis) as one primitive cylinder
  in ``extra_geoms``; the bend's miter leaves a sliver ≤ h·tan(α/2) < 1 mm uncovered under it;
* handles as chains of capsules (``extra_geoms`` for collision, capsule meshes for the visual).

Shapes (wall thickness; what the profile looks like):

* plates (4 mm): a flat floor, then one gently curved slope (≤ 20° turns on 8–12 cm fillets) up
  to a square lip at the outer radius; ``soup_plate`` has a small floor, a steep filleted well and
  a narrow flat marli;
* pans (5 mm): a flat floor, a 3 cm bottom fillet, a wall flared about 60° up to the rim, and a
  straight capsule handle (radius 11 mm) rising 10° along +x from 0.7 × the height;
* pitchers (3 mm): a flat floor, a 2 cm bottom fillet, a body widest at 0.3 × the height narrowing
  to 0.92 × the radius at the open top (no spout), and a loop handle of five capsules (radius 9 mm)
  on +x from 0.35 to 0.85 × the height, 5.8 cm out from the wall.

Handle capsules end where their spherical cap touches the wall's inner face from outside, so they
fill the wall without poking into the object's interior.

Sizes follow DESIGN.md exactly: after offsetting, the wall polygon is scaled in r and z separately
so that its outer radius and its height are the catalogue's numbers (a < 2 % change of the wall
thickness). Masses come from material densities and the exact polyhedral volume of the revolved
wall; a handle's volume, centre of mass and inertia come from a 1 mm grid quadrature of the union
of its capsules minus the wall (so overlaps are not counted twice):

=========  ==========================  ===========
object     material                    kg / m³
=========  ==========================  ===========
plates     melamine                    1500
pans       aluminium body              2700
           phenolic handle             1300
pitchers   polystyrene / ABS plastic   1050
=========  ==========================  ===========

User meshes (``.stl``/``.obj``/``.ply``) are used in their own frame (which should follow the
canonical pose) and in metres. They are decomposed into convex pieces with CoACD (threshold 0.05),
cached in ``$KAMLOG_CACHE`` or ``~/.cache/kamlog/coacd`` under the sha256 of the file; a note goes
to stderr when a decomposition runs. Mass = ``density`` (default 1000 kg/m³) × the mesh volume if the
mesh is watertight, else × its convex hull's volume (with a warning).

Point cloud: ``n_points`` roughly evenly spaced points on the surface (default: one per
``POINT_SPACING``² = (5 mm)² of surface, so the rim defaults mean the same on every object), from a fixed
internal seed (``POINT_SEED``): 8× as many area-weighted samples from a seeded generator, those
inside another part dropped (a handle's capsule end inside the wall), then thinned with
``trimesh.points.remove_close`` at the largest spacing ≤ √(area / 3n) (in steps of 7 %) that
leaves at least n points, and the first n kept. Normals are the
outward normals of the sampled faces. Rim points are found on this cloud by
:mod:`kamlog.sim.rims` (the paper's s(o) > ζ), with its defaults unless r and ζ are given.

The reach box is the mesh's bounding box grown by ``REACH`` = 0.15 m on every side. It is the
support of the grasp target (a grasp frame outside it has π = 0, see :mod:`kamlog.sim.grasp`) and
where random initial histories draw positions. 0.15 m is the hand's reach *from the grasp frame*
for fingertip grasps: over the closing motion of every preshape no point of a distal link gets
farther than 0.144 m from the grasp frame (bounding spheres of the link geoms; a test in
``tests/test_grasp.py`` recomputes it from the model), so a grasp frame farther than that from the
object cannot make a fingertip contact and no feasible grasp lies outside the box. (The open
fingertips are 0.246 m from the palm base, but the chain's pose is the grasp frame's, 0.15 m out.)
"""

from __future__ import annotations

import difflib
import functools
import hashlib
import os
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from kamlog.errors import KamlogError
from kamlog.sim import rims

SECTORS = 32
VISUAL_SECTIONS = 64
REACH = 0.15
POINT_SEED = 20240607
# Surface point spacing (m) of the default cloud: n = area / spacing², so r and ζ mean the same on every object.
POINT_SPACING = 0.005
MIN_POINTS, MAX_POINTS = 1000, 30000
COACD_THRESHOLD = 0.05
# Deepest sliver (m) a convex wall piece may add on the concave side of a bend.
PIECE_TOLERANCE = 0.0005
MESH_SUFFIXES = (".stl", ".obj", ".ply")
# Bounding-box extents outside this range are not a graspable object in metres (a mesh in mm, a speck).
MIN_EXTENT, MAX_EXTENT = 0.005, 2.0

MELAMINE, ALUMINIUM, PHENOLIC, PLASTIC = 1500.0, 2700.0, 1300.0, 1050.0


@dataclass(frozen=True)
class ObjectModel:
    """Everything the simulator, the target and the recorder need to know about one object.

    All arrays are read-only and in the object frame, in metres.

    Attributes:
        name: catalogue name or the mesh file's stem.
        source: ``"catalogue"`` or the mesh path.
        mesh_sha256: sha256 of the user's mesh file; None for catalogue objects.
        vertices: (V, 3) visual surface mesh vertices (closed parts, possibly overlapping).
        faces: (F, 3) int triangle indices into ``vertices``.
        pieces: convex collision pieces, each a (k, 3) vertex array (MuJoCo uses its hull).
        extra_geoms: primitive collision geoms as MJCF-style dicts (``type`` plus ``fromto``/``pos``
            and ``size``), e.g. handle capsules and a floor cylinder.
        mass: kg.
        com: (3,) centre of mass.
        inertia: (3, 3) inertia tensor about ``com`` in object-frame axes (kg·m²).
        max_radius: largest distance from ``com`` to a vertex (GraspIt!'s torque scale ρ).
        points: (P, 3) surface point cloud.
        normals: (P, 3) outward unit normals of ``points``.
        rim_points: (R, 3) the points of the cloud that are rim points.
        rim_zeta: ζ used for the rim test.
        rim_radius: neighbourhood radius r used for the rim test.
        reach_box: (low, high) corners of the bounding box grown by ``REACH``.
        watertight: whether the visual mesh's parts are closed (mass from volume) or not (from the hull).
        densities: the material densities used (kg/m³), by part.
    """

    name: str
    source: str
    mesh_sha256: str | None
    vertices: np.ndarray
    faces: np.ndarray
    pieces: tuple[np.ndarray, ...]
    extra_geoms: tuple[dict, ...]
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    max_radius: float
    points: np.ndarray
    normals: np.ndarray
    rim_points: np.ndarray
    rim_zeta: float
    rim_radius: float
    reach_box: tuple[np.ndarray, np.ndarray]
    watertight: bool = True
    densities: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """Scalar facts for logs and the ``/object/model`` channel."""
        return {
            "name": self.name,
            "source": self.source,
            "mass": self.mass,
            "com": self.com.tolist(),
            "max_radius": self.max_radius,
            "n_pieces": len(self.pieces),
            "n_extra_geoms": len(self.extra_geoms),
            "n_points": len(self.points),
            "n_rim_points": len(self.rim_points),
            "rim_radius": self.rim_radius,
            "rim_zeta": self.rim_zeta,
        }


@dataclass(frozen=True)
class CatalogueEntry:
    """One catalogue object: its kind and the sizes DESIGN.md fixes (metres).

    Attributes:
        kind: ``"plate"``, ``"pan"`` or ``"pitcher"``.
        radius: outer radius (plate), rim radius (pan) or body radius (pitcher).
        height: total height of the revolved body.
        handle: handle length along +x from the wall's outer surface (pans).
        deep: a deep (soup) plate profile.
        role: ``"learning"`` or ``"transfer"``.
    """

    kind: Literal["plate", "pan", "pitcher"]
    radius: float
    height: float
    handle: float | None = None
    deep: bool = False
    role: Literal["learning", "transfer"] = "learning"


CATALOGUE: dict[str, CatalogueEntry] = {
    "plate": CatalogueEntry("plate", 0.130, 0.027),
    "pan": CatalogueEntry("pan", 0.128, 0.05, handle=0.18),
    "pitcher": CatalogueEntry("pitcher", 0.075, 0.24),
    "pitcher_tall": CatalogueEntry("pitcher", 0.07, 0.27, role="transfer"),
    "pitcher_tall_wide": CatalogueEntry("pitcher", 0.08, 0.30, role="transfer"),
    "pan_small": CatalogueEntry("pan", 0.11, 0.045, handle=0.16, role="transfer"),
    "pan_large": CatalogueEntry("pan", 0.14, 0.06, handle=0.20, role="transfer"),
    "soup_plate": CatalogueEntry("plate", 0.115, 0.045, deep=True, role="transfer"),
    "plate_large": CatalogueEntry("plate", 0.14, 0.025, role="transfer"),
}
LEARNING_OBJECTS = tuple(name for name, entry in CATALOGUE.items() if entry.role == "learning")
TRANSFER_OBJECTS = tuple(name for name, entry in CATALOGUE.items() if entry.role == "transfer")
SIMILAR = {
    "pitcher_tall": "pitcher",
    "pitcher_tall_wide": "pitcher",
    "pan_small": "pan",
    "pan_large": "pan",
    "soup_plate": "plate",
    "plate_large": "plate",
}


# --------------------------------------------------------------------------------------------------
# Profiles


@dataclass(frozen=True)
class _Design:
    """A revolved wall (centreline corners, fillet radii, thickness) plus handle capsule chains."""

    corners: np.ndarray  # (m, 2) centreline corners (r, z) before rounding
    fillets: tuple[float, ...]  # fillet radius per interior corner
    thickness: float
    radius: float  # target outer radius of the wall
    height: float  # target height of the wall
    density: float
    handle_density: float = 0.0
    # Handles are placed on the finished wall by _handles: "pan" (one capsule) or "pitcher" (a loop).
    handle_kind: str | None = None
    handle_length: float = 0.0


def _design(entry: CatalogueEntry) -> _Design:
    R, H = entry.radius, entry.height
    if entry.kind == "plate":
        t = 0.004
        h = t / 2
        if entry.deep:  # soup plate: a small floor, a steep well, a narrow flat marli
            corners = [(0, h), (0.42 * R, h), (0.62 * R, 0.75 * H), (R, H - h)]
            fillets = (0.035, 0.045)
        else:  # flat (coupe) plate: a floor, then one gently curved slope up to the lip
            corners = [(0, h), (0.45 * R, h), (0.75 * R, 0.5 * H), (R, H - h)]
            fillets = (0.08, 0.12)
        return _Design(np.array(corners, float), fillets, t, R, H, MELAMINE)
    if entry.kind == "pan":
        t = 0.005
        h = t / 2
        corners = [(0, h), (0.80 * R, h), (R, H - h)]
        assert entry.handle is not None  # every pan of the catalogue names its handle length
        return _Design(np.array(corners, float), (0.03,), t, R, H, ALUMINIUM, PHENOLIC, "pan", entry.handle)
    if entry.kind == "pitcher":
        t = 0.003
        h = t / 2
        corners = [(0, h), (0.94 * R, h), (R, 0.3 * H), (0.92 * R, H)]
        return _Design(np.array(corners, float), (0.02, 0.05), t, R, H, PLASTIC, PLASTIC, "pitcher")
    raise ValueError(f"unknown catalogue kind {entry.kind!r}")


def _rounded(corners: np.ndarray, fillets: tuple[float, ...], per_fillet: int = 6) -> np.ndarray:
    """Replace each interior corner by a tangent quadratic Bézier of ``per_fillet`` segments.

    Spreading a bend over several segments keeps every profile turn small (so the rim detector
    does not call it an edge) and every segment quad convex.
    """
    out = [corners[0]]
    for k in range(1, len(corners) - 1):
        p, a, b = corners[k], corners[k - 1], corners[k + 1]
        da, db = (p - a) / np.linalg.norm(p - a), (b - p) / np.linalg.norm(b - p)
        turn = np.arccos(np.clip(da @ db, -1, 1))
        t = min(fillets[k - 1] * np.tan(turn / 2), 0.45 * np.linalg.norm(p - a), 0.45 * np.linalg.norm(b - p))
        p0, p2 = p - da * t, p + db * t
        s = np.linspace(0, 1, per_fillet + 1)[:, None]
        out.extend((1 - s) ** 2 * p0 + 2 * s * (1 - s) * p + s**2 * p2)
    out.append(corners[-1])
    return np.array(out)


def _offset(centreline: np.ndarray, half: float) -> tuple[np.ndarray, np.ndarray]:
    """Left (+normal) and right (−normal) offsets of a polyline with miter joins."""
    d = np.diff(centreline, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    n = np.column_stack((-d[:, 1], d[:, 0]))  # left normals of the segments
    miter = np.empty_like(centreline)
    miter[0], miter[-1] = n[0], n[-1]
    mid = n[:-1] + n[1:]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    # A miter of length h / cos(half turn) keeps the wall thickness h on both adjacent segments.
    miter[1:-1] = mid / np.einsum("ij,ij->i", mid, n[1:])[:, None]
    return centreline + half * miter, centreline - half * miter


def _polygon_contains(poly: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Even–odd point-in-polygon test for (n, 2) queries against a closed (m, 2) polygon."""
    x, y = q[:, 0:1], q[:, 1:2]
    a, b = poly, np.roll(poly, -1, axis=0)
    crosses = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    inside = np.logical_xor.reduce(crosses & (x < xs), axis=1)
    return inside


def _segment_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points q (n, d) to the segment ab."""
    ab = b - a
    s = np.clip((q - a) @ ab / (ab @ ab), 0, 1)
    return np.linalg.norm(q - (a + s[:, None] * ab), axis=1)


def _polyline_distance(q: np.ndarray, line: np.ndarray) -> np.ndarray:
    return np.min([_segment_distance(q, line[k], line[k + 1]) for k in range(len(line) - 1)], axis=0)


@dataclass
class _Parts:
    """Intermediate build: the wall profile and handle capsules, before sampling and rims."""

    profile: np.ndarray  # closed CCW (r, z) wall polygon
    quads: list[np.ndarray]  # convex-enough (k, 2) bands of the wall polygon, one piece per sector each
    floor: tuple[float, float, float] | None  # (radius, z centre, half height) of the floor cylinder
    capsules: list[tuple[np.ndarray, np.ndarray, float]] = field(default_factory=list)  # (a, b, radius)


def _wall(design: _Design) -> _Parts:
    centre = _rounded(design.corners, design.fillets)
    left, right = _offset(centre, design.thickness / 2)
    # Scale r and z so the wall's outer radius and height are exactly the catalogue's numbers.
    everything = np.vstack((left, right))
    scale = np.array([design.radius / everything[:, 0].max(), design.height / everything[:, 1].max()])
    left, right, centre = left * scale, right * scale, centre * scale
    left[0, 0] = right[0, 0] = 0.0
    profile = np.vstack((right, left[::-1]))
    area2 = np.sum(profile[:, 0] * np.roll(profile[:, 1], -1) - np.roll(profile[:, 0], -1) * profile[:, 1])
    assert area2 > 0, "wall profile must be counter-clockwise"
    floor = None
    first = 0
    if centre[0, 0] == 0.0 and abs(centre[1, 1] - centre[0, 1]) < 1e-12:
        # A flat floor disc is exactly one cylinder; its sectors would be 32 geoms for nothing.
        floor = (float(centre[1, 0]), float(centre[0, 1]), float((left[0, 1] - right[0, 1]) / 2))
        first = 1
    return _Parts(profile, _convex_bands(left, right, first), floor)


def _convex_bands(left: np.ndarray, right: np.ndarray, first: int, tolerance: float = PIECE_TOLERANCE) -> list[np.ndarray]:
    """Split the wall (segments ``first`` … end) into runs whose convex hull is within ``tolerance``.

    A run of segments is one convex piece when no vertex of the wall polygon of that run lies
    farther than ``tolerance`` inside its hull boundary — i.e. the hull adds at most a sliver of
    that depth on the concave side of a bend. Greedy from the first segment: runs grow while they
    stay convex enough.
    """
    def band(a: int, b: int) -> np.ndarray:
        return np.vstack((right[a : b + 1], left[a : b + 1][::-1]))

    def excess(poly: np.ndarray) -> float:
        hull = ConvexHull(poly)
        # Hull facets satisfy n·x + c ≤ 0 inside; a vertex's depth is its distance to the nearest facet.
        depth = -(poly @ hull.equations[:, :2].T + hull.equations[:, 2])
        return float(depth.min(axis=1).max())

    bands, start = [], first
    while start < len(left) - 1:
        end = start + 1
        while end + 1 < len(left) and excess(band(start, end + 1)) <= tolerance:
            end += 1
        bands.append(band(start, end))
        start = end
    return bands


def _attach(parts: _Parts, z: float, rho: float) -> float:
    """Radius at height z where a capsule end of radius ρ touches the wall's inner face from outside.

    The capsule's spherical end then fills the wall without poking into the object's interior.
    """
    n_right = len(parts.profile) // 2
    inner = parts.profile[n_right:]
    # Start on the outer face (max r of the polygon at height z), march inwards by bisection.
    a, b = parts.profile, np.roll(parts.profile, -1, axis=0)
    hit = (a[:, 1] - z) * (b[:, 1] - z) <= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        rs = a[hit, 0] + (z - a[hit, 1]) * (b[hit, 0] - a[hit, 0]) / (b[hit, 1] - a[hit, 1])
    lo, hi = float(np.nanmax(rs)) - rho, float(np.nanmax(rs)) + rho
    for _ in range(50):
        mid = (lo + hi) / 2
        inside_wall = _polygon_contains(parts.profile, np.array([[mid, z]]))[0]
        if inside_wall or _polyline_distance(np.array([[mid, z]]), inner)[0] < rho + 0.0005:
            lo = mid
        else:
            hi = mid
    return hi


def _outer_radius(parts: _Parts, z: float) -> float:
    a, b = parts.profile, np.roll(parts.profile, -1, axis=0)
    hit = (a[:, 1] - z) * (b[:, 1] - z) <= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        rs = a[hit, 0] + (z - a[hit, 1]) * (b[hit, 0] - a[hit, 0]) / (b[hit, 1] - a[hit, 1])
    return float(np.nanmax(rs))


def _handles(design: _Design, parts: _Parts) -> None:
    if design.handle_kind == "pan":
        rho, z0, tilt = 0.011, 0.7 * design.height, np.radians(10)
        start = np.array([_attach(parts, z0, rho), 0.0, z0])
        direction = np.array([np.cos(tilt), 0.0, np.sin(tilt)])
        # The handle is `handle_length` long from the wall's outer face to the capsule's tip.
        span = design.handle_length + (_outer_radius(parts, z0) - start[0]) - rho
        parts.capsules.append((start, start + span * direction, rho))
    elif design.handle_kind == "pitcher":
        # A bent loop in the x–z plane: out near the top, down, back into the body near its middle.
        rho, H = 0.009, design.height
        z_top, z_bottom = 0.85 * H, 0.35 * H
        out = _outer_radius(parts, z_top)
        path = [
            (_attach(parts, z_top, rho), z_top),
            (out + 0.040, z_top + 0.005),
            (out + 0.058, z_top - 0.03),
            (out + 0.058, z_bottom + 0.045),
            (out + 0.035, z_bottom + 0.005),
            (_attach(parts, z_bottom, rho), z_bottom),
        ]
        points = [np.array([x, 0.0, z]) for x, z in path]
        for a, b in zip(points[:-1], points[1:]):
            parts.capsules.append((a, b, rho))


# --------------------------------------------------------------------------------------------------
# Geometry → meshes, pieces, mass


def _sector_pieces(quads: list[np.ndarray], sectors: int = SECTORS) -> list[np.ndarray]:
    phi = np.linspace(0, 2 * np.pi, sectors + 1)
    pieces = []
    for q in quads:
        for k in range(sectors):
            c = np.array([np.cos(phi[k]), np.cos(phi[k + 1])])
            s = np.array([np.sin(phi[k]), np.sin(phi[k + 1])])
            r, z = q[:, 0], q[:, 1]
            xyz = np.column_stack(
                (np.outer(c, r).ravel(), np.outer(s, r).ravel(), np.tile(z, 2))
            )
            # Corners on the axis (r = 0) coincide for both angles; keep one.
            pieces.append(np.unique(np.round(xyz, 12), axis=0))
    return pieces


def _capsule_mesh(a: np.ndarray, b: np.ndarray, rho: float) -> trimesh.Trimesh:
    axis = b - a
    length = float(np.linalg.norm(axis))
    mesh = trimesh.creation.capsule(height=length, radius=rho, count=[16, 16])
    # trimesh's capsule is centred on the origin along z.
    transform = trimesh.geometry.align_vectors([0, 0, 1], axis / length)
    transform[:3, 3] = (a + b) / 2
    mesh.apply_transform(transform)
    return mesh


def _inside_capsules(q: np.ndarray, capsules, skip: int | None = None, margin: float = 1e-5) -> np.ndarray:
    inside = np.zeros(len(q), dtype=bool)
    for k, (a, b, rho) in enumerate(capsules):
        if k != skip:
            inside |= _segment_distance(q, a, b) < rho - margin
    return inside


def _inside_wall(q: np.ndarray, profile: np.ndarray, margin: float = 1e-5) -> np.ndarray:
    rz = np.column_stack((np.hypot(q[:, 0], q[:, 1]), q[:, 2]))
    # Shrink the test by `margin` so points on the wall's own surface do not count as inside.
    inside = _polygon_contains(profile, rz)
    return inside & (_polyline_distance(rz, np.vstack((profile, profile[:1]))) > margin)


def _handle_mass(parts: _Parts, density: float, step: float = 0.001):
    """Mass, com and inertia (about the origin) of the capsules' union outside the wall, on a grid."""
    if not parts.capsules:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    lows = np.min([np.minimum(a, b) - rho for a, b, rho in parts.capsules], axis=0)
    highs = np.max([np.maximum(a, b) + rho for a, b, rho in parts.capsules], axis=0)
    axes = [np.arange(lo + step / 2, hi, step) for lo, hi in zip(lows, highs)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    grid = grid[_inside_capsules(grid, parts.capsules, margin=0.0)]
    grid = grid[~_polygon_contains(parts.profile, np.column_stack((np.hypot(grid[:, 0], grid[:, 1]), grid[:, 2])))]
    cell = density * step**3
    mass = cell * len(grid)
    com = grid.mean(axis=0)
    second = cell * grid.T @ grid  # ∫ x xᵀ dm about the origin
    inertia_origin = np.trace(second) * np.eye(3) - second
    return mass, com, inertia_origin


def _steiner(mass: float, offset: np.ndarray) -> np.ndarray:
    """Parallel-axis term: I_about_origin = I_about_com + m (|c|² 1 − c cᵀ)."""
    return mass * (offset @ offset * np.eye(3) - np.outer(offset, offset))


def _sample(meshes: list[trimesh.Trimesh], outside, n_points: int | None):
    """Evenly spaced surface samples of the union of closed parts, with outward normals."""
    combined = cast(trimesh.Trimesh, trimesh.util.concatenate(meshes))  # typed as the Geometry base
    if n_points is None:
        n_points = int(np.clip(round(combined.area / POINT_SPACING**2), MIN_POINTS, MAX_POINTS))
    owner = np.repeat(np.arange(len(meshes)), [len(m.faces) for m in meshes])
    rng = np.random.default_rng(POINT_SEED)
    points, face = trimesh.sample.sample_surface(combined, 8 * n_points, seed=rng)
    keep = outside(points, owner[face])
    points, face = points[keep], face[keep]
    # remove_close culls one point of every close pair, which overshoots by an amount that depends
    # on the shape; shrink the spacing until at least n points survive, then keep the first n.
    spacing = np.sqrt(combined.area / (3 * n_points))
    for _ in range(30):
        thinned, mask = trimesh.points.remove_close(points, spacing)
        if len(thinned) >= n_points:
            break
        spacing *= 0.93
    points, face = thinned[:n_points], face[mask][:n_points]
    return points, combined.face_normals[face], combined


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _finish(
    *, name, source, sha, mesh, pieces, extra_geoms, mass, com, inertia, points, normals,
    rim_radius, rim_zeta, watertight, densities,
) -> ObjectModel:
    r, zeta = rims.rim_parameters(points, rim_radius, rim_zeta)
    mask = rims.detect_rims(points, r, zeta)
    vertices = np.asarray(mesh.vertices, float)
    low, high = vertices.min(axis=0) - REACH, vertices.max(axis=0) + REACH
    return ObjectModel(
        name=name,
        source=source,
        mesh_sha256=sha,
        vertices=_frozen(vertices),
        faces=_frozen(np.asarray(mesh.faces, np.int64)),
        pieces=tuple(_frozen(np.asarray(p, float)) for p in pieces),
        extra_geoms=tuple(extra_geoms),
        mass=float(mass),
        com=_frozen(np.asarray(com, float)),
        inertia=_frozen(np.asarray(inertia, float)),
        max_radius=float(np.linalg.norm(vertices - com, axis=1).max()),
        points=_frozen(points),
        normals=_frozen(normals),
        rim_points=_frozen(points[mask]),
        rim_zeta=zeta,
        rim_radius=r,
        reach_box=(_frozen(low), _frozen(high)),
        watertight=watertight,
        densities=densities,
    )


@functools.lru_cache(maxsize=32)
def _catalogue_object(name: str, rim_radius, rim_zeta, n_points: int | None) -> ObjectModel:
    entry = CATALOGUE[name]
    design = _design(entry)
    parts = _wall(design)
    _handles(design, parts)

    body = trimesh.creation.revolve(parts.profile, sections=VISUAL_SECTIONS)
    body.merge_vertices()  # profile corners on the axis repeat once per section
    body.remove_unreferenced_vertices()
    assert body.is_watertight and body.volume > 0, f"{name}: revolved wall is not a closed solid"
    capsule_meshes = [_capsule_mesh(a, b, rho) for a, b, rho in parts.capsules]

    body.density = design.density
    m_body, c_body = body.mass, body.center_mass
    i_body_origin = body.moment_inertia + _steiner(m_body, c_body)
    m_handle, c_handle, i_handle_origin = _handle_mass(parts, design.handle_density)
    mass = m_body + m_handle
    com = (m_body * c_body + m_handle * c_handle) / mass
    inertia = i_body_origin + i_handle_origin - _steiner(mass, com)

    def outside(points, owner):
        # Drop samples of one part that lie inside another (capsule ends inside the wall, joints).
        keep = np.ones(len(points), dtype=bool)
        on_body = owner == 0
        keep[on_body] = ~_inside_capsules(points[on_body], parts.capsules)
        for k in range(len(parts.capsules)):
            sel = owner == k + 1
            keep[sel] = ~(_inside_wall(points[sel], parts.profile) | _inside_capsules(points[sel], parts.capsules, skip=k))
        return keep

    points, normals, mesh = _sample([body, *capsule_meshes], outside, n_points)
    extra = [
        {"type": "capsule", "fromto": [*map(float, a), *map(float, b)], "size": [float(rho)]}
        for a, b, rho in parts.capsules
    ]
    if parts.floor is not None:
        radius, zc, half = parts.floor
        extra.insert(0, {"type": "cylinder", "pos": [0.0, 0.0, zc], "size": [radius, half]})
    densities = {"wall": design.density}
    if parts.capsules:
        densities["handle"] = design.handle_density
    return _finish(
        name=name, source="catalogue", sha=None, mesh=mesh, pieces=_sector_pieces(parts.quads),
        extra_geoms=extra, mass=mass, com=com, inertia=inertia, points=points, normals=normals,
        rim_radius=rim_radius, rim_zeta=rim_zeta, watertight=True, densities=densities,
    )


# --------------------------------------------------------------------------------------------------
# User meshes


def default_cache_dir() -> Path:
    """``$KAMLOG_CACHE`` if set, else ``~/.cache/kamlog/coacd``."""
    env = os.environ.get("KAMLOG_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "kamlog" / "coacd"


def _read_mesh(path: Path) -> tuple[trimesh.Trimesh, str]:
    if not path.is_file():
        raise KamlogError(f"object mesh {path}: no such file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise KamlogError(f"object mesh {path}: unsupported format {path.suffix!r} (use .stl, .obj or .ply)")
    data = path.read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    try:
        loaded = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise KamlogError(f"object mesh {path}: cannot be read ({type(exc).__name__}: {exc})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise KamlogError(f"object mesh {path}: contains no triangles")
    if not np.all(np.isfinite(loaded.vertices)):
        raise KamlogError(f"object mesh {path}: has non-finite vertex coordinates")
    loaded.remove_unreferenced_vertices()
    extent = float(loaded.extents.max())
    if not MIN_EXTENT <= extent <= MAX_EXTENT:
        raise KamlogError(
            f"object mesh {path}: largest extent {extent:g} is outside [{MIN_EXTENT}, {MAX_EXTENT}] m "
            "(meshes must be in metres)"
        )
    return loaded, sha


def cache_file(cache_dir: Path, sha256: str) -> Path:
    """Where the CoACD pieces of the mesh file with this sha256 are cached."""
    return Path(cache_dir) / f"{sha256}-t{COACD_THRESHOLD:g}.npz"


def write_cached_pieces(cache: Path, pieces: list[np.ndarray]) -> None:
    """Store convex pieces atomically (a concurrent reader sees no file or the whole file)."""
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_suffix(f".{os.getpid()}.tmp.npz")
    arrays: dict[str, Any] = {f"piece_{k}": np.asarray(p, float) for k, p in enumerate(pieces)}
    np.savez(tmp, count=len(pieces), **arrays)
    os.replace(tmp, cache)


def _coacd_pieces(mesh: trimesh.Trimesh, path: Path, sha: str, cache_dir: Path) -> list[np.ndarray]:
    cache = cache_file(cache_dir, sha)
    if cache.is_file():
        with np.load(cache) as stored:
            return [stored[f"piece_{k}"] for k in range(int(stored["count"]))]
    import coacd

    print(f"kamlog: decomposing {path} with CoACD (cached for next time)…", file=sys.stderr, flush=True)
    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32)),
        threshold=COACD_THRESHOLD,
        seed=0,
    )
    pieces = [np.asarray(v, float) for v, _ in parts]
    write_cached_pieces(cache, pieces)
    return pieces


def _convex_hull(mesh: trimesh.Trimesh, path: Path) -> trimesh.Trimesh:
    """The mesh's convex hull, or a KamlogError when its vertices span no volume.

    The flatness test comes first: trimesh 4 raised on a flat hull, trimesh 5 returns one of zero
    volume after a numpy division warning, and neither is an answer for a user."""
    vertices = np.asarray(mesh.vertices, float)
    spread = np.linalg.svd(vertices - vertices.mean(axis=0), compute_uv=False) if len(vertices) >= 4 else np.zeros(1)
    if len(spread) < 3 or not spread[2] > 1e-9 * max(float(spread[0]), 1e-300):
        raise KamlogError(f"object mesh {path}: degenerate (flat or a line, no volume)")
    try:
        with np.errstate(all="ignore"):
            return mesh.convex_hull
    except Exception:
        raise KamlogError(f"object mesh {path}: degenerate (flat or a line, no volume)") from None


def _mesh_object(path: Path, cache_dir: Path, rim_radius, rim_zeta, n_points: int | None, density: float) -> ObjectModel:
    mesh, sha = _read_mesh(path)
    watertight = bool(mesh.is_watertight)
    if watertight:
        if mesh.volume < 0:
            mesh.invert()  # inside-out winding
        solid = mesh
    else:
        warnings.warn(f"object mesh {path}: not watertight; mass and inertia from its convex hull", stacklevel=3)
        solid = _convex_hull(mesh, path)
    volume = float(solid.volume)
    if not (np.isfinite(volume) and volume > 1e-9):
        raise KamlogError(f"object mesh {path}: degenerate (volume {volume:g} m³)")
    solid.density = density
    pieces = _coacd_pieces(mesh, path, sha, cache_dir)
    points, normals, _ = _sample([mesh], lambda p, o: np.ones(len(p), dtype=bool), n_points)
    return _finish(
        name=path.stem, source=str(path), sha=sha, mesh=mesh, pieces=pieces, extra_geoms=(),
        mass=solid.mass, com=solid.center_mass, inertia=solid.moment_inertia, points=points,
        normals=normals, rim_radius=rim_radius, rim_zeta=rim_zeta, watertight=watertight,
        densities={"mesh": density},
    )


def load_object(
    spec: str | os.PathLike,
    *,
    cache_dir: Path | None = None,
    rim_radius: float | None = None,
    rim_zeta: float | None = None,
    n_points: int | None = None,
    density: float = 1000.0,
) -> ObjectModel:
    """Build the object model for a catalogue name or a mesh file.

    Args:
        spec: a ``CATALOGUE`` name or a path to a ``.stl``/``.obj``/``.ply`` mesh in metres.
        cache_dir: where CoACD pieces of user meshes are cached; None = :func:`default_cache_dir`.
        rim_radius: rim neighbourhood radius r; None = :func:`kamlog.sim.rims.default_radius`.
        rim_zeta: rim threshold ζ; None = the default for that r (:func:`kamlog.sim.rims.rim_parameters`).
        n_points: size of the surface point cloud; None = surface area / ``POINT_SPACING``²
            (clipped to [1000, 30000]).
        density: kg/m³ for user meshes (catalogue objects use their materials).

    Returns:
        The object model. Catalogue models are memoised (their arrays are read-only).

    Raises:
        KamlogError: unknown name, or a mesh that cannot be used (the message says why).
    """
    if n_points is not None and n_points < 10:
        raise KamlogError(f"n_points must be at least 10 (got {n_points})")
    n_points = None if n_points is None else int(n_points)
    name = os.fspath(spec)
    if name in CATALOGUE:
        return _catalogue_object(name, rim_radius, rim_zeta, n_points)
    path = Path(name).expanduser()
    if path.suffix.lower() not in MESH_SUFFIXES and not path.exists():
        close = difflib.get_close_matches(name, list(CATALOGUE), n=3, cutoff=0.5)
        hint = f"did you mean {' or '.join(close)}? " if close else ""
        raise KamlogError(
            f"object {name!r}: not a catalogue name nor a .stl/.obj/.ply mesh file; {hint}"
            f"(catalogue: {', '.join(CATALOGUE)})"
        )
    if not density > 0:
        raise KamlogError(f"object density must be positive (got {density})")
    return _mesh_object(path, cache_dir or default_cache_dir(), rim_radius, rim_zeta, n_points, float(density))
