"""Local moves (kamlog's method beyond the paper): a state-dependent mixture that must keep the
target. A feasible region {x₀ > 0} of a standard normal has probability 1/2; local moves are only
made from it and never leave it, and the choice probabilities in the MH ratio are what keeps the
chain's share of feasible states at 1/2. The negative control drops those factors (a plain
"propose locally when feasible" rule): the chain then over-stays in the feasible half (0.547 ± 0.008 here), and
the same test must fail on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kamlog.evaluation import Evaluation
from kamlog.sampler import chain
from kamlog.sampler.diagnostics import effective_sample_size


class HalfFeasibleNormal:
    dim = 2

    def evaluate(self, x):
        return Evaluation(log_density=-0.5 * float(x @ x), feasible=bool(x[0] > 0), reason="analytic")


def run_chain(*, iterations=30000, seed=5):
    settings = chain.ChainSettings(
        method="rw", iterations=iterations, rw_scale=1.2, local_moves=0.5, local_position_sd=0.6
    )
    rngs = chain.make_rngs(seed)
    state = chain.init(HalfFeasibleNormal(), np.array([0.5, 0.0]), settings, rngs)
    xs, moves = np.empty((iterations, 2)), []
    for j in range(iterations):
        state, info = chain.step(state, HalfFeasibleNormal(), rngs)
        xs[j] = info.position
        moves.append(info.move)
    return xs, moves


def run_uncorrected(*, iterations=30000, seed=5):
    """The same mixture without the choice factors: plain MH ratios for either move."""
    rng = np.random.default_rng(seed)
    x = np.array([0.5, 0.0])
    xs = np.empty((iterations, 2))
    for j in range(iterations):
        sd = 0.6 if (x[0] > 0 and rng.random() < 0.5) else 1.2
        y = x + sd * rng.standard_normal(2)
        if math.log(rng.random()) < -0.5 * (y @ y - x @ x):
            x = y
        xs[j] = x
    return xs


def share_test(xs):
    feasible = (xs[:, 0] > 0).astype(float)
    ess = float(effective_sample_size(feasible))
    se = math.sqrt(0.25 / ess)
    return abs(feasible.mean() - 0.5) < 4 * se, feasible.mean(), se


def test_local_moves_keep_the_target():
    xs, moves = run_chain()
    ok, share, se = share_test(xs)
    assert ok, (share, se)
    assert 0.2 < moves.count("local") / len(moves) < 0.3  # half of the time feasible, then half local
    assert abs(xs[:, 1].mean()) < 0.1 and abs(xs[:, 1].var() - 1.0) < 0.15


def test_without_the_choice_factors_the_same_test_fails():
    xs = run_uncorrected()
    ok, share, se = share_test(xs)
    assert not ok and share > 0.5, (share, se)


def test_local_moves_off_leave_the_paper_sampler_untouched():
    settings = dict(method="rw", iterations=200, rw_scale=1.0)
    a = chain.make_rngs(1)
    b = chain.make_rngs(1)
    sa = chain.init(HalfFeasibleNormal(), np.zeros(2), chain.ChainSettings(**settings), a)
    sb = chain.init(HalfFeasibleNormal(), np.zeros(2), chain.ChainSettings(**settings, local_moves=0.0), b)
    for _ in range(200):
        sa, ia = chain.step(sa, HalfFeasibleNormal(), a)
        sb, ib = chain.step(sb, HalfFeasibleNormal(), b)
        assert np.array_equal(ia.proposed, ib.proposed) and ia.accepted == ib.accepted and ib.move == "sampler"


@pytest.mark.parametrize("p", [-0.1, 1.0, float("nan")])
def test_bad_local_move_probability_is_refused(p):
    from kamlog.errors import KamlogError

    with pytest.raises(KamlogError, match="local_moves"):
        chain.ChainSettings(local_moves=p)
