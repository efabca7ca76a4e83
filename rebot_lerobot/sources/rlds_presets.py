"""RLDS presets: how one RLDS dataset's streams map onto :class:`~rebot_lerobot.episode.Episode` fields.

An :class:`RLDSPreset` says which flat RLDS keys are the cameras, state and action of a dataset, and
how to read a gripper closure (0 = open .. 1 = closed) from them. Presets for BridgeData V2
(:data:`BRIDGE_PRESET`) and DROID (:data:`DROID_PRESET`) are known by name (:data:`RLDS_PRESETS`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from rebot_lerobot.errors import SourceError

__all__ = [
    "BRIDGE_PRESET",
    "DROID_PRESET",
    "GRIPPER_RAW_SLACK",
    "RLDS_PRESETS",
    "FieldColumns",
    "GripperSpec",
    "RLDSPreset",
    "get_preset",
]

GRIPPER_RAW_SLACK = 0.25
"""How far a raw gripper value may fall outside [0, 1] before it is taken as a wrong key, column or scale."""


@dataclass(frozen=True)
class FieldColumns:
    """Some columns of one per-step feature.

    Attributes:
        key: Flat RLDS key, e.g. ``"steps/observation/state"``.
        columns: Column indices to take from the feature's ``[T, D]`` values; ``None`` takes all.
    """

    key: str
    columns: tuple[int, ...] | None = None


@dataclass(frozen=True)
class GripperSpec:
    """How to read the gripper closure (0 = open .. 1 = closed) from one column of a feature.

    The result is ``clip(1 - x, 0, 1)`` if ``invert`` else ``clip(x, 0, 1)``; raw values further
    than :data:`GRIPPER_RAW_SLACK` outside [0, 1] raise instead, because they mean the preset points
    at the wrong column or the dataset uses another scale, which clipping would hide.

    Attributes:
        key: Flat RLDS key of the feature holding the gripper value.
        column: Column of that feature.
        invert: The raw value is an opening (1 = open), not a closure.
    """

    key: str
    column: int
    invert: bool = False


@dataclass(frozen=True)
class RLDSPreset:
    """How one RLDS dataset maps onto :class:`~rebot_lerobot.episode.Episode` fields.

    Attributes:
        name: Preset name, used in messages.
        robot_type: A key of :data:`~rebot_lerobot.episode.ROBOT_TYPES`.
        fps: Control / frame rate in Hz.
        cameras: RLDS image key (``"steps/observation/image_0"``) to camera name (``"image_0"``).
            Keys absent from ``features.json`` are skipped.
        state: Features concatenated, in order, into the ``[T, S]`` state.
        state_names: One name per state column.
        action: Features concatenated into the ``[T, A]`` action.
        action_names: One name per action column.
        gripper: Where the gripper closure comes from.
        ee_pose: End-effector pose columns, xyz (m) + roll, pitch, yaw (rad), or ``None``.
        joint_positions: Arm joint position columns (rad), or ``None``.
        action_fallback: Used as the action when a key of ``action`` is absent from ``features.json``.
        action_fallback_names: One name per ``action_fallback`` column.
        instruction_keys: Per-step text features searched, in order, for the first non-empty instruction.
        camera_flags: RLDS image key to an episode-level boolean saying whether that camera holds
            real images (Bridge pads missing cameras with black frames).
        drop_blank_cameras: Drop cameras whose frames are all black (padding) when no flag says
            they are real.
        file_path_key: Episode-level text with the original data file, stored in provenance.
        camera_extrinsics: RLDS image key to an episode-level ``[x, y, z, roll, pitch, yaw]`` camera pose
            in the robot base frame (DROID's ``episode_metadata/extrinsics_exterior_cam_<n>``); keys
            absent from a record, or all zeros, are skipped. Read for Franka datasets (ZED 2
            intrinsics, :func:`~rebot_lerobot.camera.droid_camera`).
    """

    name: str
    robot_type: str
    fps: float
    cameras: Mapping[str, str] = field(hash=False)
    state: tuple[FieldColumns, ...]
    state_names: tuple[str, ...]
    action: tuple[FieldColumns, ...]
    action_names: tuple[str, ...]
    gripper: GripperSpec
    ee_pose: FieldColumns | None = None
    joint_positions: FieldColumns | None = None
    action_fallback: tuple[FieldColumns, ...] = ()
    action_fallback_names: tuple[str, ...] = ()
    instruction_keys: tuple[str, ...] = ("steps/language_instruction",)
    camera_flags: Mapping[str, str] = field(default_factory=dict, hash=False)
    drop_blank_cameras: bool = True
    file_path_key: str | None = "episode_metadata/file_path"
    camera_extrinsics: Mapping[str, str] = field(default_factory=dict, hash=False)


BRIDGE_PRESET = RLDSPreset(
    name="bridge",
    robot_type="widowx_250s",
    fps=5.0,
    cameras={f"steps/observation/image_{i}": f"image_{i}" for i in range(4)},
    camera_flags={f"steps/observation/image_{i}": f"episode_metadata/has_image_{i}" for i in range(4)},
    state=(FieldColumns("steps/observation/state"),),
    state_names=("x", "y", "z", "roll", "pitch", "yaw", "gripper_open"),
    action=(FieldColumns("steps/action"),),
    action_names=("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper_open_command"),
    # BridgeData stores the gripper as an opening: state[6] is ~1.0 at the start of every episode and
    # falls to 0.1-0.8 once the fingers close on an object, one step after the action command
    # (action[6]) drops from 1 to 0. See tests/test_rlds.py::test_bridge_gripper_direction.
    gripper=GripperSpec("steps/observation/state", column=6, invert=True),
    ee_pose=FieldColumns("steps/observation/state", columns=(0, 1, 2, 3, 4, 5)),
    joint_positions=None,
)
"""BridgeData V2 in the Octo / Open X-Embodiment ``bridge_dataset`` layout (WidowX 250s, 5 Hz)."""

# Names match the json + mp4 DROID samples source, so both sources give the same LeRobot features.
_DROID_JOINTS = tuple(f"joint_{i}" for i in range(1, 8))

DROID_PRESET = RLDSPreset(
    name="droid",
    robot_type="franka_panda_robotiq_2f85",
    fps=15.0,
    cameras={
        "steps/observation/exterior_image_1_left": "exterior_1_left",
        "steps/observation/exterior_image_2_left": "exterior_2_left",
        "steps/observation/wrist_image_left": "wrist_left",
    },
    state=(FieldColumns("steps/observation/joint_position"), FieldColumns("steps/observation/gripper_position")),
    state_names=(*_DROID_JOINTS, "gripper"),
    action=(FieldColumns("steps/action_dict/joint_position"), FieldColumns("steps/action_dict/gripper_position")),
    action_names=(*_DROID_JOINTS, "gripper"),
    # `steps/action` is documented as "6x joint velocities, 1x gripper position" but builders
    # disagree on its first six columns, so its names stay generic.
    action_fallback=(FieldColumns("steps/action"),),
    action_fallback_names=(*(f"action_{i}" for i in range(6)), "gripper"),
    # DROID's Robotiq position is already a closure: 0 = open, 1 = closed.
    gripper=GripperSpec("steps/observation/gripper_position", column=0, invert=False),
    ee_pose=FieldColumns("steps/observation/cartesian_position"),
    joint_positions=FieldColumns("steps/observation/joint_position"),
    instruction_keys=(
        "steps/language_instruction",
        "steps/language_instruction_2",
        "steps/language_instruction_3",
    ),
    camera_extrinsics={
        "steps/observation/exterior_image_1_left": "episode_metadata/extrinsics_exterior_cam_1",
        "steps/observation/exterior_image_2_left": "episode_metadata/extrinsics_exterior_cam_2",
    },
)
"""DROID in its RLDS release layout (Franka Panda + Robotiq 2F-85, 15 Hz)."""

RLDS_PRESETS: dict[str, RLDSPreset] = {"bridge": BRIDGE_PRESET, "droid": DROID_PRESET}
"""Known presets by name."""


def get_preset(preset: str | RLDSPreset) -> RLDSPreset:
    """Look a preset up by name (an :class:`RLDSPreset` is returned as is).

    Raises:
        SourceError: The name is unknown; the message lists the known presets.
    """
    if isinstance(preset, RLDSPreset):
        return preset
    try:
        return RLDS_PRESETS[preset]
    except (KeyError, TypeError):
        raise SourceError(f"unknown RLDS preset {preset!r}; known presets: {', '.join(sorted(RLDS_PRESETS))}") from None
