"""`TabletopEnv`: one evaluation task as a Gymnasium environment, in its datasets' interface.

Observations and actions are those of this project's datasets (:mod:`lerobot_env_rebot.interface`),
so a policy trained on them acts here without adapters. For the WidowX tasks: ``pixels`` =
``{"image_0": (H, W, 3) uint8}`` (lerobot-eval maps it to ``observation.images.image_0``; 640x480
by default) and ``agent_pos`` = ``(7,)`` float32 ``x y z roll pitch yaw gripper_open`` of the end
effector in the robot base frame (lerobot-eval's ``observation.state``); the action is Bridge's
``(7,)`` end-effector delta + gripper command (1 = open), executed by the replay's controller
(:class:`rebot_lerobot.replay.controller.ActionExecutor`: 6D IK on the integrated commanded pose)
once per 5 Hz step, the joint targets ramped over the step as the replay does. The commanded pose is
kept inside :data:`WORKSPACE_LOW_M` .. :data:`WORKSPACE_HIGH_M`. The Panda tasks take DROID's
joint-position actions and give DROID's joint state and two exterior cameras.

``info`` every step: ``grasped``, ``grasped_ever``, ``on_target``, ``released``, ``is_success``
(see :mod:`lerobot_env_rebot.success`), ``xy_distance_m``, ``t``. The reward is 1 from the first
step the source has been grasped (so lerobot-eval's ``avg_max_reward`` is the grasp rate); an
episode terminates on success.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from lerobot_env_rebot.errors import ActionError, EnvError
from lerobot_env_rebot.interface import INTERFACES, RobotInterface
from lerobot_env_rebot.look import Look, resolve_look
from lerobot_env_rebot.scene_setup import TaskScene, build_task_scene
from lerobot_env_rebot.success import evaluate
from lerobot_env_rebot.tasks import TaskSpec, task_spec
from rebot_lerobot.geometry import rpy_to_matrix
from rebot_lerobot.replay.controller import ActionExecutor, PoseIK, move_arm_to
from rebot_lerobot.synth.composite import CompositeConfig, appearance_gain, composite_frame

WORKSPACE_LOW_M = np.array([0.08, -0.35, -0.02])
WORKSPACE_HIGH_M = np.array([0.55, 0.35, 0.40])
"""Bounds of the WidowX's commanded end-effector position (robot base frame; z relative to the table)."""
OBS_TYPES = ("pixels_agent_pos", "state")


