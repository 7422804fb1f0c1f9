"""A disk cache of built catalogue object models (mesh, pieces, surface cloud, rims).

Building a catalogue object (revolving its profile, sampling and thinning its surface, finding its rims)
imports trimesh and costs far more than reading the cached arrays (docs/benchmarks.md). An entry
is keyed by the object's name and rim parameters, the kamlog version, the numpy and trimesh versions and
the source of the modules that build models, so any change to how a model is made is a miss. Entries are
written atomically; one that cannot be read, or whose key does not match, is rebuilt. Reading uses
``np.load(allow_pickle=False)``: a cache file never executes code.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import orjson

import kamlog

# An ObjectModel (kamlog.sim.objects), by duck type: objects imports this module, not the reverse.
Model = TypeVar("Model")

# The modules whose code decides a catalogue model's content.
_SOURCES = ("catalogue.py", "objects.py", "rims.py", "model_cache.py")
_ARRAYS = ("vertices", "faces", "com", "inertia", "points", "normals", "rim_points")


def cache_dir() -> Path:
    """``$KAMLOG_CACHE/objects`` if set, else ``~/.cache/kamlog/objects``."""
    env = os.environ.get("KAMLOG_CACHE")
    return (Path(env) if env else Path.home() / ".cache" / "kamlog") / "objects"


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "none"


def cache_key(name: str, rim_radius, rim_zeta, n_points) -> str:
    """The sha256 naming one catalogue model under these parameters and this code."""
    here = Path(__file__).parent
    code = hashlib.sha256(b"".join((here / f).read_bytes() for f in _SOURCES)).hexdigest()
    parts = [name, rim_radius, rim_zeta, n_points, kamlog.__version__, np.__version__, _version("trimesh"), code]
    return hashlib.sha256(orjson.dumps(parts)).hexdigest()


def _write(path: Path, model: Any, key: str) -> None:
    meta = {
        "key": key,
        "name": model.name,
        "source": model.source,
        "mass": model.mass,
        "max_radius": model.max_radius,
        "rim_zeta": model.rim_zeta,
        "rim_radius": model.rim_radius,
        "extra_geoms": list(model.extra_geoms),
        "densities": model.densities,
        "watertight": model.watertight,
        "n_pieces": len(model.pieces),
    }
    arrays = {a: getattr(model, a) for a in _ARRAYS}
    # The pieces as one array and their row counts, not one archive member each: np.load pays ~0.2 ms
    # per member, and the plate has ~100 pieces (a cache hit is part of every run's start-up).
    arrays["pieces"] = np.concatenate(model.pieces) if model.pieces else np.zeros((0, 3))
    arrays["piece_rows"] = np.array([len(p) for p in model.pieces], dtype=np.int64)
    arrays |= {"reach_low": model.reach_box[0], "reach_high": model.reach_box[1]}
    arrays["meta"] = np.frombuffer(orjson.dumps(meta), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _read(path: Path, key: str, restore: Callable[..., Model]) -> Model | None:
    try:
        with np.load(path, allow_pickle=False) as stored:
            meta = orjson.loads(stored["meta"].tobytes())
            if meta.get("key") != key:
                return None
            arrays = {a: stored[a] for a in _ARRAYS}
            rows, joined = stored["piece_rows"], stored["pieces"]
            if len(rows) != meta["n_pieces"] or int(rows.sum()) != len(joined):
                return None
            pieces = tuple(np.split(joined, np.cumsum(rows)[:-1])) if len(rows) else ()
            reach = (stored["reach_low"], stored["reach_high"])
        return restore(
            name=meta["name"],
            source=meta["source"],
            mesh_sha256=None,
            pieces=pieces,
            extra_geoms=tuple(meta["extra_geoms"]),
            mass=float(meta["mass"]),
            max_radius=float(meta["max_radius"]),
            rim_zeta=float(meta["rim_zeta"]),
            rim_radius=float(meta["rim_radius"]),
            reach_box=reach,
            watertight=bool(meta["watertight"]),
            densities=dict(meta["densities"]),
            **arrays,
        )
    except Exception:  # a damaged or foreign file of any kind is a miss: the model is rebuilt
        return None


def cached_model(
    name: str, rim_radius, rim_zeta, n_points, build: Callable[[], Model], restore: Callable[..., Model]
) -> Model:
    """The catalogue model from the disk cache, or ``build()`` and store it (a cache that cannot be
    written, e.g. a read-only home, only costs the build next time). ``restore(**fields)`` makes the
    model of a cached entry's fields (``ObjectModel``'s, with read-only arrays)."""
    try:
        key = cache_key(name, rim_radius, rim_zeta, n_points)
        path = cache_dir() / f"{name}-{key[:32]}.npz"
    except (OSError, RuntimeError):  # no readable source or no home directory: no cache
        return build()
    if path.is_file():
        model = _read(path, key, restore)
        if model is not None:
            return model
    model = build()
    with contextlib.suppress(OSError):
        _write(path, model, key)
    return model
