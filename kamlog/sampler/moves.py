"""Moves that compose: one protocol for every Metropolis–Hastings proposal, and their mixture.

A :class:`Move` draws x* ~ q(· | x) and returns log q(x* | x) and log q(x | x*); the chain needs
nothing else from it (as emcee's ``moves`` and BlackJAX's ``build_rmh`` over a transition
generator). The moves are the random walks of :mod:`kamlog.sampler.rw` and Kameleon's
:class:`~kamlog.sampler.kameleon.KameleonMove`. A :class:`Mixture` picks one move per step with
weights that may depend on the state; kamlog's local moves are such a mixture. A move that adapts
during burn-in is held by a :class:`Proposer`, whose adaptation is an explicit step of the chain.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np

from kamlog.evaluation import Evaluation


class Move(Protocol):
    """A proposal kernel q(· | x) on the chain's state space."""

    def propose(self, x: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float, float]:
        """Draw x* ~ q(· | x) with ``rng``; returns (x*, log q(x* | x), log q(x | x*))."""
        ...


class Weights(Protocol):
    """State-dependent mixture weights w_k(x), one per move; they sum to 1 at every state."""

    def probabilities(self, x: np.ndarray, evaluation: Evaluation) -> Sequence[float]:
        """w_k(x) at state x (with the target's evaluation of x)."""
        ...

    def log_probabilities(self, x: np.ndarray, evaluation: Evaluation) -> Sequence[float]:
        """log w_k(x) (−inf for a zero weight), computed directly rather than as log(w) where that is exacter."""
        ...


@dataclass(frozen=True, slots=True)
class Constant:
    """Weights that do not depend on the state.

    Attributes:
        weights: w_k, positive or zero, summing to 1.
    """

    weights: tuple[float, ...]
    _logs: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        logs = tuple(math.log(w) if w > 0 else -math.inf for w in self.weights)
        object.__setattr__(self, "_logs", logs)

    def probabilities(self, x: np.ndarray, evaluation: Evaluation) -> Sequence[float]:
        return self.weights

    def log_probabilities(self, x: np.ndarray, evaluation: Evaluation) -> Sequence[float]:
        return self._logs


@dataclass(frozen=True, slots=True)
class FeasibleLocal:
    """The local-move weights over (local move, the sampler's move): (p, 1 − p) at a feasible state,
    (0, 1) at an infeasible one, so a local move is only made from (and never returns to) a feasible state.

    Attributes:
        p: the probability of a local move from a feasible state, in [0, 1).
    """

    p: float

    def probabilities(self, x: np.ndarray, evaluation: Evaluation) -> Sequence[float]:
        p = self.p if evaluation.feasible else 0.0
        return p, 1.0 - p

    def log_probabilities(self, x: np.ndarray, evaluation: Evaluation) -> Sequence[float]:
        p = self.p if evaluation.feasible else 0.0
        return (math.log(p) if p > 0 else -math.inf), math.log1p(-p)


class Draw(NamedTuple):
    """One proposal of a :class:`Mixture`, before the target has seen it.

    Attributes:
        choice: k, the move that drew it.
        position: x*.
        log_q_forward: log q_k(x* | x), the move's own density.
        log_q_backward: log q_k(x | x*).
    """

    choice: int
    position: np.ndarray
    log_q_forward: float
    log_q_backward: float


