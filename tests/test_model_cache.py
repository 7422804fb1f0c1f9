"""The disk cache of catalogue models: a hit is the built model, bit for bit; damage is a rebuild."""

from pathlib import Path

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


def test_the_key_changes_with_every_part_it_names(tmp_path, monkeypatch):
    """The key names the object, its rim and point parameters, the kamlog, numpy and trimesh versions and
    the source of each module that builds models: changing any one of them alone gives a new key.

    Guards against a key that leaves one out (a model built by older code, or by another numpy, read
    back as if current)."""
    import shutil

    import kamlog

    base = model_cache.cache_key("pan", None, None, None)
    keys = {
        "name": model_cache.cache_key("pot", None, None, None),
        "rim_radius": model_cache.cache_key("pan", 0.03, None, None),
        "rim_zeta": model_cache.cache_key("pan", None, 1e-3, None),
        "n_points": model_cache.cache_key("pan", None, None, 500),
    }

    def changed(name, target, attribute, value):
        with monkeypatch.context() as m:
            m.setattr(target, attribute, value)
            keys[name] = model_cache.cache_key("pan", None, None, None)

    changed("kamlog", kamlog, "__version__", kamlog.__version__ + ".post1")
    changed("numpy", model_cache.np, "__version__", np.__version__ + ".post1")
    real = model_cache._version
    changed("trimesh", model_cache, "_version", lambda p: real(p) + ".post1" if p == "trimesh" else real(p))
    here = Path(model_cache.__file__).parent
    sources = ("catalogue.py", "objects.py", "rims.py", "model_cache.py")
    for source in sources:
        copy = tmp_path / source.removesuffix(".py")
        copy.mkdir()
        for f in sources:
            shutil.copy(here / f, copy / f)
        with open(copy / source, "a") as f:
            f.write("\n# changed\n")
        changed(source, model_cache, "__file__", str(copy / "model_cache.py"))
    assert model_cache.cache_key("pan", None, None, None) == base  # and nothing else moves it
    assert base not in keys.values() and len(set(keys.values())) == len(keys), keys


def test_a_cache_folder_whose_parents_are_missing_is_made(built, tmp_path, monkeypatch):
    """``$KAMLOG_CACHE`` may name folders that do not exist yet (the default ``~/.cache/kamlog`` on a new
    account): the entry is written there and is a hit next time.

    Guards against creating only the last folder (every write then fails quietly and every run builds)."""
    monkeypatch.setenv("KAMLOG_CACHE", str(tmp_path / "a" / "b"))
    model_cache.cached_model("pan", None, None, None, lambda: built, objects.restore_model)
    assert len(list((tmp_path / "a" / "b" / "objects").glob("pan-*.npz"))) == 1
    hit = model_cache.cached_model("pan", None, None, None, lambda: pytest.fail("a miss"), objects.restore_model)
    assert_same_model(built, hit)


def test_no_home_folder_is_no_cache(built, monkeypatch):
    """Without ``$KAMLOG_CACHE`` and without a home folder the model is built, not cached.

    Guards against that path returning nothing instead of the built model."""
    monkeypatch.delenv("KAMLOG_CACHE", raising=False)

    def no_home():
        raise RuntimeError("Could not determine home directory.")

    monkeypatch.setattr(Path, "home", no_home)
    assert model_cache.cached_model("pan", None, None, None, lambda: built, objects.restore_model) is built


def test_a_write_that_fails_leaves_no_file_and_an_entry_that_disagrees_is_a_miss(built, cache, monkeypatch):
    """A write that fails half-way (a full disk) leaves neither its temporary file nor an entry; an entry
    whose piece count disagrees with its rows is rebuilt.

    Guards against a temporary file left in the cache at every failed write, and against a consistency
    check that needs both counts wrong to call an entry bad."""
    real_savez = np.savez

    def full_disk(path, **arrays):
        Path(path).write_bytes(b"PK\x03\x04 half an archive")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(model_cache.np, "savez", full_disk)
    assert model_cache.cached_model("pan", None, None, None, lambda: built, objects.restore_model) is built
    assert list(cache.iterdir()) == []
    monkeypatch.setattr(model_cache.np, "savez", real_savez)
    model_cache.cached_model("pan", None, None, None, lambda: built, objects.restore_model)
    (path,) = cache.glob("pan-*.npz")
    with np.load(path) as stored:
        arrays = dict(stored)
    meta = bytes(arrays["meta"])
    n = len(built.pieces)
    assert f'"n_pieces":{n}'.encode() in meta
    arrays["meta"] = np.frombuffer(meta.replace(f'"n_pieces":{n}'.encode(), f'"n_pieces":{n + 1}'.encode()), np.uint8)
    np.savez(path, **arrays)
    calls = []
    model_cache.cached_model("pan", None, None, None, lambda: calls.append(1) or built, objects.restore_model)
    assert calls == [1]
