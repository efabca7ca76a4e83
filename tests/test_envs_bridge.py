"""A recorded shared Bridge episode's actions drive the env; the twin's end effector follows the recorded states."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import lerobot_env_rebot  # noqa: F401 - registers the envs
from rebot_lerobot.geometry import rpy_to_matrix
from rebot_lerobot.replay.controller import rotation_error_rad
from tests.conftest import shared_path

pytestmark = pytest.mark.robot_models


@pytest.mark.parametrize("episode", ["episode_0", "episode_6"])
def test_recorded_bridge_actions_move_the_end_effector_along_the_recorded_states(episode: str) -> None:
    annotation = json.loads(shared_path("data", "bridge_v2", episode, "annotation.json").read_text())
    state, action = np.array(annotation["state"]), np.array(annotation["action"])
    env = gym.make("rebot/WidowXCarrotOnPlate-v0", obs_type="state")
    obs, _ = env.reset(seed=0, options={"ee_pose": state[0, :6]})
    np.testing.assert_allclose(obs["agent_pos"][:3], state[0, :3], atol=2e-3)
    position_errors, rotation_errors = [], []
    for t in range(len(action)):
        obs, *_ = env.step(action[t])
        position, rotation = env.unwrapped.scene.ee_pose()
        position_errors.append(np.linalg.norm(position - state[t + 1, :3]))
        rotation_errors.append(rotation_error_rad(rotation, rpy_to_matrix(state[t + 1, 3:6])))
        # the observed state is the dataset's: xyz and rpy of the same pose, gripper open as commanded
        np.testing.assert_allclose(obs["agent_pos"][:3], position, atol=1e-5)
        assert obs["agent_pos"][6] == float(action[t, 6] >= 0.5)
    assert np.median(position_errors) < 0.002 and np.max(position_errors) < 0.01, position_errors
    assert np.median(rotation_errors) < 0.01 and np.max(rotation_errors) < 0.05, rotation_errors
    env.close()