class Mixture:
    """q(· | x): move k with probability w_k(x), the weights depending on the state.

    The chosen move is part of the proposal and the reverse step is taken to use the same move, so
    the MH ratio carries log q(x* | x) = log w_k(x) + log q_k(x* | x) and log q(x | x*) =
    log w_k(x*) + log q_k(x | x*), as the move probabilities j_m(x) enter the ratio in Green (1995),
    "Reversible jump MCMC computation and Bayesian model determination", Biometrika 82(4). Each move
    then satisfies detailed balance with the target on its own, whatever the weights' dependence on
    the state, and only the chosen move's densities are needed (not log Σ_k w_k(x) q_k(x* | x)). A
    move with w_k(x*) = 0 cannot come back, so its proposal is rejected.

    A plain class with slots rather than a frozen dataclass: a Kameleon chain makes one per burn-in
    step (``with_move``), and a frozen dataclass' ``__init__`` costs several times as much. Treat it
    as immutable.

    Attributes:
        names: one name per move, recorded as ``Info.move``.
        moves: the moves.
        weights: w_k(x); unused for a single move, which is then the chain's proposal as it is.
    """

    __slots__ = ("moves", "names", "weights")

    def __init__(self, names: tuple[str, ...], moves: tuple[Move, ...], weights: Weights) -> None:
        if len(names) != len(moves) or not moves:
            raise ValueError(f"a mixture needs one name per move (got {names} for {len(moves)} moves)")
        self.names = names
        self.moves = moves
        self.weights = weights

    def __repr__(self) -> str:
        return f"Mixture(names={self.names!r}, moves={self.moves!r}, weights={self.weights!r})"

    @classmethod
    def single(cls, name: str, move: Move) -> Mixture:
        """A mixture of one move: the move itself, with nothing added to its log q."""
        return cls((name,), (move,), Constant((1.0,)))

    def with_move(self, name: str, move: Move) -> Mixture:
        """This mixture with the move called ``name`` replaced (itself when that move is ``move`` already)."""
        k = self.names.index(name)
        if self.moves[k] is move:
            return self
        moves = list(self.moves)
        moves[k] = move
        return Mixture(self.names, tuple(moves), self.weights)

    def choose(self, x: np.ndarray, evaluation: Evaluation, rng: np.random.Generator) -> int:
        """k ~ w(x); draws one uniform from ``rng`` only when more than one weight is positive, so a
        mixture that has no choice at x leaves its moves' random stream as it would be without it."""
        if len(self.moves) == 1:
            return 0
        weights = self.weights.probabilities(x, evaluation)
        positive = [k for k, w in enumerate(weights) if w > 0]
        if len(positive) == 1:
            return positive[0]
        u = float(rng.random())
        cumulative = 0.0
        for k, w in enumerate(weights):
            cumulative += w
            if u < cumulative:
                return k
        return positive[-1]  # u within rounding of 1

    def propose(self, x: np.ndarray, evaluation: Evaluation, rng: np.random.Generator) -> Draw:
        """Choose a move at x and draw x* with it (the choice first, then the move, from one ``rng``)."""
        k = 0 if len(self.moves) == 1 else self.choose(x, evaluation, rng)
        x_new, log_q_forward, log_q_backward = self.moves[k].propose(x, rng)
        return Draw(k, x_new, log_q_forward, log_q_backward)

    def log_q(
        self, draw: Draw, x: np.ndarray, evaluation: Evaluation, evaluation_new: Evaluation
    ) -> tuple[float, float]:
        """(log q(x* | x), log q(x | x*)) of ``draw`` with the choice probabilities at x and at x*."""
        if len(self.moves) == 1:
            return draw.log_q_forward, draw.log_q_backward
        k = draw.choice
        here = self.weights.log_probabilities(x, evaluation)[k]
        there = self.weights.log_probabilities(draw.position, evaluation_new)[k]
        return draw.log_q_forward + here, draw.log_q_backward + there


class Adapted(NamedTuple):
    """What a proposer's adaptation step did at one iteration (what ``Info`` records of it).

    Attributes:
        kernel_width: Kameleon's σ (None for a move without one).
        nu2: the ν² the proposal uses (None for a move without one).
        subsample_indices: the history rows drawn as z at this iteration, else None.
        frozen_now: True at the iteration where the adaptation froze.
        subsample_states: the frozen z states when ``frozen_now``, else None.
    """

    kernel_width: float | None = None
    nu2: float | None = None
    subsample_indices: np.ndarray | None = None
    frozen_now: bool = False
    subsample_states: np.ndarray | None = None


NOT_ADAPTED = Adapted()


class Proposer(Protocol):
    """The chain's own move with its adaptation: ``adapt`` before the proposal, ``learn`` after the decision."""

    @property
    def move(self) -> Move | None:
        """The move to propose with at this iteration (None only before the first ``adapt``)."""
        ...

    @property
    def adaptation(self) -> Any:
        """The adaptation state (Kameleon's ``kameleon.Adaptation``: z, σ, ν²), or None for a move that does
        not adapt (typed ``Any``: the protocol knows no particular sampler, and moves imports none)."""
        ...

    def adapt(self, j: int, history: Callable[[], np.ndarray], rng: np.random.Generator) -> tuple[Proposer, Adapted]:
        """The adaptation before iteration j's proposal; ``history()`` gives the chain history so far."""
        ...

    def learn(self, j: int, log_alpha: float) -> Proposer:
        """The adaptation after iteration j's decision on a proposal of this proposer's own move."""
        ...


@dataclass(frozen=True, slots=True)
class Fixed:
    """A proposer whose move never adapts (the random walks).

    Attributes:
        move: the move.
    """

    move: Move
    adaptation: None = None

    def adapt(self, j: int, history: Callable[[], np.ndarray], rng: np.random.Generator) -> tuple[Fixed, Adapted]:
        return self, NOT_ADAPTED

    def learn(self, j: int, log_alpha: float) -> Fixed:
        return self
