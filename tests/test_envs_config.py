"""The LeRobot side: ``--env.type=rebot`` builds the task's vector env with the feature map lerobot-eval uses."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.robot_models


def test_rebot_env_config_makes_the_task_env_lerobot_eval_rolls_out() -> None:
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.factory import make_env, make_env_config
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    import lerobot_env_rebot
    from lerobot_env_rebot.config import RebotEnvConfig

    assert EnvConfig.get_choice_class("rebot") is RebotEnvConfig
    config = make_env_config("rebot", task="widowx_stack_cube", observation_width=64, observation_height=48)
    assert config.gym_id == "rebot/WidowXStackCube-v0" and config.package_name == "lerobot_env_rebot"
    features = env_to_policy_features(config)
    assert features["observation.images.image_0"].shape == (3, 48, 64)
    assert features["observation.state"].shape == (7,) and features["action"].shape == (7,)
    envs = make_env(config, n_envs=1)
    vec = envs["rebot"][0]
    assert vec.call("_max_episode_steps")[0] == lerobot_env_rebot.TASKS["widowx_stack_cube"].max_episode_steps
    assert vec.call("task_description")[0] == "stack the green block on the yellow block"
    observation, _ = vec.reset(seed=[0])
    batch = preprocess_observation(observation)
    assert batch["observation.images.image_0"].shape == (1, 3, 48, 64)
    assert batch["observation.state"].shape == (1, 7)
    _, reward, _, _, info = vec.step(np.zeros((1, 7), dtype=np.float32))
    assert "is_success" in info and reward.shape == (1,)
    vec.close()


def test_unknown_task_is_refused_when_the_config_is_built() -> None:
    from lerobot_env_rebot.config import RebotEnvConfig
    from lerobot_env_rebot.errors import UnknownTaskError

    with pytest.raises(UnknownTaskError, match="no_such_task"):
        RebotEnvConfig(task="no_such_task")
    assert RebotEnvConfig(task="rebot/WidowXSpoonOnTowel-v0").gym_id == "rebot/WidowXSpoonOnTowel-v0"


def test_panda_config_has_droid_features() -> None:
    from lerobot.envs.factory import make_env
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    from lerobot_env_rebot.config import RebotEnvConfig

    features = env_to_policy_features(RebotEnvConfig(task="panda_cube_on_plate"))
    assert features["observation.images.exterior_1_left"].shape == (3, 192, 320)
    assert features["observation.images.exterior_2_left"].shape == (3, 192, 320)
    assert features["observation.state"].shape == (8,) and features["action"].shape == (8,)
    config = RebotEnvConfig(task="panda_cube_on_plate", observation_width=32, observation_height=24)
    vec = make_env(config, n_envs=1)["rebot"][0]
    observation, _ = vec.reset(seed=[0])
    batch = preprocess_observation(observation)
    assert batch["observation.images.exterior_2_left"].shape == (1, 3, 24, 32)
    assert batch["observation.state"].shape == (1, 8)
    vec.close()
