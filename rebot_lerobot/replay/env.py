"""`ReplayEnv`: a real episode's digital twin as a Gymnasium environment (``rebot/Replay-v0``).

Built from an :class:`~rebot_lerobot.episode.Episode`, a new object and optionally a container,
the environment

1. plans the replay once: tracks the recorded robot (6D IK or joints), finds the grasp and release
   frames, estimates the table height, and places the object at the twin's grasp centre at grasp
   time (resting on the table, turned so the fingers close across its narrow side) and the
   container at the release position;
2. ``reset(seed)`` puts robot and objects at their start; ``step(action)`` executes one action of
   the dataset's action space for one frame period, so the same env replays a recording
   (``env.replay()``) or rolls out a policy.

Observations: ``pixels`` (camera -> RGB), ``robot_mask`` / ``object_mask`` (camera -> 0/1 uint8,
from MuJoCo's segmentation pass), optional ``depth``, and ``agent_pos`` (the dataset's state
vector). ``info``: ``distance_m`` (object centre to grasp centre), ``grasped`` (both fingers on
the object), ``is_success`` (object held and lifted at least 1 cm, latched).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode
from rebot_lerobot.errors import RebotError
from rebot_lerobot.geometry import matrix_to_rpy, rpy_to_matrix
from rebot_lerobot.replay.controller import (
    ActionExecutor,
    TrackedTrajectory,
    move_arm_to,
    rotation_error_rad,
    track_states,
)
from rebot_lerobot.replay.events import GraspEvents, detect_grasp_events
from rebot_lerobot.replay.table import table_height_from_gripper
from rebot_lerobot.replay.validate import ReplayValidation, ValidationConfig, fails_at, validate_replay
from rebot_lerobot.twin.camera import camera_preset
from rebot_lerobot.twin.scene import CONTAINER_BODY, OBJECT_BODY, PlacedObject, Scene, SceneConfig

LIFT_SUCCESS_M = 0.01
GRIPPER_CLOSE_THRESHOLD = 0.3
"""Commanded closures above this close the gripper fully (see ``binarize_gripper``)."""


class ReplayError(RebotError, ValueError):
    """A replay cannot be set up (no trajectory, unknown camera, bad action)."""


def default_cameras(episode: Episode) -> dict[str, CameraCalibration]:
    """Calibrations of the episode's cameras: its own where known, else a preset per robot type."""
    if episode.robot_type == "widowx_250s":
        name = next(iter(episode.cameras), "image_0")
        presets = {name: camera_preset("simplerenv_bridge")}
    else:
        # DROID: the two exterior cameras get generic guesses until registered; the wrist camera
        # moves with the gripper and has no preset.
        exterior = [n for n in episode.cameras if not n.startswith("wrist")] or ["exterior_1_left"]
        presets = {name: camera_preset(f"droid_exterior_{1 + i % 2}") for i, name in enumerate(exterior)}
    return {**presets, **episode.calibration}


@dataclass
class ReplayPlan:
    """What is computed once per episode, before any physics.

    Attributes:
        tracked: Joint targets that follow the recorded robot.
        events: Grasp and release frames.
        table_height_m: Table top height.
        grasp_position_m: Grasp centre at ``t_grasp`` (where the object goes).
        release_position_m: Grasp centre at ``t_release`` (where a container goes).
        object_yaw_rad: Object yaw so the fingers close across its narrow side.
    """

    tracked: TrackedTrajectory
    events: GraspEvents
    table_height_m: float
    grasp_position_m: np.ndarray | None
    release_position_m: np.ndarray | None
    object_yaw_rad: float = 0.0
    notes: list[str] = field(default_factory=list)


def _resolve(obj: object) -> object:
    if obj is None or not isinstance(obj, str):
        return obj
    from rebot_lerobot.twin.objects import resolve_object

    return resolve_object(obj)


