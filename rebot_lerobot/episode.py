"""`Episode`: the record every pipeline stage reads and writes.

An episode is one real (or synthetic) robot demonstration: per-camera frames decoded lazily, the
action and state streams, a gripper signal normalised to 0 = open .. 1 = closed, the language
instruction, the frame rate, the robot type, optional camera calibration and its provenance.
Construction validates everything that can be checked without decoding video; decoding errors
are raised later, when frames are read, and still name the episode and camera.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.errors import EpisodeError
from rebot_lerobot.frames import Frames

ROBOT_TYPES: dict[str, str] = {
    "widowx_250s": "Trossen WidowX 250 6-DOF (BridgeData V2)",
    "franka_panda_robotiq_2f85": "Franka Emika Panda with a Robotiq 2F-85 gripper (DROID)",
}
"""Robot types the digital twin knows, with what they are. Dataset ``robot_type`` values use these keys."""

GRIPPER_TOLERANCE = 0.05
"""How far outside [0, 1] a normalised gripper value may stray (sensor noise) before it is an error."""


@dataclass(frozen=True)
class Provenance:
    """Where an episode came from.

    Attributes:
        source: Dataset path or Hub repo id.
        episode_index: Index of the episode within that source.
        source_format: ``"samples"``, ``"rlds"``, ``"lerobot"`` or ``"synthetic"``.
        extra: Free-form JSON-serialisable details (original file path, object name, seed, ...).
    """

    source: str
    episode_index: int
    source_format: str
    extra: Mapping[str, object] = field(default_factory=dict)


@dataclass
class Episode:
    """One robot episode with lazily decoded frames.

    All per-frame arrays have the same length ``T`` as every camera. Arrays are float32; angles are
    radians, positions metres, in the robot base frame of the dataset.

    Attributes:
        episode_id: Human-readable identifier used in every error message.
        cameras: Camera name (e.g. ``"image_0"``, ``"exterior_1_left"``) to its frames.
        action: ``[T, A]`` actions as recorded (units as the dataset defines them).
        state: ``[T, S]`` robot state as recorded.
        gripper: ``[T]`` gripper closure, 0 = open .. 1 = closed.
        instruction: Natural-language task; may be empty (reported in ``warnings``).
        fps: Frame rate in Hz.
        robot_type: A key of :data:`ROBOT_TYPES`.
        provenance: Where the episode came from.
        action_names: One name per action dimension.
        state_names: One name per state dimension.
        ee_pose: Optional ``[T, 6]`` end-effector pose: xyz (m) + roll, pitch, yaw (rad).
        joint_positions: Optional ``[T, J]`` arm joint positions (rad).
        calibration: Optional camera name to calibration.
        scene_id: Recording setup, when the dataset says: episodes with the same ``scene_id`` were filmed
            by static cameras in the same placement (one rig, one session), so registration can fit
            their cameras jointly (:mod:`rebot_lerobot.sources.scenes`). None = not known.
        warnings: Non-fatal findings, e.g. an empty instruction; filled during validation.
    """

    episode_id: str
    cameras: dict[str, Frames]
    action: np.ndarray
    state: np.ndarray
    gripper: np.ndarray
    instruction: str
    fps: float
    robot_type: str
    provenance: Provenance
    action_names: Sequence[str] = ()
    state_names: Sequence[str] = ()
    ee_pose: np.ndarray | None = None
    joint_positions: np.ndarray | None = None
    calibration: dict[str, CameraCalibration] = field(default_factory=dict)
    scene_id: str | None = None
    warnings: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._validate()

    @property
    def length(self) -> int:
        """Number of frames ``T``."""
        return int(self.action.shape[0])

    def __len__(self) -> int:
        return self.length

    def _error(self, field_name: str, message: str) -> EpisodeError:
        return EpisodeError(self.episode_id, field_name, message)

    def _as_matrix(self, field_name: str, value: object, width: int | None = None) -> np.ndarray:
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise self._error(field_name, f"not numeric: {exc}") from exc
        if array.ndim != 2:
            raise self._error(field_name, f"expected a [T, D] array, got shape {array.shape}")
        if width is not None and array.shape[1] != width:
            raise self._error(field_name, f"expected {width} columns, got {array.shape[1]}")
        bad = ~np.isfinite(array)
        if bad.any():
            frame, dim = (int(i) for i in np.argwhere(bad)[0])
            raise self._error(
                field_name, f"{int(bad.sum())} non-finite value(s) (NaN/inf), first at frame {frame}, dim {dim}"
            )
        return array.astype(np.float32)

    def _validate(self) -> None:
        if self.scene_id is not None and (not isinstance(self.scene_id, str) or not self.scene_id.strip()):
            raise self._error("scene_id", f"must be a non-empty string or None, got {self.scene_id!r}")
        if self.robot_type not in ROBOT_TYPES:
            raise self._error(
                "robot_type", f"unknown robot type {self.robot_type!r}; known: {', '.join(sorted(ROBOT_TYPES))}"
            )
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise self._error("fps", f"must be a positive number of Hz, got {self.fps!r}")
        self.action = self._as_matrix("action", self.action)
        self.state = self._as_matrix("observation.state", self.state)
        gripper = self._as_matrix("gripper", np.asarray(self.gripper, dtype=np.float64).reshape(-1, 1), 1)[:, 0]
        out_of_range = (gripper < -GRIPPER_TOLERANCE) | (gripper > 1 + GRIPPER_TOLERANCE)
        if out_of_range.any():
            frame = int(np.argmax(out_of_range))
            raise self._error(
                "gripper", f"must be normalised to 0 (open)..1 (closed); frame {frame} is {gripper[frame]:.3f}"
            )
        self.gripper = np.clip(gripper, 0.0, 1.0)
        if self.ee_pose is not None:
            self.ee_pose = self._as_matrix("ee_pose", self.ee_pose, 6)
        if self.joint_positions is not None:
            self.joint_positions = self._as_matrix("joint_positions", self.joint_positions)

        length = self.length
        if length == 0:
            raise self._error("action", "episode has no frames")
        lengths = {"action": length, "observation.state": len(self.state), "gripper": len(self.gripper)}
        if self.ee_pose is not None:
            lengths["ee_pose"] = len(self.ee_pose)
        if self.joint_positions is not None:
            lengths["joint_positions"] = len(self.joint_positions)
        if not self.cameras:
            raise self._error("cameras", "an episode needs at least one camera")
        for name, frames in self.cameras.items():
            frames.bind(self.episode_id, f"observation.images.{name}")
            lengths[f"observation.images.{name}"] = len(frames)
        mismatched = {key: value for key, value in lengths.items() if value != length}
        if mismatched:
            described = ", ".join(f"{key}={value}" for key, value in lengths.items())
            field_name = next(iter(mismatched))
            raise self._error(field_name, f"lengths disagree ({described})")

        for names, array, field_name in (
            (self.action_names, self.action, "action"),
            (self.state_names, self.state, "observation.state"),
        ):
            if names and len(names) != array.shape[1]:
                raise self._error(field_name, f"{len(names)} names for {array.shape[1]} dimensions")
        self.action_names = list(self.action_names) or [f"action_{i}" for i in range(self.action.shape[1])]
        self.state_names = list(self.state_names) or [f"state_{i}" for i in range(self.state.shape[1])]

        for name in self.calibration:
            if name not in self.cameras:
                raise self._error("calibration", f"calibration for unknown camera {name!r}")

        if not isinstance(self.instruction, str):
            raise self._error("instruction", f"must be a string, got {type(self.instruction).__name__}")
        self.instruction = self.instruction.strip()
        if not self.instruction:
            self.warnings.append(f"episode {self.episode_id!r}: empty instruction")
