"""The disk cache of catalogue models: a hit is the built model, bit for bit; damage is a rebuild."""

import numpy as np
import pytest

from kamlog.sim import model_cache, objects

ARRAYS = ("vertices", "faces", "com", "inertia", "points", "normals", "rim_points")
SCALARS = ("name", "source", "mesh_sha256", "mass", "max_radius", "rim_zeta", "rim_radius", "watertight")


def assert_same_model(a, b):
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name
        assert not y.flags.writeable, name
    assert len(a.pieces) == len(b.pieces) and all(np.array_equal(x, y) for x, y in zip(a.pieces, b.pieces, strict=True))
    assert all(np.array_equal(x, y) for x, y in zip(a.reach_box, b.reach_box, strict=True))
    assert a.extra_geoms == b.extra_geoms and a.densities == b.densities
    assert [getattr(a, s) for s in SCALARS] == [getattr(b, s) for s in SCALARS]


@pytest.fixture(scope="module")
def built():
    return objects.build_catalogue_object("pan", None, None, None)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("KAMLOG_CACHE", str(tmp_path))
    return tmp_path / "objects"


def test_a_hit_is_the_built_model(built, cache):
    first = model_cache.cached_model("pan", None, None, None, lambda: built, objects.restore_model)
    assert first is built and len(list(cache.glob("pan-*.npz"))) == 1
    hit = model_cache.cached_model(
        "pan", None, None, None, lambda: pytest.fail("a hit must not build"), objects.restore_model
    )
    assert hit is not built
    assert_same_model(built, hit)


def test_other_parameters_are_another_entry(built, cache):
    model_cache.cached_model("pan", None, None, None, lambda: built, objects.restore_model)
    calls = []
    model_cache.cached_model("pan", 0.03, None, None, lambda: calls.append(1) or built, objects.restore_model)
    assert calls == [1] and len(list(cache.glob("pan-*.npz"))) == 2


def test_damaged_entries_are_rebuilt(built, cache):
    """Every cut and a spread of flipped bytes: never an error, never a wrong model."""
    model_cache.cached_model("pan", None, None, None, lambda: built, objects.restore_model)
    (path,) = cache.glob("pan-*.npz")
    original = path.read_bytes()
    rng = np.random.default_rng(0)
    damages = [original[:n] for n in rng.integers(0, len(original), 40)]
    for at in rng.integers(0, len(original), 40):
        damaged = bytearray(original)
        damaged[at] ^= 0xFF
        damages.append(bytes(damaged))
    rebuilt = 0
    for damaged in damages:
        path.write_bytes(damaged)
        calls: list[int] = []
        model = model_cache.cached_model(
            "pan", None, None, None, lambda calls=calls: calls.append(1) or built, objects.restore_model
        )
        rebuilt += len(calls)
        assert_same_model(built, model)
    assert rebuilt >= 40  # every cut at least is a miss (a flipped byte in padding may still read the same)


def test_a_stale_key_is_a_miss(built, cache):
    model_cache.cached_model("pan", None, None, None, lambda: built, objects.restore_model)
    (path,) = cache.glob("pan-*.npz")
    with np.load(path) as stored:
        arrays = dict(stored)
    arrays["meta"] = np.frombuffer(bytes(arrays["meta"]).replace(b'"key":"', b'"key":"0'), dtype=np.uint8)
    np.savez(path, **arrays)
    calls = []
    model_cache.cached_model("pan", None, None, None, lambda: calls.append(1) or built, objects.restore_model)
    assert calls == [1]


def test_an_unwritable_cache_only_costs_the_build(built, tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("KAMLOG_CACHE", str(blocker))
    assert model_cache.cached_model("pan", None, None, None, lambda: built, objects.restore_model) is built
