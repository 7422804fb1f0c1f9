"""Dump every field of every catalogue ObjectModel (and of one imported mesh) to an .npz; compare two dumps.

For refactors that must not change an object: dump before, dump after, compare (exit 1 if any array differs).

    PYTHONPATH=. python scripts/object_models.py dump before.npz
    PYTHONPATH=. python scripts/object_models.py dump after.npz
    python scripts/object_models.py compare before.npz after.npz
"""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile
from pathlib import Path

import numpy as np


def dump(out: str) -> None:
    import trimesh

    from kamlog.sim.objects import CATALOGUE, load_object

    arrays: dict[str, np.ndarray] = {}

    def add(prefix: str, model) -> None:
        for f in dataclasses.fields(model):
            value = getattr(model, f.name)
            if isinstance(value, np.ndarray):
                arrays[f"{prefix}/{f.name}"] = value
            elif f.name == "pieces":
                for k, piece in enumerate(value):
                    arrays[f"{prefix}/pieces/{k}"] = piece
            elif f.name == "reach_box":
                arrays[f"{prefix}/reach_low"], arrays[f"{prefix}/reach_high"] = value
            else:
                arrays[f"{prefix}/{f.name}"] = np.array(json.dumps(value, sort_keys=True, default=str))

    for name in CATALOGUE:
        add(name, load_object(name))
        add(f"{name}@n2000", load_object(name, n_points=2000, rim_radius=0.02))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ring.stl"
        trimesh.creation.annulus(r_min=0.03, r_max=0.05, height=0.04).export(path)
        model = load_object(path, cache_dir=Path(tmp) / "cache")
        add("ring", dataclasses.replace(model, source="ring.stl"))  # the temporary folder's name differs
    np.savez(out, **arrays)
    print(f"{out}: {len(arrays)} arrays")


def compare(a_path: str, b_path: str) -> int:
    a, b = np.load(a_path), np.load(b_path)
    if sorted(a.files) != sorted(b.files):
        print(f"different fields: {sorted(set(a.files) ^ set(b.files))[:10]}")
        return 1
    differ = [k for k in a.files if not (a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]))]
    print(f"{len(a.files)} arrays compared, {len(differ)} differ{': ' + ', '.join(differ[:10]) if differ else ''}")
    return 1 if differ else 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "dump":
        dump(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        sys.exit(compare(sys.argv[2], sys.argv[3]))
    else:
        sys.exit(__doc__)
