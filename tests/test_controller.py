"""IK, state tracking and delta-action integration."""

from __future__ import annotations

import numpy as np
import pytest

from rebot_lerobot.geometry import matrix_to_rpy, rpy_to_matrix
from rebot_lerobot.replay.controller import (
    ActionExecutor,
    ControllerError,
    PoseIK,
    rotation_error_rad,
    track_states,
)
from rebot_lerobot.replay.scripted import scripted_pick_place
from rebot_lerobot.sources.samples import SamplesSource
from rebot_lerobot.twin.scene import Scene, SceneConfig
from tests.conftest import shared_path

pytestmark = pytest.mark.robot_models


def test_rpy_round_trip() -> None:
    rng = np.random.default_rng(1)
    for rpy in rng.uniform([-3, -1.4, -3], [3, 1.4, 3], size=(20, 3)):
        np.testing.assert_allclose(matrix_to_rpy(rpy_to_matrix(rpy)), rpy, atol=1e-9)


def test_6d_ik_reaches_poses_from_forward_kinematics() -> None:
    scene = Scene(SceneConfig("widowx_250s"))
    ik = PoseIK(scene)
    rng = np.random.default_rng(0)
    home = np.asarray(scene.robot.home_qpos)
    for _ in range(5):
        q_true = home + rng.uniform(-0.3, 0.3, size=home.shape)
        position, rotation = ik.forward(q_true)
        result = ik.solve(position, rotation, home)
        assert result.position_error_m < 1e-4 and result.rotation_error_rad < 1e-3


def test_action_integration_reproduces_scripted_states() -> None:
    episode = scripted_pick_place()
    scene = Scene(SceneConfig("widowx_250s"))
    tracked = track_states(scene, episode)
    executor = ActionExecutor(scene, tracked.qpos[0])
    for t in range(episode.length - 1):
        executor.step(episode.action[t])
        assert np.linalg.norm(executor.target_position - episode.ee_pose[t + 1, :3]) < 1e-5  # float32 data
        assert rotation_error_rad(executor.target_rotation, rpy_to_matrix(episode.ee_pose[t + 1, 3:6])) < 1e-4
    assert executor.gripper_closure(np.array([0, 0, 0, 0, 0, 0, 1.0])) == 0.0  # Bridge: 1 = open
    with pytest.raises(ControllerError, match="shape"):
        executor.step(np.zeros(3))


def test_real_bridge_actions_integrate_to_the_recorded_states() -> None:
    source = SamplesSource(shared_path("data", "bridge_v2"), "bridge")
    scene = Scene(SceneConfig("widowx_250s"))
    for index in source.episode_indices():
        episode = source.load(index)
        tracked = track_states(scene, episode)
        assert np.median(tracked.position_error_m) < 5e-3 and np.degrees(np.median(tracked.rotation_error_rad)) < 3
        executor = ActionExecutor(scene, tracked.qpos[0])
        for t in range(episode.length - 1):
            executor.step(episode.action[t])
        assert np.linalg.norm(executor.target_position - episode.ee_pose[-1, :3]) < 1e-4


def test_droid_tracking_uses_the_recorded_joints() -> None:
    episode = SamplesSource(shared_path("data", "droid"), "droid").load(3)
    scene = Scene(SceneConfig("franka_panda_robotiq_2f85"))
    tracked = track_states(scene, episode)
    np.testing.assert_array_equal(tracked.qpos, episode.joint_positions)
    assert np.median(tracked.position_error_m) < 1e-4  # FK of the joints equals the recorded positions
    executor = ActionExecutor(scene, tracked.qpos[0])
    result = executor.step(episode.action[0])
    np.testing.assert_allclose(result.qpos, np.clip(episode.action[0, :7], *scene.arm_joint_range.T))
