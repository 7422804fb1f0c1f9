"""The chain loop: determinism (one seed, one chain), the init/step API, targets, errors, the history."""

import math

import numpy as np
import pytest

from kamlog.errors import KamlogError, TargetDivergence
from kamlog.evaluation import Evaluation
from kamlog.sampler import ChainSettings, History, init, make_rngs, sample, step
from kamlog.sampler.targets import default_gaussian

ARRAYS = (
    "states",
    "log_densities",
    "accepted",
    "proposals",
    "proposal_log_densities",
    "log_q_forward",
    "log_q_backward",
    "log_alpha",
    "temperatures",
)


def run(method, seed, **kwargs):
    target = default_gaussian(2)
    history = target.sample(100, np.random.default_rng(0))
    params = dict(iterations=300, burn_in=100, seed=seed, t0=1.0, tn=0.2)
    if method == "kameleon":
        params.update(gamma=0.2, nu=0.5, adapt_nu=True, n_subsample=50)
    params.update(kwargs)
    return sample(target, history, method=method, **params)


@pytest.mark.parametrize("method", ["kameleon", "rw"])
def test_same_seed_gives_identical_chains(method):
    a, b = run(method, 0), run(method, 0)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    if method == "kameleon":
        np.testing.assert_array_equal(a.nu2, b.nu2)
        np.testing.assert_array_equal(a.z, b.z)
    # The recorded entropy reproduces the run too.
    c = run(method, np.random.SeedSequence(a.seed_entropy))
    np.testing.assert_array_equal(a.states, c.states)


@pytest.mark.parametrize("method", ["kameleon", "rw"])
def test_different_seeds_give_different_chains(method):
    a, b = run(method, 0), run(method, 1)
    assert not np.array_equal(a.states, b.states)
    assert not np.array_equal(a.proposals[:10], b.proposals[:10])


def test_pose_walk_is_deterministic():
    start = np.array([0.0, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0])
    a = sample(lambda g: -float(g[:3] @ g[:3]), start, method="rw", pose=True, iterations=50, seed=3)
    b = sample(lambda g: -float(g[:3] @ g[:3]), start, method="rw", pose=True, iterations=50, seed=3)
    np.testing.assert_array_equal(a.states, b.states)


def test_step_api_reproduces_sample_and_the_info_is_consistent():
    target = default_gaussian(2)
    history = target.sample(100, np.random.default_rng(0))
    result = run("kameleon", 5)
    settings = ChainSettings(
        method="kameleon", iterations=300, burn_in=100, t0=1.0, tn=0.2, gamma=0.2, nu=0.5, adapt_nu=True, n_subsample=50
    )
    rngs = make_rngs(np.random.SeedSequence(5))
    state = init(target, history, settings, rngs)
    np.testing.assert_array_equal(state.position, history[-1])
    for j in range(300):
        before = state
        position_before = before.position.copy()
        state, info = step(state, target, rngs)
        np.testing.assert_array_equal(info.position, result.states[j])
        assert info.iteration == j and info.phase == ("burn_in" if j < 100 else "sampling")
        np.testing.assert_array_equal(info.current, position_before)
        np.testing.assert_array_equal(info.position, info.proposed if info.accepted else info.current)
        assert info.log_density == (info.evaluation.log_density if info.accepted else before.log_density)
        assert isinstance(info.evaluation, Evaluation) and info.evaluation.reason == "analytic"
        assert (math.log(info.u) < info.log_alpha) == info.accepted
        np.testing.assert_array_equal(before.position, position_before)  # step does not mutate its input
    assert state.iteration == 300 and len(state.history) == 400


def test_a_state_cannot_be_stepped_twice():
    target = default_gaussian(2)
    rngs = make_rngs(np.random.SeedSequence(0))
    state = init(target, np.zeros((1, 2)), ChainSettings(method="rw", iterations=10), rngs)
    step(state, target, rngs)
    with pytest.raises(RuntimeError, match="stepped only once"):
        step(state, target, rngs)
    with pytest.raises(ValueError):
        state.position[0] = 1.0  # states are read-only


def test_rw_info_has_no_kernel_fields_and_plain_callables_work():
    infos = []
    result = sample(
        lambda x: -0.5 * float(x @ x), np.zeros(3), method="rw", iterations=20, seed=0, callback=infos.append
    )
    assert result.kernel_width is None and result.z is None and result.nu2 is None
    assert all(i.kernel_width is None and i.nu2 is None and i.subsample_indices is None for i in infos)
    assert all(i.log_q_forward == i.log_q_backward for i in infos)
    assert result.acceptance_rate["burn_in"] is None and result.acceptance_rate["sampling"] == result.accepted.mean()


def test_divergence_counts_as_minus_infinity_and_is_rejected():
    class Flaky:
        dim = 1

        def evaluate(self, x):
            if x[0] > 0:
                raise TargetDivergence("boom")
            return Evaluation(log_density=-0.5 * float(x[0] ** 2))

    infos = []
    result = sample(Flaky(), np.array([-1.0]), method="rw", iterations=200, seed=0, rw_scale=2.0, callback=infos.append)
    diverged = [i for i in infos if i.proposed[0] > 0]
    assert diverged and all(i.evaluation.reason == "diverged" and not i.accepted for i in diverged)
    assert all(i.log_alpha == -math.inf for i in diverged)
    assert (result.states <= 0).all()


