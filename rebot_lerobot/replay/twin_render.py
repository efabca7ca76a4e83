"""The robot-only twin of an episode: its replay without an object, and the robot mask per frame.

The background stage uses these masks to find the real robot in the video (they are rendered at the
recorded state times; the registration's time offset maps them to video times).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode
from rebot_lerobot.replay.env import ReplayEnv, ReplayPlan, ReplayResult
from rebot_lerobot.timing import stage


@dataclass
class TwinRender:
    """The robot-only twin of an episode.

    Attributes:
        result: The replay (plan, events, grasp centre per frame).
        robot_masks: Camera -> ``(T, H, W)`` bool robot masks, one per recorded state.
    """

    result: ReplayResult
    robot_masks: dict[str, np.ndarray]


def render_robot_twin(
    episode: Episode, cameras: dict[str, CameraCalibration], tracking: str, plan: ReplayPlan | None = None
) -> TwinRender:
    """Replay without an object, keeping the robot masks per camera (they guide segmentation)."""
    env = ReplayEnv(episode, object=None, cameras=cameras, tracking=tracking, obs_mode="state", plan=plan)
    masks: dict[str, list[np.ndarray]] = {name: [] for name in cameras}

    def keep(t: int, observation: dict) -> None:
        for name in cameras:
            masks[name].append(env.scene.render(name, hide_table=True, rgb=False)["robot_mask"])

    with stage("twin render"):
        result = env.replay(frame_callback=keep)
    env.close()
    return TwinRender(result, {name: np.stack(m) for name, m in masks.items()})
