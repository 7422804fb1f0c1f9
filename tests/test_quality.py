"""Ferrari–Canny L1 ε: hand-derived values, an independent brute-force evaluation, degenerate sets,
invariances and monotonicity in μ."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kamlog.sim.quality import contact_wrenches, epsilon_from_wrenches, epsilon_l1


def brute_force_epsilon(w: np.ndarray) -> float:
    """ε by enumerating every d-subset of the points as a candidate facet (no Qhull).

    A hyperplane through d affinely independent points is a facet's plane when every point lies
    on one side; ε is the smallest distance from the origin to such a plane, or 0 if the origin is
    on the wrong side of one. Exact, and feasible for up to ~24 points in 6-D.
    """
    m, d = w.shape
    subsets = np.array(list(itertools.combinations(range(m), d)))
    base = w[subsets[:, 0]]
    diffs = w[subsets[:, 1:]] - base[:, None, :]  # (S, d−1, d)
    _, s, vt = np.linalg.svd(diffs)
    normal = vt[:, -1, :]  # orthogonal to the subset's affine hull
    ok = s[:, -1] > 1e-9 * s[:, 0]
    normal, base = normal[ok], base[ok]
    offset = -np.einsum("ij,ij->i", normal, base)  # normal·x + offset = 0 on the plane
    side = w @ normal.T + offset  # (m, S)
    tol = 1e-9
    flip = (side > tol).any(axis=0)
    side[:, flip] *= -1
    offset[flip] *= -1
    facet = (side <= tol).all(axis=0)
    assert facet.any()
    # For facets, the origin is inside iff offset < 0; its distance is −offset (unit normals).
    return float(max(0.0, np.min(-offset[facet])))


def cube_face_contacts(d: float):
    """12 contacts on the faces of the cube [−1, 1]³, two per face offset by ±d, normals inwards.

    Face ±x carries its pair offset along z, face ±y along x, face ±z along y.
    """
    positions, normals = [], []
    for axis, offset_axis in ((0, 2), (1, 0), (2, 1)):
        for sigma, delta in itertools.product((1, -1), (d, -d)):
            p = np.zeros(3)
            p[axis], p[offset_axis] = sigma, delta
            n = np.zeros(3)
            n[axis] = -sigma
            positions.append(p)
            normals.append(n)
    return np.array(positions), np.array(normals)


# --------------------------------------------------------------------------------------------------
# Values derived by hand


def test_hull_epsilon_of_known_polytopes():
    eye = np.eye(6)
    cross = np.vstack((eye, -eye))  # cross-polytope: facets x·s = 1 with s ∈ {±1}⁶ → distance 1/√6
    assert epsilon_from_wrenches(cross) == pytest.approx(1 / np.sqrt(6), abs=1e-7)
    cube = np.array(list(itertools.product((-1.0, 1.0), repeat=6)))  # inradius 1
    assert epsilon_from_wrenches(cube) == pytest.approx(1.0, abs=1e-7)
    shifted = cube + np.array([0.3, 0, 0, 0, 0, 0])  # nearest facet x₁ = −0.7
    assert epsilon_from_wrenches(shifted) == pytest.approx(0.7, abs=1e-7)
    assert epsilon_from_wrenches(cube + np.array([1.0, 0, 0, 0, 0, 0])) == pytest.approx(0.0, abs=1e-7)
    assert epsilon_from_wrenches(cube + np.array([1.5, 0, 0, 0, 0, 0])) == 0.0


@pytest.mark.parametrize("d, rho", [(0.3, 1.0), (0.6, 1.5), (0.5, 0.25)])
def test_frictionless_cube_contacts_match_the_free_sum_inradius(d, rho):
    """12 frictionless contacts on cube faces: ε = min(1, d/ρ) / √3.

    Derivation: contact (σ e_i on face i, offset δ = ±d along j) pushes with f = −σ e_i and makes
    τ = p × f = −σ δ e_k, so the wrenches are the four corners (±1, ±d/ρ) of a rectangle in each of
    three mutually orthogonal planes (f_x, τ_y), (f_y, τ_z), (f_z, τ_x). The hull of three
    orthogonal polygons is their free sum, whose support is the max of the parts' supports; the
    nearest boundary point splits the unit direction equally over the three planes, giving
    inradius(rectangle) / √3 = min(1, d/ρ) / √3.
    """
    positions, normals = cube_face_contacts(d)
    expected = min(1.0, d / rho) / np.sqrt(3)
    assert epsilon_l1(positions, normals, np.zeros(3), rho, mu=0.0) == pytest.approx(expected, abs=1e-6)


def test_single_contact_wrenches_by_hand():
    p, n = np.array([[0.1, 0.0, 0.0]]), np.array([[-1.0, 0.0, 0.0]])
    rho, mu = 0.2, 0.5
    w = contact_wrenches(p, n, np.zeros(3), rho, mu=mu, edges=8)
    assert w.shape == (8, 6)
    f, tau = w[:, :3], w[:, 3:]
    np.testing.assert_allclose(f @ n[0], 1.0)  # unit normal force
    tangential = f - np.outer(f @ n[0], n[0])
    np.testing.assert_allclose(np.linalg.norm(tangential, axis=1), mu)
    angles = np.sort(np.mod(np.arctan2(tangential[:, 2], tangential[:, 1]), 2 * np.pi))
    np.testing.assert_allclose(np.diff(angles), 2 * np.pi / 8, atol=1e-12)  # evenly spread edges
    np.testing.assert_allclose(tau, np.cross(p[0], f) / rho)


# --------------------------------------------------------------------------------------------------
# Against an independent evaluation


def _random_grasp(rng, n_contacts):
    """Contacts on a sphere of radius 0.05 with normals tilted from the inward direction."""
    p = rng.normal(size=(n_contacts, 3))
    p = 0.05 * p / np.linalg.norm(p, axis=1, keepdims=True)
    n = -p / 0.05 + 0.4 * rng.normal(size=(n_contacts, 3))
    return p, n / np.linalg.norm(n, axis=1, keepdims=True)


@pytest.mark.parametrize("n_contacts, edges, trials", [(3, 8, 2), (4, 5, 4), (6, 4, 3)])
def test_agrees_with_brute_force_facet_enumeration(n_contacts, edges, trials):
    rng = np.random.default_rng(12345)
    com, rho = np.array([0.0, 0.0, 0.01]), 0.06
    checked_positive = 0
    for _ in range(trials):
        p, n = _random_grasp(rng, n_contacts)
        w = contact_wrenches(p, n, com, rho, mu=0.8, edges=edges)
        expected = brute_force_epsilon(w)
        got = epsilon_l1(p, n, com, rho, mu=0.8, edges=edges)
        assert got == pytest.approx(expected, abs=1e-6)
        checked_positive += expected > 0
    assert checked_positive >= 1  # the comparison is not only between zeros


def test_six_axis_contacts_on_a_sphere_agree_with_brute_force():
    p = 0.04 * np.vstack((np.eye(3), -np.eye(3)))
    n = -p / 0.04
    w = contact_wrenches(p, n, np.zeros(3), 0.04, mu=1.0, edges=4)
    expected = brute_force_epsilon(w)
    assert expected > 0.1
    assert epsilon_l1(p, n, np.zeros(3), 0.04, mu=1.0, edges=4) == pytest.approx(expected, abs=1e-6)


def test_support_function_bound():
    """ε = min over unit u of max_k w_k·u; every sampled direction gives an upper bound."""
    rng = np.random.default_rng(7)
    p, n = _random_grasp(rng, 5)
    w = contact_wrenches(p, n, np.zeros(3), 0.05)
    eps = epsilon_l1(p, n, np.zeros(3), 0.05)
    assert eps > 0
    u = rng.normal(size=(6, 20000))
    u /= np.linalg.norm(u, axis=0)
    support = (w @ u).max(axis=0)
    assert eps <= support.min() + 1e-9
    assert support.min() < 3 * eps  # the sampled bound is not vacuous


# --------------------------------------------------------------------------------------------------
# Degenerate contact sets


def test_degenerate_sets_give_zero_without_exceptions():
    com, rho = np.zeros(3), 0.05
    assert epsilon_l1(np.zeros((0, 3)), np.zeros((0, 3)), com, rho) == 0.0
    assert epsilon_l1([[0.05, 0, 0]], [[-1, 0, 0]], com, rho) == 0.0
    # Two antipodal point contacts cannot resist torque about their axis.
    assert epsilon_l1([[0.05, 0, 0], [-0.05, 0, 0]], [[-1, 0, 0], [1, 0, 0]], com, rho, mu=2.0) == 0.0
    # One contact repeated: a single cone.
    assert epsilon_l1([[0.05, 0, 0]] * 6, [[-1, 0, 0]] * 6, com, rho) == 0.0
    # Everything pushes from one side (coplanar contacts on the bottom of a box).
    bottom = np.array([[x, y, 0.0] for x in (-0.03, 0.03) for y in (-0.03, 0.03)])
    assert epsilon_l1(bottom, [[0, 0, 1]] * 4, com, rho) == 0.0
    # Frictionless contacts through the centre: no torque at all.
    p = 0.05 * np.vstack((np.eye(3), -np.eye(3)))
    assert epsilon_l1(p, -p / 0.05, com, rho, mu=0.0) == 0.0


def test_invalid_contacts_are_dropped():
    positions, normals = cube_face_contacts(0.3)
    clean = epsilon_l1(positions, normals, np.zeros(3), 1.0, mu=0.5)
    assert clean > 0
    bad_p = np.vstack((positions, [[np.nan, 0, 0], [0, 0, 0], [0.2, 0.1, 0.0]]))
    bad_n = np.vstack((normals, [[1, 0, 0], [np.inf, 0, 0], [0, 0, 0]]))
    assert epsilon_l1(bad_p, bad_n, np.zeros(3), 1.0, mu=0.5) == pytest.approx(clean, abs=1e-9)
    all_nan = np.full((4, 3), np.nan)
    assert epsilon_l1(all_nan, all_nan, np.zeros(3), 1.0) == 0.0


def test_normals_need_not_be_unit():
    positions, normals = cube_face_contacts(0.3)
    a = epsilon_l1(positions, normals, np.zeros(3), 1.0, mu=0.5)
    b = epsilon_l1(positions, 3.7 * normals, np.zeros(3), 1.0, mu=0.5)
    assert a == pytest.approx(b, abs=1e-9)


def test_normal_forces_weighting_and_filtering():
    positions, normals = cube_face_contacts(0.3)
    unit = epsilon_l1(positions, normals, np.zeros(3), 1.0, mu=0.5)
    # Equal forces are the unit metric; a zero-force contact is ignored.
    assert epsilon_l1(positions, normals, np.zeros(3), 1.0, mu=0.5, normal_forces=np.full(12, 4.0)) == pytest.approx(
        unit
    )
    forces = np.ones(12)
    forces[0] = 0.0
    dropped = epsilon_l1(positions[1:], normals[1:], np.zeros(3), 1.0, mu=0.5)
    assert epsilon_l1(positions, normals, np.zeros(3), 1.0, mu=0.5, normal_forces=forces) == pytest.approx(dropped)
    # Weakening one contact shrinks the hull.
    forces[0] = 0.5
    assert epsilon_l1(positions, normals, np.zeros(3), 1.0, mu=0.5, normal_forces=forces) <= unit + 1e-12


def test_bad_parameters_raise():
    p, n = cube_face_contacts(0.3)
    with pytest.raises(ValueError):
        epsilon_l1(p, n, np.zeros(3), 1.0, mu=-0.1)
    with pytest.raises(ValueError):
        epsilon_l1(p, n, np.zeros(3), 0.0)
    with pytest.raises(ValueError):
        epsilon_l1(p, n, np.zeros(3), 1.0, edges=2)


# --------------------------------------------------------------------------------------------------
# Invariances and monotonicity


def test_permutation_and_rigid_motion_invariance():
    rng = np.random.default_rng(2024)
    p, n = _random_grasp(rng, 5)
    com, rho = np.array([0.0, 0.01, -0.005]), 0.06
    eps = epsilon_l1(p, n, com, rho)
    assert eps > 0
    order = rng.permutation(len(p))
    assert epsilon_l1(p[order], n[order], com, rho) == pytest.approx(eps, abs=1e-9)
    for rotation in (Rotation.random(random_state=3).as_matrix(), np.diag([1.0, -1.0, 1.0])):
        shift = np.array([0.3, -0.2, 0.1])
        moved = epsilon_l1(p @ rotation.T + shift, n @ rotation.T, rotation @ com + shift, rho)
        assert moved == pytest.approx(eps, abs=1e-9)
    # Scaling the object (positions, com and ρ together) changes nothing either.
    assert epsilon_l1(3 * p, n, 3 * com, 3 * rho) == pytest.approx(eps, abs=1e-9)


def test_repeatable():
    rng = np.random.default_rng(99)
    p, n = _random_grasp(rng, 6)
    values = {epsilon_l1(p, n, np.zeros(3), 0.05) for _ in range(5)}
    assert len(values) == 1


def test_monotone_in_friction():
    """A wider cone contains the narrower one (its mean is the normal), so ε cannot fall with μ."""
    rng = np.random.default_rng(5)
    for _ in range(3):
        p, n = _random_grasp(rng, 4)
        values = [epsilon_l1(p, n, np.zeros(3), 0.05, mu=mu) for mu in (0.0, 0.2, 0.5, 1.0, 2.0)]
        assert all(b >= a - 1e-9 for a, b in itertools.pairwise(values))
    positions, normals = cube_face_contacts(0.3)
    values = [epsilon_l1(positions, normals, np.zeros(3), 1.0, mu=mu) for mu in (0.0, 0.5, 1.0)]
    assert values[0] == pytest.approx(0.3 / np.sqrt(3), abs=1e-6) and values[2] > values[0]


def test_hull_offsets_are_convexhulls_bit_for_bit():
    """The direct Qhull run gives ConvexHull's facet offsets exactly (ε of the recorded runs must
    not move by a bit), and fails where ConvexHull fails."""
    from scipy.spatial import ConvexHull, QhullError

    from kamlog.sim.quality import hull_offsets

    rng = np.random.default_rng(17)
    for k in (2, 3, 6, 9):
        p, n = _random_grasp(rng, k)
        w = contact_wrenches(p, n, np.zeros(3), 0.05)
        for points in (w, w[:, :3]):
            assert np.array_equal(hull_offsets(points), ConvexHull(points, qhull_options="QJ").equations[:, -1])
    flat = np.column_stack((rng.normal(size=(20, 2)), np.zeros(20)))
    for points in (flat[:3], np.zeros((10, 3))):
        outcomes = []
        for fn in (hull_offsets, lambda x: ConvexHull(x, qhull_options="QJ").equations[:, -1]):
            try:
                outcomes.append(fn(points))
            except (QhullError, ValueError) as error:
                outcomes.append(type(error))
        if isinstance(outcomes[0], type):
            assert outcomes[1] is outcomes[0]
        else:
            assert np.array_equal(*outcomes)


def test_soft_finger_contacts_resist_torsion_about_a_pinch_axis():
    # two antipodal point contacts cannot resist torque about the line through them: ε = 0;
    # soft fingers (torsional friction) can, and ε grows with the torsion coefficient
    p = np.array([[0.0, 0.0, 0.02], [0.0, 0.0, -0.02]])
    n = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    c, rho = np.zeros(3), 0.1
    assert epsilon_l1(p, n, c, rho, mu=1.0) == 0.0
    soft = [epsilon_l1(p, n, c, rho, mu=1.0, torsion=t) for t in (0.002, 0.005, 0.01)]
    assert 0.0 < soft[0] < soft[1] < soft[2]


def test_soft_finger_hull_contains_the_point_contact_hull():
    # the soft wrenches are the point wrenches plus two per contact: the hull can only grow
    rng = np.random.default_rng(11)
    grew = 0
    for _ in range(40):
        k = rng.integers(2, 6)
        p = rng.normal(size=(k, 3)) * 0.05
        n = -p / np.linalg.norm(p, axis=1, keepdims=True) + rng.normal(size=(k, 3)) * 0.2
        point = epsilon_l1(p, n, np.zeros(3), 0.1, mu=0.8)
        soft = epsilon_l1(p, n, np.zeros(3), 0.1, mu=0.8, torsion=0.005)
        assert soft >= point - 1e-8  # Qhull's joggle (QJ) moves facets by ~1e-10
        grew += soft > point + 1e-6
        w_point = contact_wrenches(p, n, np.zeros(3), 0.1, 0.8)
        w_soft = contact_wrenches(p, n, np.zeros(3), 0.1, 0.8, torsion=0.005)
        assert len(w_soft) == len(w_point) // 8 * 10
        assert np.array_equal(w_soft.reshape(k, 10, 6)[:, :8], w_point.reshape(k, 8, 6))
    assert grew > 0  # not a no-op
    with pytest.raises(ValueError, match="torsion"):
        contact_wrenches(p, n, np.zeros(3), 0.1, torsion=-1.0)
