"""The json + mp4 sample layout of ``../shared/data/bridge_v2`` and ``../shared/data/droid``.

Each episode is a folder ``episode_<N>/`` holding ``annotation.json`` and one mp4 per camera.

Alignment decisions (documented in the README):

* **Bridge**: ``T`` video frames, ``state[T, 7]`` and ``continuous_gripper_state[T]`` per frame, but
  only ``action[T-1, 7]``: action ``t`` moves the arm from frame ``t`` to ``t+1``, so the last frame
  has no recorded action. Its action is padded with a zero end-effector motion and the last gripper
  command (hold still), which keeps every frame of the video; ``Provenance.extra["padded_action_frames"]``
  lists the padded frames.
* **DROID**: the raw arrays run at 15 Hz against 5 fps video (``raw_length`` is ``3 * T`` or one
  less). Frame ``t`` takes raw sample ``3 t``, the one recorded with it: the file's own 5 Hz
  ``states`` equal exactly those samples. The action of frame ``t`` is the commanded joint position
  and gripper position at raw sample ``3 t`` (the command issued at that frame).
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rebot_lerobot.episode import Episode, Provenance
from rebot_lerobot.errors import EpisodeError, SourceError
from rebot_lerobot.frames import Frames, VideoFileFrames
from rebot_lerobot.sources.base import EpisodeSource

BRIDGE_STATE_NAMES = ["x", "y", "z", "roll", "pitch", "yaw", "gripper_open"]
BRIDGE_ACTION_NAMES = ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper_open_command"]
DROID_JOINT_NAMES = [f"joint_{i}" for i in range(1, 8)]
DROID_CAMERAS = {"0.mp4": "exterior_1_left", "1.mp4": "exterior_2_left", "2.mp4": "wrist_left"}
DROID_RAW_PER_FRAME = 3
"""DROID's raw arrays are sampled at 15 Hz, three samples per 5 fps video frame."""


@dataclass(frozen=True)
class SamplesPreset:
    """How to read one flavour of the sample layout.

    Attributes:
        name: ``"bridge"`` or ``"droid"``.
        robot_type: Robot type of every episode.
        fps: Video frame rate in Hz.
        cameras: Video file name to camera name.
    """

    name: str
    robot_type: str
    fps: float
    cameras: dict[str, str]


SAMPLES_PRESETS: dict[str, SamplesPreset] = {
    "bridge": SamplesPreset("bridge", "widowx_250s", 5.0, {"rgb.mp4": "image_0"}),
    "droid": SamplesPreset("droid", "franka_panda_robotiq_2f85", 5.0, DROID_CAMERAS),
}


def _episode_number(path: Path) -> int:
    match = re.fullmatch(r"episode_(\d+)", path.name)
    return int(match.group(1)) if match else -1


