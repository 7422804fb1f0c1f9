"""Analytic targets on R^d implementing the ``Target`` protocol (``kamlog.evaluation``), with known moments.

:class:`GaussianTarget` (N(μ, Σ); :func:`default_gaussian` the fixed 2-D and 7-D cases) and
:class:`BananaTarget` (Haario et al.'s twisted Gaussian) give ``log_density``, ``evaluate``, exact
``sample`` draws, ``mean`` and ``variance``, for the samplers, the recorder and ``kamlog run --target``
without the simulator. :func:`analytic_target` picks one by name; bad shapes, a non-symmetric or
non-positive-definite Σ, bad banana parameters or an unknown name raise
:class:`~kamlog.errors.KamlogError`. The banana's formula and moments: docs/method.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kamlog import fixed
from kamlog.errors import KamlogError
from kamlog.evaluation import Evaluation

_LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class GaussianTarget:
    """The multivariate normal N(mean, covariance).

    Attributes:
        mean: μ, shape (d,).
        covariance: Σ, shape (d, d), symmetric positive definite.
        dim: d.
    """

    mean: np.ndarray
    covariance: np.ndarray
    dim: int = field(init=False)
    _chol: np.ndarray = field(init=False, repr=False, compare=False)
    _rows: list[list[float]] = field(init=False, repr=False, compare=False)
    _log_norm: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        mean = np.array(self.mean, dtype=float)
        cov = np.array(self.covariance, dtype=float)
        if mean.ndim != 1 or cov.shape != (mean.shape[0], mean.shape[0]):
            raise KamlogError(f"gaussian target: mean {mean.shape} and covariance {cov.shape} shapes do not match")
        if not np.allclose(cov, cov.T):
            raise KamlogError("gaussian target: covariance is not symmetric")
        chol = fixed.cholesky(cov)  # fixed-order arithmetic, as every log density a chain sees
        if chol is None:
            raise KamlogError("gaussian target: covariance is not positive definite")
        for name, value in (("mean", mean), ("covariance", cov), ("_chol", chol)):
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        object.__setattr__(self, "dim", mean.shape[0])
        object.__setattr__(self, "_rows", chol.tolist())
        log_norm = -math.fsum(map(math.log, chol.diagonal().tolist())) - 0.5 * self.dim * _LOG_2PI
        object.__setattr__(self, "_log_norm", log_norm)

    def log_density(self, x: np.ndarray) -> float:
        """log N(x; μ, Σ) including the normalising constant."""
        w = fixed.solve_lower(self._rows, (np.asarray(x, dtype=float) - self.mean).tolist())
        return self._log_norm - 0.5 * math.fsum(e * e for e in w)

    def evaluate(self, x: np.ndarray) -> Evaluation:
        return Evaluation(log_density=self.log_density(x))

    def sample(self, size: int, rng: np.random.Generator) -> np.ndarray:
        """``size`` exact independent draws, shape (size, d)."""
        return self.mean + rng.standard_normal((size, self.dim)) @ self._chol.T

    @property
    def variance(self) -> np.ndarray:
        """The marginal variances diag(Σ)."""
        return np.diagonal(self.covariance).copy()


def default_gaussian(dim: int = 2) -> GaussianTarget:
    """The fixed correlated Gaussians of the tests and ``kamlog run --target gaussian``.

    * d = 2: μ = (0.5, −1), standard deviations (1, 2), correlation 0.9.
    * other d: μ_i = linspace(−1, 1), standard deviations linspace(0.5, 1.5), AR(1) correlation
      ρ^|i−j| with ρ = 0.6 (condition number ≈ 25 for d = 7).
    """
    if dim < 1:
        raise KamlogError(f"gaussian target: dim must be ≥ 1 (got {dim})")
    if dim == 2:
        std = np.array([1.0, 2.0])
        corr = np.array([[1.0, 0.9], [0.9, 1.0]])
        mean = np.array([0.5, -1.0])
    else:
        std = np.linspace(0.5, 1.5, dim) if dim > 1 else np.ones(1)
        idx = np.arange(dim)
        corr = 0.6 ** np.abs(idx[:, None] - idx[None, :])
        mean = np.linspace(-1.0, 1.0, dim) if dim > 1 else np.zeros(1)
    return GaussianTarget(mean=mean, covariance=corr * np.outer(std, std))


@dataclass(frozen=True)
class BananaTarget:
    """Haario's twisted Gaussian ("banana") on R^d, d ≥ 2.

    Attributes:
        dim: d ≥ 2.
        bananicity: b, the twist (0.1 = strongly twisted; 0.03 in some of Sejdinovic et al.'s runs).
        v: V, the variance of the first coordinate before twisting (100 in the reference).
    """

    dim: int = 2
    bananicity: float = 0.1
    v: float = 100.0

    def __post_init__(self) -> None:
        if self.dim < 2:
            raise KamlogError(f"banana target: dim must be ≥ 2 (got {self.dim})")
        if not (self.v > 0 and math.isfinite(self.bananicity)):
            raise KamlogError(f"banana target: need V > 0 and a finite b (got V={self.v}, b={self.bananicity})")

    def log_density(self, x: np.ndarray) -> float:
        x = np.asarray(x, dtype=float)
        u1 = x[0]
        u2 = x[1] - self.bananicity * (u1 * u1 - self.v)
        rest = x[2:]
        quad = u1 * u1 / self.v + u2 * u2 + fixed.dot(rest, rest)
        return -0.5 * quad - 0.5 * math.log(self.v) - 0.5 * self.dim * _LOG_2PI

    def evaluate(self, x: np.ndarray) -> Evaluation:
        return Evaluation(log_density=self.log_density(x))

    def sample(self, size: int, rng: np.random.Generator) -> np.ndarray:
        """``size`` exact independent draws through φ, shape (size, d)."""
        x = rng.standard_normal((size, self.dim))
        x[:, 0] *= math.sqrt(self.v)
        x[:, 1] += self.bananicity * (x[:, 0] ** 2 - self.v)
        return x

    @property
    def mean(self) -> np.ndarray:
        return np.zeros(self.dim)

    @property
    def variance(self) -> np.ndarray:
        var = np.ones(self.dim)
        var[0] = self.v
        var[1] = 1.0 + 2.0 * self.bananicity**2 * self.v**2
        return var


ANALYTIC_TARGETS = ("gaussian", "banana")


def analytic_target(name: str, dim: int = 2) -> GaussianTarget | BananaTarget:
    """The built-in target called ``name`` (``"gaussian"``: :func:`default_gaussian`; ``"banana"``:
    :class:`BananaTarget` with b = 0.1, V = 100) in ``dim`` dimensions."""
    if name == "gaussian":
        return default_gaussian(dim)
    if name == "banana":
        return BananaTarget(dim=dim)
    raise KamlogError(f"target: unknown analytic target {name!r}; choose one of {', '.join(ANALYTIC_TARGETS)}")
