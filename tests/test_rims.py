"""Rim detection: the score formula, the catalogue's rims, flat disks, density and noise behaviour."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from kamlog.sim import catalogue, objects, rims
from kamlog.sim.catalogue import CATALOGUE
from kamlog.sim.objects import load_object


def naive_scores(points, radius):
    diff = points[None, :, :] - points[:, None, :]  # p_i − o for every pair
    inside = np.linalg.norm(diff, axis=2) <= radius
    sums = np.einsum("oi,oid->od", inside, diff)
    return np.einsum("od,od->o", sums, sums)


def hex_disk(radius, spacing):
    """A single flat sheet: a hexagonal grid of points in a disk (z = 0), jittered by 2 % of the
    spacing so that no pair sits exactly at the neighbourhood radius (a lattice artefact)."""
    n = int(radius / spacing) + 2
    i, j = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1))
    x = spacing * (i + 0.5 * (j % 2))
    y = spacing * j * np.sqrt(3) / 2
    keep = np.hypot(x, y) <= radius
    xy = np.column_stack((x[keep], y[keep]))
    xy += np.random.default_rng(1).uniform(-0.02, 0.02, xy.shape) * spacing
    return np.column_stack((xy, np.zeros(len(xy))))


def lip_distance(name, points):
    """(r, z) distance of points to the end face of the wall (the lip), from the catalogue profile."""
    profile = catalogue._wall(catalogue._design(CATALOGUE[name])).profile
    half = len(profile) // 2
    a, b = profile[half - 1], profile[half]  # last right-side and last left-side corner
    rz = np.column_stack((np.hypot(points[:, 0], points[:, 1]), points[:, 2]))
    return catalogue._segment_distance(rz, a, b)


def test_scores_match_the_definition():
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, size=(300, 3)) * [1, 1, 0.2]
    np.testing.assert_allclose(rims.rim_scores(points, 0.3), naive_scores(points, 0.3), rtol=1e-10, atol=1e-12)
    assert rims.rim_scores(np.zeros((0, 3)), 0.1).shape == (0,)


def test_defaults_follow_scale():
    disk = hex_disk(0.1, 0.004)
    r = rims.default_radius(disk)
    # k-th neighbour on a sheet of density 1/(√3/2 s²): π r² · density ≈ k.
    expected = np.sqrt(rims.DEFAULT_NEIGHBOURS * np.sqrt(3) / 2 * 0.004**2 / np.pi)
    assert r == pytest.approx(expected, rel=0.05)
    # Scaling the cloud scales r and ζ = (κ k r)² and leaves the rim mask unchanged (× 8 is exact
    # in floating point, so not a single comparison may change).
    r8, zeta8 = rims.rim_parameters(8 * disk)
    assert r8 == 8 * r and zeta8 == 64 * rims.rim_parameters(disk)[1]
    np.testing.assert_array_equal(rims.detect_rims(disk), rims.detect_rims(8 * disk))
    # A given r gets the ζ of its own neighbourhood size.
    _, zeta = rims.rim_parameters(disk, radius=2 * r)
    counts = (np.linalg.norm(disk[None] - disk[:, None], axis=2) <= 2 * r).sum(axis=1) - 1
    assert zeta == pytest.approx((rims.DEFAULT_KAPPA * np.median(counts) * 2 * r) ** 2)


@pytest.mark.parametrize(
    "name, n_points, rim_radius",
    [
        ("plate", None, None),
        ("plate", 2500, None),
        ("plate", 6000, None),
        ("plate", 9000, 0.022),
        ("plate_large", None, None),
    ],
)
def test_plate_rim_is_its_outer_edge(name, n_points, rim_radius):
    """For a plate with a 4 mm wall, "rim" is the lip: the end face at the outer radius and the
    bands of both faces next to it. Every rim point lies within one neighbourhood radius of the lip,
    points right at the lip are rim, and the rim goes all the way round.

    Densities: 2500 … 6000 points with the default r (30 … 19 mm). At 9000 points the default r
    (16 mm) makes the wall-thickness term t/2r = 0.13 and the underside bend turns rim (see
    ``kamlog.sim.rims``); the documented remedy, keeping r ≈ 22 mm, is what is tested there."""
    obj = load_object(name, n_points=n_points, rim_radius=rim_radius)
    r = obj.rim_radius
    rim_d = lip_distance(name, obj.rim_points)
    assert rim_d.max() <= r
    entry = CATALOGUE[name]
    rim_radius_xy = np.hypot(obj.rim_points[:, 0], obj.rim_points[:, 1])
    assert rim_radius_xy.min() >= entry.radius - r and obj.rim_points[:, 2].min() >= entry.height / 3
    near = lip_distance(name, obj.points) <= 0.15 * r
    is_rim = rims.detect_rims(obj.points, obj.rim_radius, obj.rim_zeta)
    # At u = 0.15 the thin-edge continuum value is 0.212·(1 − u²)^1.5 = 0.205 > κ = 0.18.
    assert is_rim[near].mean() > 0.9
    angle = np.arctan2(obj.rim_points[:, 1], obj.rim_points[:, 0])
    assert (np.histogram(angle, bins=36, range=(-np.pi, np.pi))[0] > 0).all()


def test_flat_disk_interior_is_not_rim():
    disk = hex_disk(0.1, 0.004)
    r = rims.default_radius(disk)
    mask = rims.detect_rims(disk)
    u = (0.1 - np.hypot(disk[:, 0], disk[:, 1])) / r  # distance to the boundary in units of r
    assert mask[u < 0.15].all()  # 0.212·(1 − 0.15²)^1.5 = 0.205 > 0.18
    assert not mask[u > 0.5].any()  # continuum value is 0 beyond u = 1 and < 0.18 beyond u = 0.32
    assert mask[(u > 0.5)].size > 0.5 * len(disk)


def test_thick_disk_interior_is_not_rim():
    """A closed 4 mm coin: both faces' interiors are not rim, the edge all round is."""
    coin = trimesh.creation.cylinder(radius=0.1, height=0.004, sections=128)
    coin.apply_translation([0, 0, 0.002])
    points, _, _ = objects._sample([coin], lambda p, o: np.ones(len(p), bool), None)
    mask = rims.detect_rims(points)
    r = rims.default_radius(points)
    distance_to_edge = 0.1 - np.hypot(points[:, 0], points[:, 1])
    assert not mask[distance_to_edge > r].any()
    assert mask[distance_to_edge < 0.1 * r].mean() > 0.9


