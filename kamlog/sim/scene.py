"""The MuJoCo scene of one run: the SDH hand (``assets/sdh.xml``) and one object, compiled once.

:func:`build_scene` takes an ``ObjectModel`` and the friction μ and returns a :class:`Scene`: the
compiled model, its MjData and every name → id lookup the evaluator needs. The object is a free body
(its convex pieces and primitive geoms) whose frame is the world frame at reset, so a grasp pose in
the object frame is the pose of the ``grasp_frame`` site. The physics options are set explicitly;
gravity is 0 in the model (the hold stage applies the object's weight as a force). A hand geom not
named ``<finger>_<link>`` raises ``ValueError``. The options and why: docs/simulation.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from scipy.spatial import ConvexHull

from kamlog import fixed

if TYPE_CHECKING:  # objects.py is another module's job; only its ObjectModel fields are used here
    from kamlog.sim.objects import ObjectModel

SDH_XML = resources.files("kamlog.sim") / "assets" / "sdh.xml"

FINGERS = ("thumb", "finger_1", "finger_2")
"""Finger names as in :class:`kamlog.evaluation.Contact` (index = finger id in the scene tables)."""
LINKS = ("palm", "knuckle", "proximal", "distal")
"""Link names as in :class:`kamlog.evaluation.Contact` (index = link id in the scene tables)."""

HINGES = ("knuckle", "finger_21", "finger_12", "finger_13", "finger_22", "finger_23", "thumb_2", "thumb_3")
"""The 8 hinge joints of the hand, in the order of ``Evaluation.joint_angles``."""
ACTUATORS = ("knuckle", "finger_12", "finger_13", "finger_22", "finger_23", "thumb_2", "thumb_3")
"""The 7 position actuators (7 DOF: finger_21 follows the knuckle through a joint equality)."""

GRASP_FRAME_OFFSET = 0.15
"""Distance of the grasp frame from the palm base along the palm axis (URDF grasp_link), m."""

HAND_PRIORITY = 1
OBJECT_MASS_FLOOR = 1e-3


@dataclass(frozen=True, eq=False)
class Scene:
    """A compiled hand + object scene and the id tables the evaluator needs.

    Attributes:
        model: the compiled model (one per run; never recompiled).
        data: the one MjData the evaluator resets for every evaluation.
        mocap: mocap index of the palm.
        object_body: body id of the object.
        object_qpos: qpos address of the object's free joint (pos 3, quat 4).
        object_dof: dof address of the object's free joint (6).
        hinge_qpos: qpos addresses of :data:`HINGES`.
        hinge_dof: dof addresses of :data:`HINGES`.
        actuator: actuator ids of :data:`ACTUATORS`, same order.
        geom_finger: per geom id, index into :data:`FINGERS`; −1 palm, −2 object.
        geom_link: per geom id, index into :data:`LINKS`; −1 for object geoms.
        hand_geoms: ids of all hand geoms.
        object_geoms: ids of all object geoms.
        grasp_site: site id of ``grasp_frame``.
        object_mass: total mass of the object body (kg) as compiled.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    mocap: int
    object_body: int
    object_qpos: int
    object_dof: int
    hinge_qpos: np.ndarray
    hinge_dof: np.ndarray
    actuator: np.ndarray
    geom_finger: np.ndarray
    geom_link: np.ndarray
    hand_geoms: np.ndarray
    object_geoms: np.ndarray
    grasp_site: int
    object_mass: float


def hand_spec() -> mujoco.MjSpec:
    """The SDH alone as an editable spec (as shipped in ``assets/sdh.xml``)."""
    return mujoco.MjSpec.from_file(str(SDH_XML))


def _piece_volume(vertices: np.ndarray) -> float:
    try:
        return float(ConvexHull(vertices).volume)
    except Exception:  # a flat or degenerate piece still collides; give it a token share of the mass
        return 0.0


def _primitive_volume(geom: dict) -> float:
    kind, size = geom["type"], np.asarray(geom.get("size", [0.0]), float)
    if kind == "capsule":
        r = size[0]
        length = fixed.norm(np.subtract(geom["fromto"][3:], geom["fromto"][:3])) if "fromto" in geom else 2 * size[1]
        return float(np.pi * r**2 * length + 4.0 / 3.0 * np.pi * r**3)
    if kind == "cylinder":
        length = fixed.norm(np.subtract(geom["fromto"][3:], geom["fromto"][:3])) if "fromto" in geom else 2 * size[1]
        return float(np.pi * size[0] ** 2 * length)
    if kind == "box":
        return float(8.0 * np.prod(size[:3]))
    if kind == "sphere":
        return float(4.0 / 3.0 * np.pi * size[0] ** 3)
    if kind == "ellipsoid":
        return float(4.0 / 3.0 * np.pi * np.prod(size[:3]))
    return 0.0


