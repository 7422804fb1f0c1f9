"""The catalogue: named objects built as thin-walled revolved wall profiles plus capsule handles.

:func:`build` gives the parts of one ``CATALOGUE`` entry in metres, in the canonical pose (object frame
at the centre of the base, z up, handle along +x): a watertight visual mesh, convex collision pieces
(wall bands over ``SECTORS`` sectors, each within ``PIECE_TOLERANCE`` of the wall), primitive
``extra_geoms`` (floor disc, handle capsules), and mass properties (kg, from material densities).
Outer radius and height match the entry exactly. An unknown kind raises ``ValueError``.
:func:`kamlog.sim.objects.load_object` samples its surface, finds its rims and makes the ``ObjectModel``.
Shapes, materials and the construction's tolerances: docs/simulation.md.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from scipy.spatial import ConvexHull

from kamlog import fixed

if TYPE_CHECKING:
    import trimesh

SECTORS = 32
VISUAL_SECTIONS = 64
# Deepest sliver (m) a convex wall piece may add on the concave side of a bend.
PIECE_TOLERANCE = 0.0005

MELAMINE, ALUMINIUM, PHENOLIC, PLASTIC = 1500.0, 2700.0, 1300.0, 1050.0


@dataclass(frozen=True)
class CatalogueEntry:
    """One catalogue object: its kind and its sizes (metres).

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
        da, db = (p - a) / fixed.norm(p - a), (b - p) / fixed.norm(b - p)
        turn = math.acos(min(1.0, max(-1.0, fixed.dot(da, db))))
        t = min(fillets[k - 1] * math.tan(turn / 2), 0.45 * fixed.norm(p - a), 0.45 * fixed.norm(b - p))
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
    miter[1:-1] = mid / fixed.rowwise_dot(mid, n[1:])[:, None]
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
    s = np.clip(fixed.matmul(q - a, ab) / fixed.dot(ab, ab), 0, 1)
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


def _convex_bands(
    left: np.ndarray, right: np.ndarray, first: int, tolerance: float = PIECE_TOLERANCE
) -> list[np.ndarray]:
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
        depth = -(fixed.matmul(poly, hull.equations[:, :2].T) + hull.equations[:, 2])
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
        direction = np.array([math.cos(tilt), 0.0, math.sin(tilt)])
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
        for a, b in itertools.pairwise(points):
            parts.capsules.append((a, b, rho))


# --------------------------------------------------------------------------------------------------
# Geometry → meshes, pieces, mass


def _sector_pieces(quads: list[np.ndarray], sectors: int = SECTORS) -> list[np.ndarray]:
    phi = np.linspace(0, 2 * np.pi, sectors + 1)
    pieces = []
    for q in quads:
        for k in range(sectors):
            c = np.array([math.cos(phi[k]), math.cos(phi[k + 1])])
            s = np.array([math.sin(phi[k]), math.sin(phi[k + 1])])
            r, z = q[:, 0], q[:, 1]
            xyz = np.column_stack((np.outer(c, r).ravel(), np.outer(s, r).ravel(), np.tile(z, 2)))
            # Corners on the axis (r = 0) coincide for both angles; keep one.
            pieces.append(np.unique(np.round(xyz, 12), axis=0))
    return pieces


def _capsule_mesh(a: np.ndarray, b: np.ndarray, rho: float) -> trimesh.Trimesh:
    import trimesh  # imported where a model is built, not when a cached one is used

    axis = b - a
    length = fixed.norm(axis)
    mesh = trimesh.creation.capsule(height=length, radius=rho, count=[16, 16])
    # trimesh's capsule is centred on the origin along z: turn z onto the axis u (Rodrigues, the
    # rotation about z × u) and move it to the segment's middle, in fixed-order arithmetic.
    ux, uy, uz = (axis / length).tolist()
    if uz < -1.0 + 1e-12:
        rotation = np.diag([1.0, -1.0, -1.0])
    else:
        f = 1.0 / (1.0 + uz)
        rotation = np.array(
            [[1.0 - ux * ux * f, -ux * uy * f, ux], [-ux * uy * f, 1.0 - uy * uy * f, uy], [-ux, -uy, uz]]
        )
    mesh.vertices = fixed.matmul(np.asarray(mesh.vertices), rotation.T) + (a + b) / 2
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
    axes = [np.arange(lo + step / 2, hi, step) for lo, hi in zip(lows, highs, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    grid = grid[_inside_capsules(grid, parts.capsules, margin=0.0)]
    grid = grid[~_polygon_contains(parts.profile, np.column_stack((np.hypot(grid[:, 0], grid[:, 1]), grid[:, 2])))]
    cell = density * step**3
    mass = cell * len(grid)
    com = fixed.sum_rows(grid) / len(grid)
    second = cell * fixed.sum_rows(grid[:, :, None] * grid[:, None, :])  # ∫ x xᵀ dm about the origin
    inertia_origin = np.trace(second) * np.eye(3) - second
    return mass, com, inertia_origin


def _steiner(mass: float, offset: np.ndarray) -> np.ndarray:
    """Parallel-axis term: I_about_origin = I_about_com + m (|c|² 1 − c cᵀ)."""
    return mass * (fixed.dot(offset, offset) * np.eye(3) - np.outer(offset, offset))


# --------------------------------------------------------------------------------------------------
# One object's parts


@dataclass(frozen=True)
class Build:
    """The parts of one catalogue object, before its surface is sampled.

    Attributes:
        meshes: closed visual parts, the revolved wall first, then one mesh per handle capsule.
        outside: ``outside(points, owner)``: which surface samples of part ``owner`` lie outside every other part.
        pieces: convex collision pieces (angular sectors of the wall bands).
        extra_geoms: primitive collision geoms (the floor cylinder, handle capsules) as MJCF-style dicts.
        mass: kg.
        com: (3,) centre of mass.
        inertia: (3, 3) inertia tensor about ``com``.
        densities: kg/m³ by part.
    """

    meshes: list[trimesh.Trimesh]
    outside: Callable[[np.ndarray, np.ndarray], np.ndarray]
    pieces: list[np.ndarray]
    extra_geoms: list[dict]
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    densities: dict[str, float]


def build(name: str) -> Build:
    """Build the parts of the catalogue object ``name`` (a key of :data:`CATALOGUE`)."""
    import trimesh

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
            keep[sel] = ~(
                _inside_wall(points[sel], parts.profile) | _inside_capsules(points[sel], parts.capsules, skip=k)
            )
        return keep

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
    return Build(
        meshes=[body, *capsule_meshes],
        outside=outside,
        pieces=_sector_pieces(parts.quads),
        extra_geoms=extra,
        mass=mass,
        com=com,
        inertia=inertia,
        densities=densities,
    )
