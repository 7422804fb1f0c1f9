"""Statistical tests that can fail: both samplers on correlated Gaussians.

For each sampler and target (the fixed correlated 2-D and 7-D Gaussians of
``kamlog.sampler.targets.default_gaussian``) the post-burn-in chain must pass:

* means within Z · sd / √ESS of the truth, per coordinate (ESS by Geyer's initial monotone sequence);
* variances within Z · sd((x − x̄)²) / √ESS((x − x̄)²);
* a KS test of every marginal, thinned by 2τ to roughly independent draws, at p > 1e-3;
* an acceptance rate equal to the stationary acceptance E_{x∼π, x*∼q(·|x)}[α(x, x*)] computed
  independently from exact draws of π (within Z standard errors of both estimates), and inside an
  a-priori sanity band.

Z = 4.5 (≈ 7e-6 two-sided per check) keeps the family of ~100 checks below a 1e-3 false-alarm rate
even when the ESS estimate is 25 % optimistic. Negative controls: the same checks against a wrong
target (mean shifted by 0.5 sd; variance inflated by 1.5) must fail, and a Kameleon chain with the
asymmetric correction dropped must fail the variance check on a target where the correction matters.

Kameleon parameters on these unit-scale targets (docs/method.md, "The samplers in detail"): Table I's γ = 1e-4
and ν = 2.38/√6 are scaled for the grasp space and leave a Gaussian-kernel proposal badly scaled, so
the tests use γ = 0.1 (≈ 0.1–0.2 × the targets' smallest sd, enough to explore where the kernel term
vanishes), the adaptive-Metropolis ν of ``adaptive_metropolis_nu`` as the start, and ``adapt_nu`` to
learn ν² towards acceptance 0.234 during burn-in. The initial history is a deliberately vague sketch:
500 draws of N(0, 3² I), not samples of the target. Seeds are fixed a priori (0, 1, 2).
"""

import math

import numpy as np
import pytest
from scipy.stats import kstest, norm

import kamlog.sampler.chain as chain_module
from kamlog.sampler import adaptive_metropolis_nu, effective_sample_size, integrated_autocorr_time, sample
from kamlog.sampler.annealing import log_accept_ratio
from kamlog.sampler.kameleon import build_proposal, median_heuristic
from kamlog.sampler.targets import GaussianTarget, default_gaussian

Z = 4.5
KS_P = 1e-3


def moment_checks(chain, mean, variance):
    """Per-coordinate pass/fail of the mean, variance and thinned-KS checks (see the module docstring)."""
    ess = effective_sample_size(chain)
    centred_sq = (chain - chain.mean(axis=0)) ** 2
    ess_sq = effective_sample_size(centred_sq)
    mean_err = np.abs(chain.mean(axis=0) - mean)
    mean_ok = mean_err <= Z * np.sqrt(variance / ess)
    var_err = np.abs(chain.var(axis=0) - variance)
    var_ok = var_err <= Z * centred_sq.std(axis=0) / np.sqrt(ess_sq)
    thin = math.ceil(2 * integrated_autocorr_time(chain).max())
    thinned = chain[::thin]
    ks_p = np.array(
        [kstest(thinned[:, i], norm(mean[i], math.sqrt(variance[i])).cdf).pvalue for i in range(chain.shape[1])]
    )
    return {"mean": mean_ok, "variance": var_ok, "ks": ks_p > KS_P, "ess": ess, "ks_p": ks_p, "thin": thin}


def assert_all_pass(checks):
    for name in ("mean", "variance", "ks"):
        assert checks[name].all(), f"{name} check failed: {checks}"


def vague_history(dim):
    return 3.0 * np.random.default_rng(2).standard_normal((500, dim))


def run_rw(target, iterations, seed):
    # An isotropic walk with the 2.38/√d scaling times the smallest sd: a sensible untuned choice.
    scale = 2.38 / math.sqrt(target.dim) * math.sqrt(target.variance.min())
    return sample(
        target, vague_history(target.dim), method="rw", iterations=iterations, burn_in=1000, seed=seed, rw_scale=scale
    ), scale


def run_kameleon(target, iterations, burn_in, seed):
    history = vague_history(target.dim)
    sigma = median_heuristic(history, np.random.default_rng(0))
    nu = adaptive_metropolis_nu(sigma, 200, target.dim)
    return sample(
        target,
        history,
        method="kameleon",
        iterations=iterations,
        burn_in=burn_in,
        seed=seed,
        gamma=0.1,
        nu=nu,
        adapt_nu=True,
        kernel_width=sigma,
    )


def stationary_acceptance_rw(target, scale, rng, n=20000):
    """E[α] with x ~ π exactly and x* = x + scale·ε (independent of the chain)."""
    x = target.sample(n, rng)
    x_new = x + scale * rng.standard_normal(x.shape)
    alpha = np.array(
        [math.exp(min(0.0, target.log_density(b) - target.log_density(a))) for a, b in zip(x, x_new, strict=True)]
    )
    return alpha.mean(), alpha.std() / math.sqrt(n)


def stationary_acceptance_kameleon(target, result, rng, n=3000):
    """E[α] with x ~ π exactly, x* ~ the frozen Kameleon proposal q_z(·|x), z and ν² from the run."""
    gamma, sigma, nu2 = 0.1, result.kernel_width, result.nu2[-1]
    alphas = []
    for x in target.sample(n, rng):
        forward = build_proposal(x, result.z, sigma, gamma, nu2)
        x_new, lq_f = forward.sample(rng)
        lq_b = build_proposal(x_new, result.z, sigma, gamma, nu2).log_pdf(x)
        alphas.append(math.exp(log_accept_ratio(target.log_density(x_new), target.log_density(x), lq_b, lq_f, 1.0)))
    alphas = np.array(alphas)
    return alphas.mean(), alphas.std() / math.sqrt(n)


