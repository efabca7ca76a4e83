"""Robot twins from MuJoCo Menagerie: joints, end-effector site, gripper mapping, base frame.

Models come from the ``mujoco-menagerie`` package, which honours ``MENAGERIE_ROOT`` (tests use
``../shared/menagerie``; with internet access it downloads the canonical models).

Frames:
    * World = the robot base frame the dataset's end-effector poses are given in. Each twin puts its
      base there, at the world origin.
    * ``ee`` site: the frame the dataset's end-effector pose refers to, position AND orientation, so
      that IK can target the recorded pose directly.
    * ``tcp`` site: the grasp centre between the fingertips; objects are placed there at grasp time.

Measured on the shared data (see tests/test_robots.py):
    * Bridge (WidowX 250s): the recorded pose is interbotix's ``ee_gripper_link``, 93.575 mm ahead of
      ``gripper_link`` along its x axis, and its orientation is the gripper frame turned by
      ``R = [[0, 0, 1], [0, -1, 0], [1, 0, 0]]`` (its rpy (pi, 0, 0) means "gripper pointing down").
      The recorded actions are exactly ``dp = R_t^T (p_{t+1} - p_t)`` and ``R_{t+1} = R_t Rpy(a)``.
    * DROID (Panda + 2F-85): the recorded cartesian position is forward kinematics of the menagerie
      Panda's ``hand`` body, 107 mm beyond ``link7``; the recorded orientation is ``link7``'s axes
      (the ``hand`` body is turned -45 deg about z from them).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from rebot_lerobot.errors import RebotError
from rebot_lerobot.twin.render_meshes import simplify_visual_meshes


class RobotError(RebotError, ValueError):
    """A robot model cannot be built or a robot type is unknown."""


@dataclass(frozen=True)
class RobotSpec:
    """What the twin needs to know about one robot.

    Attributes:
        robot_type: Key of :data:`rebot_lerobot.episode.ROBOT_TYPES`.
        menagerie_name: Menagerie robot folder.
        arm_joints: Arm joint names, base to wrist, in the order of the dataset's joint vectors.
        arm_actuators: Position actuators of those joints, same order.
        gripper_actuator: Actuator that opens and closes the gripper.
        gripper_ctrl_open: Actuator command for the dataset's gripper value 0 (open).
        gripper_ctrl_closed: Actuator command for the dataset's gripper value 1 (closed).
        max_opening_m: Widest gap between the fingers, metres.
        finger_bodies: Bodies whose contacts count as "in the gripper".
        gripper_bodies: Other gripper bodies that may touch the table (palm, linkages).
        home_qpos: Arm joint positions (rad) to start IK from.
        build: Function returning the robot's ``MjSpec`` with ``ee`` and ``tcp`` sites added; its argument,
            where not ``None``, caps the faces of each visual-only mesh (simplified for rendering).
    """

    robot_type: str
    menagerie_name: str
    arm_joints: tuple[str, ...]
    arm_actuators: tuple[str, ...]
    gripper_actuator: str
    gripper_ctrl_open: float
    gripper_ctrl_closed: float
    max_opening_m: float
    finger_bodies: tuple[str, ...]
    home_qpos: tuple[float, ...]
    build: Callable[[int | None], mujoco.MjSpec] = field(repr=False)
    gripper_bodies: tuple[str, ...] = ()
    ee_site: str = "ee"
    tcp_site: str = "tcp"

    def gripper_ctrl(self, closure: float | np.ndarray) -> float | np.ndarray:
        """Actuator command for a gripper closure (0 = open .. 1 = closed)."""
        closure = np.clip(closure, 0.0, 1.0)
        return self.gripper_ctrl_open + closure * (self.gripper_ctrl_closed - self.gripper_ctrl_open)


def _menagerie_spec(name: str, entry: str, max_visual_faces: int | None = None) -> mujoco.MjSpec:
    """A menagerie model's spec; with ``max_visual_faces``, its visual-only meshes simplified to that many
    faces (:mod:`rebot_lerobot.twin.render_meshes`)."""
    import mujoco_menagerie

    try:
        spec = mujoco_menagerie.get(name).spec(entry)
    except Exception as exc:  # download or registry errors
        root = os.environ.get("MENAGERIE_ROOT")
        hint = f" (MENAGERIE_ROOT={root})" if root else " (set MENAGERIE_ROOT to an offline copy when offline)"
        raise RobotError(f"cannot load menagerie model {name}/{entry}{hint}: {exc}") from exc
    if max_visual_faces is not None:
        simplify_visual_meshes(spec, max_visual_faces)
    return spec


def _enable_gravity_compensation(spec: mujoco.MjSpec) -> None:
    # The real arms hold their pose under gravity; without compensation position actuators sag by
    # m g l / kp, millimetres that would show up as misalignment with the video.
    for body in spec.worldbody.find_all(mujoco.mjtObj.mjOBJ_BODY):
        body.gravcomp = 1.0


SITE_GROUP = 4
"""Group of the sites this module adds: hidden in renders (MuJoCo shows groups 0-2 by default)."""

WIDOWX_ARM_KP = 5000.0
"""Arm position gain (N m / rad)."""
WIDOWX_ARM_KD = 100.0
"""Arm damping (N m s / rad)."""
WIDOWX_GRIPPER_KP = 2000.0
"""Finger position gain (N / m)."""
FINGER_FRICTION = 1.5
"""Sliding friction of the finger geoms (rubber pads)."""
WIDOWX_EE_OFFSET_M = 0.093575
"""``ee_gripper_link`` ahead of ``gripper_link`` in the interbotix WidowX 250s description (m)."""
WIDOWX_EE_QUAT_WXYZ = (0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5))
"""Site orientation so that the site frame is Bridge's end-effector frame: R = [[0,0,1],[0,-1,0],[1,0,0]]."""


