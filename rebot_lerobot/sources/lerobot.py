"""Episodes from a LeRobot v3 dataset: a local folder or a Hub repo id, through lerobot's own metadata.

Opening a source reads only its metadata (``meta/``, through ``LeRobotDatasetMetadata``; for a Hub repo
that is all it downloads). Loading an episode reads only that episode's rows of its own data file
(``data/chunk-*/file-*.parquet``, read with a filter on ``episode_index``), and its camera frames are
decoded lazily from its own mp4 files with lerobot's ``decode_video_frames``, a chunk at a time, when
they are first asked for. For a Hub repo each of those files is downloaded when it is first needed
(lerobot's snapshot cache), so a run, and each of its workers, fetches only the episodes it processes,
not the whole dataset (DROID's is 1.7 TB).
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rebot_lerobot.camera import CameraCalibration, droid_camera
from rebot_lerobot.episode import ROBOT_TYPES, Episode, Provenance
from rebot_lerobot.errors import EpisodeError, SourceError
from rebot_lerobot.frames import CallableFrames, Frames
from rebot_lerobot.sources.base import EpisodeSource
from rebot_lerobot.sources.scenes import scene_from_extrinsics

ROBOT_TYPE_ALIASES: dict[str, str] = {
    "widowx": "widowx_250s",
    "widowx_250": "widowx_250s",
    "wx250s": "widowx_250s",
    "panda": "franka_panda_robotiq_2f85",
    "franka": "franka_panda_robotiq_2f85",
    "franka_panda": "franka_panda_robotiq_2f85",
    "droid": "franka_panda_robotiq_2f85",
}
"""``robot_type`` strings seen in public LeRobot datasets, mapped to this project's robot types."""

_INDEXED_KEY = re.compile(r"^(?P<key>[^\[\]]+)\[(?P<index>-?\d+)\]$")

TOLERANCE_S = 1e-4
"""How far a decoded frame's timestamp may be from the one asked for (lerobot's default), in seconds."""


@dataclass
class LeRobotKeyMap:
    """Which dataset features play which role in an :class:`Episode`.

    Every field left ``None`` is filled from the dataset's features (see :meth:`resolve`).
    A feature may be indexed, ``"observation.state[6]"``, to take one column of a vector.

    Attributes:
        cameras: Video feature keys; default: every ``observation.images.*`` video feature.
        state: State vector key.
        action: Action vector key.
        gripper: Gripper feature; default ``observation.gripper`` (written by this project), else the
            last column of the state when its name mentions "gripper".
        gripper_open: Raw value meaning fully open (normalised to 0).
        gripper_closed: Raw value meaning fully closed (normalised to 1).
        ee_pose: End-effector pose feature ``[6]`` (xyz + rpy); default ``observation.ee_pose``, else
            ``observation.state.cartesian_position`` (LeRobot's DROID port).
        joint_positions: Arm joint positions feature; default ``observation.joint_positions``, else
            ``observation.state.joint_position`` (LeRobot's DROID port).
        camera_extrinsics: Per-camera pose feature, ``{camera}`` standing for the camera name: the
            camera's pose in the robot base frame as ``[x, y, z, roll, pitch, yaw]`` (DROID's
            convention, :func:`~rebot_lerobot.camera.camera_from_pose6`); used for Franka
            datasets (ZED 2 intrinsics) when present and not all zeros.
        robot_type: Overrides the dataset's ``robot_type``.
    """

    cameras: list[str] | None = None
    state: str = "observation.state"
    action: str = "action"
    gripper: str | None = None
    gripper_open: float = 0.0
    gripper_closed: float = 1.0
    ee_pose: str | None = None
    joint_positions: str | None = None
    camera_extrinsics: str = "camera_extrinsics.{camera}"
    robot_type: str | None = None

    def resolve(self, features: dict[str, dict], dataset: str) -> LeRobotKeyMap:
        """A copy with defaults filled in from ``features``; raises SourceError on unknown keys."""
        resolved = LeRobotKeyMap(**{**self.__dict__})
        if resolved.cameras is None:
            resolved.cameras = [k for k, v in features.items() if k.startswith("observation.images.")]
            resolved.cameras = [k for k in resolved.cameras if features[k]["dtype"] in ("video", "image")]
        if resolved.gripper is None:
            if "observation.gripper" in features:
                resolved.gripper = "observation.gripper[0]"
            else:
                names = _flat_names(features.get(resolved.state, {}))
                if names and "gripper" in str(names[-1]).lower():
                    resolved.gripper = f"{resolved.state}[-1]"
        if resolved.ee_pose is None:
            resolved.ee_pose = _first_present(features, "observation.ee_pose", "observation.state.cartesian_position")
        if resolved.joint_positions is None:
            resolved.joint_positions = _first_present(
                features, "observation.joint_positions", "observation.state.joint_position"
            )
        if not resolved.cameras:
            raise SourceError(f"{dataset}: no camera features (observation.images.*); set the key map's cameras")
        if resolved.gripper is None:
            raise SourceError(
                f"{dataset}: cannot tell which feature is the gripper; pass gripper='<key>[<column>]' "
                "with gripper_open/gripper_closed values"
            )
        for role, key in (
            ("state", resolved.state),
            ("action", resolved.action),
            ("gripper", resolved.gripper),
            ("ee_pose", resolved.ee_pose),
            ("joint_positions", resolved.joint_positions),
            *(("camera", c) for c in resolved.cameras),
        ):
            if key is not None and _split_key(key)[0] not in features:
                raise SourceError(f"{dataset}: {role} feature {key!r} not in the dataset (has {sorted(features)})")
        if resolved.gripper_open == resolved.gripper_closed:
            raise SourceError("gripper_open and gripper_closed must differ")
        return resolved


