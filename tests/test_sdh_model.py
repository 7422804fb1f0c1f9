"""The SDH model (kamlog/sim/assets/sdh.xml): it compiles, steps without warnings, matches the URDF's
forward kinematics, keeps the knuckle coupling, and never collides with itself."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kamlog.sim.grasp import PRESHAPES
from kamlog.sim.objects import load_object
from kamlog.sim.scene import ACTUATORS, FINGERS, HINGES, SDH_XML, build_scene

HALF_PI = math.pi / 2

# The URDF chain of the SDH (ipa320 schunk_description sdh.urdf.xacro), computed here in
# numpy independently of the MJCF: (parent, child, origin xyz, rpy yaw, axis or None for fixed).
URDF_JOINTS = [
    ("palm", "finger_11", (0.01905, 0.033, 0.0745), math.pi, (0, 0, 1), "knuckle"),
    ("finger_11", "finger_12", (0, 0, 0.0165), 0.0, (0, 1, 0), "finger_12"),
    ("finger_12", "finger_13", (0, 0, 0.0865), 0.0, (0, 1, 0), "finger_13"),
    ("palm", "finger_21", (0.01905, -0.033, 0.0745), math.pi, (0, 0, -1), "finger_21"),
    ("finger_21", "finger_22", (0, 0, 0.0165), 0.0, (0, 1, 0), "finger_22"),
    ("finger_22", "finger_23", (0, 0, 0.0865), 0.0, (0, 1, 0), "finger_23"),
    ("palm", "thumb_1", (-0.03811, 0, 0.0745), 0.0, None, None),
    ("thumb_1", "thumb_2", (0, 0, 0.0165), 0.0, (0, 1, 0), "thumb_2"),
    ("thumb_2", "thumb_3", (0, 0, 0.0865), 0.0, (0, 1, 0), "thumb_3"),
]
URDF_FRAMES = {"grasp_frame": ("palm", (0, 0, 0.15)), "tip_frame": ("palm", (0, 0, 0.22))}
# The distal links end 0.0685 m out along their z axis (the finger_tip mesh extent in sdh.md).
TIP_SITES = {"thumb_tip": "thumb_3", "finger_1_tip": "finger_13", "finger_2_tip": "finger_23"}


def urdf_fk(angles: dict[str, float], palm_pos: np.ndarray, palm_rot: np.ndarray) -> dict[str, tuple]:
    """World (position, rotation matrix) of every URDF link for joint ``angles``."""
    frames = {"palm": (palm_pos, palm_rot)}
    for parent, child, xyz, yaw, axis, joint in URDF_JOINTS:
        p, r = frames[parent]
        local = Rotation.from_euler("z", yaw).as_matrix()
        if axis is not None:
            local = local @ Rotation.from_rotvec(np.asarray(axis, float) * angles[joint]).as_matrix()
        frames[child] = (p + r @ np.asarray(xyz, float), r @ local)
    return frames


@pytest.fixture(scope="module")
def hand():
    model = mujoco.MjModel.from_xml_path(str(SDH_XML))
    return model, mujoco.MjData(model)


def set_joints(model, data, angles: dict[str, float]) -> None:
    for name, value in angles.items():
        data.joint(name).qpos = value


def test_model_has_seven_actuated_dof_and_named_parts(hand):
    model, _ = hand
    assert model.nu == 7 and model.njnt == 8 and model.neq == 1
    assert [model.actuator(i).name for i in range(model.nu)] == list(ACTUATORS)
    assert sorted(model.joint(i).name for i in range(model.njnt)) == sorted(HINGES)
    for site in ("grasp_frame", "tip_frame", *TIP_SITES):
        assert model.site(site).id >= 0
    pads = [model.geom(f"{f}_pad").id for f in FINGERS]
    assert len(set(pads)) == 3
    knuckle = model.joint("knuckle")
    assert np.allclose(model.jnt_range[knuckle.id], [0, HALF_PI])
    for name in HINGES[2:]:
        assert np.allclose(model.jnt_range[model.joint(name).id], [-HALF_PI, HALF_PI])
    assert model.body("palm").mocapid[0] >= 0


def test_forward_kinematics_match_the_urdf(hand):
    model, data = hand
    rng = np.random.default_rng(7)
    configs = [dict.fromkeys(HINGES, 0.0), {**dict.fromkeys(HINGES, HALF_PI)}]
    for _ in range(6):
        k = rng.uniform(0, HALF_PI)
        config = {name: rng.uniform(-HALF_PI, HALF_PI) for name in HINGES}
        config["knuckle"] = config["finger_21"] = k
        configs.append(config)
    for config in configs:
        palm_pos = rng.uniform(-0.3, 0.3, 3)
        palm_quat = Rotation.random(random_state=int(rng.integers(1 << 30))).as_quat(scalar_first=True)
        mujoco.mj_resetData(model, data)
        data.mocap_pos[0], data.mocap_quat[0] = palm_pos, palm_quat
        set_joints(model, data, config)
        mujoco.mj_kinematics(model, data)
        frames = urdf_fk(config, palm_pos, Rotation.from_quat(palm_quat, scalar_first=True).as_matrix())
        for body, (p, r) in frames.items():
            assert np.linalg.norm(data.body(body).xpos - p) < 1e-3, body
            assert np.allclose(data.body(body).xmat.reshape(3, 3), r, atol=1e-6), body
        for site, (parent, xyz) in URDF_FRAMES.items():
            p, r = frames[parent]
            assert np.linalg.norm(data.site(site).xpos - (p + r @ np.asarray(xyz))) < 1e-3, site
        for site, parent in TIP_SITES.items():
            p, r = frames[parent]
            assert np.linalg.norm(data.site(site).xpos - (p + r @ np.array([0, 0, 0.0685]))) < 1e-3, site


def test_open_fingertips_sit_where_the_urdf_puts_them(hand):
    model, data = hand
    mujoco.mj_resetData(model, data)
    mujoco.mj_kinematics(model, data)
    # The SDH URDF: finger bases on a 38.1 mm circle, proximal joints at z = 0.091, open tips at 0.246
    for site in TIP_SITES:
        assert data.site(site).xpos[2] == pytest.approx(0.246, abs=1e-3)
        assert np.hypot(*data.site(site).xpos[:2]) == pytest.approx(0.0381, abs=1e-3)
    assert data.body("finger_12").xpos[2] == pytest.approx(0.091, abs=1e-4)


@pytest.mark.parametrize("target", [0.3, 1.0, HALF_PI - 0.05])
def test_knuckle_coupling_holds_after_stepping(hand, target):
    model, data = hand
    mujoco.mj_resetData(model, data)
    data.actuator("knuckle").ctrl = target
    data.ctrl[1:] = 0.4
    mujoco.mj_step(model, data, nstep=250)
    knuckle, coupled = data.joint("knuckle").qpos[0], data.joint("finger_21").qpos[0]
    assert abs(coupled - knuckle) < 1e-3
    assert knuckle == pytest.approx(target, abs=0.02)
    assert not data.warning.number.any()


def test_steps_with_deterministic_noise_without_warnings():
    """Menagerie's model test: random targets within the control ranges, on the hand and on a scene."""
    scene = build_scene(load_object("plate"))
    for model in (mujoco.MjModel.from_xml_path(str(SDH_XML)), scene.model):
        data = mujoco.MjData(model)
        rng = np.random.default_rng(0)
        low, high = model.actuator_ctrlrange.T
        if model.nmocap:
            data.mocap_pos[0] = (0.0, 0.0, 0.3)  # above the plate
        for _ in range(40):
            data.ctrl[:] = rng.uniform(low, high)
            mujoco.mj_step(model, data, nstep=10)
        assert not data.warning.number.any()
        assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()