def assert_acceptance_matches(result, reference, band):
    flags = result.accepted[result.burn_in :].astype(float)
    rate = flags.mean()
    se_chain = flags.std() / math.sqrt(effective_sample_size(flags))
    ref, se_ref = reference
    assert band[0] < rate < band[1], f"acceptance {rate:.3f} outside {band}"
    assert abs(rate - ref) < Z * math.hypot(se_chain, se_ref), f"acceptance {rate:.4f} vs stationary {ref:.4f}"


def assert_negative_controls(chain, target):
    """The same checks against wrong targets must fail (so the test as a whole fails)."""
    sd = np.sqrt(target.variance)
    shifted = moment_checks(chain, target.mean + 0.5 * sd, target.variance)
    # 0.5 sd is ≥ 1.7 × the mean tolerance Z/√ESS at the ESS ≥ 250 these runs reach: every coordinate sees it.
    assert not shifted["mean"].any()
    assert not shifted["ks"].all()
    inflated = moment_checks(chain, target.mean, 1.5 * target.variance)
    assert inflated["variance"].mean() < 0.5  # most coordinates reject a 1.5× variance


# (dim, RW iterations, Kameleon iterations, Kameleon burn-in); long enough for ESS ≳ 250 per coordinate,
# where the variance check resolves a 1.5× error.
CASES = [(2, 20000, 25000, 1000), (7, 40000, 20000, 2000)]


@pytest.mark.parametrize("dim, rw_iterations, kam_iterations, kam_burn_in", CASES)
def test_random_walk_on_correlated_gaussian(dim, rw_iterations, kam_iterations, kam_burn_in):
    target = default_gaussian(dim)
    result, scale = run_rw(target, rw_iterations, seed=0)
    chain = result.sampling_states
    assert_all_pass(moment_checks(chain, target.mean, target.variance))
    assert_acceptance_matches(result, stationary_acceptance_rw(target, scale, np.random.default_rng(1)), (0.1, 0.7))
    assert_negative_controls(chain, target)


@pytest.mark.parametrize("dim, rw_iterations, kam_iterations, kam_burn_in", CASES)
def test_kameleon_on_correlated_gaussian(dim, rw_iterations, kam_iterations, kam_burn_in):
    target = default_gaussian(dim)
    result = run_kameleon(target, kam_iterations, kam_burn_in, seed=0)
    chain = result.sampling_states
    assert_all_pass(moment_checks(chain, target.mean, target.variance))
    reference = stationary_acceptance_kameleon(target, result, np.random.default_rng(1))
    assert_acceptance_matches(result, reference, (0.05, 0.6))
    assert_negative_controls(chain, target)


def test_adapt_nu_rescues_a_badly_scaled_nu():
    # Start ν 100× too small: almost every proposal is accepted; learning ν² must raise it by orders
    # of magnitude and bring the last burn-in stretch near 0.234.
    target = default_gaussian(2)
    history = vague_history(2)
    sigma = median_heuristic(history, np.random.default_rng(0))
    nu = adaptive_metropolis_nu(sigma, 200, 2) / 100
    result = sample(
        target,
        history,
        method="kameleon",
        iterations=4000,
        burn_in=3000,
        seed=1,
        gamma=0.01,
        nu=nu,
        adapt_nu=True,
        kernel_width=sigma,
    )
    assert result.nu2[result.burn_in] > 100 * nu**2
    assert 0.1 < result.accepted[2000:3000].mean() < 0.45


def kameleon_on_standard_normal(correct, monkeypatch):
    """Kameleon with a fixed z of 200 target draws and σ = 1: the proposal covariance is large near
    the centre of z and falls to γ²I in the tails, so q(x|x*)/q(x*|x) is far from 1."""
    if not correct:
        monkeypatch.setattr(
            chain_module,
            "log_accept_ratio",
            lambda new, old, q_b, q_f, t, rule: log_accept_ratio(new, old, 0.0, 0.0, t, rule),
        )
    target = GaussianTarget(np.zeros(2), np.eye(2))
    z = target.sample(200, np.random.default_rng(0))
    result = sample(
        target,
        z,
        method="kameleon",
        iterations=20000,
        seed=2,
        gamma=0.2,
        nu=0.5,
        kernel_width=1.0,
        freeze_from_start=True,
    )
    return moment_checks(result.states, target.mean, target.variance)


def test_kameleon_with_the_asymmetric_correction_is_right(monkeypatch):
    assert_all_pass(kameleon_on_standard_normal(True, monkeypatch))


def test_kameleon_without_the_asymmetric_correction_is_wrong(monkeypatch):
    # Dropping log q(x|x*) − log q(x*|x) makes the chain sample a different law (here with variance
    # ≈ 0.75 instead of 1); the checks that pass above must catch it.
    checks = kameleon_on_standard_normal(False, monkeypatch)
    assert not checks["variance"].any()


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dim", [2, 7])
def test_long_runs_both_samplers(seed, dim):
    target = default_gaussian(dim)
    rw, _ = run_rw(target, 200000, seed=seed)
    assert_all_pass(moment_checks(rw.sampling_states, target.mean, target.variance))
    kam = run_kameleon(target, 60000, 5000, seed=seed)
    assert_all_pass(moment_checks(kam.sampling_states, target.mean, target.variance))
