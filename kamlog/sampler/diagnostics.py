"""Chain diagnostics: autocorrelation, integrated autocorrelation time τ and effective sample size N / τ.

:func:`integrated_autocorr_time` and :func:`effective_sample_size` take a series (N,) or a chain (N, d)
(one value per column) and use Geyer's (1992) initial monotone sequence estimator. They raise
:class:`ChainTooShortError` (a ``KamlogError``) rather than return an estimate they cannot trust: fewer
than ``MIN_LENGTH`` samples, a constant series, an autocorrelation that never dies out, or N < tol · τ.
The estimator: docs/method.md.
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
