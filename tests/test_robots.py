"""Robot twins against the real data: end-effector frames, action conventions, gripper mapping."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from rebot_lerobot.geometry import rpy_to_matrix
from rebot_lerobot.replay.controller import rotation_error_rad, track_states
from rebot_lerobot.sources.samples import SamplesSource
from rebot_lerobot.twin.robots import ROBOTS, RobotError, robot_spec
from rebot_lerobot.twin.scene import Scene, SceneConfig
from tests.conftest import shared_path

pytestmark = pytest.mark.robot_models


@pytest.mark.parametrize("robot_type", sorted(ROBOTS))
def test_every_robot_builds_with_its_sites_and_actuators(robot_type: str) -> None:
    scene = Scene(SceneConfig(robot_type))
    spec = scene.robot
    assert len(scene.arm_qpos_adr) == len(spec.arm_joints) == len(spec.home_qpos)
    assert scene.model.actuator_ctrllimited[scene.gripper_actuator_id]
    low, high = scene.model.actuator_ctrlrange[scene.gripper_actuator_id]
    assert low <= spec.gripper_ctrl(0.0) <= high and low <= spec.gripper_ctrl(1.0) <= high
    # closing the gripper moves the fingers together
    left, right = (scene.model.body("robot/" + name).id for name in spec.finger_bodies[:2])

    def gap() -> float:
        return float(np.linalg.norm(scene.data.xpos[left] - scene.data.xpos[right]))

    scene.reset(gripper_closure=0.0)
    scene.step(0.5)
    open_gap = gap()
    scene.set_gripper(1.0)
    scene.step(0.5)
    assert gap() < open_gap - 0.01
    scene.close()


def test_unknown_robot_type() -> None:
    with pytest.raises(RobotError, match="widowx_250s"):
        robot_spec("ur5e")


def test_droid_cartesian_poses_are_forward_kinematics_of_the_ee_site() -> None:
    root = shared_path("data", "droid")
    scene = Scene(SceneConfig("franka_panda_robotiq_2f85"))
    data = mujoco.MjData(scene.model)
    for episode in range(7):
        annotation = json.loads((root / f"episode_{episode}" / "annotation.json").read_text())
        joints = np.asarray(annotation["observation.state.joint_position"])[::9]
        poses = np.asarray(annotation["observation.state.cartesian_position"])[::9]
        for q, pose in zip(joints, poses, strict=True):
            data.qpos[scene.arm_qpos_adr] = q
            mujoco.mj_kinematics(scene.model, data)
            assert np.linalg.norm(data.site_xpos[scene.ee_site_id] - pose[:3]) < 1e-4
            rotation = data.site_xmat[scene.ee_site_id].reshape(3, 3)
            assert rotation_error_rad(rotation, rpy_to_matrix(pose[3:6])) < 1e-4


def test_bridge_poses_are_reachable_with_the_gripper_pointing_down() -> None:
    episode = SamplesSource(shared_path("data", "bridge_v2"), "bridge").load(0)
    scene = Scene(SceneConfig("widowx_250s"))
    tracked = track_states(scene, episode)
    assert np.median(tracked.position_error_m) < 1e-4 and np.median(tracked.rotation_error_rad) < 1e-3
    # the site frame is Bridge's EE frame: at rpy ~ (pi, 0, 0) the gripper (gripper_link x) points down
    data = mujoco.MjData(scene.model)
    data.qpos[scene.arm_qpos_adr] = tracked.qpos[0]
    mujoco.mj_kinematics(scene.model, data)
    gripper_axis = data.xmat[scene.model.body("robot/wx250s/gripper_link").id].reshape(3, 3)[:, 0]
    assert gripper_axis[2] < -0.9
