"""The move protocol (kamlog.sampler.moves): every move's log q both ways against scipy's densities,
the mixture's choice and its choice factors, detailed balance of a state-dependent mixture on a
discrete space (exact, by enumeration), and Kameleon's adaptation as an explicit step."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import multivariate_normal, norm, vonmises_fisher

from kamlog.evaluation import Evaluation
from kamlog.sampler.annealing import log_accept_ratio
from kamlog.sampler.kameleon import Adaptation, AdaptiveKameleon, KameleonMove, proposal_covariance
from kamlog.sampler.moves import Constant, Draw, FeasibleLocal, Fixed, Mixture
from kamlog.sampler.rw import DiagonalGaussianWalk, GaussianRandomWalk, PoseRandomWalk

FEASIBLE = Evaluation(log_density=0.0, feasible=True, reason="analytic")
INFEASIBLE = Evaluation(log_density=0.0, feasible=False, reason="low_quality")


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


# -- each move's log q both ways against a direct density ------------------------------------------


def gaussian_walk_density(to, given):
    return multivariate_normal(given, 0.3**2 * np.eye(3)).logpdf(to)


def diagonal_walk_density(to, given):
    return multivariate_normal(given, np.diag([0.2, 0.2, 0.5]) ** 2).logpdf(to)


def pose_walk_density(to, given):
    # N(pos*; pos, 0.01 I₃) · vMF(q*; q̂, 5), with both quaternions unit vectors
    return norm(given[:3], 0.1).logpdf(to[:3]).sum() + vonmises_fisher(unit(given[3:]), 5.0).logpdf(to[3:])


Z_KAMELEON = np.random.default_rng(11).standard_normal((30, 3))


def kameleon_density(to, given):
    # the paper's γ²I + ν² M H Mᵀ at the point the proposal is centred on
    return multivariate_normal(given, proposal_covariance(given, Z_KAMELEON, 1.2, 0.1, 0.8)).logpdf(to)


MOVES = {
    "gaussian": (GaussianRandomWalk(scale=0.3), gaussian_walk_density, np.array([0.2, -1.0, 0.4])),
    "diagonal": (DiagonalGaussianWalk(np.array([0.2, 0.2, 0.5])), diagonal_walk_density, np.array([0.2, -1.0, 0.4])),
    "pose": (PoseRandomWalk(), pose_walk_density, np.concatenate([[0.1, 0.2, 0.3], unit([1.0, 0.5, -0.2, 0.1])])),
    "kameleon": (KameleonMove(Z_KAMELEON, 1.2, 0.1, 0.8), kameleon_density, np.array([0.2, -1.0, 0.4])),
}


@pytest.mark.parametrize("name", MOVES)
def test_each_move_returns_its_log_q_both_ways(name):
    move, density, x = MOVES[name]
    rng = np.random.default_rng(3)
    for _ in range(20):
        x_new, log_q_forward, log_q_backward = move.propose(x, rng)
        assert log_q_forward == pytest.approx(density(x_new, x), rel=1e-9, abs=1e-9)
        assert log_q_backward == pytest.approx(density(x, x_new), rel=1e-9, abs=1e-9)
        x = x_new


def test_kameleon_move_reuses_its_proposals_without_changing_a_number():
    kept = KameleonMove(Z_KAMELEON, 1.2, 0.1, 0.8)
    x = np.array([0.2, -1.0, 0.4])
    x.flags.writeable = False
    a, b = np.random.default_rng(4), np.random.default_rng(4)
    for j in range(30):
        fresh = KameleonMove(Z_KAMELEON, 1.2, 0.1, 0.8)  # builds both proposals every time
        got, want = kept.propose(x, a), fresh.propose(x, b)
        assert got[1:] == want[1:] and np.array_equal(got[0], want[0])
        if j % 5 == 4:  # a local move accepted: the next step starts from a point the move never saw
            x = x + 0.01
            x.flags.writeable = False
        elif j % 3:  # "accept" two of three: the next step starts from x* (else from x again)
            x = got[0]


# -- the mixture -------------------------------------------------------------------------------------


class Fixed1D:
    """A move that always proposes x + 1 with given log q's, to see what the mixture adds."""

    def __init__(self, forward, backward):
        self.forward, self.backward = forward, backward

    def propose(self, x, rng):
        return x + 1.0, self.forward, self.backward