def test_a_start_at_zero_density_escapes_at_the_first_finite_proposal():
    def log_density(x):
        return -math.inf if abs(x[0]) > 1 else 0.0

    # Proposals at −inf are never accepted, so the chain waits at x = 1.5 for a proposal in [−1, 1].
    result = sample(log_density, np.array([1.5]), method="rw", iterations=500, seed=0, rw_scale=1.0)
    assert result.start_log_density == -math.inf
    finite = np.isfinite(result.proposal_log_densities)
    assert finite.any()
    first = int(np.argmax(finite))
    assert not result.accepted[:first].any()
    assert result.accepted[first] and np.isfinite(result.log_densities[first:]).all()


def test_bad_inputs_get_one_clear_error():
    target = default_gaussian(2)
    with pytest.raises(KamlogError, match="method"):
        sample(target, np.zeros((1, 2)), method="hmc", iterations=5)
    with pytest.raises(KamlogError, match="burn_in"):
        sample(target, np.zeros((1, 2)), method="rw", iterations=5, burn_in=5)
    with pytest.raises(KamlogError, match="iterations"):
        sample(target, np.zeros((1, 2)), method="rw", iterations=0)
    with pytest.raises(KamlogError, match="initial_history"):
        sample(target, np.zeros((1, 2, 2)), method="rw", iterations=5)
    with pytest.raises(KamlogError, match="initial_history"):
        sample(target, np.array([[0.0, np.nan]]), method="rw", iterations=5)
    with pytest.raises(KamlogError, match="start"):
        sample(target, np.zeros((1, 2)), method="rw", iterations=5, start=[1.0, 2.0, 3.0])
    with pytest.raises(KamlogError, match="dim"):
        sample(target, np.zeros((1, 3)), method="rw", iterations=5)
    with pytest.raises(KamlogError, match="gamma"):
        sample(target, np.zeros((1, 2)), method="kameleon", iterations=5, gamma=-1.0, kernel_width=1.0)
    with pytest.raises(KamlogError, match=r"NaN|nan"):
        sample(lambda x: math.nan, np.zeros((1, 2)), method="rw", iterations=5)


def test_custom_start_and_stepping_past_the_schedule_grow_the_history():
    target = default_gaussian(2)
    rngs = make_rngs(np.random.SeedSequence(1))
    settings = ChainSettings(method="kameleon", iterations=5, burn_in=2, gamma=0.2, nu=0.5, kernel_width=1.0)
    state = init(target, target.sample(3, np.random.default_rng(0)), settings, rngs, start=[0.5, -1.0])
    np.testing.assert_array_equal(state.position, [0.5, -1.0])
    positions = []
    for _ in range(50):  # ten times the preallocated capacity's chain part
        state, info = step(state, target, rngs)
        positions.append(info.position)
        assert info.temperature == 1.0
    assert len(state.history) == 53
    np.testing.assert_array_equal(state.history.view()[3:], np.array(positions))


def test_history_grows_amortised_and_views_are_read_only():
    history = History(np.zeros((2, 3)), capacity=2)
    for i in range(100):
        history.append(np.full(3, float(i)))
    view = history.view()
    assert view.shape == (102, 3) and view[-1, 0] == 99.0
    with pytest.raises(ValueError):
        view[0, 0] = 1.0


def test_make_rngs_gives_independent_reproducible_streams():
    a, b = make_rngs(np.random.SeedSequence(0)), make_rngs(np.random.SeedSequence(0))
    assert a.proposal.random() == b.proposal.random()
    c = make_rngs(np.random.SeedSequence(0))
    assert len({c.proposal.random(), c.accept.random(), c.subsample.random()}) == 3


def test_paper_annealing_rule_is_used_when_asked():
    tempered, paper = run("rw", 0, t0=1.0, tn=0.05), run("rw", 0, t0=1.0, tn=0.05, annealing="paper")
    # Same proposals until the first decision that differs; the paper rule accepts more when cold.
    assert paper.accepted[150:].mean() > tempered.accepted[150:].mean()


def test_init_and_step_called_directly_check_their_inputs_and_take_plain_callables():
    """``sample`` checks the history and wraps the target itself; ``init`` and ``step`` (the public
    step API) must do the same for a caller that uses them directly."""
    settings = ChainSettings(method="rw", iterations=5)
    rngs = make_rngs(np.random.SeedSequence(0))
    for bad in (np.zeros((0, 2)), np.zeros((1, 2, 2)), np.zeros((2, 0))):
        with pytest.raises(KamlogError, match="initial_history: expected an"):
            init(default_gaussian(2), bad, settings, rngs)
    with pytest.raises(KamlogError, match="its dim is 2 but the initial history has 3 columns"):
        init(default_gaussian(2), np.zeros((1, 3)), settings, rngs)

    def log_density(x):
        return -0.5 * float(x @ x)

    rngs = make_rngs(np.random.SeedSequence(4))
    state = init(log_density, np.zeros((1, 2)), settings, rngs)
    positions = []
    for _ in range(5):
        state, info = step(state, log_density, rngs)
        positions.append(info.position)
    expected = sample(log_density, np.zeros((1, 2)), method="rw", iterations=5, seed=4)
    np.testing.assert_array_equal(np.array(positions), expected.states)