@pytest.mark.parametrize("name", list(CATALOGUE))
def test_every_catalogue_object_has_its_lip_and_handles_as_rim(name):
    obj = load_object(name)
    r = obj.rim_radius
    is_rim = rims.detect_rims(obj.points, r, obj.rim_zeta)
    assert len(obj.rim_points) == is_rim.sum()
    at_lip = lip_distance(name, obj.points) <= 0.15 * r
    assert is_rim[at_lip].mean() > 0.8
    lip_rim = obj.rim_points[lip_distance(name, obj.rim_points) <= r]
    angle = np.arctan2(lip_rim[:, 1], lip_rim[:, 0])
    assert (np.histogram(angle, bins=18, range=(-np.pi, np.pi))[0] > 0).all()
    capsules = [
        (np.array(g["fromto"][:3]), np.array(g["fromto"][3:]), g["size"][0])
        for g in obj.extra_geoms
        if g["type"] == "capsule"
    ]
    if capsules:
        # A tube of radius a pulls the centroid by ≈ 2 (a/r)² ≈ 0.3 > κ: most handle points are rim.
        on_handle = np.zeros(len(obj.points), bool)
        for a, b, rho in capsules:
            on_handle |= catalogue._segment_distance(obj.points, a, b) < rho + 1e-3
        assert is_rim[on_handle].mean() > 0.5


def test_iid_noise_and_the_neighbour_count():
    """i.i.d. points on a flat sheet: false rim points are rare at k = 120 and common at k = 30.

    Per-component centroid noise 1/(2√k) gives a false-positive rate ≈ exp(−2kκ²): 4·10⁻⁴ at
    k = 120 (so ≤ 2·10⁻³ with ample Poisson slack for ~9000 interior points) and ≈ 0.14 at k = 30.
    """
    rng = np.random.default_rng(11)
    n = 12000
    sheet = np.column_stack((rng.uniform(-0.2, 0.2, (n, 2)), np.zeros(n)))
    interior_margin = lambda r: (np.abs(sheet[:, :2]) < 0.2 - r).all(axis=1)  # noqa: E731
    r120 = rims.default_radius(sheet, 120)
    mask120 = rims.rim_scores(sheet, r120) > rims.default_zeta(r120, 120)
    rate120 = mask120[interior_margin(r120)].mean()
    r30 = rims.default_radius(sheet, 30)
    mask30 = rims.rim_scores(sheet, r30) > rims.default_zeta(r30, 30)
    rate30 = mask30[interior_margin(r30)].mean()
    assert rate120 < 2e-3
    assert rate30 > 0.05
    # The boundary is still found in the noisy cloud.
    boundary = (np.abs(sheet[:, :2]) > 0.2 - 0.1 * r120).any(axis=1)
    assert mask120[boundary].mean() > 0.8


def test_normal_position_noise_keeps_the_disk_interior_clean():
    """1 mm of noise along the normal shifts the centroid by about σ/r ≈ 0.05 < κ."""
    rng = np.random.default_rng(4)
    disk = hex_disk(0.1, 0.004)
    noisy = disk + np.column_stack((np.zeros((len(disk), 2)), rng.normal(0, 0.001, len(disk))))
    r = rims.default_radius(noisy)
    mask = rims.detect_rims(noisy)
    u = (0.1 - np.hypot(disk[:, 0], disk[:, 1])) / r
    assert mask[u > 0.5].mean() < 5e-3
    assert mask[u < 0.15].mean() > 0.9