class SamplesSource(EpisodeSource):
    """Episodes from a folder of ``episode_<N>/`` sample folders.

    Args:
        root: Folder holding the ``episode_<N>`` folders.
        preset: ``"bridge"`` or ``"droid"`` (or a :class:`SamplesPreset`).
        episodes: Positions (0-based, in ascending ``N`` order) to select; ``None`` selects all.

    Raises:
        SourceError: ``root`` is missing, holds no episode folders, or the preset is unknown.
    """

    source_format = "samples"

    def __init__(self, root: str | Path, preset: str | SamplesPreset = "bridge", episodes: Sequence[int] | None = None):
        super().__init__(episodes)
        self.root = Path(root)
        if isinstance(preset, str):
            if preset not in SAMPLES_PRESETS:
                raise SourceError(f"unknown preset {preset!r}; known: {', '.join(SAMPLES_PRESETS)}")
            preset = SAMPLES_PRESETS[preset]
        self.preset = preset
        if not self.root.is_dir():
            raise SourceError(f"sample folder not found: {self.root}")
        self._folders = sorted(
            (p for p in self.root.iterdir() if p.is_dir() and _episode_number(p) >= 0), key=_episode_number
        )
        if not self._folders:
            raise SourceError(f"{self.root} holds no episode_<N> folders")

    @property
    def name(self) -> str:
        return str(self.root)

    def num_episodes(self) -> int:
        return len(self._folders)

    def load(self, index: int) -> Episode:
        folder = self._folders[index]
        episode_id = f"{self.root.name}/{folder.name}"
        annotation_path = folder / "annotation.json"
        if not annotation_path.is_file():
            raise EpisodeError(episode_id, "annotation.json", f"missing: {annotation_path}")
        try:
            annotation = json.loads(annotation_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise EpisodeError(episode_id, "annotation.json", f"cannot parse {annotation_path}: {exc}") from exc
        cameras: dict[str, Frames] = {}
        for file_name, camera in self.preset.cameras.items():
            cameras[camera] = VideoFileFrames(folder / file_name, episode_id, f"observation.images.{camera}")
        num_frames = len(next(iter(cameras.values())))
        provenance_extra: dict[str, object] = {"folder": str(folder), "episode_id": str(annotation.get("episode_id"))}
        reader = _bridge_fields if self.preset.name == "bridge" else _droid_fields
        fields = reader(annotation, num_frames, episode_id, provenance_extra)
        return Episode(
            episode_id=episode_id,
            cameras=cameras,
            instruction=_instruction(annotation, episode_id),
            fps=self.preset.fps,
            robot_type=self.preset.robot_type,
            provenance=Provenance(self.name, index, self.source_format, provenance_extra),
            **fields,
        )


def _instruction(annotation: dict, episode_id: str) -> str:
    texts = annotation.get("texts", [""])
    if isinstance(texts, str):
        texts = [texts]
    if not isinstance(texts, list) or not all(isinstance(t, str) for t in texts):
        raise EpisodeError(episode_id, "texts", f"expected a list of strings, got {texts!r:.80}")
    return next((t.strip() for t in texts if t.strip()), "")


def _array(annotation: dict, key: str, episode_id: str, ndim: int) -> np.ndarray:
    if key not in annotation:
        raise EpisodeError(episode_id, key, "missing from annotation.json")
    try:
        array = np.asarray(annotation[key], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise EpisodeError(episode_id, key, f"not a numeric array: {exc}") from exc
    if array.ndim != ndim:
        raise EpisodeError(episode_id, key, f"expected {ndim} dimensions, got shape {array.shape}")
    return array


def _bridge_fields(annotation: dict, num_frames: int, episode_id: str, extra: dict[str, object]) -> dict:
    state = _array(annotation, "state", episode_id, 2)
    action = _array(annotation, "action", episode_id, 2)
    gripper = _array(annotation, "continuous_gripper_state", episode_id, 1)
    if len(state) != num_frames:
        raise EpisodeError(episode_id, "state", f"{len(state)} rows for {num_frames} video frames")
    if len(gripper) != num_frames:
        raise EpisodeError(episode_id, "continuous_gripper_state", f"{len(gripper)} values for {num_frames} frames")
    if state.shape[1] != 7 or action.shape[1] != 7:
        raise EpisodeError(episode_id, "state" if state.shape[1] != 7 else "action", "expected 7 columns")
    if len(action) == num_frames - 1:
        hold = np.zeros((1, 7))
        hold[0, 6] = action[-1, 6] if len(action) else state[-1, 6]
        action = np.concatenate([action, hold])
        extra["padded_action_frames"] = [num_frames - 1]
    elif len(action) != num_frames:
        raise EpisodeError(
            episode_id, "action", f"{len(action)} rows for {num_frames} video frames (expected {num_frames - 1})"
        )
    return {
        "action": action,
        "state": state,
        "gripper": gripper,
        "ee_pose": state[:, :6],
        "action_names": BRIDGE_ACTION_NAMES,
        "state_names": BRIDGE_STATE_NAMES,
    }


def _droid_fields(annotation: dict, num_frames: int, episode_id: str, extra: dict[str, object]) -> dict:
    if int(annotation.get("video_length", num_frames)) != num_frames:
        raise EpisodeError(
            episode_id, "video_length", f"annotation says {annotation['video_length']}, videos have {num_frames} frames"
        )
    raw_index = np.arange(num_frames) * DROID_RAW_PER_FRAME
    raw: dict[str, np.ndarray] = {}
    for key, ndim in (
        ("observation.state.joint_position", 2),
        ("observation.state.gripper_position", 1),
        ("observation.state.cartesian_position", 2),
        ("action.joint_position", 2),
        ("action.gripper_position", 1),
    ):
        array = _array(annotation, key, episode_id, ndim)
        if len(array) <= raw_index[-1]:
            raise EpisodeError(
                episode_id,
                key,
                f"{len(array)} raw samples at 15 Hz cannot cover {num_frames} frames at 5 fps "
                f"(need at least {raw_index[-1] + 1})",
            )
        raw[key] = array[raw_index]
    joints = raw["observation.state.joint_position"]
    gripper = raw["observation.state.gripper_position"]
    extra["raw_per_frame"] = DROID_RAW_PER_FRAME
    return {
        "action": np.concatenate([raw["action.joint_position"], raw["action.gripper_position"][:, None]], axis=1),
        "state": np.concatenate([joints, gripper[:, None]], axis=1),
        "gripper": gripper,
        "ee_pose": raw["observation.state.cartesian_position"],
        "joint_positions": joints,
        "action_names": [*DROID_JOINT_NAMES, "gripper"],
        "state_names": [*DROID_JOINT_NAMES, "gripper"],
    }
