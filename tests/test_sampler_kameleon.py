"""The MCMC Kameleon proposal and its adaptation (docs/method.md; Sejdinovic et al. 2014).

The fast O(n d²) covariance and the Cholesky log density are checked against the paper's formula
built naively (explicit n × n centring matrix H, scipy's multivariate_normal); the chain's records
are checked against the same naive densities, with z reconstructed from the recorded indices.
"""

import math

import numpy as np
import pytest
from scipy.spatial.distance import pdist
from scipy.stats import multivariate_normal

import kamlog.sampler.chain as chain_module
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.sampler import ChainSettings, sample
from kamlog.sampler.annealing import log_accept_ratio
from kamlog.sampler.kameleon import (
    KameleonMove,
    adaptive_metropolis_nu,
    build_proposal,
    cholesky_with_jitter,
    draw_subsample,
    median_heuristic,
    proposal_covariance,
    update_nu2,
)
from kamlog.sampler.targets import default_gaussian


def naive_covariance(y, z, sigma, gamma, nu2):
    """γ²I + ν² M H Mᵀ with M the d × n matrix of 2∇ₓk(x, z_i)|ₓ₌ᵧ and H = I − 11ᵀ/n, as in the paper."""
    n, d = z.shape
    m = np.zeros((d, n))
    for i in range(n):
        k = math.exp(-np.sum((y - z[i]) ** 2) / (2 * sigma**2))
        m[:, i] = 2.0 * k * (z[i] - y) / sigma**2
    h = np.eye(n) - np.ones((n, n)) / n
    return gamma**2 * np.eye(d) + nu2 * m @ h @ m.T


