"""Analytic targets: densities against scipy / the change of variables, exact samplers' moments."""

import math

import numpy as np
import pytest
from scipy import integrate
from scipy.stats import multivariate_normal

from kamlog.errors import KamlogError
from kamlog.evaluation import Evaluation
from kamlog.sampler.targets import BananaTarget, GaussianTarget, analytic_target, default_gaussian

Z = 4.5


@pytest.mark.parametrize("dim", [1, 2, 7])
def test_gaussian_log_density_equals_scipy(dim):
    target = default_gaussian(dim)
    rng = np.random.default_rng(0)
    reference = multivariate_normal(target.mean, target.covariance)
    for x in rng.standard_normal((10, dim)):
        assert target.log_density(x) == pytest.approx(reference.logpdf(x), rel=1e-12)
    evaluation = target.evaluate(np.zeros(dim))
    assert isinstance(evaluation, Evaluation) and evaluation.reason == "analytic" and evaluation.feasible


def test_default_gaussians_are_correlated():
    two = default_gaussian(2)
    assert two.covariance[0, 1] / math.sqrt(two.covariance[0, 0] * two.covariance[1, 1]) == pytest.approx(0.9)
    seven = default_gaussian(7)
    assert seven.dim == 7 and np.linalg.cond(seven.covariance) > 10


def test_gaussian_sampler_moments():
    target = default_gaussian(7)
    x = target.sample(20000, np.random.default_rng(1))
    assert np.all(np.abs(x.mean(axis=0) - target.mean) < Z * np.sqrt(target.variance / 20000))
    np.testing.assert_allclose(np.cov(x.T), target.covariance, atol=Z * 1.5**2 * math.sqrt(2 / 20000) * 2)


def test_gaussian_target_refuses_bad_covariances():
    with pytest.raises(KamlogError, match="positive definite"):
        GaussianTarget(np.zeros(2), np.array([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(KamlogError, match="shapes"):
        GaussianTarget(np.zeros(3), np.eye(2))


def test_banana_density_is_the_twisted_gaussian_and_normalised():
    target = BananaTarget(dim=2, bananicity=0.1)
    base = multivariate_normal(np.zeros(2), np.diag([100.0, 1.0]))
    y = np.array([3.0, 1.0])
    x = np.array([y[0], y[1] - 0.1 * (y[0] ** 2 - 100.0)])  # φ⁻¹(y); unit Jacobian
    assert target.log_density(y) == pytest.approx(base.logpdf(x))
    # Integrate y₂ over ±12 around the ridge y₂ = b(y₁² − V) (the density is ~e⁻⁷² beyond).
    ridge = lambda a: 0.1 * (a * a - 100.0)  # noqa: E731
    total, _ = integrate.dblquad(
        lambda b, a: math.exp(target.log_density(np.array([a, b]))),
        -80,
        80,
        lambda a: ridge(a) - 12,
        lambda a: ridge(a) + 12,
    )
    assert total == pytest.approx(1.0, abs=1e-6)


def test_banana_sampler_matches_its_moments_and_density():
    target = BananaTarget(dim=3, bananicity=0.1)
    x = target.sample(40000, np.random.default_rng(2))
    sd = np.sqrt(target.variance)
    assert np.all(np.abs(x.mean(axis=0) - target.mean) < Z * sd / math.sqrt(40000))
    # Var(y₂) = 1 + 2b²V² = 201 (y₂ has excess kurtosis; the check allows a loose 5 %).
    np.testing.assert_allclose(x.var(axis=0), target.variance, rtol=0.05)
    with pytest.raises(KamlogError, match="dim"):
        BananaTarget(dim=1)


def test_analytic_targets_by_name():
    assert analytic_target("gaussian", 7).dim == 7
    assert isinstance(analytic_target("banana", 3), BananaTarget)
    with pytest.raises(KamlogError, match="unknown analytic target"):
        analytic_target("donut")