def test_mixture_log_q_adds_the_choice_probabilities_at_both_ends():
    p = 0.3
    local, sampler = Fixed1D(-1.0, -2.0), Fixed1D(-3.0, -4.0)
    mixture = Mixture(("local", "sampler"), (local, sampler), FeasibleLocal(p))
    x = np.zeros(1)
    for k, (f, b) in enumerate([(-1.0, -2.0), (-3.0, -4.0)]):
        draw = Draw(k, x + 1.0, f, b)
        weights = [(p, 1 - p), (0.0, 1.0)]
        for there, w_there in zip((FEASIBLE, INFEASIBLE), weights, strict=True):
            forward, backward = mixture.log_q(draw, x, FEASIBLE, there)
            assert forward == pytest.approx(math.log(p if k == 0 else 1 - p) + f)
            assert backward == (pytest.approx(math.log(w_there[k]) + b) if w_there[k] > 0 else -math.inf)


def test_mixture_chooses_each_move_with_its_weight_and_draws_nothing_without_a_choice():
    moves = (Fixed1D(0.0, 0.0), Fixed1D(0.0, 0.0), Fixed1D(0.0, 0.0))
    mixture = Mixture(("a", "b", "c"), moves, Constant((0.2, 0.5, 0.3)))
    rng = np.random.default_rng(6)
    n = 20000
    counts = np.bincount([mixture.propose(np.zeros(1), FEASIBLE, rng).choice for _ in range(n)], minlength=3)
    for count, w in zip(counts, (0.2, 0.5, 0.3), strict=True):
        assert abs(count / n - w) < 4 * math.sqrt(w * (1 - w) / n)
    # at an infeasible state the local mixture has no choice: the generator is left untouched
    local = Mixture(("local", "sampler"), moves[:2], FeasibleLocal(0.5))
    rng, twin = np.random.default_rng(7), np.random.default_rng(7)
    assert local.propose(np.zeros(1), INFEASIBLE, rng).choice == 1
    assert rng.random() == twin.random()
    single = Mixture.single("sampler", moves[0])
    assert single.log_q(Draw(0, np.ones(1), -1.5, -2.5), np.zeros(1), FEASIBLE, INFEASIBLE) == (-1.5, -2.5)


# -- detailed balance of a state-dependent mixture, exactly, on Z₆ -----------------------------------

STATES = 6
PI = np.array([1.0, 3.0, 2.0, 5.0, 1.0, 4.0]) / 16.0
FEASIBLE_SET = {0, 1, 2}  # the local move is made from these only


class CyclicStep:
    """±1 on Z₆ with probabilities (up, 1 − up); asymmetric unless up = 1/2."""

    def __init__(self, up):
        self.up = up

    def q(self, to, given):
        d = (to - given) % STATES
        return self.up if d == 1 else (1 - self.up) if d == STATES - 1 else 0.0

    def propose(self, x, rng):
        y = (x + (1 if rng.random() < self.up else -1)) % STATES
        return y, math.log(self.q(int(y[0]), int(x[0]))), math.log(self.q(int(x[0]), int(y[0])))


class Jump:
    """Uniform on Z₆ (symmetric)."""

    def q(self, to, given):
        return 1.0 / STATES

    def propose(self, x, rng):
        y = np.array([float(rng.integers(STATES))])
        return y, -math.log(STATES), -math.log(STATES)


def evaluation(i):
    return Evaluation(log_density=math.log(PI[i]), feasible=i in FEASIBLE_SET, reason="analytic")


