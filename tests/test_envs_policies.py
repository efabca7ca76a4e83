"""Baselines: the scripted oracle grasps and places on every task, a random policy does not."""

from __future__ import annotations

import gymnasium as gym
import pytest

from lerobot_env_rebot.policies import OraclePolicy, RandomPolicy
from lerobot_env_rebot.rollout import run_episode
from lerobot_env_rebot.tasks import TASKS

pytestmark = pytest.mark.robot_models


@pytest.mark.parametrize("task", list(TASKS))
def test_oracle_succeeds_and_random_fails(task: str) -> None:
    env = gym.make(TASKS[task].gym_id, obs_type="state")
    oracle = OraclePolicy(env)
    for seed in (0, 1):
        rollout = run_episode(env, oracle, seed)
        assert rollout.grasped and rollout.success, (task, seed, oracle.phase)
        assert rollout.steps < TASKS[task].max_episode_steps  # terminated on success
    random = run_episode(env, RandomPolicy(env, seed=0), 0)
    assert not random.success
    env.close()


@pytest.mark.parametrize("task", ["widowx_spoon_on_towel", "widowx_eggplant_in_basket"])
def test_without_shared_data_the_tasks_fall_back_to_primitives_on_a_table(task: str, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setenv("REBOT_OBJECTS_ROOT", str(tmp_path))  # no SimplerEnv assets
    monkeypatch.setenv("REBOT_SIMPLERENV_ROOT", str(tmp_path))  # no SimplerEnv backgrounds
    env = gym.make(TASKS[task].gym_id, obs_type="state")
    unwrapped = env.unwrapped
    assert unwrapped.look.source == "table" and unwrapped.task_scene.source.kind == "box"
    rollout = run_episode(env, OraclePolicy(env), 0)
    assert rollout.grasped and rollout.success
    env.close()
