"""lerobot_env_rebot envs: registration, Gymnasium conformance, seeded determinism, the data's interface, bad input."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lerobot_env_rebot
from lerobot_env_rebot.env import TabletopEnv
from lerobot_env_rebot.errors import ActionError, BackgroundError, EnvError, UnknownTaskError
from lerobot_env_rebot.tasks import TASKS
from rebot_lerobot.errors import RebotError
from rebot_lerobot.twin.camera import camera_preset

pytestmark = pytest.mark.robot_models

REBOT_TASK_IDS = sorted(
    env_id for env_id in gym.registry if env_id.startswith("rebot/") and env_id != "rebot/Replay-v0"
)
SIZE = {"observation_width": 64, "observation_height": 48}


def test_every_task_is_registered_with_its_episode_length() -> None:
    assert sorted(lerobot_env_rebot.GYM_IDS) == sorted(spec.gym_id for spec in TASKS.values())
    assert set(lerobot_env_rebot.GYM_IDS) <= set(REBOT_TASK_IDS)
    for spec in TASKS.values():
        assert gym.spec(spec.gym_id).max_episode_steps == spec.max_episode_steps


@pytest.mark.parametrize("env_id", REBOT_TASK_IDS)
def test_check_env_and_seeded_determinism(env_id: str) -> None:
    env = gym.make(env_id, **SIZE)
    check_env(env.unwrapped, skip_render_check=False)
    first, info = env.reset(seed=3)
    second, _ = env.reset(seed=3)
    other, _ = env.reset(seed=4)
    camera = env.unwrapped.interface.cameras[0]
    assert np.array_equal(first["pixels"][camera], second["pixels"][camera])
    assert np.array_equal(first["agent_pos"], second["agent_pos"])
    assert not np.array_equal(first["pixels"][camera], other["pixels"][camera])  # objects moved
    action = env.action_space.sample()
    env.reset(seed=3)
    step_a = env.step(action)
    env.reset(seed=3)
    step_b = env.step(action)
    assert np.array_equal(step_a[0]["pixels"][camera], step_b[0]["pixels"][camera])
    assert np.array_equal(step_a[0]["agent_pos"], step_b[0]["agent_pos"])
    assert step_a[4] == step_b[4]
    for key in ("grasped", "grasped_ever", "on_target", "released", "is_success"):
        assert key in info and key in step_a[4]
    assert env.render().shape == (48, 64, 3)
    env.close()


def test_observations_and_actions_have_the_bridge_datasets_shapes() -> None:
    env = gym.make("rebot/WidowXCarrotOnPlate-v0", **SIZE)
    assert env.observation_space["pixels"]["image_0"].shape == (48, 64, 3)
    assert env.observation_space["agent_pos"].shape == (7,)
    assert env.action_space.shape == (7,)
    obs, _ = env.reset(seed=0)
    assert obs["pixels"]["image_0"].dtype == np.uint8 and obs["agent_pos"].dtype == np.float32
    # the start pose points the gripper down (Bridge rpy near (pi, 0, 0)) and the gripper is open
    assert abs(abs(obs["agent_pos"][3]) - np.pi) < 0.2 and obs["agent_pos"][6] == 1.0
    # a +2 cm x delta with the gripper pointing down moves the end effector 2 cm along the gripper's x
    position, rotation = env.unwrapped.commanded_pose()
    after, *_ = env.step(np.array([0.02, 0, 0, 0, 0, 0, 1.0]))
    np.testing.assert_allclose(after["agent_pos"][:3], position + rotation[:, 0] * 0.02, atol=2e-3)
    closed, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, 0.0]))
    assert closed["agent_pos"][6] == 0.0
    assert env.unwrapped.task_description == TASKS["widowx_carrot_on_plate"].instruction
    assert env.unwrapped.metadata["render_fps"] == 5
    env.close()


def test_panda_tasks_have_the_droid_datasets_interface() -> None:
    env = gym.make("rebot/PandaCubeOnPlate-v0", **SIZE)
    assert set(env.observation_space["pixels"]) == {"exterior_1_left", "exterior_2_left"}
    assert env.observation_space["agent_pos"].shape == (8,) and env.action_space.shape == (8,)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs["agent_pos"][:7], TASKS["panda_cube_on_plate"].init_qpos, atol=0.02)
    target = obs["agent_pos"][:7] + np.array([0.1, 0, 0, 0, 0, 0, 0])
    after, *_ = env.step(np.array([*target, 1.0], dtype=np.float32))  # joint targets; gripper 1 = closed
    np.testing.assert_allclose(after["agent_pos"][:7], target, atol=0.01)
    assert after["agent_pos"][7] == 1.0
    env.close()


def test_textured_table_without_real_background() -> None:
    env = TabletopEnv("widowx_stack_cube", background="table", **SIZE)
    assert not env.look.real and env.look.source == "table"
    obs, _ = env.reset(seed=0)
    assert obs["pixels"]["image_0"].std() > 5  # a textured table, not a blank image
    env.close()


def test_a_background_folder_of_the_users_own_scene(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import cv2

    camera = camera_preset("simplerenv_bridge").scaled(80, 60)
    camera.save(tmp_path / "camera.json")
    (tmp_path / "background").mkdir()
    cv2.imwrite(str(tmp_path / "background" / "00000.png"), np.full((60, 80, 3), (0, 200, 0), np.uint8))
    env = TabletopEnv("widowx_carrot_on_plate", background=str(tmp_path), **SIZE)
    obs, _ = env.reset(seed=0)
    image = obs["pixels"]["image_0"]
    assert image.shape == (48, 64, 3)
    assert (np.abs(image.astype(int) - [0, 200, 0]).sum(axis=-1) < 10).mean() > 0.3  # the user's pixels
    env.close()
    # a real frame whose robot is bright grey: the sim robot's colours are matched to it
    cv2.imwrite(str(tmp_path / "reference.png"), np.full((60, 80, 3), 120, np.uint8))
    cv2.imwrite(str(tmp_path / "reference_mask.png"), np.full((60, 80), 255, np.uint8))
    matched = TabletopEnv("widowx_carrot_on_plate", background=str(tmp_path), **SIZE)
    gain = np.array(matched.colour_gains["image_0"])
    assert gain.shape == (3,) and (gain > 1.0).all()  # the sim WidowX is darker than grey 120
    robot = matched.scene.render("image_0", hide_table=True)["robot_mask"]
    brighter = matched.reset(seed=0)[0]["pixels"]["image_0"]
    assert brighter[robot].mean() > image[robot].mean()
    matched.close()


def test_bad_input_names_what_is_wrong(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(UnknownTaskError, match=r"'put_mug_in_sink'.*widowx_carrot_on_plate"):
        TabletopEnv("put_mug_in_sink", **SIZE)
    missing = tmp_path / "no_such_folder"
    with pytest.raises(BackgroundError, match=re.escape(str(missing))):
        TabletopEnv("widowx_carrot_on_plate", background=str(missing), **SIZE)
    with pytest.raises(BackgroundError, match=r"camera\.json"):
        TabletopEnv("widowx_carrot_on_plate", background=str(tmp_path), **SIZE)
    env = TabletopEnv("widowx_carrot_on_plate", obs_type="state")
    with pytest.raises(EnvError, match="reset"):
        env.step(np.zeros(7))
    env.reset(seed=0)
    with pytest.raises(ActionError, match=r"shape \(7,\).*\(6,\)"):
        env.step(np.zeros(6))
    with pytest.raises(ActionError, match="non-finite"):
        env.step(np.array([np.nan, 0, 0, 0, 0, 0, 1]))
    assert issubclass(ActionError, RebotError) and issubclass(UnknownTaskError, RebotError)
    env.close()
