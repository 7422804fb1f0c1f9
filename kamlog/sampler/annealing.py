"""Simulated annealing for the MH samplers: the temperature schedule and the two acceptance rules.

:func:`temperature` gives T_j = max(T_N, T_0 (T_N / T_0)^(j / N)) (paper Sec. IV-B, Eq. 3);
:func:`log_accept_ratio` gives log α ≤ 0 under ``"tempered"`` (the target tempered, the default) or
``"paper"`` (the whole MH ratio raised to T). In log space: a proposal at log π = −inf is never
accepted, a current state at −inf accepts any finite proposal, and no case yields NaN. Bad iterations,
temperatures or rule names raise :class:`~kamlog.errors.KamlogError`; a NaN log density raises
``ValueError``. The rules and why both are kept: docs/method.md.
"""

from __future__ import annotations

import math

from kamlog.errors import KamlogError

ANNEALING_RULES = ("tempered", "paper")


def temperature(j: int, iterations: int, t0: float, tn: float) -> float:
    """The annealing temperature T_j = max(T_N, T_0 · (T_N/T_0)^(j/N)).

    Args:
        j: the iteration index (0-based; j = N gives T_N).
        iterations: N, the number of iterations of the run.
        t0: T_0 > 0, the initial temperature.
        tn: T_N > 0, the final temperature.

    Returns:
        T_j. With t0 = tn the schedule is constant (no annealing).
    """
    if iterations <= 0:
        raise KamlogError(f"iterations must be positive (got {iterations})")
    if not (t0 > 0 and tn > 0 and math.isfinite(t0) and math.isfinite(tn)):
        raise KamlogError(f"temperatures must be positive and finite (got t0={t0}, tn={tn})")
    return max(tn, t0 * (tn / t0) ** (j / iterations))


def log_accept_ratio(
    log_pi_new: float,
    log_pi_old: float,
    log_q_backward: float,
    log_q_forward: float,
    temperature: float,
    rule: str = "tempered",
) -> float:
    """The capped log MH acceptance probability log α ≤ 0.

    Args:
        log_pi_new: log π(x*) of the proposal (−inf allowed).
        log_pi_old: log π(x) of the current state (−inf allowed).
        log_q_backward: log q(x | x*), the density of proposing the current state from the proposal.
        log_q_forward: log q(x* | x), the density of the proposal that was drawn.
        temperature: T > 0.
        rule: ``"tempered"`` or ``"paper"`` (see the module docstring).

    Returns:
        log α in [−inf, 0].
    """
    if rule not in ANNEALING_RULES:
        raise KamlogError(f"annealing must be 'tempered' or 'paper' (got {rule!r})")
    if math.isnan(log_pi_new) or math.isnan(log_pi_old):
        raise ValueError(f"log density is NaN (log π(x*)={log_pi_new}, log π(x)={log_pi_old})")
    if log_pi_new == -math.inf:
        return -math.inf
    if log_pi_old == -math.inf:
        return 0.0
    log_q_ratio = log_q_backward - log_q_forward
    if math.isnan(log_q_ratio):  # both log q infinite: the proposal cannot be reversed
        return -math.inf
    delta = log_pi_new - log_pi_old
    if rule == "tempered":
        log_ratio = delta / temperature + log_q_ratio
    else:
        log_ratio = temperature * (delta + log_q_ratio)
    return min(0.0, log_ratio)
