"""The MCMC Kameleon proposal (Sejdinovic et al. 2014; paper Sec. III): q_z(· | y) = N(y, γ²I + ν² M H Mᵀ).

:func:`build_proposal` gives the Gaussian proposal at state y for a subsample z (n × d) of the history,
kernel width σ, γ and ν², built in O(n d²), with its log density from a Cholesky factor (a diagonal
jitter, recorded, when the covariance is numerically not positive definite; ``FloatingPointError``
when none helps or it is not finite). :class:`KameleonMove` returns log q both ways with the same z;
:class:`AdaptiveKameleon` redraws z during burn-in, learns ν² (:func:`update_nu2`) and freezes both
at the end of burn-in. :func:`median_heuristic` sets σ and raises :class:`~kamlog.errors.KamlogError`
on a history of < 2 states or of median pairwise distance 0. The formulas and the scale of ν: docs/method.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from kamlog import fixed
from kamlog.errors import KamlogError
from kamlog.sampler.moves import NOT_ADAPTED, Adapted

_LOG_2PI = math.log(2.0 * math.pi)
TARGET_ACCEPTANCE = 0.234
"""The acceptance rate ν² is learned towards (Roberts, Gelman and Gilks 1997)."""


class GaussianProposal(NamedTuple):
    """N(mean, LLᵀ): the Kameleon proposal at one point (one or two built per step).

    Attributes:
        mean: the point y the proposal is centred on, shape (d,).
        chol: the lower Cholesky factor L of the covariance, shape (d, d).
        log_norm: −Σ log L_ii − (d/2) log 2π, the log density at the mean.
        jitter: the diagonal jitter that was added to make the covariance factorisable (0 if none).
    """

    mean: np.ndarray
    chol: np.ndarray
    log_norm: float
    jitter: float = 0.0

    def sample(self, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        """Draw x ~ N(mean, LLᵀ).

        Returns:
            (x, log q(x | mean)); the density uses x − mean = Lε, so no triangular solve is needed.
        """
        eps = rng.standard_normal(self.mean.shape).tolist()
        x = self.mean + np.array(fixed.lower_matvec(self.chol.tolist(), eps))
        return x, self.log_norm - 0.5 * math.fsum(e * e for e in eps)

    def log_pdf(self, x: np.ndarray) -> float:
        """log N(x; mean, LLᵀ) via one triangular solve."""
        w = fixed.solve_lower(self.chol.tolist(), (x - self.mean).tolist())
        return self.log_norm - 0.5 * math.fsum(e * e for e in w)


def proposal_covariance(y: np.ndarray, z: np.ndarray, kernel_width: float, gamma: float, nu2: float) -> np.ndarray:
    """R = γ²I + ν² M_cᵀM_c in O(n d²) (M_c: the column-centred n × d gradient matrix).

    Args:
        y: the point the proposal is centred on, shape (d,).
        z: the subsample, shape (n, d); n = 0 is allowed (R = γ²I).
        kernel_width: σ of the Gaussian kernel.
        gamma: γ, the isotropic exploration (the covariance carries γ²).
        nu2: ν².
    """
    d = y.shape[0]
    if z.shape[0] == 0:
        return np.eye(d) * gamma**2
    # Fixed-order arithmetic throughout (kamlog.fixed): no BLAS, so one result on every machine.
    inv_s2 = 1.0 / (kernel_width * kernel_width)
    diff = z - y
    k = fixed.sum_columns(diff * diff)
    k *= -0.5 * inv_s2
    k = fixed.exp(k)  # k_i = k(y, z_i)
    diff *= k[:, None]  # rows k(y, z_i)(z_i − y); M = (2/σ²)·this
    diff -= fixed.sum_rows(diff) * (1.0 / z.shape[0])  # column-centred
    cov = fixed.sum_rows(diff[:, :, None] * diff[:, None, :])  # Σ_i m_i m_iᵀ, symmetric bit for bit
    cov *= nu2 * 4.0 * inv_s2 * inv_s2
    cov.flat[:: d + 1] += gamma * gamma
    return cov


def cholesky_with_jitter(cov: np.ndarray, *, max_tries: int = 12) -> tuple[np.ndarray, float]:
    """The lower Cholesky factor of ``cov``, adding diagonal jitter when the factorisation fails.

    The jitter starts at 1e-12 × mean diagonal and grows tenfold per retry (``max_tries`` + 1 tries: up to
    the mean diagonal itself).

    Returns:
        (L, jitter) with LLᵀ = cov + jitter·I.

    Raises:
        FloatingPointError: when ``cov`` is not finite or no jitter up to the mean diagonal helps.
    """
    chol = fixed.cholesky(cov)
    if chol is not None:
        return chol, 0.0
    scale = math.fsum(cov.diagonal().tolist()) / cov.shape[0]
    if not (math.isfinite(scale) and scale > 0 and np.isfinite(cov).all()):
        raise FloatingPointError("Kameleon proposal covariance is not finite/positive")
    jitter = 1e-12 * scale
    d = cov.shape[0]
    for _ in range(max_tries + 1):
        jittered = cov.copy()
        jittered.flat[:: d + 1] += jitter
        chol = fixed.cholesky(jittered)
        if chol is not None:
            return chol, jitter
        jitter *= 10.0
    raise FloatingPointError(f"Kameleon proposal covariance not positive definite even with jitter {jitter / 10:g}")


def build_proposal(y: np.ndarray, z: np.ndarray, kernel_width: float, gamma: float, nu2: float) -> GaussianProposal:
    """The Kameleon proposal q_z(· | y) = N(y, γ²I + ν² M H Mᵀ), factorised."""
    cov = proposal_covariance(y, z, kernel_width, gamma, nu2)
    chol, jitter = cholesky_with_jitter(cov)
    log_norm = -math.fsum(map(math.log, chol.diagonal().tolist())) - 0.5 * y.shape[0] * _LOG_2PI
    if not math.isfinite(log_norm):
        raise FloatingPointError(f"Kameleon proposal at {y.tolist()} has a degenerate covariance")
    return GaussianProposal(mean=y, chol=chol, log_norm=log_norm, jitter=jitter)


MEDIAN_STATES = ("distinct", "all")
"""Which states of the initial history the median heuristic takes: every row, or each distinct state once."""
WAY_OUT = (
    'set kernel_width = <sigma> or median_states = "distinct" in a --config TOML file '
    "(kamlog run also takes --kernel-width and --median-states)"
)
"""How a run whose median heuristic has no width gets one, on every command that runs chains."""


def median_heuristic(
    x: np.ndarray, rng: np.random.Generator, *, max_points: int = 1000, states: str = "distinct"
) -> float:
    """σ = median pairwise Euclidean distance / √2 (so that 2σ² = median²), as the reference code does.

    Args:
        x: states, shape (m, d).
        rng: used only to subsample ``max_points`` rows without replacement when there are more.
        max_points: the largest number of points whose pairwise distances are computed.
        states: each ``"distinct"`` row of x once, or ``"all"`` rows: a chain's history repeats its state
            at every rejection, and the pairs of repeats add distances of 0 that say nothing of the
            spread (a chain held at one state for most of its run has median 0).

    Raises:
        KamlogError: fewer than two states, or the median distance is 0 (more than half the pairs
            coincide), so there is no width to infer; the message names the ways out (:data:`WAY_OUT`).
    """
    x = np.asarray(x, dtype=float)
    if states == "distinct":  # first occurrences, in order: a history without repeats is left as it is
        x = x[np.sort(np.unique(x, axis=0, return_index=True)[1])]
    elif states != "all":
        raise KamlogError(f"median heuristic: states must be one of {', '.join(MEDIAN_STATES)} (got {states!r})")
    if x.shape[0] > max_points:
        x = x[rng.choice(x.shape[0], size=max_points, replace=False)]
    kind = "distinct states" if states == "distinct" else "states"
    if x.shape[0] < 2:
        raise KamlogError(
            f"kernel_width: the median heuristic needs an initial history of at least two {kind} "
            f"(got {x.shape[0]}); {WAY_OUT}"
        )
    median = float(np.median(fixed.pairwise_distances(x)))
    if not median > 0:
        raise KamlogError(
            f"kernel_width: the median pairwise distance of the initial history's {kind} is 0 (mostly repeated "
            f"states); {WAY_OUT}"
        )
    return median / math.sqrt(2.0)


def adaptive_metropolis_nu(kernel_width: float, n_subsample: int, dim: int) -> float:
    """The ν that matches adaptive Metropolis' (2.38²/d)·Σ̂ in the large-σ limit: (2.38/√d)·σ²/(2√n)."""
    return (2.38 / math.sqrt(dim)) * kernel_width**2 / (2.0 * math.sqrt(n_subsample))


