"""The SDH hand as drawn: finger polylines by MuJoCo forward kinematics on ``kamlog/sim/assets/sdh.xml``
at an evaluation's final joint angles, and palm transforms from grasp poses.
"""

from __future__ import annotations

import math

import numpy as np


class HandModel:
    """Forward kinematics of the SDH (``sdh.xml``) for drawing: finger polylines in the palm frame.

    Attributes:
        palm_half_sizes, palm_centre: the palm box (palm frame, m).
        grasp_offset: distance of the grasp frame from the palm base along the palm z axis (m).
        fingers: the finger names, in the order of :meth:`finger_points`.
        open_angles: the 8 hinge angles drawn for an evaluation without joint angles.
    """

    _CHAINS = (
        ("thumb", ("thumb_1", "thumb_2", "thumb_3"), "thumb_tip"),
        ("finger_1", ("finger_11", "finger_12", "finger_13"), "finger_1_tip"),
        ("finger_2", ("finger_21", "finger_22", "finger_23"), "finger_2_tip"),
    )

    def __init__(self, preshape: str = "centric") -> None:
        import mujoco

        from kamlog.sim.scene import GRASP_FRAME_OFFSET, HINGES, hand_spec

        self._mujoco = mujoco
        self.model = hand_spec().compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._hinge_qpos = np.array([m.jnt_qposadr[m.joint(name).id] for name in HINGES])
        self._bodies = [[m.body(b).id for b in bodies] for _, bodies, _ in self._CHAINS]
        self._sites = [m.site(site).id for _, _, site in self._CHAINS]
        palm = m.geom("palm")
        self.palm_half_sizes = np.array(palm.size[:3], float)
        self.palm_centre = np.array(palm.pos, float)
        self.grasp_offset = float(GRASP_FRAME_OFFSET)
        self.fingers = tuple(name for name, _, _ in self._CHAINS)
        self.open_angles = self._open(preshape, HINGES)
        self._cache: dict[bytes, np.ndarray] = {}

    @staticmethod
    def _open(preshape: str, hinges: tuple[str, ...]) -> np.ndarray:
        try:
            from kamlog.sim.grasp import PRESHAPES

            shape = PRESHAPES[preshape]
            knuckle, (proximal, distal) = shape.knuckle, shape.open
        except (ImportError, KeyError):  # the grasp module is optional for drawing: straight fingers
            knuckle, proximal, distal = math.pi / 3, 0.0, 0.0
        values = {"knuckle": knuckle, "finger_21": knuckle}
        return np.array([values.get(h, proximal if h.endswith(("12", "22", "_2")) else distal) for h in hinges])

    def finger_points(self, angles: np.ndarray) -> np.ndarray:
        """Finger polylines for each row of ``angles`` (n, 8): (n, 3 fingers, 4 points, 3) in the palm frame.

        Knuckle → proximal joint → distal joint → tip; each distinct row is computed once (``mj_kinematics``)
        and remembered, so the open preshape of unsimulated evaluations costs nothing after the first.
        """
        angles = np.ascontiguousarray(angles, float).reshape(-1, 8)
        out = np.empty((len(angles), 3, 4, 3))
        m, d, mj = self.model, self.data, self._mujoco
        for i, row in enumerate(angles):
            key = row.tobytes()
            table = self._cache.get(key)
            if table is None:
                table = np.empty((3, 4, 3))
                d.qpos[self._hinge_qpos] = row
                mj.mj_kinematics(m, d)
                for f, bodies in enumerate(self._bodies):
                    table[f, :3] = d.xpos[bodies]
                    table[f, 3] = d.site_xpos[self._sites[f]]
                if len(self._cache) < 100_000:
                    self._cache[key] = table
            out[i] = table
        return out


def palm_transforms(poses: np.ndarray, grasp_offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Palm translations and xyzw quaternions of grasp-frame poses (n, 7: x, y, z, qw, qx, qy, qz)."""
    quat = poses[:, 3:7] / np.linalg.norm(poses[:, 3:7], axis=1, keepdims=True)
    w, x, y, z = quat.T
    # The palm z axis (third column of the rotation matrix); the grasp frame is offset along it.
    axis = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)
    return poses[:, :3] - grasp_offset * axis, np.stack([x, y, z, w], axis=1)