def _first_present(features: dict[str, dict], *keys: str) -> str | None:
    return next((key for key in keys if key in features), None)


def _split_key(key: str) -> tuple[str, int | None]:
    match = _INDEXED_KEY.match(key)
    return (match["key"], int(match["index"])) if match else (key, None)


def normalise_robot_type(robot_type: str | None) -> str | None:
    if robot_type is None:
        return None
    lowered = robot_type.strip().lower()
    return lowered if lowered in ROBOT_TYPES else ROBOT_TYPE_ALIASES.get(lowered, robot_type)


class LeRobotSource(EpisodeSource):
    """Episodes of a LeRobot v3 dataset.

    Args:
        source: A local dataset folder (holding ``meta/info.json``) or a Hub repo id ``user/name``
            (its metadata, then each loaded episode's files, downloaded into lerobot's cache when
            first needed; needs the network unless they are cached).
        episodes: Episode indices to select; ``None`` selects all.
        key_map: Feature roles; defaults suit datasets written by this project and most others.
        repo_id: Repo id to use for a local folder (default ``local/<folder name>``).

    Raises:
        SourceError: The folder or repo cannot be loaded, or the key map does not fit it.
    """

    source_format = "lerobot"

    def __init__(
        self,
        source: str | Path,
        episodes: Sequence[int] | None = None,
        key_map: LeRobotKeyMap | None = None,
        repo_id: str | None = None,
    ) -> None:
        super().__init__(episodes)
        from lerobot.datasets import LeRobotDatasetMetadata

        self._source = str(source)
        path = Path(source).expanduser()
        try:
            if path.exists():
                if not (path / "meta" / "info.json").is_file():
                    raise SourceError(f"{path} is not a LeRobot dataset (no meta/info.json)")
                self.meta = LeRobotDatasetMetadata(repo_id or f"local/{path.name}", root=path)
                self._hub = False
            elif re.fullmatch(r"[\w.-]+/[\w.-]+", str(source)) and not str(source).startswith((".", "/")):
                self.meta = LeRobotDatasetMetadata(str(source))  # meta/ only: episodes' files come when loaded
                self._hub = True
            else:
                raise SourceError(f"dataset not found: {source} is neither a folder nor a Hub repo id")
        except SourceError:
            raise
        except Exception as exc:  # lerobot/hub raise many kinds (offline, 404, corrupt parquet)
            raise SourceError(f"cannot load LeRobot dataset {source}: {type(exc).__name__}: {exc}") from exc
        self._root = Path(self.meta.root)
        self.key_map = (key_map or LeRobotKeyMap()).resolve(self.meta.features, self._source)
        self.robot_type = normalise_robot_type(self.key_map.robot_type or self.meta.robot_type) or "unknown"
        self._records = _read_records(self._root)

    @property
    def name(self) -> str:
        return self._source

    def num_episodes(self) -> int:
        return int(self.meta.total_episodes)

    def _file(self, relative: Path | str, episode_id: str, key: str) -> Path:
        """The local path of one of the dataset's files, downloading it first from a Hub repo if needed."""
        path = self._root / relative
        if path.is_file() or not self._hub:
            return path
        from huggingface_hub import snapshot_download
        from lerobot.utils.constants import HF_LEROBOT_HUB_CACHE

        try:  # as LeRobotDataset downloads a selection of episodes: the same revision, the same cache
            downloaded = snapshot_download(self.meta.repo_id, repo_type="dataset", revision=self.meta.revision,
                                           cache_dir=HF_LEROBOT_HUB_CACHE, allow_patterns=[str(relative)])  # fmt: skip
            self._root = Path(downloaded)
        except Exception as exc:  # offline, 404, network: many kinds
            raise EpisodeError(episode_id, key, f"cannot download {relative} from {self.meta.repo_id}: {exc}") from exc
        return self._root / relative

    def _rows(self, index: int, episode_id: str) -> object:
        """The episode's rows of its data file (a ``pyarrow.Table``, in frame order); no other file is read."""
        import pyarrow.parquet as pq

        path = self._file(self.meta.get_data_file_path(index), episode_id, "data")
        try:
            rows = pq.read_table(path, filters=[("episode_index", "=", index)])
        except Exception as exc:  # pyarrow raises many kinds for a missing or corrupt file
            raise EpisodeError(episode_id, "data", f"cannot read {path}: {exc}") from exc
        return rows.sort_by("index") if "index" in rows.column_names else rows

    def _column(self, rows: object, key: str, episode_id: str) -> np.ndarray:
        base, column = _split_key(key)
        values = _as_array(rows.column(base))  # type: ignore[attr-defined]
        if column is not None:
            if not -values.shape[1] <= column < values.shape[1]:
                raise EpisodeError(episode_id, key, f"column {column} out of range for width {values.shape[1]}")
            values = values[:, column : column + 1] if column != -1 else values[:, -1:]
        return values

    def _camera(self, episode_index: int, key: str, timestamps: np.ndarray, episode_id: str) -> Frames:
        from lerobot.datasets.video_utils import decode_video_frames

        record = self.meta.episodes[episode_index]
        relative = self.meta.get_video_file_path(episode_index, key)
        offset = float(record[f"videos/{key}/from_timestamp"])
        height, width = (int(v) for v in self.meta.features[key]["shape"][:2])

        def get_many(start: int, stop: int) -> np.ndarray:
            video_path = self._file(relative, episode_id, key)  # fetched on the first decode, not before
            try:
                frames = decode_video_frames(
                    video_path, [offset + float(t) for t in timestamps[start:stop]], TOLERANCE_S, return_uint8=True
                )
            except Exception as exc:  # decoder errors come in many types
                raise EpisodeError(episode_id, key, f"cannot decode {video_path}: {exc}") from exc
            # (N, C, H, W) -> (N, H, W, C) made contiguous here: a permuted view keeps the colour planes apart
            # in memory, and every later OpenCV call and pixel hash would copy it again.
            return np.ascontiguousarray(frames.permute(0, 2, 3, 1).numpy())

        return CallableFrames(
            lambda index: get_many(index, index + 1)[0], len(timestamps), height, width, get_many, chunk=16
        )

    def load(self, index: int) -> Episode:
        episode_id = f"{Path(self._source).name}/episode_{index}"
        if not 0 <= index < self.num_episodes():
            raise SourceError(f"{self.name}: episode index {index} out of range (source has {self.num_episodes()})")
        rows = self._rows(index, episode_id)
        keys = self.key_map
        action = self._column(rows, keys.action, episode_id)
        state = self._column(rows, keys.state, episode_id)
        raw_gripper = self._column(rows, keys.gripper, episode_id)[:, 0]  # type: ignore[arg-type]
        gripper = (raw_gripper - keys.gripper_open) / (keys.gripper_closed - keys.gripper_open)
        timestamps = _as_array(rows.column("timestamp"))[:, 0]  # type: ignore[attr-defined]
        task_indices = _as_array(rows.column("task_index"))[:, 0].astype(np.int64)  # type: ignore[attr-defined]
        instruction = str(self.meta.tasks.index[int(task_indices[0])]) if len(task_indices) else ""
        cameras = {
            key.removeprefix("observation.images."): self._camera(index, key, timestamps, episode_id)
            for key in keys.cameras or []
        }
        names = self.meta.features
        record_extra = self._records.get(index, {})
        calibration = self._dataset_extrinsics(cameras, rows, episode_id)
        scene_id = record_extra.get("scene_id") or scene_from_extrinsics(calibration)
        calibration.update(  # what this project wrote beats the dataset's raw extrinsics
            {
                name: CameraCalibration.from_json(data)
                for name, data in (record_extra.get("calibration") or {}).items()
                if name in cameras
            }
        )
        return Episode(
            episode_id=episode_id,
            cameras=cameras,
            action=action,
            state=state,
            gripper=gripper,
            instruction=instruction,
            fps=float(self.meta.fps),
            robot_type=self.robot_type,
            provenance=Provenance(self.name, index, self.source_format, {"repo_id": self.meta.repo_id}),
            action_names=_names(names.get(keys.action, {}), action.shape[1]),
            state_names=_names(names.get(keys.state, {}), state.shape[1]),
            ee_pose=self._column(rows, keys.ee_pose, episode_id) if keys.ee_pose else None,
            joint_positions=self._column(rows, keys.joint_positions, episode_id) if keys.joint_positions else None,
            calibration=calibration,
            scene_id=scene_id,
        )

    def _dataset_extrinsics(
        self, cameras: dict[str, Frames], rows: object, episode_id: str
    ) -> dict[str, CameraCalibration]:
        """Cameras the dataset calibrates itself (DROID's ``camera_extrinsics.<camera>``), Franka only."""
        if self.robot_type != "franka_panda_robotiq_2f85":
            return {}
        out = {}
        for name, frames in cameras.items():
            key = self.key_map.camera_extrinsics.format(camera=name)
            if key not in self.meta.features:
                continue
            pose = self._column(rows, key, episode_id)[0]
            camera = droid_camera(pose, frames.width, frames.height, origin=key)
            if camera is not None:
                out[name] = camera
        return out