def update_nu2(nu2: float, log_alpha: float, j: int) -> float:
    """One Robbins–Monro step of log ν² towards acceptance 0.234: log ν² += (α_j − 0.234)/√(j + 1)."""
    alpha = math.exp(log_alpha) if log_alpha < 0 else 1.0
    return nu2 * math.exp((alpha - TARGET_ACCEPTANCE) / math.sqrt(j + 1.0))


class Adaptation(NamedTuple):
    """Kameleon's adaptation state: updated only during burn-in, then frozen.

    Attributes:
        z_indices: the rows of the chain history (initial history first, then one row per
            iteration) that form the subsample z; None before the first draw.
        z: the subsample states, shape (|z|, d); None before the first draw.
        kernel_width: σ of the Gaussian kernel (given, or the median heuristic on the initial history).
        nu2: ν², the current scale of the kernel term (changes during burn-in when adapt_nu is set).
        frozen: True once burn-in is over (or from the start for a transfer [0, z] run); then z,
            σ and ν² never change again.
    """

    z_indices: np.ndarray | None
    z: np.ndarray | None
    kernel_width: float
    nu2: float
    frozen: bool = False


def draw_subsample(history: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Draw z as min(n, len(history)) rows of ``history`` uniformly without replacement.

    Returns:
        (indices, states); when the history holds at most n rows, z is all of it (indices 0..m−1).
    """
    m = history.shape[0]
    if m <= n:
        indices = np.arange(m)
    else:
        indices = rng.choice(m, size=n, replace=False)
    z = history[indices]
    indices.flags.writeable = False
    z.flags.writeable = False
    return indices, z


class KameleonMove:
    """The Kameleon proposal as a move: q_z(· | y) at whatever y, with z, σ, γ and ν² fixed.

    Both densities use the same z, so log q(x | x*) − log q(x* | x) is the asymmetric MH correction.
    The proposals built in the last ``propose`` are kept (keyed by the identity of the read-only
    point they are centred on): after the freeze the same move serves every step, and the next
    step starts from x (rejected) or x* (accepted), so each step builds one proposal, not two.
    A plain class with slots, not a frozen dataclass, for the cost of ``__init__`` (see ``moves.Mixture``):
    burn-in makes one per step. Treat its fields as read-only.

    Attributes:
        z: the subsample, shape (n, d).
        kernel_width: σ.
        gamma: γ.
        nu2: ν².
    """

    __slots__ = ("_built", "gamma", "kernel_width", "nu2", "z")

    def __init__(self, z: np.ndarray, kernel_width: float, gamma: float, nu2: float) -> None:
        self.z = z
        self.kernel_width = kernel_width
        self.gamma = gamma
        self.nu2 = nu2
        self._built: tuple[tuple[np.ndarray, GaussianProposal], ...] = ()

    def __repr__(self) -> str:
        return f"KameleonMove(|z| = {len(self.z)}, σ = {self.kernel_width}, γ = {self.gamma}, ν² = {self.nu2})"

    def propose(self, x: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float, float]:
        """Draw x* ~ q_z(· | x) (read-only); returns (x*, log q(x* | x), log q(x | x*))."""
        built = self._built  # (x, q(· | x)) and (x*, q(· | x*)) of the last propose
        if built and built[0][0] is x:
            forward = built[0][1]
        elif built and built[1][0] is x:
            forward = built[1][1]
        else:
            forward = build_proposal(x, self.z, self.kernel_width, self.gamma, self.nu2)
        x_new, log_q_forward = forward.sample(rng)
        x_new.flags.writeable = False
        backward = build_proposal(x_new, self.z, self.kernel_width, self.gamma, self.nu2)
        self._built = ((x, forward), (x_new, backward))
        return x_new, log_q_forward, backward.log_pdf(x)


class Schedule(NamedTuple):
    """What an :class:`AdaptiveKameleon` keeps from step to step: γ and the adaptation's settings.

    Attributes:
        gamma: γ.
        burn_in: the number of iterations that adapt.
        n_subsample: n, the size of z.
        adapt_nu: learn ν² during burn-in.
    """

    gamma: float
    burn_in: int
    n_subsample: int
    adapt_nu: bool


class AdaptiveKameleon:
    """Kameleon's move with its burn-in adaptation as explicit steps (a ``moves.Proposer``).

    ``adapt`` (before iteration j's proposal): during burn-in (j < burn_in) redraw z from the
    history; at the first j ≥ burn_in freeze z, σ and ν². ``learn`` (after the decision on a
    Kameleon proposal, burn-in only, with ``adapt_nu``): log ν² += (α_j − 0.234)/√(j + 1). A frozen
    proposer never changes again, so its move (and the proposals that move keeps) serves every step.
    Each step makes new proposers rather than changing one, so a chain's earlier states keep theirs.

    Attributes:
        adaptation: z, σ, ν² and whether they are frozen.
        schedule: γ, burn-in, n and whether ν² is learned.
    """

    __slots__ = ("_move", "_steady", "adaptation", "schedule")

    def __init__(self, adaptation: Adaptation, schedule: Schedule) -> None:
        self.adaptation = adaptation
        self.schedule = schedule
        self._move: KameleonMove | None = None
        # what every step after the freeze reports (made once, at the freeze)
        self._steady = Adapted(adaptation.kernel_width, adaptation.nu2) if adaptation.frozen else NOT_ADAPTED

    def __repr__(self) -> str:
        ad = self.adaptation
        return f"AdaptiveKameleon(σ = {ad.kernel_width}, ν² = {ad.nu2}, frozen = {ad.frozen}, {self.schedule})"

    @classmethod
    def start(
        cls, adaptation: Adaptation, *, gamma: float, burn_in: int, n_subsample: int, adapt_nu: bool
    ) -> AdaptiveKameleon:
        """The proposer before iteration 0."""
        return cls(adaptation, Schedule(gamma, burn_in, n_subsample, adapt_nu))

    @property
    def move(self) -> KameleonMove | None:
        """The Kameleon move with this adaptation's z, σ and ν² (None before z is first drawn); made
        when first asked for, since a proposer made by ``learn`` in burn-in is never proposed from."""
        move = self._move
        if move is None:
            ad = self.adaptation
            if ad.z is None:
                return None
            move = self._move = KameleonMove(ad.z, ad.kernel_width, self.schedule.gamma, ad.nu2)
        return move

    def adapt(
        self, j: int, history: Callable[[], np.ndarray], rng: np.random.Generator
    ) -> tuple[AdaptiveKameleon, Adapted]:
        """Redraw z during burn-in (or when there is none yet), freeze at the first j ≥ burn_in."""
        ad = self.adaptation
        if ad.frozen:
            return self, self._steady
        burn_in = self.schedule.burn_in
        indices = None
        frozen_now = j >= burn_in
        if j < burn_in or ad.z is None:
            indices, z = draw_subsample(history(), self.schedule.n_subsample, rng)
            ad = Adaptation(indices, z, ad.kernel_width, ad.nu2, frozen_now)
        elif frozen_now:
            ad = Adaptation(ad.z_indices, ad.z, ad.kernel_width, ad.nu2, True)
        adapted = Adapted(ad.kernel_width, ad.nu2, indices, frozen_now, ad.z if frozen_now else None)
        return (self if ad is self.adaptation else AdaptiveKameleon(ad, self.schedule)), adapted

    def learn(self, j: int, log_alpha: float) -> AdaptiveKameleon:
        """ν² towards acceptance 0.234 after a Kameleon proposal, during burn-in with ``adapt_nu``."""
        ad = self.adaptation
        if not self.schedule.adapt_nu or ad.frozen:
            return self
        nu2 = update_nu2(ad.nu2, log_alpha, j)
        return AdaptiveKameleon(Adaptation(ad.z_indices, ad.z, ad.kernel_width, nu2, False), self.schedule)