def test_hand_never_collides_with_itself(hand):
    model, data = hand
    mujoco.mj_resetData(model, data)
    # centric, fully curled: fingertips pass through each other near the palm axis
    set_joints(model, data, {"knuckle": math.pi / 3, "finger_21": math.pi / 3, **dict.fromkeys(HINGES[2:], 1.2)})
    mujoco.mj_forward(model, data)
    assert data.ncon == 0


def test_preshapes_use_the_documented_knuckle_angles():
    assert PRESHAPES["centric"].knuckle == pytest.approx(math.pi / 3)
    assert PRESHAPES["parallel"].knuckle == 0.0
    assert PRESHAPES["cylindrical"].knuckle == 0.0
    for preshape in PRESHAPES.values():
        for angle in (*preshape.open, *preshape.closed):
            assert -HALF_PI <= angle <= HALF_PI


def test_fingers_are_force_limited(hand):
    model, _ = hand
    limits = {model.actuator(i).name: model.actuator_forcerange[i] for i in range(model.nu)}
    for name in ("finger_12", "finger_22", "thumb_2"):
        assert np.allclose(limits[name], [-2.1, 2.1])
    for name in ("finger_13", "finger_23", "thumb_3"):
        assert np.allclose(limits[name], [-1.4, 1.4])
    assert all(model.actuator_forcelimited[model.actuator(n).id] for n in ACTUATORS)
