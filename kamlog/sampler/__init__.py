"""The samplers of the paper: random-walk MH and MCMC Kameleon, with simulated annealing, on any log density.

:func:`sample` runs a whole chain on a ``log_density(x) -> float`` on R^d or a ``Target`` (``evaluate(x)
-> Evaluation``) from an (m, d) initial history and returns a :class:`SampleResult` (states, log densities,
proposals, acceptance, temperatures, the burn-in); ``init`` / ``step`` / ``make_rngs`` drive it one
iteration at a time. Same seed, same chain. Unknown settings or a malformed history raise
:class:`~kamlog.errors.KamlogError`. Nothing here imports MuJoCo or :mod:`kamlog.sim`. Modules: ``chain``,
``moves``, ``rw``, ``vmf``, ``kameleon``, ``annealing``, ``targets``, ``diagnostics``. Usage and the
algorithms: docs/method.md ("The samplers in detail").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from kamlog.errors import KamlogError
from kamlog.sampler.annealing import log_accept_ratio, temperature
from kamlog.sampler.chain import ChainSettings, History, Info, Rngs, State, as_target, init, make_rngs, step
from kamlog.sampler.diagnostics import effective_sample_size, integrated_autocorr_time
from kamlog.sampler.kameleon import adaptive_metropolis_nu, build_proposal, median_heuristic


@dataclass(frozen=True)
class SampleResult:
    """The outcome of :func:`sample`; row j of every per-iteration array is iteration j.

    Attributes:
        states: the state after each iteration, shape (N, d).
        log_densities: log π of those states, shape (N,).
        accepted: whether iteration j accepted its proposal, shape (N,).
        proposals: x* of each iteration, shape (N, d).
        proposal_log_densities: log π(x*), shape (N,).
        log_q_forward: log q(x* | x), shape (N,).
        log_q_backward: log q(x | x*), shape (N,).
        log_alpha: the capped log acceptance probabilities, shape (N,).
        temperatures: T_j, shape (N,).
        nu2: the ν² used at each iteration (Kameleon), else None.
        acceptance_rate: {"burn_in": rate or None, "sampling": rate or None, "all": rate}.
        method: ``"kameleon"`` or ``"rw"``.
        burn_in: the number of burn-in iterations (states[burn_in:] is the sampling phase).
        kernel_width: σ (Kameleon), else None.
        z: the final (frozen) subsample z, shape (|z|, d) (Kameleon), else None.
        z_indices: its rows in the history (initial history first, then one row per iteration).
        start: the first state, shape (d,); start_log_density: its log π.
        seed_entropy: the entropy of the run's SeedSequence (an int, or the int sequence it was given).
        final_state: the chain's last State (can be stepped further with :func:`step`).
    """

    states: np.ndarray
    log_densities: np.ndarray
    accepted: np.ndarray
    proposals: np.ndarray
    proposal_log_densities: np.ndarray
    log_q_forward: np.ndarray
    log_q_backward: np.ndarray
    log_alpha: np.ndarray
    temperatures: np.ndarray
    nu2: np.ndarray | None
    acceptance_rate: dict[str, float | None]
    method: str
    burn_in: int
    kernel_width: float | None
    z: np.ndarray | None
    z_indices: np.ndarray | None
    start: np.ndarray
    start_log_density: float
    seed_entropy: Any
    final_state: State

    @property
    def sampling_states(self) -> np.ndarray:
        """The states after burn-in, shape (N − burn_in, d)."""
        return self.states[self.burn_in :]


def sample(
    log_density_or_target: Callable[[np.ndarray], float] | Any,
    initial_history: np.ndarray,
    settings: ChainSettings | None = None,
    *,
    seed: int | np.random.SeedSequence | None = None,
    start: np.ndarray | None = None,
    callback: Callable[[Info], None] | None = None,
    **changes: Any,
) -> SampleResult:
    """Run random-walk MH or MCMC Kameleon on any log density on R^d.

    Args:
        log_density_or_target: ``log_density(x) -> float`` (−inf allowed) or a Target with
            ``evaluate(x) -> Evaluation``.
        initial_history: the initial chain history, shape (m, d), or one point of shape (d,).
        settings: the chain's :class:`ChainSettings` (default ``ChainSettings()``: Kameleon, no
            burn-in, no annealing).
        seed: an int, a SeedSequence or None (fresh entropy, see ``seed_entropy``).
        start: the first state (default: the last row of ``initial_history``).
        callback: called with every iteration's :class:`Info`.
        **changes: :class:`ChainSettings` fields to set on ``settings``, e.g. ``method="rw"``,
            ``iterations=5000``, ``burn_in=1000``, ``adapt_nu=True``. Kameleon's ``gamma`` defaults to
            Table I's 1e-4, which suits the grasp space; for other targets pick γ at ~0.1–0.2 of the
            target's scale. Its ``nu`` defaults to Table I's 2.38/√6, badly scaled for a Gaussian
            kernel (see ``adaptive_metropolis_nu``): set ``adapt_nu`` or rescale it.

    Returns:
        A :class:`SampleResult`.

    Raises:
        KamlogError: on bad input (named in the message).
    """
    known = {f.name for f in dataclasses.fields(ChainSettings)}
    unknown = sorted(set(changes) - known)
    if unknown:
        raise KamlogError(f"sample: unknown setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    settings = dataclasses.replace(settings or ChainSettings(), **changes)
    seed_sequence = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    rngs = make_rngs(seed_sequence)
    history = np.asarray(initial_history, dtype=float)
    if history.ndim not in (1, 2):
        raise KamlogError(
            f"initial_history: expected an (m, d) array or one point of shape (d,), got shape {history.shape}"
        )
    target = as_target(log_density_or_target, history.shape[-1])
    state = init(target, history, settings, rngs, start=start)
    start_x, start_log_density = state.position, state.log_density

    n, d, burn_in = settings.iterations, state.position.shape[0], settings.burn_in
    states = np.empty((n, d))
    proposals = np.empty((n, d))
    log_densities = np.empty(n)
    proposal_log_densities = np.empty(n)
    log_q_forward = np.empty(n)
    log_q_backward = np.empty(n)
    log_alpha = np.empty(n)
    temperatures = np.empty(n)
    accepted = np.empty(n, dtype=bool)
    nu2 = np.empty(n) if settings.method == "kameleon" else None
    for j in range(n):
        state, info = step(state, target, rngs)
        states[j] = info.position
        proposals[j] = info.proposed
        log_densities[j] = info.log_density
        proposal_log_densities[j] = info.evaluation.log_density
        log_q_forward[j] = info.log_q_forward
        log_q_backward[j] = info.log_q_backward
        log_alpha[j] = info.log_alpha
        temperatures[j] = info.temperature
        accepted[j] = info.accepted
        if nu2 is not None:
            nu2[j] = info.nu2
        if callback is not None:
            callback(info)

    def rate(flags: np.ndarray) -> float | None:
        return float(flags.mean()) if flags.size else None

    ad = state.adaptation
    return SampleResult(
        states=states,
        log_densities=log_densities,
        accepted=accepted,
        proposals=proposals,
        proposal_log_densities=proposal_log_densities,
        log_q_forward=log_q_forward,
        log_q_backward=log_q_backward,
        log_alpha=log_alpha,
        temperatures=temperatures,
        nu2=nu2,
        acceptance_rate={
            "burn_in": rate(accepted[:burn_in]),
            "sampling": rate(accepted[burn_in:]),
            "all": rate(accepted),
        },
        method=settings.method,
        burn_in=burn_in,
        kernel_width=ad.kernel_width if ad is not None else None,
        z=ad.z if ad is not None else None,
        z_indices=ad.z_indices if ad is not None else None,
        start=start_x,
        start_log_density=start_log_density,
        seed_entropy=seed_sequence.entropy,
        final_state=state,
    )


__all__ = [
    "ChainSettings",
    "History",
    "Info",
    "Rngs",
    "SampleResult",
    "State",
    "adaptive_metropolis_nu",
    "build_proposal",
    "effective_sample_size",
    "init",
    "integrated_autocorr_time",
    "log_accept_ratio",
    "make_rngs",
    "median_heuristic",
    "sample",
    "step",
    "temperature",
]
