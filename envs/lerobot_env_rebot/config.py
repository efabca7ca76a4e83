"""The LeRobot ``EnvConfig`` of these tasks: ``lerobot-eval --env.type=rebot --env.task=<task>``.

lerobot imports this package at start-up (an installed distribution whose name starts with
``lerobot_env_``), which registers the config under ``rebot``. Its features are the env's
``pixels/<camera>`` (H, W, 3) and ``agent_pos``, mapped to the dataset keys
``observation.images.<camera>`` and ``observation.state``, and the ``action`` of the task's robot
(:mod:`lerobot_env_rebot.interface`: Bridge's 7-D end-effector delta for the WidowX tasks, DROID's
8-D joint positions for the Panda tasks).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_env_rebot.interface import INTERFACES
from lerobot_env_rebot.tasks import task_spec


@EnvConfig.register_subclass("rebot")
@dataclass
class RebotEnvConfig(EnvConfig):
    """LeRobot env config of the rebot evaluation tasks.

    Attributes:
        task: Task name (``python -m lerobot_env_rebot.record --list``) or its gym id.
        fps: Control rate, Hz (the datasets' 5).
        episode_length: Steps per episode; ``None`` = the task's (SimplerEnv's 60, 120 for the eggplant).
        obs_type: ``"pixels_agent_pos"`` or ``"state"``.
        observation_width: Image width, pixels (``None``: the task's, 640 WidowX, 320 Panda).
        observation_height: Image height, pixels (``None``: the task's, 480 WidowX, 192 Panda).
        background: ``None`` (SimplerEnv's real background when present, else a textured table),
            ``"simplerenv"``, ``"table"`` or a folder with ``background.png`` and ``camera.json``.
        colour_gain: Per-channel gain of the sim layer (appearance matching), or ``None``.
        render_mode: Only ``"rgb_array"``.
    """

    task: str | None = "widowx_carrot_on_plate"
    fps: int = 5
    episode_length: int | None = None
    obs_type: str = "pixels_agent_pos"
    observation_width: int | None = None
    observation_height: int | None = None
    background: str | None = None
    colour_gain: list[float] | None = None
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        spec = task_spec(self.task or "")  # an unknown task fails here, naming the known ones
        interface = INTERFACES[spec.robot_type]
        width = self.observation_width or spec.image_size[0]
        height = self.observation_height or spec.image_size[1]
        self.fps = spec.fps
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(interface.action_dim,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(interface.state_dim,)),
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
        if self.obs_type == "pixels_agent_pos":
            for camera in interface.cameras:
                self.features[f"pixels/{camera}"] = PolicyFeature(type=FeatureType.VISUAL, shape=(height, width, 3))
                self.features_map[f"pixels/{camera}"] = f"{OBS_IMAGES}.{camera}"

    @property
    def package_name(self) -> str:
        return "lerobot_env_rebot"

    @property
    def gym_id(self) -> str:
        return task_spec(self.task or "").gym_id

    @property
    def gym_kwargs(self) -> dict:
        kwargs: dict = {
            "obs_type": self.obs_type,
            "observation_width": self.observation_width,
            "observation_height": self.observation_height,
            "background": self.background,
            "colour_gain": None if self.colour_gain is None else tuple(self.colour_gain),
            "render_mode": self.render_mode,
        }
        if self.episode_length is not None:
            kwargs["max_episode_steps"] = self.episode_length
        return kwargs
