"""One gymnasium id per task (``rebot/<Name>-v0``), registered when the package is imported."""

from __future__ import annotations

import gymnasium as gym

from lerobot_env_rebot.tasks import TASKS

ENTRY_POINT = "lerobot_env_rebot.env:TabletopEnv"


def register_tasks() -> list[str]:
    """Register every task of :data:`TASKS` that is not registered yet; returns all the task gym ids."""
    for spec in TASKS.values():
        if spec.gym_id not in gym.registry:
            gym.register(
                id=spec.gym_id,
                entry_point=ENTRY_POINT,
                kwargs={"task": spec.name},
                max_episode_steps=spec.max_episode_steps,
            )
    return [spec.gym_id for spec in TASKS.values()]
