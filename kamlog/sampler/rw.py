"""Random-walk Metropolis–Hastings proposals (paper Sec. IV-C), each a :class:`kamlog.sampler.moves.Move`.

:class:`PoseRandomWalk` (the paper's grasp walk on (x, y, z, qw, qx, qy, qz): N(position, v·I₃) and
vMF(q̂, κ) on S³), :class:`GaussianRandomWalk` (x + s·ε on R^d) and :class:`DiagonalGaussianWalk`
(x + s ⊙ ε, the local move). All are symmetric: ``propose`` returns x* and log q(x*|x) = log q(x|x*).
Non-positive scales, or a pose that is not 7-D or has a zero quaternion, raise
:class:`~kamlog.errors.KamlogError`. The densities and their reference measure: docs/method.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kamlog import fixed
from kamlog.errors import KamlogError
from kamlog.sampler import vmf

_LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class GaussianRandomWalk:
    """x* = x + scale·ε with ε ~ N(0, I_d).

    Attributes:
        scale: the standard deviation s of each coordinate's step (> 0).
    """

    scale: float

    def __post_init__(self) -> None:
        if not (self.scale > 0 and math.isfinite(self.scale)):
            raise KamlogError(f"rw_scale must be a positive number (got {self.scale})")

    def propose(self, x: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float, float]:
        """Draw x* given x.

        Returns:
            (x*, log q(x*|x), log q(x|x*)); the two densities are equal.
        """
        d: int = x.shape[0]
        eps = rng.standard_normal(d)
        x_new = x + self.scale * eps
        log_q = -0.5 * fixed.dot(eps, eps) - d * math.log(self.scale) - 0.5 * d * _LOG_2PI
        return x_new, log_q, log_q


@dataclass(frozen=True)
class DiagonalGaussianWalk:
    """x* = x + scale ⊙ ε with ε ~ N(0, I_d): N(x, diag(scale²)).

    Attributes:
        scale: the standard deviation of each coordinate's step, shape (d,), all > 0.
    """

    scale: np.ndarray
    _sum_log_scale: float = field(init=False, repr=False, compare=False)
    _half_d_log_2pi: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        scale = np.array(self.scale, dtype=float)
        if scale.ndim != 1 or not (np.isfinite(scale).all() and (scale > 0).all()):
            raise KamlogError(f"local move scale must be positive numbers (got {self.scale})")
        scale.flags.writeable = False
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "_sum_log_scale", math.fsum(map(math.log, scale.tolist())))
        object.__setattr__(self, "_half_d_log_2pi", 0.5 * scale.shape[0] * _LOG_2PI)

    def propose(self, x: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float, float]:
        """Draw x* given x (shape (d,)).

        Returns:
            (x*, log q(x*|x), log q(x|x*)); the two densities are equal.
        """
        x_new = x + self.scale * rng.standard_normal(x.shape[0])
        log_q = (
            -0.5 * math.fsum((((x_new - x) / self.scale) ** 2).tolist()) - self._sum_log_scale - self._half_d_log_2pi
        )
        return x_new, log_q, log_q


@dataclass(frozen=True)
class PoseRandomWalk:
    """The grasp-pose random walk on R³ × S³ (state layout x, y, z, qw, qx, qy, qz).

    Attributes:
        position_variance: v, the variance of each position coordinate's step (Σ = v·I₃, m²).
        kappa: the von Mises–Fisher concentration κ of the orientation step.
    """

    position_variance: float = 0.01
    kappa: float = 5.0
    _log_c: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("position_variance", "kappa"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise KamlogError(f"rw_{name} must be a positive number (got {value})")
        object.__setattr__(self, "_log_c", vmf.log_normaliser(4, self.kappa))

    def propose(self, x: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float, float]:
        """Draw g* given g (shape (7,)).

        Returns:
            (g*, log q(g*|g), log q(g|g*)); equal, since q̂ᵀq* is symmetric.
        """
        if x.shape != (7,):
            raise KamlogError(f"pose random walk needs 7-D states (x, y, z, qw, qx, qy, qz), got shape {x.shape}")
        q = x[3:]
        norm = fixed.norm(q)
        if not norm > 0:
            raise KamlogError(f"pose random walk: the current quaternion {q.tolist()} has zero length")
        q_hat = q / norm
        std = math.sqrt(self.position_variance)
        eps = rng.standard_normal(3)
        q_new = vmf.sample(q_hat, self.kappa, rng)
        x_new = np.empty(7)
        x_new[:3] = x[:3] + std * eps
        x_new[3:] = q_new
        log_q = (
            -0.5 * fixed.dot(eps, eps)
            - 1.5 * math.log(2.0 * math.pi * self.position_variance)
            + self._log_c
            + self.kappa * fixed.dot(q_hat, q_new)
        )
        return x_new, log_q, log_q
