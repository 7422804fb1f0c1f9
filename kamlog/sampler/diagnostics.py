"""Chain diagnostics: autocorrelation, integrated autocorrelation time and effective sample size.

The integrated autocorrelation time τ = 1 + 2 Σ_{k≥1} ρ_k is estimated with Geyer's (1992) initial
monotone sequence estimator: the sample autocorrelations ρ_k (FFT, biased normalisation) are summed in
pairs Γ_m = ρ_{2m} + ρ_{2m+1}; the sum stops before the first negative Γ_m, and the Γ_m are made
non-increasing (for a reversible chain the true Γ_m are positive and decreasing). τ = −1 + 2 Σ Γ_m
and ESS = N / τ.

Like emcee's ``autocorr.integrated_time``, these functions refuse chains too short to trust: the
estimate is only used when N ≥ tol · τ (tol = 50 by default), when the pair sequence turned negative
before the end of the chain, and when the chain moved at all. Otherwise they raise
:class:`ChainTooShortError`.
"""

from __future__ import annotations

import numpy as np

from kamlog.errors import KamlogError

MIN_LENGTH = 20


class ChainTooShortError(KamlogError):
    """The chain is too short (or too sticky) for a trustworthy autocorrelation estimate."""


def autocorrelation(x: np.ndarray) -> np.ndarray:
    """The normalised sample autocorrelation ρ_0..ρ_{N−1} of a 1-D series (FFT, biased estimator)."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    centred = x - x.mean()
    size = 1 << (2 * n - 1).bit_length()
    spectrum = np.fft.rfft(centred, n=size)
    acov = np.fft.irfft(spectrum * np.conjugate(spectrum), n=size)[:n] / n
    if not acov[0] > 0:
        raise ChainTooShortError("chain: the series is constant (the chain never moved); no autocorrelation")
    return acov / acov[0]


def _tau_1d(x: np.ndarray, tol: float, label: str) -> float:
    n = x.shape[0]
    if n < MIN_LENGTH:
        raise ChainTooShortError(f"chain{label}: {n} samples; at least {MIN_LENGTH} are needed")
    rho = autocorrelation(x)
    pairs = rho[: 2 * (n // 2)].reshape(-1, 2).sum(axis=1)
    negative = np.flatnonzero(pairs < 0)
    if negative.size == 0:
        raise ChainTooShortError(
            f"chain{label}: the autocorrelation never dies out within {n} samples; run the chain longer"
        )
    monotone = np.minimum.accumulate(pairs[: negative[0]])
    tau = float(-1.0 + 2.0 * monotone.sum())
    if n < tol * tau:
        raise ChainTooShortError(
            f"chain{label}: {n} samples < {tol:g} × autocorrelation time {tau:.1f}; run the chain longer"
        )
    return tau


def integrated_autocorr_time(x: np.ndarray, *, tol: float = 50.0) -> float | np.ndarray:
    """τ of a chain (Geyer's initial monotone sequence).

    Args:
        x: a series of shape (N,) or a chain of shape (N, d) (one τ per column).
        tol: refuse when N < tol · τ.

    Returns:
        τ (a float for 1-D input, an array of shape (d,) otherwise).

    Raises:
        ChainTooShortError: the chain is too short or constant (see the module docstring).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        return _tau_1d(x, tol, "")
    if x.ndim != 2:
        raise KamlogError(f"chain: expected shape (N,) or (N, d), got {x.shape}")
    return np.array([_tau_1d(x[:, i], tol, f" (column {i})") for i in range(x.shape[1])])


def effective_sample_size(x: np.ndarray, *, tol: float = 50.0) -> float | np.ndarray:
    """ESS = N / τ of a chain of shape (N,) or (N, d) (per column); raises like :func:`integrated_autocorr_time`."""
    x = np.asarray(x, dtype=float)
    return x.shape[0] / integrated_autocorr_time(x, tol=tol)
