"""Objects: catalogue geometry, mass properties, collision pieces, point clouds, user meshes."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from kamlog.errors import KamlogError
from kamlog.sim import catalogue, mesh_import, objects
from kamlog.sim.catalogue import CATALOGUE, LEARNING_OBJECTS, SIMILAR, TRANSFER_OBJECTS
from kamlog.sim.objects import REACH, load_object


def _wall_profile(name):
    """The object's (r, z) wall polygon, rebuilt from its catalogue entry (used as ground truth)."""
    return catalogue._wall(catalogue._design(CATALOGUE[name])).profile


def _polygon_distance(profile, rz):
    """Distance from (n, 2) points to the polygon, negative inside."""
    closed = np.vstack((profile, profile[:1]))
    d = catalogue._polyline_distance(rz, closed)
    return np.where(catalogue._polygon_contains(profile, rz), -d, d)


def _rz(p):
    return np.column_stack((np.hypot(p[:, 0], p[:, 1]), p[:, 2]))


def test_catalogue_sets():
    assert set(LEARNING_OBJECTS) == {"plate", "pan", "pitcher"}
    assert set(TRANSFER_OBJECTS) == {
        "pitcher_tall",
        "pitcher_tall_wide",
        "pan_small",
        "pan_large",
        "soup_plate",
        "plate_large",
    }
    assert set(SIMILAR) == set(TRANSFER_OBJECTS)
    assert all(SIMILAR[t] in LEARNING_OBJECTS and CATALOGUE[t].kind == CATALOGUE[SIMILAR[t]].kind for t in SIMILAR)


@pytest.mark.parametrize("name", list(CATALOGUE))
def test_catalogue_sizes_pose_and_mass(name):
    entry = CATALOGUE[name]
    obj = load_object(name)
    assert obj.name == name and obj.source == "catalogue" and obj.mesh_sha256 is None
    # The wall (the half x ≤ 0 holds no handle) has exactly the catalogue's radius and height.
    back = obj.vertices[obj.vertices[:, 0] <= 0]
    assert np.hypot(back[:, 0], back[:, 1]).max() == pytest.approx(entry.radius, abs=1e-6)
    assert back[:, 2].max() == pytest.approx(entry.height, abs=1e-6)
    assert obj.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # object frame at the base
    if entry.kind == "pan":
        # Handle along +x, the catalogue length from the wall's outer face to its tip (±2 mm for the tilt).
        x_tip = obj.vertices[:, 0].max()
        assert x_tip - entry.radius == pytest.approx(entry.handle * np.cos(np.radians(10)), abs=0.01)
        assert 0.7 < obj.mass < 1.3
    elif entry.kind == "pitcher":
        assert obj.vertices[:, 0].max() > entry.radius + 0.05  # the handle loop sticks out on +x
        assert 0.38 < obj.mass < 0.6
    else:
        assert np.ptp(obj.vertices[:, 0]) == pytest.approx(2 * entry.radius, abs=1e-6)
        assert 0.25 < obj.mass < 0.4
    # Mirror symmetric in y; plates are symmetric about z so their com is on the axis.
    assert abs(obj.com[1]) < 1e-9
    if entry.kind == "plate":
        assert np.hypot(*obj.com[:2]) < 1e-9
    else:
        assert obj.com[0] > 0.005  # the handle pulls the com towards +x
    assert 0 < obj.com[2] < entry.height * (1.0 if entry.kind != "pan" else 0.6)
    inertia = obj.inertia
    np.testing.assert_allclose(inertia, inertia.T, atol=1e-12)
    eig = np.linalg.eigvalsh(inertia)
    assert eig.min() > 0 and eig[0] + eig[1] >= eig[2] - 1e-12  # a physical (triangle-inequality) tensor
    assert obj.max_radius == pytest.approx(np.linalg.norm(obj.vertices - obj.com, axis=1).max())
    low, high = obj.reach_box
    np.testing.assert_allclose(low, obj.vertices.min(axis=0) - REACH)
    np.testing.assert_allclose(high, obj.vertices.max(axis=0) + REACH)
    for array in (obj.vertices, obj.points, obj.rim_points, obj.com, *obj.pieces):
        assert not array.flags.writeable


def test_plate_mass_matches_density_times_volume():
    obj = load_object("plate")
    body = trimesh.Trimesh(obj.vertices, obj.faces)
    assert body.is_watertight  # no handle: the visual mesh is the revolved wall alone
    assert obj.mass == pytest.approx(catalogue.MELAMINE * body.volume, rel=1e-9)
    np.testing.assert_allclose(obj.com, body.center_mass, atol=1e-9)


