"""A scripted pick-and-place episode for the Panda + Robotiq twin, in DROID's conventions.

The counterpart of :func:`rebot_lerobot.replay.scripted.scripted_pick_place` (WidowX, Bridge's
conventions), used by the lab scene's "real" episodes (:mod:`rebot_lerobot.labscene`): the grasp
centre follows waypoints with the gripper pointing down, the joints come from the twin's 6D IK, and
state and action are DROID's 7 joint positions + gripper. Its camera frames are grey placeholders.
"""

from __future__ import annotations

import mujoco
import numpy as np

from rebot_lerobot.episode import Episode, Provenance
from rebot_lerobot.frames import CallableFrames
from rebot_lerobot.geometry import matrix_to_rpy, rpy_to_matrix
from rebot_lerobot.replay.controller import PoseIK
from rebot_lerobot.sources.samples import DROID_JOINT_NAMES
from rebot_lerobot.twin.scene import Scene, SceneConfig

PANDA = "franka_panda_robotiq_2f85"
PANDA_CAMERAS = ("exterior_1_left", "exterior_2_left")
"""DROID's two exterior cameras."""
PANDA_SIZE = (320, 192)
"""DROID's frame size (width, height) in the shared data."""


def scripted_panda_pick_place(
    pick_xy_m: tuple[float, float],
    place_xy_m: tuple[float, float],
    grasp_height_m: float = 0.025,
    fps: float = 5.0,
    closed_level: float = 0.6,
) -> Episode:
    """A Panda + Robotiq pick-and-place in DROID's conventions, the table top at z = 0.

    The grasp centre (the twin's ``tcp`` site) follows waypoints like
    :func:`~rebot_lerobot.replay.scripted.scripted_pick_place`'s with the gripper pointing down; the
    joints come from the twin's 6D IK. State and action are 7 joint positions (rad) + gripper
    (0 = open .. 1 = closed); the action is the next frame's joints and the gripper command.

    Args:
        pick_xy_m: Grasp point (robot base frame, metres).
        place_xy_m: Release point.
        grasp_height_m: Grasp centre height when grasping, metres.
        fps: Frame rate, Hz.
        closed_level: Gripper closure recorded on the object (0..1).
    """
    scene = Scene(SceneConfig(PANDA, table_height_m=-10.0))
    ik = PoseIK(scene)
    home = np.asarray(scene.robot.home_qpos, dtype=np.float64)
    position, rotation = ik.forward(home)
    scene.data.qpos[scene.arm_qpos_adr] = home
    mujoco.mj_kinematics(scene.model, scene.data)
    tcp_in_ee = rotation.T @ (scene.tcp_position() - position)
    scene.close()
    above = 0.20
    start = np.array([0.45, 0.0, 0.30])
    pick, place = np.array([*pick_xy_m, above]), np.array([*place_xy_m, above])
    low_pick, low_place = np.array([*pick_xy_m, grasp_height_m]), np.array([*place_xy_m, grasp_height_m + 0.01])
    waypoints = [(pick, 5, 0.0), (low_pick, 4, 0.0), (low_pick, 3, 1.0), (pick, 4, 1.0), (place, 6, 1.0),
                 (low_place, 3, 1.0), (low_place, 3, 0.0), (place, 3, 0.0)]  # fmt: skip
    tcp, closing = [start[None]], [0.0]
    for target, frames, close in waypoints:
        tcp.append(tcp[-1][-1] + (target - tcp[-1][-1]) * np.linspace(0, 1, frames + 1)[1:, None])
        closing.extend([close] * frames)
    tcp_path = np.concatenate(tcp)
    command = np.array(closing)
    length = len(tcp_path)
    yaw = np.linspace(-np.pi / 4, -np.pi / 4 + 0.3, length)
    joints, ee = [], []
    q = home
    for t in range(length):
        R = rpy_to_matrix([np.pi, 0.0, yaw[t]])
        result = ik.solve(tcp_path[t] - R @ tcp_in_ee, R, q)
        q = result.qpos
        joints.append(q)
        p, R_reached = ik.forward(q)
        ee.append(np.concatenate([p, matrix_to_rpy(R_reached)]))
    joint_positions = np.array(joints)
    gripper = np.zeros(length)
    for t in range(1, length):
        gripper[t] = closed_level * command[t - 1] if command[t - 1] else 0.5 * gripper[t - 1]
    gripper[gripper < 0.02] = 0.0
    action = np.concatenate([np.vstack([joint_positions[1:], joint_positions[-1:]]), command[:, None]], axis=1)
    action[:-1, -1] = command[1:]
    frames = CallableFrames(lambda index: np.full((PANDA_SIZE[1], PANDA_SIZE[0], 3), 128, np.uint8), length,
                            PANDA_SIZE[1], PANDA_SIZE[0])  # fmt: skip
    names = [*DROID_JOINT_NAMES, "gripper"]
    return Episode(
        episode_id="scripted/panda_pick_place",
        cameras={name: frames for name in PANDA_CAMERAS},
        action=action,
        state=np.concatenate([joint_positions, gripper[:, None]], axis=1),
        gripper=gripper,
        instruction="put the red cube on the table",
        fps=fps,
        robot_type=PANDA,
        provenance=Provenance(
            "scripted", 0, "synthetic", {"pick_xy_m": list(pick_xy_m), "place_xy_m": list(place_xy_m)}
        ),
        action_names=names,
        state_names=names,
        ee_pose=np.array(ee),
        joint_positions=joint_positions,
    )