class TabletopEnv(gym.Env):
    """A task of :data:`lerobot_env_rebot.tasks.TASKS` in the twin, composited over a real background.

    Args:
        task: Task name or gym id.
        obs_type: ``"pixels_agent_pos"`` (images + state) or ``"state"`` (state only, no rendering).
        observation_width: Image width, pixels (default: the task's, 640 for WidowX, 320 for Panda).
        observation_height: Image height, pixels (default: the task's, 480 / 192).
        background: ``None``/``"auto"``, ``"simplerenv"``, ``"table"`` or a folder (see :mod:`lerobot_env_rebot.look`).
        colour_gain: Per-channel gain (3,) of the sim layer; ``None``: matched to a background folder's
            ``reference.png`` when it has one (as the compositor does it), else none.
        terminate_on_success: End the episode at the first successful step.
        render_mode: Only ``"rgb_array"``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        task: str = "widowx_carrot_on_plate",
        obs_type: str = "pixels_agent_pos",
        observation_width: int | None = None,
        observation_height: int | None = None,
        background: str | None = None,
        colour_gain: tuple[float, float, float] | None = None,
        terminate_on_success: bool = True,
        render_mode: str | None = "rgb_array",
    ) -> None:
        self.spec_task: TaskSpec = task_spec(task)
        self.interface: RobotInterface = INTERFACES[self.spec_task.robot_type]
        if obs_type not in OBS_TYPES:
            raise EnvError(f"obs_type must be one of {OBS_TYPES}, got {obs_type!r}")
        if render_mode not in (None, "rgb_array"):
            raise EnvError(f"render_mode must be 'rgb_array', got {render_mode!r}")
        width = observation_width or self.spec_task.image_size[0]
        height = observation_height or self.spec_task.image_size[1]
        if width < 8 or height < 8:
            raise EnvError(f"image size must be at least 8x8, got {width}x{height}")
        self.obs_type = obs_type
        self.render_mode = render_mode
        self.terminate_on_success = terminate_on_success
        self.metadata = {**self.metadata, "render_fps": self.spec_task.fps}
        self.look: Look = resolve_look(self.spec_task, self.interface.cameras, background, width, height)
        self.composite = CompositeConfig(colour_gain=None if colour_gain is None else tuple(colour_gain))
        self.task_scene: TaskScene = build_task_scene(self.spec_task, self.look)
        self.scene = self.task_scene.scene
        self._substeps = max(1, round(1.0 / (self.spec_task.fps * self.scene.model.opt.timestep)))
        state_box = gym.spaces.Box(-np.inf, np.inf, shape=(self.interface.state_dim,), dtype=np.float32)
        spaces: dict[str, gym.Space] = {"agent_pos": state_box}
        if obs_type == "pixels_agent_pos":
            image = gym.spaces.Box(0, 255, shape=(height, width, 3), dtype=np.uint8)
            spaces["pixels"] = gym.spaces.Dict({name: image for name in self.interface.cameras})
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(*self.interface.action_bounds(self.scene), dtype=np.float32)
        self._ik = PoseIK(self.scene)
        self._executor: ActionExecutor | None = None
        self._gripper_open = True
        self._grasped_ever = False
        self._t = 0
        self._frames: dict[str, np.ndarray] = {}
        self.colour_gains = self._match_appearance()

    # -- what lerobot-eval reads ----------------------------------------------------------------

    @property
    def task_description(self) -> str:
        return self.spec_task.instruction

    @property
    def task(self) -> str:
        return self.spec_task.instruction

    # -- gym API --------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Place the objects from the seed and start the arm at the task's posture.

        ``options["ee_pose"]``: start the end effector at this ``(6,)`` pose instead (xyz m, rpy rad;
        Bridge's state convention), solved by IK from the task's posture.
        """
        super().reset(seed=seed)
        options = options or {}
        q0 = np.asarray(self.spec_task.init_qpos, dtype=np.float64)
        if options.get("ee_pose") is not None:
            pose = np.asarray(options["ee_pose"], dtype=np.float64).reshape(-1)
            if pose.shape != (6,):
                raise EnvError(f"options['ee_pose'] must have shape (6,), got {pose.shape}")
            q0 = self._ik.solve(pose[:3], rpy_to_matrix(pose[3:6]), q0).qpos
        self.scene.reset(q0, 0.0)
        self.task_scene.place(self.np_random)
        self.scene.step(0.3)  # objects settle on the table before the first frame
        self.task_scene.after_settle()
        self._executor = ActionExecutor(self.scene, q0, self.interface.action_space)
        self._gripper_open = True
        self._grasped_ever = False
        self._t = 0
        return self._observation(), self._info()

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        if self._executor is None:
            raise EnvError("call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ActionError(
                f"action must have shape {self.action_space.shape} ({' '.join(self.interface.action_names)}), "
                f"got {action.shape}"
            )
        if not np.isfinite(action).all():
            raise ActionError(f"action at step {self._t} has non-finite values: {action.tolist()}")
        target = self._executor.step(action).qpos
        if self.interface.action_space == "ee_delta":
            target = self._keep_in_workspace(target)
        self._gripper_open = self.interface.gripper_open(action)
        self._move_to(target, 0.0 if self._gripper_open else 1.0)
        self._t += 1
        observation = self._observation()
        info = self._info()
        terminated = bool(self.terminate_on_success and info["is_success"])
        return observation, float(self._grasped_ever), terminated, False, info

    def render(self) -> np.ndarray | None:
        """The first camera's frame of the current step."""
        if self.render_mode is None:
            return None
        name = self.interface.cameras[0]
        if name not in self._frames:
            self._frames[name] = self._render_frame(name)
        return self._frames[name]

    def close(self) -> None:
        self.scene.close()

    # -- state ----------------------------------------------------------------------------------

    def commanded_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The controller's commanded end-effector position (3,) m and rotation (3, 3)."""
        if self._executor is None:
            raise EnvError("call reset() first")
        return self._executor.target_position.copy(), self._executor.target_rotation.copy()

    @property
    def commanded_qpos(self) -> np.ndarray:
        """The controller's arm joint targets (rad)."""
        if self._executor is None:
            raise EnvError("call reset() first")
        return self._executor.qpos.copy()

    def agent_pos(self) -> np.ndarray:
        """The dataset's state vector (:mod:`lerobot_env_rebot.interface`), float32."""
        return self.interface.state(self.scene, self._gripper_open)

    def _keep_in_workspace(self, qpos: np.ndarray) -> np.ndarray:
        executor = self._executor
        assert executor is not None
        table = np.array([0.0, 0.0, self.scene.config.table_height_m])
        clipped = np.clip(executor.target_position, WORKSPACE_LOW_M + table, WORKSPACE_HIGH_M + table)
        if np.array_equal(clipped, executor.target_position):
            return qpos
        executor.target_position = clipped
        executor.qpos = self._ik.solve(clipped, executor.target_rotation, executor.qpos).qpos
        return executor.qpos

    def _move_to(self, arm_target: np.ndarray, closure: float) -> None:
        move_arm_to(self.scene, arm_target, closure, self._substeps)  # as ReplayEnv drives the twin

    def _render_frame(self, camera: str) -> np.ndarray:
        background = self.look.backgrounds.get(camera)
        if background is None:
            return self.scene.render(camera, masks=False)["rgb"]  # the colour pass alone
        layer = self.scene.render(camera, hide_table=True)
        mask = layer["robot_mask"] | layer["object_mask"]
        if self.task_scene.composite_container:
            mask = mask | layer["container_mask"]
        config = self.composite
        if config.colour_gain is None and camera in self.colour_gains:
            config = CompositeConfig(colour_gain=self.colour_gains[camera])
        return composite_frame(background, layer["rgb"], mask, config=config)

    def _match_appearance(self) -> dict[str, tuple[float, ...]]:
        """Per camera with a reference frame, the gain that maps the sim robot's mean colour at the start
        posture to the real robot's (``appearance_gain``, once per env as the compositor does it per episode)."""
        gains: dict[str, tuple[float, ...]] = {}
        if not self.look.references:
            return gains
        self.scene.reset(np.asarray(self.spec_task.init_qpos, dtype=np.float64), 0.0)
        for camera, (real, real_mask) in self.look.references.items():
            layer = self.scene.render(camera, hide_table=True)
            gains[camera] = tuple(float(g) for g in appearance_gain(layer["rgb"], layer["robot_mask"], real, real_mask))
        return gains

    def _observation(self) -> dict[str, Any]:
        self._frames = {}
        observation: dict[str, Any] = {"agent_pos": self.agent_pos()}
        if self.obs_type == "pixels_agent_pos":
            self._frames = {name: self._render_frame(name) for name in self.interface.cameras}
            observation["pixels"] = {name: frame.copy() for name, frame in self._frames.items()}
        return observation

    def _info(self) -> dict[str, Any]:
        target = self.task_scene.target
        assert target is not None
        result = evaluate(self.scene, target, self.task_scene.source_half_height_m, self._gripper_open)
        self._grasped_ever = self._grasped_ever or result.grasped
        return {
            "t": self._t,
            "grasped": result.grasped,
            "grasped_ever": self._grasped_ever,
            "on_target": result.on_target,
            "released": result.released,
            "xy_distance_m": result.xy_distance_m,
            "is_success": result.success,
        }
