"""The MH chain as ``init`` + a pure ``step`` over an explicit, frozen state.

``init(target, initial_history, settings, rngs)`` checks its inputs and returns the first
:class:`State`; ``step(state, target, rngs)`` runs one iteration (adapt, propose, evaluate, accept
at T_j, learn, append) and returns the next state and the :class:`Info` that is recorded. Three
generators (:class:`Rngs`, :func:`make_rngs`) from one ``SeedSequence``: same seed, same chain. ``step``
never mutates its input; stepping a state whose history has moved on raises ``RuntimeError``. Bad
settings, targets or histories, and a log density that is NaN or +inf, raise
:class:`~kamlog.errors.KamlogError`. One iteration in detail: docs/method.md.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from kamlog.errors import KamlogError, TargetDivergence
from kamlog.evaluation import Evaluation
from kamlog.sampler.annealing import ANNEALING_RULES, log_accept_ratio, temperature
from kamlog.sampler.kameleon import MEDIAN_STATES, Adaptation, AdaptiveKameleon, draw_subsample, median_heuristic
from kamlog.sampler.moves import FeasibleLocal, Fixed, Mixture, Proposer
from kamlog.sampler.rw import DiagonalGaussianWalk, GaussianRandomWalk, PoseRandomWalk

METHODS = ("kameleon", "rw")


# --------------------------------------------------------------------------------------------------
# Randomness


@dataclass(frozen=True)
class Rngs:
    """Independent generators, one per consumer.

    Attributes:
        proposal: proposal noise (Gaussian steps, vMF draws).
        accept: the MH uniforms u.
        subsample: Kameleon's subsample draws and the median-heuristic subsample.
    """

    proposal: np.random.Generator
    accept: np.random.Generator
    subsample: np.random.Generator


def make_rngs(seed_sequence: np.random.SeedSequence | int | None) -> Rngs:
    """Spawn the three chain generators from one ``SeedSequence`` (an int or None is wrapped first).

    ``spawn`` advances the sequence's child counter, so pass a freshly made ``SeedSequence(seed)``
    (or an int) to get the same generators again.
    """
    if not isinstance(seed_sequence, np.random.SeedSequence):
        seed_sequence = np.random.SeedSequence(seed_sequence)
    proposal, accept, subsample = (np.random.default_rng(s) for s in seed_sequence.spawn(3))
    return Rngs(proposal=proposal, accept=accept, subsample=subsample)


# --------------------------------------------------------------------------------------------------
# The chain history


class History:
    """The chain history: an append-only, preallocated, growable (amortised O(1)) array of states.

    Rows 0..m−1 are the initial history, row m + j is the state after iteration j.
    """

    def __init__(self, initial: np.ndarray, capacity: int = 0) -> None:
        initial = np.asarray(initial, dtype=float)
        m, d = initial.shape
        self._buffer = np.empty((max(capacity, m, 1), d))
        self._buffer[:m] = initial
        self._length = m

    def __len__(self) -> int:
        return self._length

    @property
    def dim(self) -> int:
        return self._buffer.shape[1]

    def append(self, x: np.ndarray) -> None:
        if self._length == self._buffer.shape[0]:
            grown = np.empty((2 * self._buffer.shape[0], self._buffer.shape[1]))
            grown[: self._length] = self._buffer[: self._length]
            self._buffer = grown
        self._buffer[self._length] = x
        self._length += 1

    def view(self, length: int | None = None) -> np.ndarray:
        """A read-only view of the first ``length`` rows (default: all)."""
        out = self._buffer[: self._length if length is None else length]
        out.flags.writeable = False
        return out


# --------------------------------------------------------------------------------------------------
# Settings, state and info


@dataclass(frozen=True)
class ChainSettings:
    """Static settings of one chain; ``step`` never changes them.

    Attributes:
        method: ``"kameleon"`` or ``"rw"``.
        iterations: N, the length of the annealing schedule (the chain may be stepped further; T stays T_N).
        burn_in: Kameleon adapts z (and ν²) for iterations j < burn_in; also labels the phase for RW.
        t0, tn: the annealing schedule's initial and final temperature (t0 = tn = 1: no annealing).
        annealing: ``"tempered"`` or ``"paper"``.
        gamma: Kameleon's γ (the covariance carries γ²I).
        nu: Kameleon's initial ν (the covariance carries ν² M H Mᵀ).
        n_subsample: n, the size of z.
        kernel_width: σ of the Gaussian kernel; None = median heuristic on the initial history.
        median_states: the median heuristic's states (:data:`~kamlog.sampler.kameleon.MEDIAN_STATES`).
        adapt_nu: learn ν² towards acceptance 0.234 during burn-in.
        freeze_from_start: transfer row [0, z]: the initial history *is* z, frozen from iteration 0
            (needs burn_in = 0).
        pose: RW only: use the grasp-pose random walk on R³ × S³ instead of a Gaussian walk.
        rw_scale: the Gaussian RW step's standard deviation; None = 2.38/√d.
        rw_position_variance: the pose RW's position step variance v (Σ = v·I₃).
        rw_kappa: the pose RW's von Mises–Fisher concentration κ.
        local_moves: p, the probability of a local move from a feasible state (0: the paper's sampler).
        local_position_sd: s_x (m) of a local move.
        local_quaternion_sd: s_q of a local move, on the raw quaternion coordinates (≈ 2·s_q rad).
    """

    method: str = "kameleon"
    iterations: int = 5000
    burn_in: int = 0
    t0: float = 1.0
    tn: float = 1.0
    annealing: str = "tempered"
    gamma: float = 1e-4
    nu: float = 2.38 / math.sqrt(6)
    n_subsample: int = 200
    kernel_width: float | None = None
    median_states: str = "distinct"
    adapt_nu: bool = False
    freeze_from_start: bool = False
    pose: bool = False
    rw_scale: float | None = None
    rw_position_variance: float = 0.01
    rw_kappa: float = 5.0
    local_moves: float = 0.0
    local_position_sd: float = 0.005
    local_quaternion_sd: float = 0.01

    def __post_init__(self) -> None:
        problems = []
        if not (isinstance(self.local_moves, numbers.Real) and 0.0 <= self.local_moves < 1.0):
            problems.append(f"local_moves must be a probability in [0, 1) (got {self.local_moves!r})")
        for name in ("local_position_sd", "local_quaternion_sd"):
            value = getattr(self, name)
            if not (isinstance(value, numbers.Real) and float(value) > 0 and math.isfinite(value)):
                problems.append(f"{name} must be a positive number (got {value!r})")
        if self.method not in METHODS:
            problems.append(f"method must be 'kameleon' or 'rw' (got {self.method!r})")
        if self.median_states not in MEDIAN_STATES:
            problems.append(f"median_states must be one of {', '.join(MEDIAN_STATES)} (got {self.median_states!r})")
        if self.annealing not in ANNEALING_RULES:
            problems.append(f"annealing must be 'tempered' or 'paper' (got {self.annealing!r})")
        if not (isinstance(self.iterations, (int, np.integer)) and self.iterations > 0):
            problems.append(f"iterations must be a positive integer (got {self.iterations!r})")
        elif not (isinstance(self.burn_in, (int, np.integer)) and 0 <= self.burn_in < self.iterations):
            problems.append(f"burn_in must be an integer in [0, iterations) (got {self.burn_in!r})")
        for name in ("t0", "tn", "gamma", "nu", "rw_position_variance", "rw_kappa"):
            value = getattr(self, name)
            if not (
                isinstance(value, numbers.Real)
                and not isinstance(value, bool)
                and float(value) > 0
                and math.isfinite(value)
            ):
                problems.append(f"{name} must be a positive number (got {value!r})")
        for name in ("kernel_width", "rw_scale"):
            value = getattr(self, name)
            if value is not None and not (
                isinstance(value, numbers.Real) and float(value) > 0 and math.isfinite(value)
            ):
                problems.append(f"{name} must be a positive number or None (got {value!r})")
        if not (isinstance(self.n_subsample, (int, np.integer)) and self.n_subsample > 0):
            problems.append(f"n_subsample must be a positive integer (got {self.n_subsample!r})")
        if self.freeze_from_start and self.burn_in != 0:
            problems.append(f"freeze_from_start (transfer [0, z]) needs burn_in = 0 (got {self.burn_in})")
        if self.pose and self.method != "rw":
            problems.append("pose=True selects the grasp-pose random walk and needs method='rw'")
        if problems:
            raise KamlogError("sampler: " + "; ".join(problems))


@dataclass(slots=True)
class State:
    """The chain after some iterations (read-only by convention).

    Like :class:`Info`, a slotted dataclass that is not frozen: the chain makes one per step, and a
    frozen dataclass' ``__init__`` (one ``object.__setattr__`` per field) costs several times as much.

    Attributes:
        position: the current state x, shape (d,), read-only.
        log_density: log π(x).
        evaluation: the target's Evaluation of x.
        iteration: j, the index of the next iteration to run (0 after ``init``).
        settings: the chain's static settings.
        proposer: the sampler's own move and its adaptation (``moves.Proposer``).
        history: the shared append-only chain history buffer.
        history_length: how many history rows belong to this state (initial history + iteration).
        moves: the mixture the last step proposed from (None before the first step of a chain whose
            move needs its first adaptation).
    """

    position: np.ndarray
    log_density: float
    evaluation: Evaluation
    iteration: int
    settings: ChainSettings
    proposer: Proposer
    history: History
    history_length: int
    moves: Mixture | None = None

    @property
    def adaptation(self) -> Adaptation | None:
        """Kameleon's adaptation state (z, σ, ν², frozen), None for RW."""
        return self.proposer.adaptation


@dataclass(slots=True)
class Info:
    """Everything the recorder writes about one iteration (``/sampler/*`` and ``/sim/*`` channels);
    read-only by convention (not frozen, for the cost of ``__init__``: see :class:`State`).

    Attributes:
        iteration: j.
        phase: ``"burn_in"`` (j < burn_in) or ``"sampling"``.
        current: x, the state before the step.
        proposed: x*, the proposal (raw, as the chain holds it).
        evaluation: the target's Evaluation of x* (``.log_density`` = log π(x*)).
        log_q_forward: log q(x* | x).
        log_q_backward: log q(x | x*).
        kernel_width: σ (None for RW).
        nu2: the ν² used for this proposal (None for RW).
        temperature: T_j.
        log_alpha: the capped log acceptance probability.
        u: the uniform the decision used (accepted ⇔ log u < log α).
        accepted: whether x* was accepted.
        position: the state after the step.
        log_density: its log π.
        subsample_indices: the history rows drawn as z at this iteration, else None.
        subsample_frozen_now: True at the iteration where z became frozen.
        subsample_states: the frozen z states (|z|, d) when ``subsample_frozen_now``, else None.
        move: ``"sampler"`` (the chain's own proposal) or ``"local"`` (a local move).
    """

    iteration: int
    phase: str
    current: np.ndarray
    proposed: np.ndarray
    evaluation: Evaluation
    log_q_forward: float
    log_q_backward: float
    kernel_width: float | None
    nu2: float | None
    temperature: float
    log_alpha: float
    u: float
    accepted: bool
    position: np.ndarray
    log_density: float
    subsample_indices: np.ndarray | None
    subsample_frozen_now: bool
    subsample_states: np.ndarray | None
    move: str = "sampler"


# --------------------------------------------------------------------------------------------------
# Targets


class CallableTarget:
    """Wraps a plain ``log_density(x) -> float`` as a Target returning ``Evaluation(log_density=...)``."""

    def __init__(self, log_density: Callable[[np.ndarray], float], dim: int) -> None:
        self.log_density = log_density
        self.dim = dim

    def evaluate(self, x: np.ndarray) -> Evaluation:
        return Evaluation(log_density=float(self.log_density(x)))


def as_target(log_density_or_target: Any, dim: int) -> Any:
    """A Target for a Target-like object (has ``evaluate``) or a plain callable log density."""
    if hasattr(log_density_or_target, "evaluate"):
        target_dim = getattr(log_density_or_target, "dim", dim)
        if target_dim != dim:
            raise KamlogError(f"target: its dim is {target_dim} but the initial history has {dim} columns")
        return log_density_or_target
    if callable(log_density_or_target):
        return CallableTarget(log_density_or_target, dim)
    raise KamlogError(
        "target: expected a log density callable or an object with evaluate(x), "
        f"got {type(log_density_or_target).__name__}"
    )


def _evaluate(target: Any, x: np.ndarray) -> Evaluation:
    try:
        evaluation = target.evaluate(x)
    except TargetDivergence:
        return Evaluation(log_density=-math.inf, feasible=False, reason="diverged")
    log_density = evaluation.log_density
    if math.isnan(log_density) or log_density == math.inf:
        raise KamlogError(
            f"target: log density is {log_density} at x = {np.asarray(x).tolist()} (must be finite or -inf)"
        )
    return evaluation


def _readonly(x: np.ndarray) -> np.ndarray:
    x.flags.writeable = False
    return x


# --------------------------------------------------------------------------------------------------
# init and step


def init(
    target: Any,
    initial_history: np.ndarray,
    settings: ChainSettings,
    rngs: Rngs,
    *,
    start: np.ndarray | None = None,
) -> State:
    """Set up a chain.

    Args:
        target: an object with ``evaluate(x) -> Evaluation`` (see ``kamlog.evaluation.Target``) or a
            plain ``log_density(x) -> float`` callable.
        initial_history: the initial chain history, shape (m, d) (or (d,) for a single point).
            Kameleon draws z from it (and with ``freeze_from_start`` it *is* z); for RW it only
            provides the default start.
        settings: the chain's static settings.
        rngs: the chain's generators (the median heuristic may subsample with ``rngs.subsample``).
        start: the first state; default: the last row of ``initial_history``.

    Returns:
        The state before iteration 0, with the target evaluated at the start.
    """
    history_array = np.array(initial_history, dtype=float)
    if history_array.ndim == 1:
        history_array = history_array[None, :]
    if history_array.ndim != 2 or history_array.shape[0] == 0 or history_array.shape[1] == 0:
        raise KamlogError(
            f"initial_history: expected an (m, d) array with m, d ≥ 1, got shape {np.shape(initial_history)}"
        )
    if not np.isfinite(history_array).all():
        raise KamlogError("initial_history: contains NaN or infinite values")
    m, d = history_array.shape
    if start is None:
        start_x = history_array[-1].copy()
    else:
        start_x = np.array(start, dtype=float)
        if start_x.shape != (d,) or not np.isfinite(start_x).all():
            raise KamlogError(f"start: expected a finite vector of length {d}, got {np.asarray(start).tolist()}")
    target = as_target(target, d)
    evaluation = _evaluate(target, _readonly(start_x.copy()))
    history = History(history_array, capacity=m + settings.iterations)
    proposer = _PROPOSERS[settings.method](settings, history, rngs)
    return State(
        position=_readonly(start_x),
        log_density=float(evaluation.log_density),
        evaluation=evaluation,
        iteration=0,
        settings=settings,
        proposer=proposer,
        history=history,
        history_length=m,
        moves=None if proposer.move is None else _mixture(settings, d, proposer),
    )


def _kameleon(settings: ChainSettings, history: History, rngs: Rngs) -> Proposer:
    initial = history.view()
    width = settings.kernel_width
    if width is None:
        width = median_heuristic(initial, rngs.subsample, states=settings.median_states)
    z_indices = z = None
    if settings.freeze_from_start:
        z_indices, z = draw_subsample(initial, initial.shape[0], rngs.subsample)  # all of it
    adaptation = Adaptation(z_indices=z_indices, z=z, kernel_width=float(width), nu2=settings.nu**2)
    return AdaptiveKameleon.start(
        adaptation,
        gamma=settings.gamma,
        burn_in=settings.burn_in,
        n_subsample=settings.n_subsample,
        adapt_nu=settings.adapt_nu,
    )


def _random_walk(settings: ChainSettings, history: History, rngs: Rngs) -> Proposer:
    if settings.pose:
        return Fixed(PoseRandomWalk(position_variance=settings.rw_position_variance, kappa=settings.rw_kappa))
    scale = settings.rw_scale if settings.rw_scale is not None else 2.38 / math.sqrt(history.dim)
    return Fixed(GaussianRandomWalk(scale=scale))


_PROPOSERS: dict[str, Callable[[ChainSettings, History, Rngs], Proposer]] = {
    "kameleon": _kameleon,
    "rw": _random_walk,
}
"""The sampler's own proposer for each of ``METHODS``, made once per chain by ``init``."""

SAMPLER, LOCAL = "sampler", "local"
"""The mixture's move names as ``Info.move`` records them."""


def _mixture(settings: ChainSettings, dim: int, proposer: Proposer) -> Mixture:
    """The chain's moves: the sampler's alone, or with local moves the mixture (local, sampler); the
    sampler's move comes last, which ``step`` relies on to see that it changed."""
    move = proposer.move
    assert move is not None  # called once the proposer has its move
    if settings.local_moves == 0.0:
        return Mixture.single(SAMPLER, move)
    scale = np.empty(dim)
    scale[:3], scale[3:] = settings.local_position_sd, settings.local_quaternion_sd
    return Mixture((LOCAL, SAMPLER), (DiagonalGaussianWalk(scale), move), FeasibleLocal(settings.local_moves))


def step(state: State, target: Any, rngs: Rngs) -> tuple[State, Info]:
    """Run one MH iteration (see the module docstring).

    Args:
        state: the chain before iteration j = ``state.iteration``.
        target: the same target ``init`` got (a Target or a plain log-density callable).
        rngs: the chain's generators.

    Returns:
        (the state after iteration j, what happened in it).
    """
    s = state.settings
    j = state.iteration
    x = state.position
    history = state.history
    if len(history) != state.history_length:
        raise RuntimeError(
            f"chain history has {len(history)} rows but this state owns {state.history_length}: "
            "a state can be stepped only once (branch by re-running init)"
        )
    if not hasattr(target, "evaluate"):
        target = CallableTarget(target, x.shape[0])
    t_j = temperature(j, s.iterations, s.t0, s.tn)

    proposer, adapted = state.proposer.adapt(j, history.view, rngs.subsample)
    own = proposer.move
    assert own is not None  # every proposer has its move after its first adaptation
    moves = state.moves
    if moves is None:
        moves = _mixture(s, x.shape[0], proposer)
    elif moves.moves[-1] is not own:  # the proposer adapted (its move is the mixture's last: _mixture)
        moves = moves.with_move(SAMPLER, own)
    draw = moves.propose(x, state.evaluation, rngs.proposal)
    proposed = _readonly(draw.position)
    evaluation = _evaluate(target, proposed)
    log_q_forward, log_q_backward = moves.log_q(draw, x, state.evaluation, evaluation)

    log_pi_new = float(evaluation.log_density)
    log_alpha = log_accept_ratio(log_pi_new, state.log_density, log_q_backward, log_q_forward, t_j, s.annealing)
    u = float(rngs.accept.random())
    accepted = (math.log(u) if u > 0.0 else -math.inf) < log_alpha
    if moves.moves[draw.choice] is own:  # the proposer learns from its own proposals only
        proposer = proposer.learn(j, log_alpha)

    if accepted:
        new_x, new_log_density, new_evaluation = proposed, log_pi_new, evaluation
    else:
        new_x, new_log_density, new_evaluation = x, state.log_density, state.evaluation
    history.append(new_x)

    new_state = State(
        position=new_x,
        log_density=new_log_density,
        evaluation=new_evaluation,
        iteration=j + 1,
        settings=s,
        proposer=proposer,
        history=history,
        history_length=state.history_length + 1,
        moves=moves,
    )
    info = Info(
        iteration=j,
        phase="burn_in" if j < s.burn_in else "sampling",
        current=x,
        proposed=proposed,
        evaluation=evaluation,
        log_q_forward=log_q_forward,
        log_q_backward=log_q_backward,
        kernel_width=adapted.kernel_width,
        nu2=adapted.nu2,
        temperature=t_j,
        log_alpha=log_alpha,
        u=u,
        accepted=accepted,
        position=new_x,
        log_density=new_log_density,
        subsample_indices=adapted.subsample_indices,
        subsample_frozen_now=adapted.frozen_now,
        subsample_states=adapted.subsample_states,
        move=moves.names[draw.choice],
    )
    return new_state, info