def plan_replay(episode: Episode, table_height_m: float | None = None) -> ReplayPlan:
    """Track the recording kinematically, find the grasp, the table and where objects go."""
    scene = Scene(SceneConfig(episode.robot_type, table_height_m=-10.0))
    tracked = track_states(scene, episode)
    events = detect_grasp_events(episode.gripper)
    notes = [events.reason] if events.reason else []
    data = mujoco.MjData(scene.model)

    def grasp_frame(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        data.qpos[scene.arm_qpos_adr] = qpos
        mujoco.mj_kinematics(scene.model, data)
        return data.site_xpos[scene.tcp_site_id].copy(), data.site_xmat[scene.tcp_site_id].reshape(3, 3).copy()

    if table_height_m is None:
        # The fingers close and open on an object resting on the table: the table is just below
        # the fingertips at those two frames. Without a grasp, below the lowest point they reach.
        frames = None if events.t_grasp is None else [events.t_grasp, min(events.t_release, len(tracked.qpos) - 1)]
        table_height_m = table_height_from_gripper(scene, tracked.qpos, frames)
        where = "over the episode" if frames is None else f"at frames {frames[0]} and {frames[1]}"
        notes.append(f"table height {table_height_m:.3f} m: just below the lowest fingertip point {where}")
    grasp = release = None
    yaw = 0.0
    if events.t_grasp is not None:
        grasp, grasp_rotation = grasp_frame(tracked.qpos[events.t_grasp])
        # Fingers close along the tcp frame's y axis (both robots): put the object's narrow (x) side
        # across it, i.e. the object's long axis along the tcp's horizontal x direction.
        closing = grasp_rotation[:, 1]
        yaw = float(np.arctan2(closing[1], closing[0]) + np.pi / 2)
        release_frame = min(events.t_release or len(tracked.qpos) - 1, len(tracked.qpos) - 1)
        release, _ = grasp_frame(tracked.qpos[release_frame])
    scene.close()
    return ReplayPlan(tracked, events, float(table_height_m), grasp, release, yaw, notes)


TABLE_MARGIN_M = 0.15


def _table_extent(plan: ReplayPlan) -> dict[str, tuple[float, float]]:
    """A table top covering the grasp and release points with a margin, not the whole workspace.

    The height is only known where the gripper closes and opens; elsewhere the real scene may be
    lower (DROID picks from shelves and drops into bins), and an infinite table there would block
    the replayed gripper.
    """
    points = [p[:2] for p in (plan.grasp_position_m, plan.release_position_m) if p is not None]
    if not points:
        return {}
    low = np.min(points, axis=0) - TABLE_MARGIN_M
    high = np.max(points, axis=0) + TABLE_MARGIN_M
    return {"table_center_xy_m": tuple((low + high) / 2), "table_size_m": tuple(high - low)}


class ReplayEnv(gym.Env):
    """Digital twin of one real episode with a new object.

    Args:
        episode: The source episode (or give ``dataset`` + ``episode_index``).
        dataset: A LeRobot dataset folder / repo id to load the episode from.
        episode_index: Episode index in ``dataset``.
        object: Object to place at the grasp point: a library name, primitive spec or mesh path, or
            a ``SceneObject``; ``None`` for a robot-only twin.
        container: Optional container placed at the release point.
        cameras: Camera calibrations (default: the episode's, else a robot preset).
        tracking: ``"action"`` (default): ``step`` integrates the given action, as a policy would;
            ``"state"``: the arm follows the recorded states exactly (video alignment) and only the
            gripper command of the action is used.
        obs_mode: ``"pixels"`` (RGB + masks + agent_pos) or ``"state"`` (agent_pos only, no rendering).
        depth: Include depth images in observations.
        image_scale: Render at this fraction of the calibrated resolution (speed).
        table_height_m: Table top height; estimated from the recording when ``None``.
        binarize_gripper: Close fully whenever the commanded closure exceeds 0.3: the new object may
            be smaller than the real one, and a closure calibrated to the old width would not grip it.
        randomize_object: On reset, jitter the object's yaw (+-15 deg) and position (+-5 mm) from the seed.
        object_offset_m: Shift (x, y) of the object from the grasp point, metres (robustness studies;
            a 10 cm shift must make validation reject the replay).
        table_texture: Give the twin's table a procedural texture (for twin videos meant to be seen).
        plan: The episode's :func:`plan_replay`, when the caller already has it (it is the same for
            every object, and costs about 0.9 s on a DROID episode); ``table_height_m`` is then unused.
        validation: Thresholds for :meth:`replay`.
        render_mode: Only ``"rgb_array"``.
        max_visual_faces: Simplify the robot's visual-only meshes to at most this many faces each for
            rendering (``SceneConfig.max_visual_faces``; physics unchanged); ``None`` keeps them.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        episode: Episode | None = None,
        dataset: str | None = None,
        episode_index: int = 0,
        object: object = "green_cube",
        container: object = None,
        cameras: dict[str, CameraCalibration] | None = None,
        tracking: str = "action",
        obs_mode: str = "pixels",
        depth: bool = False,
        image_scale: float = 1.0,
        table_height_m: float | None = None,
        binarize_gripper: bool = True,
        randomize_object: bool = False,
        object_offset_m: tuple[float, float] = (0.0, 0.0),
        table_texture: bool = False,
        plan: ReplayPlan | None = None,
        validation: ValidationConfig | None = None,
        render_mode: str | None = "rgb_array",
        max_visual_faces: int | None = None,
    ) -> None:
        if episode is None:
            if dataset is None:
                from rebot_lerobot.replay.scripted import scripted_pick_place

                episode = scripted_pick_place()
            else:
                from rebot_lerobot.sources.lerobot import LeRobotSource

                episode = LeRobotSource(dataset).load(episode_index)
        if tracking not in ("action", "state"):
            raise ReplayError(f"tracking must be 'action' or 'state', got {tracking!r}")
        if obs_mode not in ("pixels", "state"):
            raise ReplayError(f"obs_mode must be 'pixels' or 'state', got {obs_mode!r}")
        if render_mode not in (None, "rgb_array"):
            raise ReplayError(f"render_mode must be 'rgb_array', got {render_mode!r}")
        self.episode = episode
        self.tracking = tracking
        self.obs_mode = obs_mode
        self.depth = depth
        self.render_mode = render_mode
        self.binarize_gripper = binarize_gripper
        self.randomize_object = randomize_object
        self.validation_config = validation or ValidationConfig()
        self.metadata = {**self.metadata, "render_fps": round(episode.fps)}
        calibrations = cameras if cameras is not None else default_cameras(episode)
        if image_scale != 1.0:
            calibrations = {
                name: c.scaled(max(8, round(c.width * image_scale)), max(8, round(c.height * image_scale)))
                for name, c in calibrations.items()
            }
        self.cameras = calibrations
        self.object = _resolve(object)
        self.container = _resolve(container)

        self.plan = plan if plan is not None else plan_replay(episode, table_height_m)
        placed = []
        if self.object is not None and self.plan.grasp_position_m is not None:
            position = np.array([*(self.plan.grasp_position_m[:2] + object_offset_m), self.plan.table_height_m])
            placed.append(PlacedObject(self.object, position, self.plan.object_yaw_rad, OBJECT_BODY))
        if self.container is not None and self.plan.release_position_m is not None:
            position = np.array([*self.plan.release_position_m[:2], self.plan.table_height_m])
            placed.append(PlacedObject(self.container, position, 0.0, CONTAINER_BODY))
        self.scene = Scene(
            SceneConfig(
                episode.robot_type,
                self.cameras,
                table_height_m=self.plan.table_height_m,
                objects=placed,
                table_texture=table_texture,
                max_visual_faces=max_visual_faces,
                **_table_extent(self.plan),
            )
        )
        self._object_joint = {
            role: self.scene.model.body_jntadr[body] for role, body in self.scene.object_body_ids.items()
        }
        self._object_start = {role: self.scene.data.qpos[self._qpos_slice(role)].copy() for role in self._object_joint}
        self._substeps = max(1, round(1.0 / (episode.fps * self.scene.model.opt.timestep)))
        self._build_spaces()
        self._t = 0
        self._rest_z = 0.0
        self._executor: ActionExecutor | None = None
        self._success = False

    # -- spaces ---------------------------------------------------------------------------------

    def _qpos_slice(self, role: str) -> slice:
        adr = int(self.scene.model.jnt_qposadr[self._object_joint[role]])
        return slice(adr, adr + 7)

    def _build_spaces(self) -> None:
        episode = self.episode
        state_dim = episode.state.shape[1]
        spaces: dict[str, gym.Space] = {
            "agent_pos": gym.spaces.Box(-np.inf, np.inf, shape=(state_dim,), dtype=np.float32),
        }
        if self.obs_mode == "pixels":

            def images(channels: tuple[int, ...], low: float, high: float, dtype: type) -> gym.spaces.Dict:
                return gym.spaces.Dict(
                    {
                        name: gym.spaces.Box(low, high, shape=(c.height, c.width, *channels), dtype=dtype)
                        for name, c in self.cameras.items()
                    }
                )

            spaces["pixels"] = images((3,), 0, 255, np.uint8)
            spaces["robot_mask"] = images((), 0, 1, np.uint8)
            spaces["object_mask"] = images((), 0, 1, np.uint8)
            if self.depth:
                spaces["depth"] = images((), 0.0, np.inf, np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        if episode.robot_type == "widowx_250s":
            # Bridge deltas per 5 Hz step stay well inside 5 cm and 0.25 rad.
            low = np.array([-0.05] * 3 + [-0.25] * 3 + [0.0], dtype=np.float32)
            high = np.array([0.05] * 3 + [0.25] * 3 + [1.0], dtype=np.float32)
        else:
            joint_low, joint_high = self.scene.arm_joint_range.T
            low = np.array([*joint_low, 0.0], dtype=np.float32)
            high = np.array([*joint_high, 1.0], dtype=np.float32)
        self.action_space = gym.spaces.Box(low, high, dtype=np.float32)

    # -- gym API --------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        q0 = self.plan.tracked.qpos[0]
        self.scene.reset(q0, self._closure(float(self.episode.gripper[0])))
        for role, start in self._object_start.items():
            qpos = start.copy()
            if self.randomize_object and role == OBJECT_BODY:
                qpos[:2] += self.np_random.uniform(-0.005, 0.005, size=2)
                yaw = self.np_random.uniform(-np.radians(15), np.radians(15))
                turn = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
                mujoco.mju_mulQuat(qpos[3:7], turn, start[3:7].copy())
            self.scene.data.qpos[self._qpos_slice(role)] = qpos
        mujoco.mj_forward(self.scene.model, self.scene.data)
        self.scene.step(0.3)  # let objects settle on the table before the first frame
        center = self.object_center()
        self._rest_z = 0.0 if center is None else float(center[2])
        self._executor = ActionExecutor(self.scene, q0)
        self._t = 0
        self._success = False
        return self._observation(), self._info()

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        assert self._executor is not None, "call reset() first"
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ReplayError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        if not np.isfinite(action).all():
            raise ReplayError(f"action at step {self._t} has non-finite values: {action.tolist()}")
        next_frame = min(self._t + 1, self.episode.length - 1)
        if self.tracking == "state":
            target = self.plan.tracked.qpos[next_frame]
            self._executor.qpos = target
        else:
            target = self._executor.step(action).qpos
        closure = self._closure(self._executor.gripper_closure(action))
        self._move_to(target, closure)
        self._t += 1
        info = self._info()
        self._success = self._success or (info["grasped"] and info["lift_m"] >= LIFT_SUCCESS_M)
        info["is_success"] = self._success
        truncated = self._t >= self.episode.length - 1
        return self._observation(), float(self._success), False, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        camera = next(iter(self.cameras))
        return self.scene.render(camera)["rgb"]

    def close(self) -> None:
        self.scene.close()

    # -- helpers --------------------------------------------------------------------------------

    def _closure(self, closure: float) -> float:
        if self.binarize_gripper:
            return 1.0 if closure > GRIPPER_CLOSE_THRESHOLD else 0.0
        return closure

    def _move_to(self, arm_target: np.ndarray, closure: float) -> None:
        move_arm_to(self.scene, arm_target, closure, self._substeps)

    def object_center(self) -> np.ndarray | None:
        if OBJECT_BODY not in self.scene.object_body_ids:
            return None
        return self.scene.data.xipos[self.scene.object_body_ids[OBJECT_BODY]].copy()

    def _info(self) -> dict[str, Any]:
        center = self.object_center()
        tcp = self.scene.tcp_position()
        lift = 0.0 if center is None else float(center[2] - self._rest_z)
        return {
            "t": self._t,
            "distance_m": float("nan") if center is None else float(np.linalg.norm(center - tcp)),
            "grasped": self.scene.object_in_gripper_contact(),
            "lift_m": lift,
            "is_success": self._success,
        }

    def agent_pos(self) -> np.ndarray:
        """The dataset's state vector computed from the twin."""
        closure = float(
            np.clip(
                (self.scene.data.ctrl[self.scene.gripper_actuator_id] - self.scene.robot.gripper_ctrl_open)
                / (self.scene.robot.gripper_ctrl_closed - self.scene.robot.gripper_ctrl_open),
                0,
                1,
            )
        )
        if self.episode.robot_type == "widowx_250s":
            position, rotation = self.scene.ee_pose()
            return np.array([*position, *matrix_to_rpy(rotation), 1.0 - closure], dtype=np.float32)
        return np.array([*self.scene.arm_qpos(), closure], dtype=np.float32)

    def _observation(self) -> dict[str, Any]:
        obs: dict[str, Any] = {"agent_pos": self.agent_pos()}
        if self.obs_mode == "state":
            return obs
        pixels, robot, objects, depth = {}, {}, {}, {}
        for name in self.cameras:
            layer = self.scene.render(name, depth=self.depth)
            pixels[name] = layer["rgb"]
            robot[name] = layer["robot_mask"].astype(np.uint8)
            objects[name] = layer["object_mask"].astype(np.uint8)
            if self.depth:
                depth[name] = layer["depth"]
        obs.update({"pixels": pixels, "robot_mask": robot, "object_mask": objects})
        if self.depth:
            obs["depth"] = depth
        return obs

    # -- replay of the recording -----------------------------------------------------------------

    def replay(
        self, seed: int | None = 0, frame_callback: Any = None, stop_when_rejected: bool = False
    ) -> ReplayResult:
        """Replay the recorded actions from ``reset(seed)`` to the end and validate the result.

        Args:
            seed: Reset seed.
            frame_callback: Called as ``callback(t, observation)`` for every frame (t = 0 .. T-1).
            stop_when_rejected: Stop at the first frame that already rejects the replay
                (:func:`~rebot_lerobot.replay.validate.fails_at`: the object out of the gripper or below the
                table inside the validation window, or non-finite): the same replays are accepted and rejected,
                the result's arrays end there, and where two reasons would reject it, the reason is the first
                to happen (a full replay names a sinking object before one that left the gripper earlier).

        Returns:
            Tracking errors against the recording, per-frame positions and the validation.
        """
        obs, _ = self.reset(seed=seed)
        T = self.episode.length
        centers, tcps, ee_positions, ee_rotations = [], [], [], []

        def record(observation: dict) -> None:
            center = self.object_center()
            centers.append(center if center is not None else np.full(3, np.nan))
            tcps.append(self.scene.tcp_position())
            position, rotation = self.scene.ee_pose()
            ee_positions.append(position)
            ee_rotations.append(rotation)
            if frame_callback is not None:
                frame_callback(len(centers) - 1, observation)

        record(obs)
        check = stop_when_rejected and self.object is not None
        for t in range(T - 1):
            obs, *_ = self.step(self.episode.action[t].astype(np.float64))
            record(obs)
            if check and fails_at(t + 1, centers[-1], tcps[-1], self.plan.events, self.plan.table_height_m,
                                  self.validation_config):  # fmt: skip
                break
        played = len(centers)
        position_error = rotation_error = np.zeros(played)
        if self.episode.ee_pose is not None:
            recorded = self.episode.ee_pose[:played]
            position_error = np.linalg.norm(np.array(ee_positions) - recorded[:, :3], axis=1)
            rotation_error = np.array(
                [rotation_error_rad(r, rpy_to_matrix(p[3:6])) for r, p in zip(ee_rotations, recorded, strict=True)]
            )
        validation = (
            validate_replay(
                np.array(centers), np.array(tcps), self.plan.events, self.plan.table_height_m, self.validation_config
            )
            if self.object is not None
            else None
        )
        return ReplayResult(self.plan, position_error, rotation_error, np.array(centers), np.array(tcps), validation)


@dataclass
class ReplayResult:
    """What :meth:`ReplayEnv.replay` measured.

    Attributes:
        plan: The replay plan (events, table height, placement).
        position_error_m: ``[T]`` simulated end-effector vs recorded position.
        rotation_error_rad: ``[T]`` simulated vs recorded orientation (Bridge).
        object_center_m: ``[T, 3]`` object centre per frame.
        grasp_center_m: ``[T, 3]`` gripper grasp centre per frame.
        validation: Accept/reject with the reason (``None`` without an object).
    """

    plan: ReplayPlan
    position_error_m: np.ndarray
    rotation_error_rad: np.ndarray
    object_center_m: np.ndarray
    grasp_center_m: np.ndarray
    validation: ReplayValidation | None
