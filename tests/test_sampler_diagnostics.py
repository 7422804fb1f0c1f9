"""ESS / autocorrelation time against AR(1) series with a known answer, and the refusals."""

import numpy as np
import pytest

from kamlog.sampler.diagnostics import (
    ChainTooShortError,
    autocorrelation,
    effective_sample_size,
    integrated_autocorr_time,
)


def ar1(phi, n, rng):
    x = np.empty(n)
    x[0] = rng.standard_normal() / np.sqrt(1 - phi**2)
    eps = rng.standard_normal(n)
    for t in range(1, n):
        x[t] = phi * x[t - 1] + eps[t]
    return x


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.9])
def test_tau_of_ar1_is_one_plus_phi_over_one_minus_phi(phi):
    rng = np.random.default_rng(0)
    tau_true = (1 + phi) / (1 - phi)
    estimates = [integrated_autocorr_time(ar1(phi, 20000, rng)) for _ in range(5)]
    # The estimator's relative sd is ≈ √(2(2M+1)/N) with M the window, < 10 % here.
    assert np.mean(estimates) == pytest.approx(tau_true, rel=0.1)


def test_autocorrelation_of_ar1():
    rho = autocorrelation(ar1(0.8, 50000, np.random.default_rng(1)))
    assert rho[0] == 1.0
    np.testing.assert_allclose(rho[1:4], [0.8, 0.64, 0.512], atol=0.03)


def test_ess_per_column_and_shape():
    rng = np.random.default_rng(2)
    chain = np.stack([ar1(0.0, 5000, rng), ar1(0.9, 5000, rng)], axis=1)
    ess = effective_sample_size(chain)
    assert ess.shape == (2,)
    assert ess[0] > 3 * ess[1]
    assert ess[1] == pytest.approx(5000 / 19, rel=0.35)


def test_refuses_chains_too_short_to_trust():
    rng = np.random.default_rng(3)
    with pytest.raises(ChainTooShortError, match="at least"):
        effective_sample_size(rng.standard_normal(10))
    with pytest.raises(ChainTooShortError, match="constant"):
        effective_sample_size(np.ones(1000))
    # τ ≈ 199 for φ = 0.99: 2000 samples are < 50 τ.
    with pytest.raises(ChainTooShortError, match="longer"):
        effective_sample_size(ar1(0.99, 2000, rng))
    # A laxer tolerance accepts the same series.
    assert effective_sample_size(ar1(0.9, 2000, rng), tol=5) > 0