def _build_widowx(max_visual_faces: int | None = None) -> mujoco.MjSpec:
    spec = _menagerie_spec("trossen_wx250s", "wx250s", max_visual_faces)
    gripper = spec.body("wx250s/gripper_link")
    gripper.add_site(
        name="ee", pos=[WIDOWX_EE_OFFSET_M, 0, 0], quat=list(WIDOWX_EE_QUAT_WXYZ), size=[0.004] * 3, group=SITE_GROUP
    )
    # Finger pads (the collision spheres) sit 42 mm into the 66 mm-offset finger links.
    gripper.add_site(name="tcp", pos=[0.066 + 0.042, 0, 0], size=[0.004] * 3, group=SITE_GROUP)
    for geom in spec.body("wx250s/left_finger_link").geoms + spec.body("wx250s/right_finger_link").geoms:
        geom.friction = [FINGER_FRICTION, 0.005, 0.0001]
    gripper_actuator = spec.actuator("gripper")
    # Menagerie's kp=200 squeezes with about 2 N: carrots and spoons slid out of replays. The real
    # gripper's servo holds such objects, so grip with about 10x that (still under the 35 N limit).
    gripper_actuator.gainprm[0] = WIDOWX_GRIPPER_KP
    gripper_actuator.biasprm[1] = -WIDOWX_GRIPPER_KP
    for actuator in spec.actuators:
        if actuator.name != "gripper":
            # Much stiffer than menagerie's kp=50 (with its 0.1 kg m^2 armature) so the replayed arm
            # follows the recorded pose within a few millimetres (kp=400 lagged by 11 mm, see
            # benchmarks); damping near critical for that armature.
            actuator.gainprm[0] = WIDOWX_ARM_KP
            actuator.biasprm[1] = -WIDOWX_ARM_KP
            actuator.biasprm[2] = -WIDOWX_ARM_KD
            actuator.forcerange = [-200.0, 200.0]
    _enable_gravity_compensation(spec)
    return spec


PANDA_GAIN_SCALE = 4.0
"""Scale of the Panda arm's position gains and force limits over menagerie's."""
PANDA_HAND_POS = (0.0, 0.0, 0.107)
PANDA_HAND_QUAT_WXYZ = (0.9238795, 0.0, 0.0, -0.3826834)
"""Pose of menagerie ``panda.xml``'s ``hand`` body in ``link7``: DROID's cartesian positions refer to it."""
DROID_EE_QUAT_WXYZ = (1.0, 0.0, 0.0, 0.0)
"""DROID's cartesian orientation is ``link7``'s axes (measured: the ``hand`` body is turned 45 deg from it)."""