def test_handle_mass_quadrature_against_exact_capsule():
    """The grid quadrature of a single straight capsule reproduces its closed-form volume and com."""
    a, b, rho = np.array([0.3, 0.0, 0.02]), np.array([0.45, 0.0, 0.05]), 0.011
    far_wall = np.array([[0.0, 0.0], [0.01, 0.0], [0.01, 0.001], [0.0, 0.001]])  # nowhere near
    parts = catalogue._Parts(far_wall, [], None, [(a, b, rho)])
    mass, com, _ = catalogue._handle_mass(parts, 1000.0)
    exact = 1000.0 * (np.pi * rho**2 * np.linalg.norm(b - a) + 4 / 3 * np.pi * rho**3)
    assert mass == pytest.approx(exact, rel=0.01)
    np.testing.assert_allclose(com, (a + b) / 2, atol=2e-4)


@pytest.mark.parametrize("name", ["plate", "pan", "pitcher", "soup_plate"])
def test_collision_pieces_match_the_wall(name):
    """Pieces neither stick out of the wall nor leave its inside uncovered (up to chord + sliver)."""
    obj = load_object(name)
    profile = _wall_profile(name)
    rng = np.random.default_rng(0)
    chord = CATALOGUE[name].radius * (1 - np.cos(np.pi / catalogue.SECTORS))
    for piece in obj.pieces:
        hull = ConvexHull(piece)
        assert hull.volume > 0
        w = rng.dirichlet(np.ones(len(piece)) * 0.3, size=50)
        inside = w @ piece
        assert _polygon_distance(profile, _rz(inside)).max() <= catalogue.PIECE_TOLERANCE + chord + 1e-6
    # Points 1 mm under the wall surface must be inside some piece or primitive.
    extra = obj.extra_geoms
    assert extra[0]["type"] == "cylinder"
    body = np.array(
        [
            not catalogue._inside_capsules(
                p[None],
                [
                    (np.array(g["fromto"][:3]), np.array(g["fromto"][3:]), g["size"][0] + 0.002)
                    for g in extra
                    if g["type"] == "capsule"
                ],
            )[0]
            for p in obj.points
        ]
    )
    probes = (obj.points - 0.001 * obj.normals)[body][::7]
    # Sector chords cut up to `chord` off the outer face; probes deeper than that must be covered.
    probes = probes[_polygon_distance(profile, _rz(probes)) < -(chord + 1e-5)]
    assert len(probes) > 100
    covered = np.zeros(len(probes), dtype=bool)
    for piece in obj.pieces:
        eq = ConvexHull(piece).equations
        covered |= np.all(probes @ eq[:, :3].T + eq[:, 3] <= 1e-9, axis=1)
    cyl = extra[0]
    zc, (radius, half) = cyl["pos"][2], cyl["size"]
    covered |= (np.hypot(probes[:, 0], probes[:, 1]) <= radius) & (np.abs(probes[:, 2] - zc) <= half)
    assert covered.all(), f"{(~covered).sum()} of {len(probes)} probes outside every piece"


@pytest.mark.parametrize("name", ["plate", "pan", "pitcher"])
def test_point_cloud_on_surface_with_outward_normals(name):
    obj = load_object(name)
    assert obj.points.shape == obj.normals.shape and obj.points.shape[1] == 3
    np.testing.assert_allclose(np.linalg.norm(obj.normals, axis=1), 1.0, atol=1e-9)
    profile = _wall_profile(name)
    capsules = [
        (np.array(g["fromto"][:3]), np.array(g["fromto"][3:]), g["size"][0])
        for g in obj.extra_geoms
        if g["type"] == "capsule"
    ]
    # On the surface of the exact solid: the revolved wall or a handle capsule, up to the facets
    # of the visual mesh (64 sections, 16-sided capsules: < 0.3 mm).
    gap = np.abs(_polygon_distance(profile, _rz(obj.points)))
    for a, b, rho in capsules:
        gap = np.minimum(gap, np.abs(catalogue._segment_distance(obj.points, a, b) - rho))
    assert gap.max() < 3e-4
    # No sample hides inside another part (e.g. a handle end inside the wall).
    assert (_polygon_distance(profile, _rz(obj.points)) > -3e-4).all()
    for a, b, rho in capsules:
        assert (catalogue._segment_distance(obj.points, a, b) > rho - 3e-4).all()

    # Outward normals: a step out leaves the solid, a step in enters it.
    def solid(q):
        inside = catalogue._polygon_contains(profile, _rz(q))
        for a, b, rho in capsules:
            inside |= catalogue._segment_distance(q, a, b) < rho
        return inside

    assert solid(obj.points - 5e-4 * obj.normals).mean() > 0.99
    assert solid(obj.points + 5e-4 * obj.normals).mean() < 0.01
    # Evenly spaced: nearest neighbours are neither stacked nor far apart.
    from scipy.spatial import cKDTree

    nn = cKDTree(obj.points).query(obj.points, k=2)[0][:, 1]
    assert nn.min() > 0.001 and np.median(nn) < 2 * objects.POINT_SPACING


def test_catalogue_build_is_deterministic():
    build = objects.build_catalogue_object
    a, b = build("pitcher", None, None, None), build("pitcher", None, None, None)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.rim_points, b.rim_points)
    assert a.mass == b.mass and len(a.pieces) == len(b.pieces)


