"""ReBot evaluation environments: SimplerEnv-like tabletop tasks in MuJoCo, as a LeRobot env plugin.

Importing the package registers one gymnasium id per task (``rebot/WidowXCarrotOnPlate-v0``, ...)
and, when lerobot is importable, the LeRobot ``EnvConfig`` ``rebot``
(``lerobot-eval --env.type=rebot --env.task=widowx_carrot_on_plate``).
"""

from __future__ import annotations

from lerobot_env_rebot.registration import register_tasks
from lerobot_env_rebot.tasks import TASKS, TaskSpec, task_spec

GYM_IDS = register_tasks()

try:  # the LeRobot side; the gymnasium envs work without it
    from lerobot_env_rebot.config import RebotEnvConfig
except ImportError:  # pragma: no cover - lerobot is a dependency of rebot-lerobot
    RebotEnvConfig = None  # type: ignore[assignment,misc]

__all__ = ["GYM_IDS", "TASKS", "RebotEnvConfig", "TaskSpec", "task_spec"]