def _build_panda_robotiq(max_visual_faces: int | None = None) -> mujoco.MjSpec:
    spec = _menagerie_spec("franka_emika_panda", "panda_nohand", max_visual_faces)
    gripper = _menagerie_spec("robotiq_2f85", "2f85", max_visual_faces)
    link7 = spec.body("link7")
    link7.add_site(
        name="ee", pos=list(PANDA_HAND_POS), quat=list(DROID_EE_QUAT_WXYZ), size=[0.004] * 3, group=SITE_GROUP
    )
    # The 2F-85 model asks for elliptic friction cones (better for grasping); match it so attach agrees.
    spec.option.cone = gripper.option.cone
    spec.attach(gripper, prefix="gripper/", site=spec.site("attachment_site"))
    for actuator in spec.actuators:
        if actuator.name.startswith("actuator"):
            # 4x menagerie's gains (and force limits): DROID moves fast between 5 fps frames, and
            # the stock gains lagged the recorded joints by up to 1 cm at the hand.
            actuator.gainprm[0] *= PANDA_GAIN_SCALE
            actuator.biasprm[1] *= PANDA_GAIN_SCALE
            actuator.biasprm[2] *= np.sqrt(PANDA_GAIN_SCALE)
            actuator.forcerange = [f * PANDA_GAIN_SCALE for f in actuator.forcerange]
    pinch = spec.site("gripper/pinch")
    pinch.parent.add_site(name="tcp", pos=list(pinch.pos), quat=list(pinch.quat), size=[0.004] * 3, group=SITE_GROUP)
    _enable_gravity_compensation(spec)
    return spec


ROBOTS: dict[str, RobotSpec] = {
    "widowx_250s": RobotSpec(
        robot_type="widowx_250s",
        menagerie_name="trossen_wx250s",
        arm_joints=("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate"),
        arm_actuators=("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate"),
        gripper_actuator="gripper",
        gripper_ctrl_open=0.037,
        gripper_ctrl_closed=0.015,
        max_opening_m=0.074,
        finger_bodies=("wx250s/left_finger_link", "wx250s/right_finger_link"),
        home_qpos=(0.0, -0.4, 0.4, 0.0, 1.2, 0.0),
        build=_build_widowx,
        gripper_bodies=("wx250s/gripper_link",),
    ),
    "franka_panda_robotiq_2f85": RobotSpec(
        robot_type="franka_panda_robotiq_2f85",
        menagerie_name="franka_emika_panda",
        arm_joints=tuple(f"joint{i}" for i in range(1, 8)),
        arm_actuators=tuple(f"actuator{i}" for i in range(1, 8)),
        gripper_actuator="gripper/fingers_actuator",
        gripper_ctrl_open=0.0,
        gripper_ctrl_closed=255.0,
        max_opening_m=0.085,
        finger_bodies=(
            "gripper/left_pad",
            "gripper/right_pad",
            "gripper/left_silicone_pad",
            "gripper/right_silicone_pad",
            "gripper/left_follower",
            "gripper/right_follower",
        ),
        home_qpos=(0.0, -0.6, 0.0, -2.4, 0.0, 1.9, 0.8),
        build=_build_panda_robotiq,
        gripper_bodies=(
            "gripper/base",
            "gripper/left_driver",
            "gripper/right_driver",
            "gripper/left_coupler",
            "gripper/right_coupler",
            "gripper/left_spring_link",
            "gripper/right_spring_link",
        ),
    ),
}


def robot_spec(robot_type: str) -> RobotSpec:
    """The :class:`RobotSpec` of ``robot_type``; raises :class:`RobotError` listing known types."""
    if robot_type not in ROBOTS:
        raise RobotError(f"unknown robot type {robot_type!r}; known: {', '.join(sorted(ROBOTS))}")
    return ROBOTS[robot_type]


def robot_models_available() -> str | None:
    """``None`` when every robot model can be loaded without a download, else why not.

    Models are available from ``MENAGERIE_ROOT`` or from the ``mujoco-menagerie`` cache of an
    earlier download; anything else would need the network.
    """
    import mujoco_menagerie

    cache = mujoco_menagerie.Cache()
    names = sorted({spec.menagerie_name for spec in ROBOTS.values()} | {"robotiq_2f85"})
    if cache.root is not None:
        missing = [n for n in names if not (cache.root / n).is_dir()]
        return f"MENAGERIE_ROOT={cache.root} lacks {', '.join(missing)}" if missing else None
    missing = [n for n in names if not cache.is_cached(mujoco_menagerie.get(n))]
    if missing:
        return f"robot models {', '.join(missing)} are not downloaded and MENAGERIE_ROOT is not set"
    return None