@pytest.mark.parametrize("n, d", [(1, 3), (2, 2), (50, 4), (200, 7)])
def test_fast_covariance_equals_the_naive_one(n, d):
    rng = np.random.default_rng(0)
    z = rng.standard_normal((n, d))
    y = rng.standard_normal(d)
    for sigma in (0.5, 1.5, 20.0):
        fast = proposal_covariance(y, z, sigma, 0.3, 1.7)
        np.testing.assert_allclose(fast, naive_covariance(y, z, sigma, 0.3, 1.7), rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("sigma", [0.7, 2.5])
def test_the_covariance_uses_twice_the_kernel_gradient_by_finite_differences(sigma):
    """M built from a numerical gradient of k, independent of the closed form the code and
    ``naive_covariance`` share, gives the proposal's covariance."""
    rng = np.random.default_rng(5)
    z = rng.standard_normal((6, 3))
    y = rng.standard_normal(3) * 0.5

    def kernel(x, zi):
        return math.exp(-np.sum((x - zi) ** 2) / (2 * sigma**2))

    h = 1e-6
    numeric = np.array([[(kernel(y + h * e, zi) - kernel(y - h * e, zi)) / (2 * h) for e in np.eye(3)] for zi in z])
    m = 2 * numeric.T  # d × n
    centring = np.eye(len(z)) - np.ones((len(z), len(z))) / len(z)
    expected = 0.3**2 * np.eye(3) + 1.7 * m @ centring @ m.T
    np.testing.assert_allclose(proposal_covariance(y, z, sigma, 0.3, 1.7), expected, rtol=1e-6, atol=1e-12)


def test_single_point_subsample_gives_the_isotropic_walk():
    y = np.array([0.3, -0.2])
    cov = proposal_covariance(y, np.array([[1.0, 2.0]]), 1.0, 0.5, 10.0)
    np.testing.assert_allclose(cov, 0.25 * np.eye(2), atol=1e-15)  # one column, centred, is 0


def test_proposal_log_density_equals_scipy_multivariate_normal():
    rng = np.random.default_rng(1)
    z = rng.standard_normal((200, 7))
    y = rng.standard_normal(7)
    proposal = build_proposal(y, z, 2.0, 1e-2, 3.0)
    reference = multivariate_normal(mean=y, cov=naive_covariance(y, z, 2.0, 1e-2, 3.0))
    for _ in range(20):
        x = y + rng.standard_normal(7) * 0.5
        assert proposal.log_pdf(x) == pytest.approx(reference.logpdf(x), rel=1e-9, abs=1e-9)
    for _ in range(20):
        x, log_q = proposal.sample(rng)
        assert log_q == pytest.approx(reference.logpdf(x), rel=1e-9, abs=1e-9)


def test_proposal_draws_have_the_proposal_covariance():
    rng = np.random.default_rng(2)
    z = rng.standard_normal((100, 3))
    y = np.array([0.2, 0.0, -0.1])
    proposal = build_proposal(y, z, 1.0, 0.1, 2.0)
    cov = naive_covariance(y, z, 1.0, 0.1, 2.0)
    draws = np.stack([proposal.sample(rng)[0] for _ in range(20000)])
    # Whitened with the naive covariance the draws are standard normal: mean 0, covariance I.
    white = np.linalg.solve(np.linalg.cholesky(cov), (draws - y).T).T
    n = white.shape[0]
    assert np.all(np.abs(white.mean(axis=0)) < 4.5 / math.sqrt(n))
    emp = white.T @ white / n
    assert np.all(np.abs(emp - np.eye(3)) < 4.5 * math.sqrt(2.0 / n))


def test_cholesky_adds_jitter_only_when_needed():
    spd = np.array([[2.0, 0.5], [0.5, 1.0]])
    chol, jitter = cholesky_with_jitter(spd)
    assert jitter == 0.0
    np.testing.assert_allclose(chol @ chol.T, spd)
    singular = np.outer([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])  # rank 1: not factorisable as is
    chol, jitter = cholesky_with_jitter(singular)
    assert 0 < jitter < 1e-6
    np.testing.assert_allclose(chol @ chol.T, singular + jitter * np.eye(3), atol=1e-12)
    with pytest.raises(FloatingPointError):
        cholesky_with_jitter(np.array([[np.nan, 0.0], [0.0, 1.0]]))


def test_the_jitter_grows_tenfold_from_1e_12_of_the_mean_diagonal_up_to_the_mean_diagonal():
    # Indefinite: eigenvalues 100 and -20, mean diagonal 40. The jitters tried are 40e-12 · 10^k; the
    # first above 20 is 40 (k = 12, the last of the 13 tries), with which the factor exists.
    indefinite = np.diag([100.0, -20.0])
    chol, jitter = cholesky_with_jitter(indefinite)
    assert jitter == pytest.approx(40.0, rel=1e-9)
    np.testing.assert_allclose(chol @ chol.T, np.diag([140.0, 20.0]))
    # -50 needs more than the largest jitter, 25e-12 · 10^12 = 25, which the message names
    with pytest.raises(FloatingPointError, match=r"even with jitter 25$"):
        cholesky_with_jitter(np.diag([100.0, -50.0]))


def test_a_kameleon_proposal_is_read_only():
    """The move keeps the proposals it built keyed by the identity of their centre, so a proposed point
    must never change after the move returns it."""
    move = KameleonMove(np.random.default_rng(1).standard_normal((20, 3)), 1.0, 0.5, 1.0)
    x = np.zeros(3)
    x.flags.writeable = False
    x_new, _, _ = move.propose(x, np.random.default_rng(2))
    with pytest.raises(ValueError, match="read-only"):
        x_new[0] = 1.0


def test_tiny_gamma_and_rank_deficient_kernel_term_still_give_a_density():
    # Table I's γ = 1e-4 with z on a line in R^3: M H Mᵀ has rank 1, R ≈ 1e-8 I + rank-1.
    z = np.outer(np.linspace(-1, 1, 30), [1.0, 1.0, 0.0])
    proposal = build_proposal(np.zeros(3), z, 1.0, 1e-4, 2.38**2 / 6)
    assert np.isfinite(proposal.log_pdf(np.array([1e-4, -1e-4, 1e-4])))


def test_median_heuristic_matches_its_definition_and_subsamples_with_the_rng():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((300, 4)) * 2.0
    assert median_heuristic(x, rng) == pytest.approx(np.median(pdist(x)) / math.sqrt(2))
    big = rng.standard_normal((3000, 4))
    a = median_heuristic(big, np.random.default_rng(7))
    b = median_heuristic(big, np.random.default_rng(7))
    assert a == b
    # A 1000-point subsample estimates the full median within a few percent (√(2·4)/√2 = 2 for N(0, I₄)).
    assert a == pytest.approx(np.median(pdist(big[:1500])) / math.sqrt(2), rel=0.05)
    with pytest.raises(KamlogError, match="kernel_width"):
        median_heuristic(np.zeros((1, 3)), rng)
    with pytest.raises(KamlogError, match="kernel_width"):
        median_heuristic(np.zeros((10, 3)), rng)


def test_median_heuristic_over_distinct_states_ignores_the_repeats_of_rejections():
    rng = np.random.default_rng(5)
    distinct = rng.standard_normal((40, 3))
    # A chain's history: each state held for a run of rejections, the first one 400 times (median 0 over all).
    held = np.repeat(distinct, [400] + [3] * 39, axis=0)
    expected = np.median(pdist(distinct)) / math.sqrt(2)
    assert median_heuristic(held, np.random.default_rng(0), states="distinct") == pytest.approx(expected, rel=1e-15)
    with pytest.raises(KamlogError, match=r"median pairwise distance .* is 0.*median_states"):
        median_heuristic(held, np.random.default_rng(0), states="all")
    # Without repeats the reading changes nothing, the rng's draws included: an np history's width stays.
    big = rng.standard_normal((3000, 3))
    assert median_heuristic(big, np.random.default_rng(7), states="distinct") == median_heuristic(
        big, np.random.default_rng(7), states="all"
    )
    with pytest.raises(KamlogError, match="at least two distinct states"):
        median_heuristic(np.repeat(distinct[:1], 50, axis=0), rng, states="distinct")
    with pytest.raises(KamlogError, match="states must be one of distinct, all"):
        median_heuristic(big, rng, states="unique")


def test_the_chain_uses_the_median_states_setting():
    target = default_gaussian(2)
    distinct = target.sample(30, np.random.default_rng(8))
    initial = np.repeat(distinct, [200] + [2] * 29, axis=0)
    result = sample(target, initial, method="kameleon", iterations=3, seed=0)  # distinct: the default
    assert result.kernel_width == pytest.approx(np.median(pdist(distinct)) / math.sqrt(2))
    assert ChainSettings().median_states == RunConfig().median_states == "distinct"
    with pytest.raises(KamlogError, match="median_states"):
        sample(target, initial, method="kameleon", iterations=3, seed=0, median_states="all")
    with pytest.raises(KamlogError, match="median_states must be one of distinct, all"):
        ChainSettings(median_states="unique")


def test_adaptive_metropolis_nu_matches_am_in_the_large_width_limit():
    rng = np.random.default_rng(4)
    z = rng.standard_normal((200, 3)) * np.array([1.0, 2.0, 0.5])
    sigma = 1e3
    nu = adaptive_metropolis_nu(sigma, 200, 3)
    cov = proposal_covariance(np.zeros(3), z, sigma, 0.0, nu**2)
    np.testing.assert_allclose(cov, (2.38**2 / 3) * np.cov(z.T, bias=True), rtol=2e-3, atol=1e-6)


def test_nu2_update_moves_towards_acceptance_0234():
    assert update_nu2(1.0, math.log(0.9), 0) > 1.0
    assert update_nu2(1.0, -math.inf, 0) < 1.0
    assert update_nu2(1.0, math.log(0.234), 5) == pytest.approx(1.0)
    # The step shrinks as 1/√(j+1).
    assert abs(math.log(update_nu2(1.0, 0.0, 99))) == pytest.approx((1 - 0.234) / 10)


# -- the chain's adaptation -------------------------------------------------------------------------


def run_recorded(**kwargs):
    infos = []
    result = sample(
        kwargs.pop("target"), kwargs.pop("initial_history"), method="kameleon", callback=infos.append, **kwargs
    )
    return result, infos


def test_z_is_redrawn_every_burn_in_iteration_and_frozen_after():
    target = default_gaussian(2)
    initial = target.sample(50, np.random.default_rng(5))
    burn_in, n = 30, 20
    result, infos = run_recorded(
        target=target,
        initial_history=initial,
        iterations=60,
        burn_in=burn_in,
        n_subsample=n,
        seed=0,
        gamma=0.2,
        nu=0.5,
        adapt_nu=True,
    )
    history = np.concatenate([initial, result.states])
    previous = None
    for info in infos[:burn_in]:
        idx = info.subsample_indices
        assert idx is not None and len(idx) == n == len(set(idx.tolist()))
        assert idx.min() >= 0 and idx.max() < 50 + info.iteration  # only rows that existed
        assert not info.subsample_frozen_now and info.phase == "burn_in"
        assert previous is None or set(idx.tolist()) != set(previous.tolist())
        previous = idx
    freeze = infos[burn_in]
    assert freeze.subsample_frozen_now and freeze.subsample_indices is None and freeze.phase == "sampling"
    np.testing.assert_array_equal(freeze.subsample_states, history[infos[burn_in - 1].subsample_indices])
    for info in infos[burn_in + 1 :]:
        assert info.subsample_indices is None and not info.subsample_frozen_now and info.subsample_states is None
    np.testing.assert_array_equal(result.z, freeze.subsample_states)
    np.testing.assert_array_equal(result.z_indices, infos[burn_in - 1].subsample_indices)
    assert result.final_state.adaptation.frozen
    # ν² is learned during burn-in and constant afterwards; σ never changes.
    assert len(set(result.nu2[:burn_in].tolist())) > 1
    assert np.all(result.nu2[burn_in:] == result.nu2[burn_in])
    assert len({info.kernel_width for info in infos}) == 1


def test_burn_in_zero_draws_z_once_and_freezes_at_the_first_iteration():
    target = default_gaussian(2)
    initial = target.sample(300, np.random.default_rng(6))
    result, infos = run_recorded(
        target=target, initial_history=initial, iterations=10, burn_in=0, n_subsample=100, seed=1, gamma=0.2, nu=0.5
    )
    assert infos[0].subsample_frozen_now and len(infos[0].subsample_indices) == 100
    assert all(info.subsample_indices is None for info in infos[1:])
    np.testing.assert_array_equal(result.z, initial[infos[0].subsample_indices])


def test_freeze_from_start_uses_the_initial_history_as_z():
    target = default_gaussian(2)
    z = target.sample(40, np.random.default_rng(7))
    result, infos = run_recorded(
        target=target,
        initial_history=z,
        iterations=20,
        seed=2,
        gamma=0.2,
        nu=0.5,
        n_subsample=200,
        freeze_from_start=True,
    )
    np.testing.assert_array_equal(result.z, z)
    np.testing.assert_array_equal(result.z_indices, np.arange(40))
    assert infos[0].subsample_frozen_now and all(info.phase == "sampling" for info in infos)
    np.testing.assert_array_equal(result.start, z[-1])  # [0, z] starts at the last element of z
    with pytest.raises(KamlogError, match="burn_in"):
        sample(target, z, method="kameleon", iterations=20, burn_in=5, freeze_from_start=True)


def test_single_point_history_starts_as_the_isotropic_walk_and_grows_z():
    target = default_gaussian(2)
    gamma = 0.3
    result, infos = run_recorded(
        target=target,
        initial_history=np.array([0.0, 0.0]),
        iterations=40,
        burn_in=30,
        n_subsample=10,
        seed=3,
        gamma=gamma,
        nu=1.0,
        kernel_width=1.0,
    )
    first = infos[0]
    step = first.proposed - first.current
    isotropic = -2 * math.log(gamma) - math.log(2 * math.pi) - 0.5 * float(step @ step) / gamma**2
    assert first.log_q_forward == pytest.approx(isotropic)
    assert first.log_q_backward == pytest.approx(isotropic)
    assert [len(info.subsample_indices) for info in infos[:30]] == [min(10, 1 + j) for j in range(30)]
    assert np.isfinite(result.log_densities).all()


def test_median_heuristic_is_the_default_width_and_needs_two_states():
    target = default_gaussian(2)
    initial = target.sample(200, np.random.default_rng(8))
    result = sample(target, initial, method="kameleon", iterations=3, seed=0)
    assert result.kernel_width == pytest.approx(np.median(pdist(initial)) / math.sqrt(2))
    with pytest.raises(KamlogError, match="kernel_width"):
        sample(target, np.zeros(2), method="kameleon", iterations=3, seed=0)


def naive_records(infos, result, initial, gamma):
    """Recompute log q both ways and log α for every iteration from the naive formula and scipy."""
    history = np.concatenate([initial, result.states])
    z = None
    out = []
    for info in infos:
        if info.subsample_indices is not None:
            z = history[info.subsample_indices]
        sigma, nu2 = info.kernel_width, info.nu2
        lq_f = multivariate_normal(info.current, naive_covariance(info.current, z, sigma, gamma, nu2)).logpdf(
            info.proposed
        )
        lq_b = multivariate_normal(info.proposed, naive_covariance(info.proposed, z, sigma, gamma, nu2)).logpdf(
            info.current
        )
        out.append((lq_f, lq_b))
    return out


def test_chain_uses_both_log_q_with_the_same_z_in_both_phases():
    target = default_gaussian(2)
    initial = target.sample(60, np.random.default_rng(9))
    gamma, burn_in = 0.2, 25
    result, infos = run_recorded(
        target=target,
        initial_history=initial,
        iterations=50,
        burn_in=burn_in,
        n_subsample=30,
        seed=4,
        gamma=gamma,
        nu=0.7,
        adapt_nu=True,
    )
    log_pi_current = result.start_log_density
    for info, (lq_f, lq_b) in zip(infos, naive_records(infos, result, initial, gamma), strict=True):
        assert info.log_q_forward == pytest.approx(lq_f, rel=1e-9, abs=1e-9)
        assert info.log_q_backward == pytest.approx(lq_b, rel=1e-9, abs=1e-9)
        # Detailed balance: α(x, x*) = min(1, π(x*) q(x|x*) / (π(x) q(x*|x))) with the naive densities.
        expected = min(0.0, info.evaluation.log_density - log_pi_current + lq_b - lq_f)
        assert info.log_alpha == pytest.approx(expected, rel=1e-9, abs=1e-9)
        log_pi_current = info.log_density
    # The asymmetry is real: the two directions differ.
    assert max(abs(i.log_q_forward - i.log_q_backward) for i in infos) > 0.1


def test_a_dropped_asymmetric_correction_breaks_the_detailed_balance_check(monkeypatch):
    # The same check as above must fail when the chain ignores log q(x|x*) − log q(x*|x).
    monkeypatch.setattr(
        chain_module,
        "log_accept_ratio",
        lambda new, old, q_b, q_f, t, rule: log_accept_ratio(new, old, 0.0, 0.0, t, rule),
    )
    target = default_gaussian(2)
    initial = target.sample(60, np.random.default_rng(9))
    result, infos = run_recorded(
        target=target,
        initial_history=initial,
        iterations=50,
        burn_in=25,
        n_subsample=30,
        seed=4,
        gamma=0.2,
        nu=0.7,
        adapt_nu=True,
    )
    log_pi_current = result.start_log_density
    mismatches = 0
    for info, (lq_f, lq_b) in zip(infos, naive_records(infos, result, initial, 0.2), strict=True):
        expected = min(0.0, info.evaluation.log_density - log_pi_current + lq_b - lq_f)
        mismatches += not math.isclose(info.log_alpha, expected, rel_tol=1e-9, abs_tol=1e-9)
        log_pi_current = info.log_density
    assert mismatches > 10


def test_the_median_heuristic_subsamples_only_above_max_points():
    from scipy.spatial.distance import pdist

    x = np.random.default_rng(2).standard_normal((200, 3))
    chosen = x[np.random.default_rng(3).choice(200, size=20, replace=False)]
    sigma = median_heuristic(x, np.random.default_rng(3), max_points=20)
    assert sigma == pytest.approx(float(np.median(pdist(chosen))) / math.sqrt(2))
    assert sigma != pytest.approx(float(np.median(pdist(x))) / math.sqrt(2))
    rng = np.random.default_rng(4)
    assert median_heuristic(x[:20], rng, max_points=20) == pytest.approx(float(np.median(pdist(x[:20]))) / math.sqrt(2))
    assert rng.random() == np.random.default_rng(4).random()  # at max_points exactly: no draw


def test_the_subsample_is_read_only():
    history = np.arange(30.0).reshape(10, 3)
    for n in (4, 20):
        indices, z = draw_subsample(history, n, np.random.default_rng(0))
        assert not indices.flags.writeable and not z.flags.writeable
        np.testing.assert_array_equal(z, history[indices])


def test_an_empty_subsample_gives_the_isotropic_walk():
    """n = 0 (no history drawn yet) is allowed: R = γ²I, like one point (whose centred column is 0)."""
    cov = proposal_covariance(np.array([0.3, -0.2, 1.0]), np.zeros((0, 3)), 1.0, 0.5, 10.0)
    np.testing.assert_array_equal(cov, 0.25 * np.eye(3))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_covariance_not_finite_only_in_its_last_entry_is_refused(bad):
    """LAPACK factorises such a matrix without complaint; only its last diagonal entry shows it."""
    cov = np.eye(3)
    cov[-1, -1] = bad
    with pytest.raises(FloatingPointError, match="not finite"):
        cholesky_with_jitter(cov)


def test_the_median_heuristic_of_kameleons_code_uses_at_most_1000_states():
    """The Kameleon authors' median heuristic subsamples to at most 1000 points: 1001 states give the
    width of the 1000 the rng draws; 1000 give that of all of them, without a draw."""
    x = np.random.default_rng(5).standard_normal((1001, 2))
    chosen = x[np.random.default_rng(6).choice(1001, size=1000, replace=False)]
    assert median_heuristic(x, np.random.default_rng(6)) == pytest.approx(np.median(pdist(chosen)) / math.sqrt(2))
    rng = np.random.default_rng(7)
    assert median_heuristic(x[:1000], rng) == pytest.approx(np.median(pdist(x[:1000])) / math.sqrt(2))
    assert rng.random() == np.random.default_rng(7).random()


def test_a_move_given_a_point_it_did_not_propose_from_or_to_builds_the_proposal_there():
    """``KameleonMove`` keeps the proposals at x and x* of its last ``propose``; at any other point
    (another move's state, a new chain) it proposes from a proposal centred on that point."""
    z = np.random.default_rng(8).standard_normal((30, 3))
    move = KameleonMove(z, 1.0, 0.5, 1.0)
    first = np.zeros(3)
    first.flags.writeable = False
    move.propose(first, np.random.default_rng(9))
    other = np.full(3, 2.0)
    other.flags.writeable = False
    x_new, log_forward, log_backward = move.propose(other, np.random.default_rng(10))
    forward = build_proposal(other, z, 1.0, 0.5, 1.0)
    expected, expected_log_forward = forward.sample(np.random.default_rng(10))
    np.testing.assert_array_equal(x_new, expected)
    assert log_forward == pytest.approx(expected_log_forward)
    assert log_backward == pytest.approx(build_proposal(x_new, z, 1.0, 0.5, 1.0).log_pdf(other))


def test_the_median_heuristic_of_one_state_says_it_needs_two():
    with pytest.raises(KamlogError, match=r"at least two distinct states \(got 1\)"):
        median_heuristic(np.zeros((1, 3)), np.random.default_rng(0))


def test_the_median_heuristic_takes_any_array_like_and_any_positive_spread():
    """σ = median pairwise distance / √2 for a list of lists as for the array, and for a history whose
    distances are all below 1 (a small object's poses): only a median of exactly 0 is refused."""
    x = np.random.default_rng(12).standard_normal((40, 3)) * 0.01  # pairwise distances about 0.017
    expected = float(np.median(pdist(x))) / math.sqrt(2)
    assert expected < 0.1
    assert median_heuristic(x, np.random.default_rng(0)) == pytest.approx(expected, rel=1e-12)
    assert median_heuristic(x.tolist(), np.random.default_rng(0)) == pytest.approx(expected, rel=1e-12)


def test_a_gaussian_proposal_built_without_jitter_says_zero():
    """``jitter`` is 0 unless one was added, also for a proposal made directly from its factor."""
    from kamlog.sampler.kameleon import GaussianProposal

    proposal = GaussianProposal(np.zeros(2), np.eye(2), -math.log(2 * math.pi))
    assert proposal.jitter == 0.0
    assert build_proposal(np.zeros(3), np.zeros((0, 3)), 1.0, 0.5, 1.0).jitter == 0.0


def test_the_median_heuristic_of_two_states_is_their_distance_over_root_2():
    two = np.array([[0.0, 0.0, 0.0], [0.3, 0.4, 0.0]])
    assert median_heuristic(two, np.random.default_rng(0)) == pytest.approx(0.5 / math.sqrt(2), rel=1e-12)