def transition_matrix(mixture, weights_of):
    """P(i → k) = Σ_m w_m(i) q_m(k | i) α_m(i, k) from the moves' own q and the mixture's log q."""
    p = np.zeros((STATES, STATES))
    for i in range(STATES):
        here = evaluation(i)
        for m, move in enumerate(mixture.moves):
            for k in range(STATES):
                q = move.q(k, i)
                if q == 0.0 or weights_of(i)[m] == 0.0:
                    continue
                draw = Draw(m, np.array([float(k)]), math.log(q), math.log(move.q(i, k)) if move.q(i, k) else -math.inf)
                forward, backward = mixture.log_q(draw, np.array([float(i)]), here, evaluation(k))
                alpha = math.exp(log_accept_ratio(math.log(PI[k]), math.log(PI[i]), backward, forward, 1.0))
                p[i, k] += weights_of(i)[m] * q * alpha
        p[i, i] += 1.0 - p[i].sum()
    return p


@pytest.mark.parametrize("moves", [(CyclicStep(0.5), Jump()), (CyclicStep(0.8), CyclicStep(0.3))])
def test_a_state_dependent_mixture_keeps_detailed_balance(moves):
    local = FeasibleLocal(0.4)
    mixture = Mixture(("local", "sampler"), moves, local)

    def weights_of(i):
        return local.probabilities(np.array([float(i)]), evaluation(i))

    p = transition_matrix(mixture, weights_of)
    flow = PI[:, None] * p
    np.testing.assert_allclose(flow, flow.T, atol=1e-15)
    np.testing.assert_allclose(PI @ p, PI, atol=1e-15)
    # and the exact kernel is what propose draws: the chosen move's frequencies from state 1
    rng = np.random.default_rng(8)
    x = np.array([1.0])
    n = 20000
    picks = np.bincount([mixture.propose(x, evaluation(1), rng).choice for _ in range(n)], minlength=2)
    assert abs(picks[0] / n - 0.4) < 4 * math.sqrt(0.24 / n)


def test_detailed_balance_fails_without_the_choice_probability_at_the_proposal():
    # negative control: weights taken at x for both directions (the factor at x* dropped)
    class AtHereOnly(Mixture):
        def log_q(self, draw, x, evaluation, evaluation_new):
            return super().log_q(draw, x, evaluation, evaluation)

    local = FeasibleLocal(0.4)
    mixture = AtHereOnly(("local", "sampler"), (CyclicStep(0.5), Jump()), local)
    p = transition_matrix(mixture, lambda i: local.probabilities(np.array([float(i)]), evaluation(i)))
    flow = PI[:, None] * p
    assert np.abs(flow - flow.T).max() > 1e-3


# -- Kameleon's adaptation as an explicit step --------------------------------------------------------


def test_kameleon_adapts_during_burn_in_freezes_once_and_then_never_changes():
    history = np.random.default_rng(9).standard_normal((50, 3))
    proposer = AdaptiveKameleon.start(
        Adaptation(None, None, 1.0, 0.5), gamma=0.1, burn_in=3, n_subsample=10, adapt_nu=True
    )
    assert proposer.move is None  # no z before the first adaptation step
    rng = np.random.default_rng(10)
    for j in range(3):
        proposer, adapted = proposer.adapt(j, lambda: history, rng)
        assert len(adapted.subsample_indices) == 10 and not adapted.frozen_now
        np.testing.assert_array_equal(proposer.move.z, history[adapted.subsample_indices])
        nu2 = proposer.adaptation.nu2
        proposer = proposer.learn(j, math.log(0.9))  # accepted more often than 0.234: ν² grows
        assert proposer.adaptation.nu2 > nu2 and proposer.move.nu2 == proposer.adaptation.nu2
    z = proposer.adaptation.z
    proposer, adapted = proposer.adapt(3, lambda: history, rng)
    assert adapted.frozen_now and adapted.subsample_indices is None and adapted.subsample_states is z
    frozen = proposer
    for j in range(4, 8):
        proposer, adapted = proposer.adapt(j, lambda: history, rng)
        proposer = proposer.learn(j, 0.0)
        assert proposer is frozen and not adapted.frozen_now and adapted.nu2 == frozen.adaptation.nu2


def test_a_fixed_proposer_never_adapts():
    walk = GaussianRandomWalk(scale=1.0)
    proposer = Fixed(walk)
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    again, adapted = proposer.adapt(0, lambda: np.zeros((1, 1)), rng)
    assert again is proposer and proposer.learn(0, 0.0) is proposer and adapted.nu2 is None
    assert rng.bit_generator.state == state
