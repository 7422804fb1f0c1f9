"""The annealing schedule and the two acceptance rules (docs/method.md)."""

import itertools
import math

import numpy as np
import pytest

from kamlog.errors import KamlogError
from kamlog.sampler import sample
from kamlog.sampler.annealing import log_accept_ratio, temperature


@pytest.mark.parametrize("t0, tn", [(1.0, 0.05), (2.0, 0.5), (1.0, 1.0)])
def test_temperature_at_start_middle_and_end(t0, tn):
    n = 5000
    assert temperature(0, n, t0, tn) == pytest.approx(t0, rel=1e-15)
    # Halfway the geometric schedule is at the geometric mean of T_0 and T_N.
    assert temperature(n // 2, n, t0, tn) == pytest.approx(math.sqrt(t0 * tn), rel=1e-12)
    assert temperature(n, n, t0, tn) == pytest.approx(tn, rel=1e-12)


def test_temperature_is_monotone_and_floored_at_tn():
    values = [temperature(j, 100, 1.0, 0.05) for j in range(0, 151)]
    assert all(a >= b for a, b in itertools.pairwise(values))
    assert min(values) == pytest.approx(0.05)
    assert temperature(150, 100, 1.0, 0.05) == pytest.approx(0.05)  # past N the schedule stays at T_N


def test_temperature_rejects_bad_input():
    with pytest.raises(KamlogError, match="iterations"):
        temperature(0, 0, 1.0, 0.05)
    with pytest.raises(KamlogError, match="temperatures"):
        temperature(0, 10, 0.0, 0.05)


def test_tempered_rule_tempers_only_the_target():
    # Δ log π = −1, log q(x|x*) − log q(x*|x) = 0.3, T = 0.5 ⇒ −1/0.5 + 0.3.
    assert log_accept_ratio(-3.0, -2.0, -1.0, -1.3, 0.5, "tempered") == pytest.approx(-2.0 + 0.3)
    # Uphill moves are capped at 0.
    assert log_accept_ratio(0.0, -5.0, 0.0, 0.0, 0.5, "tempered") == 0.0


def test_paper_rule_raises_the_whole_ratio_to_the_power_t():
    assert log_accept_ratio(-3.0, -2.0, -1.0, -1.3, 0.5, "paper") == pytest.approx(0.5 * (-1.0 + 0.3))
    assert log_accept_ratio(0.0, -5.0, 0.0, 0.0, 0.5, "paper") == 0.0


def test_rules_agree_at_temperature_one():
    args = (-3.2, -1.1, -0.4, 0.9)
    assert log_accept_ratio(*args, 1.0, "tempered") == pytest.approx(log_accept_ratio(*args, 1.0, "paper"))


def test_cooling_makes_downhill_moves_rarer_under_tempered_and_likelier_under_paper():
    downhill = (-2.0, -1.0, 0.0, 0.0)
    hot, cold = 1.0, 0.05
    assert log_accept_ratio(*downhill, cold, "tempered") < log_accept_ratio(*downhill, hot, "tempered")
    assert log_accept_ratio(*downhill, cold, "paper") > log_accept_ratio(*downhill, hot, "paper")


@pytest.mark.parametrize("rule", ["tempered", "paper"])
def test_minus_infinity_never_gives_nan(rule):
    inf = math.inf
    assert log_accept_ratio(-inf, -1.0, 0.0, 0.0, 0.3, rule) == -inf  # proposal with zero density: never
    assert log_accept_ratio(-inf, -inf, 0.0, 0.0, 0.3, rule) == -inf
    assert log_accept_ratio(-50.0, -inf, 0.0, 0.0, 0.3, rule) == 0.0  # current at zero density: always
    assert log_accept_ratio(-1.0, -2.0, -inf, 0.0, 0.3, rule) == -inf  # the reverse move is impossible


def test_unknown_rule_and_nan_density_are_refused():
    with pytest.raises(KamlogError, match="annealing"):
        log_accept_ratio(0.0, 0.0, 0.0, 0.0, 1.0, "boltzmann")
    with pytest.raises(ValueError, match="NaN"):
        log_accept_ratio(math.nan, 0.0, 0.0, 0.0, 1.0)


def test_chain_records_the_schedule_and_cools_towards_the_mode():
    # A 1-D standard normal sampled at falling temperature: the tempered rule targets π^(1/T), so the
    # late chain is much narrower than the early one.
    n = 4000
    result = sample(
        lambda x: -0.5 * float(x @ x),
        np.zeros((1, 1)),
        method="rw",
        iterations=n,
        seed=0,
        t0=1.0,
        tn=0.01,
        rw_scale=0.5,
    )
    expected = [temperature(j, n, 1.0, 0.01) for j in range(n)]
    np.testing.assert_allclose(result.temperatures, expected, rtol=1e-12)
    early, late = result.states[:1000, 0], result.states[-1000:, 0]
    # At T ≈ 0.01–0.03 the stationary sd is ≈ √T ≤ 0.2, against 1 at T ≈ 1.
    assert late.std() < 0.5 * early.std()
