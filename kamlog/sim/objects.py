"""Objects to grasp, as one frozen ``ObjectModel``: a name of the catalogue or a user's mesh file.

:func:`load_object` is the entry point for both: it takes the parts from :mod:`kamlog.sim.catalogue` or
:mod:`kamlog.sim.mesh_import`, samples ``n_points`` evenly spaced surface points with outward normals
(default one per ``POINT_SPACING``², fixed seed ``POINT_SEED``, so the same object always gives the
same cloud), finds the rim points (:mod:`kamlog.sim.rims`) and sets the reach box, the mesh's bounding
box grown by ``REACH`` (m): the grasp target's support. Lengths in metres. A name that is neither a
catalogue object nor a mesh file, too few points or a non-positive density raise
:class:`~kamlog.errors.KamlogError`. Sampling and the reach box's derivation: docs/simulation.md.
"""

from __future__ import annotations

import difflib
import functools
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np

from kamlog.errors import KamlogError
from kamlog.sim import catalogue, mesh_import, model_cache, rims
from kamlog.sim.catalogue import CATALOGUE
from kamlog.sim.mesh_import import MESH_SUFFIXES, default_cache_dir

if TYPE_CHECKING:
    import trimesh

__all__ = ["MAX_POINTS", "MIN_POINTS", "POINT_SEED", "POINT_SPACING", "REACH", "ObjectModel", "load_object"]

REACH = 0.15
POINT_SEED = 20240607
# Surface point spacing (m) of the default cloud: n = area / spacing², so r and ζ mean the same on every object.
POINT_SPACING = 0.005
MIN_POINTS, MAX_POINTS = 1000, 30000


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


# --------------------------------------------------------------------------------------------------
# Surface samples, rims, the frozen model


def _sample(meshes: list[trimesh.Trimesh], outside, n_points: int | None):
    """Evenly spaced surface samples of the union of closed parts, with outward normals."""
    import trimesh  # only when a model is built: a cached catalogue model needs no trimesh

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


def frozen(a: np.ndarray) -> np.ndarray:
    """A read-only contiguous copy of ``a`` (model arrays are shared, so nobody may write them)."""
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _finish(
    *,
    name,
    source,
    sha,
    mesh,
    pieces,
    extra_geoms,
    mass,
    com,
    inertia,
    points,
    normals,
    rim_radius,
    rim_zeta,
    watertight,
    densities,
) -> ObjectModel:
    r, zeta = rims.rim_parameters(points, rim_radius, rim_zeta)
    mask = rims.detect_rims(points, r, zeta)
    vertices = np.asarray(mesh.vertices, float)
    low, high = vertices.min(axis=0) - REACH, vertices.max(axis=0) + REACH
    return ObjectModel(
        name=name,
        source=source,
        mesh_sha256=sha,
        vertices=frozen(vertices),
        faces=frozen(np.asarray(mesh.faces, np.int64)),
        pieces=tuple(frozen(np.asarray(p, float)) for p in pieces),
        extra_geoms=tuple(extra_geoms),
        mass=float(mass),
        com=frozen(np.asarray(com, float)),
        inertia=frozen(np.asarray(inertia, float)),
        max_radius=float(np.linalg.norm(vertices - com, axis=1).max()),
        points=frozen(points),
        normals=frozen(normals),
        rim_points=frozen(points[mask]),
        rim_zeta=zeta,
        rim_radius=r,
        reach_box=(frozen(low), frozen(high)),
        watertight=watertight,
        densities=densities,
    )


@functools.lru_cache(maxsize=32)
def catalogue_object(name: str, rim_radius, rim_zeta, n_points: int | None) -> ObjectModel:
    """A catalogue object, memoised and cached on disk (:mod:`kamlog.sim.model_cache`)."""
    return model_cache.cached_model(
        name,
        rim_radius,
        rim_zeta,
        n_points,
        lambda: build_catalogue_object(name, rim_radius, rim_zeta, n_points),
        restore_model,
    )


def restore_model(**fields) -> ObjectModel:
    """An ObjectModel of cached fields, its arrays frozen as a built model's are."""
    for name, value in fields.items():
        if isinstance(value, np.ndarray):
            fields[name] = frozen(value)
    fields["pieces"] = tuple(frozen(p) for p in fields["pieces"])
    fields["reach_box"] = tuple(frozen(a) for a in fields["reach_box"])
    return ObjectModel(**fields)


def build_catalogue_object(name: str, rim_radius, rim_zeta, n_points: int | None) -> ObjectModel:
    """A catalogue object built, sampled and its rims found, with no cache (the benchmarks time it)."""
    parts = catalogue.build(name)
    points, normals, mesh = _sample(parts.meshes, parts.outside, n_points)
    return _finish(
        name=name,
        source="catalogue",
        sha=None,
        mesh=mesh,
        pieces=parts.pieces,
        extra_geoms=parts.extra_geoms,
        mass=parts.mass,
        com=parts.com,
        inertia=parts.inertia,
        points=points,
        normals=normals,
        rim_radius=rim_radius,
        rim_zeta=rim_zeta,
        watertight=True,
        densities=parts.densities,
    )


def _mesh_object(
    path: Path, cache_dir: Path, rim_radius, rim_zeta, n_points: int | None, density: float
) -> ObjectModel:
    imported = mesh_import.import_mesh(path, cache_dir, density)
    points, normals, _ = _sample([imported.mesh], lambda p, o: np.ones(len(p), dtype=bool), n_points)
    return _finish(
        name=path.stem,
        source=str(path),
        sha=imported.sha256,
        mesh=imported.mesh,
        pieces=imported.pieces,
        extra_geoms=(),
        mass=imported.mass,
        com=imported.com,
        inertia=imported.inertia,
        points=points,
        normals=normals,
        rim_radius=rim_radius,
        rim_zeta=rim_zeta,
        watertight=imported.watertight,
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
        The object model. Catalogue models are memoised (their arrays are read-only) and cached on disk
        (:mod:`kamlog.sim.model_cache`).

    Raises:
        KamlogError: unknown name, or a mesh that cannot be used (the message says why).
    """
    if n_points is not None and n_points < 10:
        raise KamlogError(f"n_points must be at least 10 (got {n_points})")
    n_points = None if n_points is None else int(n_points)
    name = os.fspath(spec)
    if name in CATALOGUE:
        return catalogue_object(name, rim_radius, rim_zeta, n_points)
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
