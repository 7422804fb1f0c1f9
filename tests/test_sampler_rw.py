"""Random-walk proposals: the numpy vMF sampler against scipy, the Gaussian and grasp-pose walks."""

import math

import numpy as np
import pytest
from scipy.stats import ks_2samp, multivariate_normal, norm, vonmises_fisher

from kamlog.errors import KamlogError
from kamlog.sampler import effective_sample_size, sample, vmf
from kamlog.sampler.rw import GaussianRandomWalk, PoseRandomWalk

Z = 4.5  # two-sided tolerance in standard errors (≈ 7e-6 per check)


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("p", [3, 4, 5])
@pytest.mark.parametrize("kappa", [0.5, 5.0, 50.0, 800.0])
def test_vmf_logpdf_equals_scipy(p, kappa):
    rng = np.random.default_rng(0)
    mu = unit(rng.standard_normal(p))
    x = np.stack([unit(rng.standard_normal(p)) for _ in range(5)] + [mu])
    np.testing.assert_allclose(vmf.logpdf(x, mu, kappa), vonmises_fisher(mu, kappa).logpdf(x), rtol=1e-10, atol=1e-8)


@pytest.mark.parametrize("p, kappa", [(4, 5.0), (4, 60.0), (3, 2.0)])
def test_wood_sampler_matches_scipy_moments_and_distribution(p, kappa):
    rng = np.random.default_rng(1)
    mu = unit(np.arange(1.0, p + 1.0))
    n = 8000
    ours = vmf.sample_many(mu, kappa, n, rng)
    theirs = vonmises_fisher(mu, kappa).rvs(n, random_state=np.random.default_rng(2))
    np.testing.assert_allclose(np.linalg.norm(ours, axis=1), 1.0, atol=1e-12)
    # E[x] = A_p(κ) μ, component by component.
    mean = ours.mean(axis=0)
    se = ours.std(axis=0) / math.sqrt(n)
    assert np.all(np.abs(mean - vmf.mean_resultant_length(p, kappa) * mu) < Z * se)
    # The law of μᵀx and of a projection orthogonal to μ equal scipy's.
    ortho = unit(np.linalg.svd(mu[None, :])[2][-1])
    for direction in (mu, ortho):
        assert ks_2samp(ours @ direction, theirs @ direction).pvalue > 1e-3


def test_wood_sampler_is_deterministic_per_generator():
    mu = unit([1.0, 2.0, 0.0, -1.0])
    a = vmf.sample_many(mu, 5.0, 10, np.random.default_rng(3))
    b = vmf.sample_many(mu, 5.0, 10, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)


def test_gaussian_walk_steps_and_symmetric_log_q():
    rng = np.random.default_rng(4)
    walk = GaussianRandomWalk(scale=0.3)
    x = np.array([1.0, -2.0, 0.5])
    steps = []
    for _ in range(5000):
        x_new, lq_f, lq_b = walk.propose(x, rng)
        steps.append(x_new - x)
        assert lq_f == lq_b
    assert lq_f == pytest.approx(multivariate_normal(x, 0.09 * np.eye(3)).logpdf(x_new))
    steps = np.array(steps)
    assert np.all(np.abs(steps.mean(axis=0)) < Z * 0.3 / math.sqrt(5000))
    assert np.all(np.abs(steps.var(axis=0) - 0.09) < Z * 0.09 * math.sqrt(2 / 5000))
    with pytest.raises(KamlogError, match="rw_scale"):
        GaussianRandomWalk(scale=0.0)


def test_pose_walk_position_variance_quaternion_and_log_q():
    rng = np.random.default_rng(5)
    walk = PoseRandomWalk()
    assert (walk.position_variance, walk.kappa) == (0.01, 5.0)
    q = np.array([2.0, 0.0, 0.0, 0.0])  # not unit: the walk centres the vMF on q / ‖q‖
    g = np.concatenate([[0.1, 0.2, 0.3], q])
    draws = []
    for _ in range(6000):
        g_new, lq_f, lq_b = walk.propose(g, rng)
        assert lq_f == lq_b
        draws.append(g_new)
    expected = norm(g[:3], 0.1).logpdf(g_new[:3]).sum() + vonmises_fisher(np.array([1.0, 0, 0, 0]), 5.0).logpdf(
        g_new[3:]
    )
    assert lq_f == pytest.approx(expected)
    draws = np.array(draws)
    np.testing.assert_allclose(np.linalg.norm(draws[:, 3:], axis=1), 1.0, atol=1e-12)
    pos_step = draws[:, :3] - g[:3]
    assert np.all(np.abs(pos_step.var(axis=0) - 0.01) < Z * 0.01 * math.sqrt(2 / 6000))
    w = draws[:, 3]
    assert abs(w.mean() - vmf.mean_resultant_length(4, 5.0)) < Z * w.std() / math.sqrt(6000)


def test_pose_walk_refuses_other_dimensions_and_zero_quaternions():
    walk = PoseRandomWalk()
    with pytest.raises(KamlogError, match="7-D"):
        walk.propose(np.zeros(6), np.random.default_rng(0))
    with pytest.raises(KamlogError, match="zero length"):
        walk.propose(np.zeros(7), np.random.default_rng(0))
    with pytest.raises(KamlogError, match="pose"):
        sample(lambda x: 0.0, np.zeros((1, 7)), method="kameleon", pose=True, iterations=5)


def test_pose_chain_samples_a_position_gaussian_times_vmf_target():
    # π(g) = N(p; m, 0.1² I₃) · vMF(q/‖q‖; μ, 8) on R³ × S³, the measure the pose walk is symmetric in.
    m, mu, kappa_t = np.array([0.0, 0.05, -0.05]), unit([1.0, 1.0, 0.0, 0.0]), 8.0

    def log_density(g):
        p, q = g[:3], g[3:] / np.linalg.norm(g[3:])
        return -0.5 * float((p - m) @ (p - m)) / 0.01 + kappa_t * float(mu @ q)

    start = np.concatenate([m, [1.0, 0.0, 0.0, 0.0]])
    result = sample(log_density, start, method="rw", pose=True, iterations=20000, seed=0)
    chain = result.states[500:]
    assert 0.1 < result.acceptance_rate["all"] < 0.8
    ess = effective_sample_size(chain[:, :3])
    assert np.all(np.abs(chain[:, :3].mean(axis=0) - m) < Z * 0.1 / np.sqrt(ess))
    w = chain[:, 3:] @ mu
    ess_w = effective_sample_size(w)
    assert abs(w.mean() - vmf.mean_resultant_length(4, kappa_t)) < Z * w.std() / math.sqrt(ess_w)
