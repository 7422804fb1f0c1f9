"""Users' meshes as objects to grasp: reading, checking, mass properties, and CoACD pieces cached on disk.

User meshes (``.stl``/``.obj``/``.ply``) are used in their own frame (which should follow the
canonical pose) and in metres. They are decomposed into convex pieces with CoACD (threshold 0.05),
cached in ``$KAMLOG_CACHE`` or ``~/.cache/kamlog/coacd`` under the sha256 of the file; a note goes
to stderr when a decomposition runs. Mass = ``density`` (default 1000 kg/m³) × the mesh volume if the
mesh is watertight, else × its convex hull's volume (with a warning).

:func:`import_mesh` gives the parts of one mesh; :func:`kamlog.sim.objects.load_object` samples its
surface, finds its rims and makes the ``ObjectModel``.
"""

from __future__ import annotations

import hashlib
import os
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from kamlog.errors import KamlogError

if TYPE_CHECKING:
    import trimesh

COACD_THRESHOLD = 0.05
MESH_SUFFIXES = (".stl", ".obj", ".ply")
# Bounding-box extents outside this range are not a graspable object in metres (a mesh in mm, a speck).
MIN_EXTENT, MAX_EXTENT = 0.005, 2.0


def default_cache_dir() -> Path:
    """``$KAMLOG_CACHE`` if set, else ``~/.cache/kamlog/coacd``."""
    env = os.environ.get("KAMLOG_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "kamlog" / "coacd"


def _read_mesh(path: Path) -> tuple[trimesh.Trimesh, str]:
    import trimesh  # only for users' meshes (catalogue models come from their own cache)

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
    try:
        np.savez(tmp, count=len(pieces), **arrays)
        os.replace(tmp, cache)
    except OSError:
        tmp.unlink(missing_ok=True)  # a full disk: no cache this time, and no half file left behind
        raise


def _coacd_pieces(mesh: trimesh.Trimesh, path: Path, sha: str, cache_dir: Path) -> list[np.ndarray]:
    cache = cache_file(cache_dir, sha)
    if cache.is_file():
        try:
            with np.load(cache) as stored:
                return [stored[f"piece_{k}"] for k in range(int(stored["count"]))]
        except Exception:
            pass
    import coacd

    print(f"kamlog: decomposing {path} with CoACD (cached for next time)…", file=sys.stderr, flush=True)
    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32)),
        threshold=COACD_THRESHOLD,
        seed=0,
    )
    pieces = [np.asarray(v, float) for v, _ in parts]
    try:
        write_cached_pieces(cache, pieces)
    except OSError as exc:
        print(
            f"kamlog: warning: cannot cache the CoACD pieces in {cache.parent} ({exc.strerror or exc})", file=sys.stderr
        )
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


@dataclass(frozen=True)
class ImportedMesh:
    """One user mesh, checked, with its mass properties and convex pieces.

    Attributes:
        mesh: the mesh as loaded (inverted if its winding was inside-out).
        sha256: sha256 of the file (the cache key).
        pieces: convex collision pieces from CoACD (or the cache).
        mass: kg, ``density`` × the volume of the mesh (watertight) or of its convex hull.
        com: (3,) centre of mass.
        inertia: (3, 3) inertia tensor about ``com``.
        watertight: whether the mass properties come from the mesh itself.
    """

    mesh: trimesh.Trimesh
    sha256: str
    pieces: list[np.ndarray]
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    watertight: bool


def import_mesh(path: Path, cache_dir: Path, density: float) -> ImportedMesh:
    """Read the mesh file ``path``, check it, and decompose it (or read its pieces from ``cache_dir``).

    Raises:
        KamlogError: a file that is missing, unreadable, empty, not in metres or without volume.
    """
    mesh, sha = _read_mesh(path)
    watertight = bool(mesh.is_watertight)
    if watertight:
        if mesh.volume < 0:
            mesh.invert()  # inside-out winding
        solid = mesh
    else:
        # stacklevel 4: the warning names the caller of load_object (import_mesh ← _mesh_object ← load_object).
        warnings.warn(f"object mesh {path}: not watertight; mass and inertia from its convex hull", stacklevel=4)
        solid = _convex_hull(mesh, path)
    volume = float(solid.volume)
    if not (np.isfinite(volume) and volume > 1e-9):
        raise KamlogError(f"object mesh {path}: degenerate (volume {volume:g} m³)")
    solid.density = density
    pieces = _coacd_pieces(mesh, path, sha, cache_dir)
    return ImportedMesh(mesh, sha, pieces, solid.mass, solid.center_mass, solid.moment_inertia, watertight)
