"""Grasp poses g = (x, y, z, qw, qx, qy, qz): normalisation and uniform random poses.

The chain of the paper (Zech, Xiong, Piater, Sec. IV) lives in R^7; the simulator uses the pose with
the normalised quaternion, sign-fixed to w ≥ 0 (q and −q are the same rotation). A quaternion of
zero length (or any non-finite entry) names no rotation: :func:`normalise_pose` returns None and the
evaluator reports the pose as infeasible with reason ``"invalid_pose"`` and log π = −inf.

:func:`random_poses` draws the random initial history of Kameleon [burn-in, np] and the random start
of RW: positions uniform in the object's reach box, orientations uniform on SO(3) (a normalised
4-D standard normal is uniform on S³), sign-fixed to w ≥ 0.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from kamlog import fixed

if TYPE_CHECKING:
    from kamlog.sim.objects import ObjectModel

QUAT_EPS = 1e-12
"""Quaternions shorter than this are treated as invalid."""


def normalise_pose(x: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Split a 7-vector into a position and a unit quaternion with w ≥ 0.

    Args:
        x: (x, y, z, qw, qx, qy, qz).

    Returns:
        ``(pos, quat)`` as float arrays of shape (3,) and (4,), or None when ``x`` is not a pose
        (wrong length, non-finite entries, or a quaternion of (near) zero length).
    """
    x = np.asarray(x, dtype=float)
    if x.shape != (7,) or not np.isfinite(x).all():
        return None
    quat = x[3:]
    norm = fixed.norm(quat)  # not BLAS: the pose is a recorded value (kamlog.fixed)
    if norm < QUAT_EPS:
        return None
    quat = quat / norm
    if quat[0] < 0:
        quat = -quat
    return x[:3].copy(), quat


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat.tolist()  # Python floats: the same IEEE arithmetic, without numpy scalar overhead
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def random_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` quaternions uniform on SO(3), as (n, 4) with w ≥ 0."""
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q


def random_poses(rng: np.random.Generator, n: int, object_model: ObjectModel) -> np.ndarray:
    """``n`` poses: positions uniform in ``object_model.reach_box``, uniform random orientations.

    Args:
        rng: the generator to draw from.
        n: number of poses.
        object_model: supplies ``reach_box = (low, high)``, the bounding box grown by the hand's reach.

    Returns:
        (n, 7) array of (x, y, z, qw, qx, qy, qz) with unit quaternions, w ≥ 0.
    """
    low, high = (np.asarray(b, dtype=float) for b in object_model.reach_box)
    positions = rng.uniform(low, high, size=(n, 3))
    return np.concatenate([positions, random_quaternions(rng, n)], axis=1)


def random_walk_poses(
    rng: np.random.Generator,
    n: int,
    object_model: ObjectModel,
    *,
    position_variance: float = 0.01,
    kappa: float = 5.0,
) -> np.ndarray:
    """A "randomly generated chain" of ``n`` poses: a random walk with the RW sampler's steps.

    It starts at a uniform pose in the reach box (:func:`random_poses`) and takes the RW MCMC
    sampler's steps (Gaussian position step Σ = ``position_variance``·I₃, von Mises–Fisher orientation
    step of concentration ``kappa``), every step accepted; positions are reflected at the reach box
    so that the chain stays where the target has support.
    """
    from kamlog.sampler.rw import PoseRandomWalk

    low, high = (np.asarray(b, dtype=float) for b in object_model.reach_box)
    walk = PoseRandomWalk(position_variance=position_variance, kappa=kappa)
    out = np.empty((n, 7))
    x = random_poses(rng, 1, object_model)[0]
    for i in range(n):
        out[i] = x
        x = walk.propose(x, rng)[0]
        span = high - low
        # reflect into [low, high]: fold the offset with period 2·span
        t = np.mod(x[:3] - low, 2 * span)
        x[:3] = low + np.where(t > span, 2 * span - t, t)
    return out