_GEOM_TYPES = {
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
}


def _add_object(spec: mujoco.MjSpec, obj: ObjectModel) -> None:
    """Add the object as a free body; mass is split over its geoms by volume unless an inertia is given."""
    body = spec.worldbody.add_body(name="object")
    body.add_freejoint(name="object")
    volumes = [_piece_volume(np.asarray(p, float)) for p in obj.pieces]
    volumes += [_primitive_volume(g) for g in obj.extra_geoms]
    total = sum(volumes)
    shares = [v / total if total > 0 else 1.0 / len(volumes) for v in volumes]
    explicit = obj.inertia is not None
    common = dict(contype=0, conaffinity=1, condim=4, group=1, rgba=[0.8, 0.6, 0.4, 1.0])
    for i, piece in enumerate(obj.pieces):
        spec.add_mesh(name=f"object_piece_{i}", uservert=np.asarray(piece, float).ravel().tolist())
        geom = body.add_geom(
            name=f"object_piece_{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"object_piece_{i}", **common
        )
        geom.mass = 0.0 if explicit else max(obj.mass * shares[i], OBJECT_MASS_FLOOR * obj.mass)
    for j, extra in enumerate(obj.extra_geoms):
        geom = body.add_geom(name=f"object_extra_{j}", type=_GEOM_TYPES[extra["type"]], **common)
        size = list(extra.get("size", [])) + [0.0] * (3 - len(extra.get("size", [])))
        geom.size = size[:3]
        if "fromto" in extra:
            geom.fromto = list(extra["fromto"])
        if "pos" in extra:
            geom.pos = list(extra["pos"])
        if "quat" in extra:
            geom.quat = list(extra["quat"])
        share = shares[len(obj.pieces) + j]
        geom.mass = 0.0 if explicit else max(obj.mass * share, OBJECT_MASS_FLOOR * obj.mass)
    if explicit:
        inertia = np.asarray(obj.inertia, float)
        body.explicitinertial = True
        body.mass = float(obj.mass)
        body.ipos = np.asarray(obj.com, float).tolist()
        full = inertia if inertia.shape == (3, 3) else np.diag(inertia)
        body.fullinertia = [full[0, 0], full[1, 1], full[2, 2], full[0, 1], full[0, 2], full[1, 2]]


def _hand_geom_tables(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Finger and link index of every geom, from the geom names of sdh.xml."""
    finger = np.full(model.ngeom, -2, dtype=np.int64)
    link = np.full(model.ngeom, -1, dtype=np.int64)
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if name.startswith("object"):
            continue
        if name == "palm":
            finger[g], link[g] = -1, LINKS.index("palm")
            continue
        prefix, _, part = name.rpartition("_")
        if prefix not in FINGERS or part not in ("knuckle", "proximal", "distal", "pad"):
            raise ValueError(f"sdh.xml: hand geom {name!r} does not follow <finger>_<link> naming")
        finger[g] = FINGERS.index(prefix)
        link[g] = LINKS.index("distal" if part == "pad" else part)
    return finger, link


def build_scene(obj: ObjectModel, *, mu: float = 1.0) -> Scene:
    """Compile the SDH and ``obj`` into one scene.

    Args:
        obj: the object (convex pieces, extra primitive geoms, mass, COM, optional inertia).
        mu: sliding friction of every hand–object contact; the GWS uses the same μ.

    Returns:
        The compiled :class:`Scene`.
    """
    spec = hand_spec()
    opt = spec.option
    opt.timestep = 0.004
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 10.0
    opt.gravity = [0.0, 0.0, 0.0]
    for geom in spec.geoms:
        # The hand's contact parameters win (priority), so they need not be repeated on the object.
        geom.priority = HAND_PRIORITY
        geom.friction = [mu, 0.005, 0.0001]
    _add_object(spec, obj)
    model = spec.compile()
    data = mujoco.MjData(model)

    def jid(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

    def aid(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

    palm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "palm")
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    free = jid("object")
    finger, link = _hand_geom_tables(model)
    return Scene(
        model=model,
        data=data,
        mocap=int(model.body_mocapid[palm]),
        object_body=body,
        object_qpos=int(model.jnt_qposadr[free]),
        object_dof=int(model.jnt_dofadr[free]),
        hinge_qpos=np.array([model.jnt_qposadr[jid(n)] for n in HINGES]),
        hinge_dof=np.array([model.jnt_dofadr[jid(n)] for n in HINGES]),
        actuator=np.array([aid(n) for n in ACTUATORS]),
        geom_finger=finger,
        geom_link=link,
        hand_geoms=np.flatnonzero(finger > -2),
        object_geoms=np.flatnonzero(finger == -2),
        grasp_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "grasp_frame"),
        object_mass=float(model.body_subtreemass[body]),
    )
