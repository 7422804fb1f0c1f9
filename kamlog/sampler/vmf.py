"""The von Mises–Fisher distribution vMF(μ, κ) on the unit sphere S^{p−1} ⊂ R^p: density and sampling.

:func:`logpdf` and :func:`log_normaliser` give the log density with respect to the surface measure;
:func:`sample` / :func:`sample_many` draw unit vectors by Wood's (1994) rejection sampler from a
unit mean direction μ and κ > 0 with a given ``numpy`` Generator (same generator state, same draws).
The grasp random walk draws its quaternion from vMF(q_t, κ = 5) on S³. The algorithm and why not
scipy's sampler: docs/method.md.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ive

from kamlog import fixed


def log_normaliser(p: int, kappa: float) -> float:
    """log C_p(κ), computed with the exponentially scaled Bessel function (no overflow for large κ)."""
    v = p / 2.0 - 1.0
    log_bessel = math.log(ive(v, kappa)) + kappa  # log I_v(κ)
    return v * math.log(kappa) - (p / 2.0) * math.log(2.0 * math.pi) - log_bessel


def logpdf(x: np.ndarray, mu: np.ndarray, kappa: float) -> np.ndarray | float:
    """log vMF(x; μ, κ) for unit vector(s) x of shape (p,) or (m, p); μ must be a unit vector."""
    mu = np.asarray(mu, dtype=float)
    return log_normaliser(mu.shape[0], kappa) + kappa * (np.asarray(x, dtype=float) @ mu)


def mean_resultant_length(p: int, kappa: float) -> float:
    """A_p(κ) = E[μᵀx] = I_{p/2}(κ) / I_{p/2−1}(κ)."""
    return float(ive(p / 2.0, kappa) / ive(p / 2.0 - 1.0, kappa))


def sample(mu: np.ndarray, kappa: float, rng: np.random.Generator) -> np.ndarray:
    """One draw from vMF(μ, κ) by Wood's (1994) algorithm.

    Args:
        mu: the mean direction, a unit vector of shape (p,), p ≥ 2.
        kappa: the concentration κ > 0.
        rng: the generator to draw from.

    Returns:
        A unit vector of shape (p,).
    """
    p = mu.shape[0]
    pm1 = p - 1.0
    # b = (−2κ + √(4κ² + (p−1)²)) / (p−1), written without the cancellation for large κ.
    b = pm1 / (2.0 * kappa + math.sqrt(4.0 * kappa * kappa + pm1 * pm1))
    x0 = (1.0 - b) / (1.0 + b)
    c = kappa * x0 + pm1 * math.log(1.0 - x0 * x0)
    while True:
        beta = rng.beta(pm1 / 2.0, pm1 / 2.0)
        w = (1.0 - (1.0 + b) * beta) / (1.0 - (1.0 - b) * beta)
        if kappa * w + pm1 * math.log(1.0 - x0 * w) - c >= math.log(rng.random()):
            break
    v = rng.standard_normal(p - 1)
    v *= math.sqrt(max(0.0, 1.0 - w * w)) / fixed.norm(v)
    x = np.empty(p)
    x[0] = w
    x[1:] = v
    # Householder reflection H = I − 2uuᵀ/‖u‖² with u = e₁ − μ maps e₁ to μ.
    u = -mu.astype(float, copy=True)
    u[0] += 1.0
    uu = fixed.dot(u, u)
    if uu > 1e-24:
        x -= (2.0 * fixed.dot(u, x) / uu) * u
    return x


def sample_many(mu: np.ndarray, kappa: float, size: int, rng: np.random.Generator) -> np.ndarray:
    """``size`` independent draws from vMF(μ, κ), shape (size, p) (a loop over :func:`sample`)."""
    return np.stack([sample(mu, kappa, rng) for _ in range(size)])