def _as_array(column: object) -> np.ndarray:
    """A parquet column as ``(frames, width)`` float64: scalars give width 1, (nested) lists are flattened."""
    import pyarrow as pa
    import pyarrow.compute as pc

    values = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    count = len(values)  # type: ignore[arg-type]
    lists = (pa.types.is_list, pa.types.is_large_list, pa.types.is_fixed_size_list)
    while any(is_list(values.type) for is_list in lists):  # type: ignore[attr-defined]
        values = pc.list_flatten(values)
    flat = np.asarray(values.to_numpy(zero_copy_only=False), dtype=np.float64)  # type: ignore[attr-defined]
    return flat.reshape(count, -1) if count else flat.reshape(0, 1)


def _read_records(root: Path) -> dict[int, dict]:
    """Per-episode records this project writes next to a dataset (``meta/rebot_episodes.jsonl``)."""
    path = root / "meta" / "rebot_episodes.jsonl"
    if not path.is_file():
        return {}
    records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {int(r["episode_index"]): r for r in records if "episode_index" in r}


def _flat_names(feature: dict) -> list[str]:
    """A feature's column names; datasets converted from Open X nest them, e.g. ``{"axes": [...]}``."""
    names = feature.get("names")
    if isinstance(names, dict):
        names = next(iter(names.values()), None)
    return [str(n) for n in names] if isinstance(names, list) else []


def _names(feature: dict, width: int) -> list[str]:
    names = _flat_names(feature)
    return names if len(names) == width else []