def test_rim_parameters_are_passed_through():
    obj = load_object("plate", rim_radius=0.03, rim_zeta=0.5, n_points=2000)
    assert obj.rim_radius == 0.03 and obj.rim_zeta == 0.5 and len(obj.points) == 2000


def test_unknown_name_is_a_user_error():
    with pytest.raises(KamlogError, match=r"'teapot'.*catalogue"):
        load_object("teapot")


# --------------------------------------------------------------------------------------------------
# User meshes


@pytest.fixture
def cup_stl(tmp_path):
    """A small open-top cup (a revolved closed profile), watertight, in metres."""
    profile = np.array([[0, 0], [0.04, 0], [0.04, 0.06], [0.036, 0.06], [0.036, 0.004], [0, 0.004]])
    mesh = trimesh.creation.revolve(profile, sections=12)
    mesh.merge_vertices()
    path = tmp_path / "cup.stl"
    mesh.export(path)
    return path, mesh


def test_user_mesh_decomposed_cached_and_described(cup_stl, tmp_path, capsys):
    path, mesh = cup_stl
    cache = tmp_path / "cache"
    obj = load_object(str(path), cache_dir=cache, density=800.0)
    assert "decomposing" in capsys.readouterr().err
    assert obj.name == "cup" and obj.source == str(path)
    assert obj.mesh_sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert list(cache.glob(f"{obj.mesh_sha256}*.npz"))
    assert len(obj.pieces) >= 2 and obj.extra_geoms == ()
    assert obj.watertight
    assert obj.mass == pytest.approx(800.0 * mesh.volume, rel=1e-6)
    assert len(obj.rim_points) > 0
    # Pieces cover the mesh's bounding box closely (CoACD hulls, not something else).
    pts = np.vstack(obj.pieces)
    np.testing.assert_allclose(pts.min(axis=0), mesh.bounds[0], atol=0.003)
    np.testing.assert_allclose(pts.max(axis=0), mesh.bounds[1], atol=0.003)
    again = load_object(path, cache_dir=cache, density=800.0)
    assert "decomposing" not in capsys.readouterr().err  # served from the cache
    assert all(np.array_equal(a, b) for a, b in zip(obj.pieces, again.pieces, strict=True))


def test_open_mesh_warns_and_uses_the_hull(tmp_path):
    box = trimesh.creation.box(extents=(0.05, 0.04, 0.03))
    box.update_faces(np.arange(len(box.faces)) != 0)  # drop one triangle: a hole
    path = tmp_path / "open.obj"
    box.export(path)
    # CoACD needs ~2 minutes to remesh an open mesh; seed the cache with the closed box's (real,
    # single-piece) decomposition so this test exercises the cache hit and the open-mesh rules.
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    mesh_import.write_cached_pieces(
        mesh_import.cache_file(tmp_path, sha), [trimesh.creation.box(extents=(0.05, 0.04, 0.03)).vertices]
    )
    with pytest.warns(UserWarning, match="not watertight"):
        obj = load_object(path, cache_dir=tmp_path)
    assert not obj.watertight
    assert obj.mass == pytest.approx(1000.0 * 0.05 * 0.04 * 0.03, rel=1e-6)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda p: None, "no such file"),
        (lambda p: p.write_bytes(b""), "cannot be read|no triangles"),
        (lambda p: p.write_bytes(b"solid x\n this is not an stl\n"), "cannot be read|no triangles"),
        (lambda p: trimesh.creation.box(extents=(50, 40, 30)).export(p), r"extent 50 .*metres"),
        (lambda p: trimesh.creation.box(extents=(1e-4, 1e-4, 1e-4)).export(p), "extent"),
        (
            lambda p: trimesh.Trimesh(
                [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2]]
            ).export(p),
            "degenerate",
        ),
    ],
    ids=["missing", "empty", "garbage", "millimetres", "speck", "flat"],
)
def test_unusable_meshes_name_path_and_problem(tmp_path, make, message):
    path = tmp_path / "bad.stl"
    make(path)
    with pytest.raises(KamlogError, match=message) as info, pytest.warns() if "degenerate" in message else _nothing():
        load_object(path, cache_dir=tmp_path)
    assert str(path) in str(info.value)


def test_cli_prints_a_library_warning_as_one_line(tmp_path, cli):
    path = tmp_path / "flat.stl"
    trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2]]).export(path)
    proc = cli("run", "--object", str(path), "-o", str(tmp_path / "r.mcap"))
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        f"kamlog: warning: object mesh {path}: not watertight; mass and inertia from its convex hull",
        f"kamlog: error: object mesh {path}: degenerate (flat or a line, no volume)",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flat.stl"]


def test_wrong_suffix_is_a_user_error(tmp_path):
    path = tmp_path / "cup.txt"
    path.write_text("hello")
    with pytest.raises(KamlogError, match="unsupported format"):
        load_object(path)


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
