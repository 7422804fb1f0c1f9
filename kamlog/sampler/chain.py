"""The MH chain as ``init`` + a ``step`` over an explicit, frozen state (STYLE.md items 1–3).

One iteration j of N (paper Sec. IV-C, "Complete learning method"; DESIGN.md "The method"):

1. Kameleon only — adaptation. During burn-in (j < burn_in) redraw the subsample z as
   min(n, |history|) rows of the history uniformly without replacement; the history is the initial
   history followed by the state after every iteration so far (repeats included). At the first
   iteration j ≥ burn_in, z (with σ and ν²) is frozen; that iteration's Info reports the freeze.
2. Propose x* ~ q(· | x): Kameleon's N(x, γ²I + ν² M H Mᵀ), the grasp-pose random walk, or a
   Gaussian random walk; log q(x* | x) and log q(x | x*) are computed with the same z.
3. Evaluate the target at x* (a ``TargetDivergence`` counts as log π = −inf, reason "diverged").
4. Accept with log α from :func:`kamlog.sampler.annealing.log_accept_ratio` at temperature T_j.
5. Kameleon with ``adapt_nu``, burn-in only: log ν² += (α_j − 0.234)/√(j + 1).
6. Append the new state to the history.

Local moves (``local_moves`` = p > 0; kamlog's method beyond the paper, off by default): from a
*feasible* state x the step is, with probability p, a small symmetric Gaussian move
N(x, diag(s_x² I₃, s_q² I₄)) instead of the sampler's own proposal (probability 1 − p). From an
infeasible state the sampler's proposal is always used. The choice depends on the state, so the MH
ratio carries the choice probabilities: a local move x → x* is accepted with
log α = min(0, Δlog π/T + log p(x*) − log p(x)), where p(x*) = 0 for an infeasible x* (a local move
never leaves the feasible set), and a sampler move carries log(1 − p(x*)) − log(1 − p(x)). With these
factors every component satisfies detailed balance with π^(1/T), so the chain keeps its target. Once
a chain has found a feasible grasp it explores that grasp's neighbourhood at the scale of a
fingertip, where the frozen Kameleon proposal (median position step ≈ 12 cm) cannot.

``step`` does not mutate its input state; the only shared mutable object is the append-only
:class:`History` buffer, and a state records how many of its rows belong to it, so stepping an old
state again is detected instead of silently corrupting the history.

After burn-in the proposal built at the current state is cached in the state (z, σ and ν² are
frozen), so a step builds one proposal instead of two.

Randomness: three independent generators (:class:`Rngs`) spawned from one ``SeedSequence``:
proposal noise, the acceptance uniforms and the subsample draws. Each step consumes a fixed amount
of each, so one seed gives one chain.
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
from kamlog.sampler.kameleon import (
    Adaptation,
    GaussianProposal,
    build_proposal,
    draw_subsample,
    median_heuristic,
    update_nu2,
)
from kamlog.sampler.rw import GaussianRandomWalk, PoseRandomWalk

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


@dataclass(frozen=True)
class State:
    """The chain after some iterations.

    Attributes:
        position: the current state x, shape (d,), read-only.
        log_density: log π(x).
        evaluation: the target's Evaluation of x.
        iteration: j, the index of the next iteration to run (0 after ``init``).
        settings: the chain's static settings.
        adaptation: Kameleon's adaptation state (None for RW).
        history: the shared append-only chain history buffer.
        history_length: how many history rows belong to this state (initial history + iteration).
        walk: the random-walk proposal (None for Kameleon).
        proposal_cache: after the freeze, the Kameleon proposal built at ``position`` (else None).
    """

    position: np.ndarray
    log_density: float
    evaluation: Evaluation
    iteration: int
    settings: ChainSettings
    adaptation: Adaptation | None
    history: History
    history_length: int
    walk: GaussianRandomWalk | PoseRandomWalk | None = None
    proposal_cache: GaussianProposal | None = None


@dataclass(frozen=True, slots=True)
class Info:
    """Everything the recorder writes about one iteration (``/sampler/*`` and ``/sim/*`` channels).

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

    adaptation = None
    walk: PoseRandomWalk | GaussianRandomWalk | None = None
    if settings.method == "kameleon":
        width = settings.kernel_width
        if width is None:
            width = median_heuristic(history_array, rngs.subsample)
        z_indices = z = None
        if settings.freeze_from_start:
            z_indices, z = draw_subsample(history.view(), m, rngs.subsample)  # all of it
        adaptation = Adaptation(z_indices=z_indices, z=z, kernel_width=float(width), nu2=settings.nu**2)
    elif settings.pose:
        walk = PoseRandomWalk(position_variance=settings.rw_position_variance, kappa=settings.rw_kappa)
    else:
        walk = GaussianRandomWalk(scale=settings.rw_scale if settings.rw_scale is not None else 2.38 / math.sqrt(d))
    return State(
        position=_readonly(start_x),
        log_density=float(evaluation.log_density),
        evaluation=evaluation,
        iteration=0,
        settings=settings,
        adaptation=adaptation,
        history=history,
        history_length=m,
        walk=walk,
    )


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

    subsample_indices = None
    frozen_now = False
    ad = state.adaptation
    if s.method == "kameleon":
        assert ad is not None  # init gives every Kameleon chain an adaptation state
        if not ad.frozen and (j < s.burn_in or ad.z is None):
            subsample_indices, z = draw_subsample(history.view(), s.n_subsample, rngs.subsample)
            ad = Adaptation(subsample_indices, z, ad.kernel_width, ad.nu2, False)
        if not ad.frozen and j >= s.burn_in:
            ad = Adaptation(ad.z_indices, ad.z, ad.kernel_width, ad.nu2, True)
            frozen_now = True
    # a local move only from a feasible state, and only drawn for when local moves are on, so that
    # the proposal stream of the paper's sampler is untouched
    p_here = s.local_moves if state.evaluation.feasible else 0.0
    local = p_here > 0.0 and float(rngs.proposal.random()) < p_here
    forward = None
    if local:
        scale = np.empty_like(x)
        scale[:3], scale[3:] = s.local_position_sd, s.local_quaternion_sd
        proposed = x + scale * rngs.proposal.standard_normal(x.shape[0])
        _readonly(proposed)
        evaluation = _evaluate(target, proposed)
        log_q = (
            -0.5 * float(np.sum(((proposed - x) / scale) ** 2))
            - float(np.sum(np.log(scale)))
            - 0.5 * x.shape[0] * math.log(2 * math.pi)
        )
        p_there = s.local_moves if evaluation.feasible else 0.0
        log_q_forward = math.log(p_here) + log_q
        log_q_backward = (math.log(p_there) if p_there > 0 else -math.inf) + log_q
    elif s.method == "kameleon":
        assert ad is not None and ad.z is not None  # z is drawn above unless frozen, and a frozen z is never None
        forward = state.proposal_cache
        if forward is None:
            forward = build_proposal(x, ad.z, ad.kernel_width, s.gamma, ad.nu2)
        proposed, log_q_forward = forward.sample(rngs.proposal)
        _readonly(proposed)
        evaluation = _evaluate(target, proposed)
        backward = build_proposal(proposed, ad.z, ad.kernel_width, s.gamma, ad.nu2)
        log_q_backward = backward.log_pdf(x)
    else:
        assert state.walk is not None  # init gives every RW chain its walk
        proposed, log_q_forward, log_q_backward = state.walk.propose(x, rngs.proposal)
        _readonly(proposed)
        evaluation = _evaluate(target, proposed)
    if not local and s.local_moves > 0.0:  # the choice probabilities of a sampler move
        p_there = s.local_moves if evaluation.feasible else 0.0
        log_q_forward += math.log1p(-p_here)
        log_q_backward += math.log1p(-p_there)

    log_pi_new = float(evaluation.log_density)
    log_alpha = log_accept_ratio(log_pi_new, state.log_density, log_q_backward, log_q_forward, t_j, s.annealing)
    u = float(rngs.accept.random())
    accepted = (math.log(u) if u > 0.0 else -math.inf) < log_alpha

    nu2_used = None
    cache = None
    if s.method == "kameleon":
        assert ad is not None
        nu2_used = ad.nu2
        if s.adapt_nu and not ad.frozen and not local:
            ad = Adaptation(ad.z_indices, ad.z, ad.kernel_width, update_nu2(ad.nu2, log_alpha, j), False)
        if ad.frozen:
            if local:  # the cached proposal is built at x: still valid while the chain stays at x
                cache = None if accepted else state.proposal_cache
            else:
                cache = backward if accepted else forward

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
        adaptation=ad,
        history=history,
        history_length=state.history_length + 1,
        walk=state.walk,
        proposal_cache=cache,
    )
    info = Info(
        iteration=j,
        phase="burn_in" if j < s.burn_in else "sampling",
        current=x,
        proposed=proposed,
        evaluation=evaluation,
        log_q_forward=log_q_forward,
        log_q_backward=log_q_backward,
        kernel_width=ad.kernel_width if ad is not None else None,
        nu2=nu2_used,
        temperature=t_j,
        log_alpha=log_alpha,
        u=u,
        accepted=accepted,
        position=new_x,
        log_density=new_log_density,
        subsample_indices=subsample_indices,
        subsample_frozen_now=frozen_now,
        subsample_states=ad.z if frozen_now and ad is not None else None,
        move="local" if local else "sampler",
    )
    return new_state, info
