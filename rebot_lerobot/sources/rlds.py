"""RLDS datasets stored by TFDS (Open X-Embodiment, BridgeData V2, DROID), read without TensorFlow.

A TFDS version folder (e.g. ``bridge_dataset/1.0.0``) holds ``dataset_info.json`` (splits and their
shards), ``features.json`` (the feature tree: shapes and dtypes) and TFRecord shards named like
``bridge_dataset-train.tfrecord-00000-of-00004``. Each record is one episode: a ``tf.train.Example``
whose keys flatten the feature tree (``steps/observation/state``, ``episode_metadata/file_path``)
and whose per-step lists hold all steps concatenated, so ``steps/observation/state`` of a 10-step
episode with a ``[7]`` state is a FloatList of 70 values and ``steps/observation/image_0`` a
BytesList of 10 JPEGs.

What the streams mean differs per dataset; an :class:`RLDSPreset` says which keys are the cameras,
state and action, and how to read a gripper closure (0 = open .. 1 = closed) from them. This module
holds the source and its episode builder; presets live in :mod:`rebot_lerobot.sources.rlds_presets`
and the ``features.json`` reader in :mod:`rebot_lerobot.sources.rlds_features` (both re-exported here).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.camera import CameraCalibration, droid_camera
from rebot_lerobot.episode import ROBOT_TYPES, Episode, Provenance
from rebot_lerobot.errors import EpisodeError, SourceError
from rebot_lerobot.frames import EncodedImageFrames
from rebot_lerobot.sources.base import EpisodeSource
from rebot_lerobot.sources.rlds_features import FeatureSpec, load_feature_specs
from rebot_lerobot.sources.rlds_presets import (
    GRIPPER_RAW_SLACK,
    RLDS_PRESETS,
    FieldColumns,
    GripperSpec,
    RLDSPreset,
    get_preset,
)
from rebot_lerobot.sources.scenes import scene_from_extrinsics, session_from_path
from rebot_lerobot.sources.tfrecord import FeatureValue, TFRecordReader, parse_example

__all__ = [
    "RLDS_PRESETS",
    "FeatureSpec",
    "FieldColumns",
    "GripperSpec",
    "RLDSPreset",
    "RLDSSource",
    "get_preset",
    "load_feature_specs",
]

BLANK_PIXEL_MAX = 8
"""A frame whose brightest pixel is at most this (0..255) counts as a black padding frame (JPEG noise)."""

_DEFAULT_FILEPATH_TEMPLATE = "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}"


@dataclass(frozen=True)
class _Shard:
    split: str
    path: Path
    length: int
    start: int  # global index of the shard's first episode
    split_start: int  # index of the shard's first episode within its split


def _is_blank(images: Sequence[bytes]) -> bool:
    """True if every frame is black padding. Decodes each distinct image once, stopping at the first real one."""
    seen: set[bytes] = set()
    for blob in images:
        if blob in seen or not blob:
            continue
        seen.add(blob)
        pixels = cv2.imdecode(np.frombuffer(blob, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
        if pixels is None or int(pixels.max()) > BLANK_PIXEL_MAX:
            # Undecodable bytes are not padding: keep the camera so decoding fails loudly, with its name.
            return False
    return True


class RLDSSource(EpisodeSource):
    """Episodes of a TFDS RLDS dataset, one TFRecord record per episode.

    Episodes are numbered across the shards of the split in shard order (the order TFDS reads
    them without shuffling). Opening the source reads only the two JSON files; a shard is indexed
    (headers only) the first time an episode in it is loaded.

    Args:
        path: TFDS version folder, e.g. ``shared/data/bridge_rlds_debug/bridge_dataset/1.0.0``.
        preset: Preset name (a key of :data:`RLDS_PRESETS`) or a custom :class:`RLDSPreset`.
        split: Split to read (``"train"``, ``"val"``, ...); ``None`` reads every split, in the order
            ``dataset_info.json`` lists them.
        episodes: Indices to select, in order; ``None`` selects every episode.
        verify_data: Check the CRC of every record payload (slow; see :class:`TFRecordReader`).

    Raises:
        SourceError: The folder, its JSON files or a shard is missing, the split is unknown, or the
            dataset lacks a feature the preset needs, or its shape disagrees with the preset.
    """

    source_format = "rlds"

    def __init__(
        self,
        path: str | Path,
        preset: str | RLDSPreset = "bridge",
        split: str | None = "train",
        episodes: Sequence[int] | None = None,
        verify_data: bool = False,
    ) -> None:
        super().__init__(episodes)
        self._name = str(path)
        self.path = Path(path)
        self.preset = get_preset(preset)
        self.split = split
        self.verify_data = verify_data
        if self.preset.robot_type not in ROBOT_TYPES:
            raise SourceError(f"preset {self.preset.name!r}: unknown robot type {self.preset.robot_type!r}")
        if not self.path.is_dir():
            raise SourceError(f"{self.path}: RLDS dataset folder not found")
        self.dataset_name, self._shards = self._read_shards()
        self.features = load_feature_specs(self.path / "features.json")
        self._readers: dict[Path, TFRecordReader] = {}
        self._action, self._action_names = self._choose_action()
        self._check_preset()

    # -- opening ---------------------------------------------------------------------------------

    def _read_shards(self) -> tuple[str, list[_Shard]]:
        info_path = self.path / "dataset_info.json"
        if not info_path.is_file():
            nested = sorted(p.parent for p in self.path.glob("*/*/dataset_info.json")) + sorted(
                p.parent for p in self.path.glob("*/dataset_info.json")
            )
            hint = f"; did you mean {', '.join(str(p) for p in nested)}?" if nested else ""
            raise SourceError(
                f"{self.path}: no dataset_info.json; point at a TFDS version folder "
                f"(e.g. .../bridge_dataset/1.0.0){hint}"
            )
        try:
            info = json.loads(info_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SourceError(f"{info_path}: cannot read: {exc}") from exc
        dataset = str(info.get("name") or self.path.parent.name)
        file_format = str(info.get("fileFormat") or "tfrecord")
        if file_format != "tfrecord":
            raise SourceError(f"{info_path}: file format {file_format!r} is not supported (only tfrecord)")
        splits = {str(s.get("name")): s for s in info.get("splits", [])}
        if not splits:
            raise SourceError(f"{info_path}: lists no splits")
        if self.split is not None and self.split not in splits:
            raise SourceError(f"{self.path}: no split {self.split!r}; splits: {', '.join(splits)}")
        chosen = list(splits) if self.split is None else [self.split]

        shards: list[_Shard] = []
        start = 0
        for name in chosen:
            split_info = splits[name]
            try:
                lengths = [int(n) for n in split_info.get("shardLengths", [])]
            except (TypeError, ValueError) as exc:
                raise SourceError(f"{info_path}: split {name!r}: bad shardLengths: {exc}") from exc
            template = str(split_info.get("filepathTemplate") or _DEFAULT_FILEPATH_TEMPLATE)
            split_start = 0
            for shard_index, length in enumerate(lengths):
                file_name = (
                    template.replace("{DATASET}", dataset)
                    .replace("{SPLIT}", name)
                    .replace("{FILEFORMAT}", file_format)
                    .replace("{SHARD_X_OF_Y}", f"{shard_index:05d}-of-{len(lengths):05d}")
                )
                shard_path = self.path / file_name
                if not shard_path.is_file():
                    raise SourceError(f"{shard_path}: shard {shard_index} of split {name!r} is missing")
                shards.append(_Shard(name, shard_path, length, start, split_start))
                start += length
                split_start += length
        return dataset, shards

    def _spec(self, key: str) -> FeatureSpec:
        try:
            return self.features[key]
        except KeyError:
            available = ", ".join(sorted(self.features))
            raise SourceError(
                f"{self.path}: preset {self.preset.name!r} needs feature {key!r}, which features.json lacks; "
                f"features: {available}"
            ) from None

    def _choose_action(self) -> tuple[tuple[FieldColumns, ...], tuple[str, ...]]:
        preset = self.preset
        if preset.action_fallback and any(part.key not in self.features for part in preset.action):
            return preset.action_fallback, preset.action_fallback_names
        return preset.action, preset.action_names

    def _width(self, part: FieldColumns) -> int:
        spec = self._spec(part.key)
        if spec.kind != "tensor" or not spec.per_step:
            raise SourceError(f"{self.path}: feature {part.key!r} is a per-episode {spec.kind}, not a per-step tensor")
        if spec.encoding != "none":
            raise SourceError(
                f"{self.path}: feature {part.key!r} uses encoding {spec.encoding!r}; only 'none' is supported"
            )
        if spec.size is None or len(spec.shape) > 1:
            raise SourceError(f"{self.path}: feature {part.key!r} has shape {spec.shape}; expected a fixed [D] vector")
        if part.columns is None:
            return spec.size
        bad = [c for c in part.columns if not 0 <= c < spec.size]
        if bad:
            raise SourceError(
                f"{self.path}: feature {part.key!r} has {spec.size} columns; preset asks for column {bad[0]}"
            )
        return len(part.columns)

    def _check_preset(self) -> None:
        preset = self.preset
        for label, parts, names in (
            ("state", preset.state, preset.state_names),
            ("action", self._action, self._action_names),
        ):
            width = sum(self._width(part) for part in parts)
            if names and len(names) != width:
                raise SourceError(
                    f"{self.path}: preset {preset.name!r} names {len(names)} {label} dimensions, "
                    f"but {' + '.join(p.key for p in parts)} give {width}"
                )
        self._width(FieldColumns(preset.gripper.key, (preset.gripper.column,)))
        if preset.ee_pose is not None and self._width(preset.ee_pose) != 6:
            raise SourceError(f"{self.path}: ee_pose from {preset.ee_pose.key!r} must have 6 columns")
        if preset.joint_positions is not None:
            self._width(preset.joint_positions)
        self._cameras = {key: name for key, name in preset.cameras.items() if key in self.features}
        if not self._cameras:
            raise SourceError(
                f"{self.path}: none of preset {preset.name!r}'s cameras ({', '.join(preset.cameras)}) "
                "is in features.json"
            )
        for key in self._cameras:
            spec = self.features[key]
            if spec.kind != "image" or not spec.per_step:
                raise SourceError(f"{self.path}: camera feature {key!r} is a {spec.kind}, not a per-step image")
        self._instruction_keys = [key for key in preset.instruction_keys if key in self.features]
        keys = {part.key for part in (*preset.state, *self._action)} | {preset.gripper.key} | set(self._cameras)
        keys |= set(self._instruction_keys)
        keys |= {preset.camera_flags[k] for k in self._cameras if k in preset.camera_flags}
        keys |= {preset.camera_extrinsics[k] for k in self._cameras if k in preset.camera_extrinsics}
        for optional in (preset.ee_pose, preset.joint_positions):
            if optional is not None:
                keys.add(optional.key)
        if preset.file_path_key:
            keys.add(preset.file_path_key)
        # Step counts come from a one-value-per-step feature when there is one, so that a wrong
        # count in a vector feature is reported against that feature rather than taken as T.
        self._length_keys = [
            key
            for key in ("steps/is_first", "steps/is_last", *self._instruction_keys, *self._cameras)
            if key in self.features and self.features[key].per_step and self.features[key].values_per_step == 1
        ]
        self._keys = keys | set(self._length_keys)

    # -- EpisodeSource ---------------------------------------------------------------------------

    @property
    def name(self) -> str:
        """The dataset path as given."""
        return self._name

    def num_episodes(self) -> int:
        """Episodes in the selected split(s), from ``dataset_info.json``'s shard lengths."""
        return sum(shard.length for shard in self._shards)

    def _locate(self, index: int) -> tuple[_Shard, int]:
        for shard in self._shards:
            if index < shard.start + shard.length:
                return shard, index - shard.start
        raise AssertionError("index checked against num_episodes")

    def _reader(self, shard: _Shard) -> TFRecordReader:
        reader = self._readers.get(shard.path)
        if reader is None:
            reader = TFRecordReader(shard.path, verify_data=self.verify_data)
            if len(reader) != shard.length:
                raise SourceError(
                    f"{shard.path}: holds {len(reader)} records but dataset_info.json says {shard.length}"
                )
            self._readers[shard.path] = reader
        return reader

    def load(self, index: int) -> Episode:
        """Read and validate episode ``index`` (frames stay JPEG-encoded until read).

        Raises:
            SourceError: The index is out of range or the shard is truncated or corrupt (the message
                names the file and record).
            EpisodeError: A feature is missing from the record or its size disagrees with
                ``features.json``; the error names the episode and the RLDS key.
        """
        total = self.num_episodes()
        if not 0 <= index < total:
            raise SourceError(f"{self.name}: episode index {index} out of range (source has {total})")
        shard, record = self._locate(index)
        episode_id = f"{self.dataset_name}/{shard.split}/{shard.split_start + record}"
        where = f"{shard.path.name} record {record}"
        data = self._reader(shard)[record]
        try:
            example = parse_example(data, keys=self._keys)
        except SourceError as exc:
            raise EpisodeError(episode_id, "record", f"{where}: {exc}") from exc
        return _EpisodeBuilder(self, example, episode_id, where).build(shard, record, index)


class _EpisodeBuilder:
    """Turns one parsed record into an :class:`Episode`, naming the episode and key in every error."""

    def __init__(self, source: RLDSSource, example: dict[str, FeatureValue], episode_id: str, where: str) -> None:
        self.source = source
        self.example = example
        self.episode_id = episode_id
        self.where = where

    def _error(self, key: str, message: str) -> EpisodeError:
        return EpisodeError(self.episode_id, key, f"{message} ({self.where})")

    def _raw(self, key: str) -> FeatureValue:
        try:
            return self.example[key]
        except KeyError:
            raise self._error(key, "feature missing from the record") from None

    def _num_steps(self) -> int:
        for key in self.source._length_keys:
            if key in self.example:
                return len(self._raw(key))
        # No one-value-per-step feature: derive T from the first state feature.
        part = self.source.preset.state[0]
        values = self._raw(part.key)
        size = self.source.features[part.key].size or 1
        if len(values) % size:
            raise self._error(part.key, f"{len(values)} values is not a whole number of {size}-value steps")
        return len(values) // size

    def _matrix(self, part: FieldColumns, steps: int) -> np.ndarray:
        spec = self.source.features[part.key]
        values = self._raw(part.key)
        if not isinstance(values, np.ndarray):
            raise self._error(part.key, f"expected numbers ({spec.dtype}), got a list of {len(values)} byte strings")
        size = spec.size or 1
        if values.size != steps * size:
            raise self._error(
                part.key,
                f"{values.size} values, expected {steps} steps x {size} = {steps * size} (shape {list(spec.shape)} "
                "in features.json)",
            )
        matrix = values.reshape(steps, size)
        return matrix if part.columns is None else matrix[:, list(part.columns)]

    def _concat(self, parts: Sequence[FieldColumns], steps: int) -> np.ndarray:
        return np.concatenate([self._matrix(part, steps).astype(np.float32) for part in parts], axis=1)

    def _byte_list(self, key: str, steps: int | None) -> list[bytes]:
        values = self._raw(key)
        if isinstance(values, np.ndarray):
            raise self._error(key, f"expected byte strings, got {values.size} numbers")
        if steps is not None and len(values) != steps:
            raise self._error(key, f"{len(values)} entries, expected one per step ({steps})")
        return values

    def _text(self, key: str, blob: bytes) -> str:
        try:
            return blob.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise self._error(key, f"text is not UTF-8: {exc}") from exc

    def _cameras(self, steps: int) -> tuple[dict[str, EncodedImageFrames], list[str]]:
        preset = self.source.preset
        cameras: dict[str, EncodedImageFrames] = {}
        contradicted: list[str] = []
        for key, name in self.source._cameras.items():
            images = self._byte_list(key, steps)
            flag_key = preset.camera_flags.get(key)
            flag_values = self.example.get(flag_key) if flag_key else None
            flag = None if flag_values is None or len(flag_values) == 0 else bool(flag_values[0])
            if flag is not True and (flag is False or preset.drop_blank_cameras):
                if _is_blank(images):
                    continue
                if flag is False:
                    # Seen in the Octo Bridge debug shards: every has_image_N is False although
                    # image_0..2 hold real frames. Content beats a flag that contradicts it.
                    contradicted.append(f"{name} ({flag_key})")
            field_name = f"observation.images.{name}"
            frames = EncodedImageFrames(images, episode=self.episode_id, field=field_name)
            spec = self.source.features[key]
            if len(spec.shape) >= 2 and None not in spec.shape[:2] and (frames.height, frames.width) != spec.shape[:2]:
                raise EpisodeError(
                    self.episode_id,
                    field_name,
                    f"{key}: frames are {frames.height}x{frames.width}, features.json says "
                    f"{spec.shape[0]}x{spec.shape[1]} ({self.where})",
                )
            cameras[name] = frames
        if not cameras:
            raise self._error("cameras", f"every camera ({', '.join(self.source._cameras)}) is blank padding")
        notes = []
        if contradicted:
            notes.append(f"kept cameras flagged as missing whose frames are not blank: {', '.join(contradicted)}")
        return cameras, notes

    def _gripper(self, steps: int) -> np.ndarray:
        spec = self.source.preset.gripper
        raw = self._matrix(FieldColumns(spec.key, (spec.column,)), steps)[:, 0].astype(np.float64)
        value = 1.0 - raw if spec.invert else raw
        finite = value[np.isfinite(value)]
        if finite.size and (finite.min() < -GRIPPER_RAW_SLACK or finite.max() > 1 + GRIPPER_RAW_SLACK):
            raise self._error(
                spec.key,
                f"gripper column {spec.column} spans {raw.min():.3f}..{raw.max():.3f}, not 0..1: "
                "wrong preset column or scale?",
            )
        return np.clip(value, 0.0, 1.0)  # NaN passes through, for Episode to report

    def _instruction(self, steps: int) -> str:
        for key in self.source._instruction_keys:
            if key not in self.example:
                continue
            for blob in self._byte_list(key, steps):
                text = self._text(key, blob).strip()
                if text:
                    return text
        return ""

    def _calibration(self, cameras: dict[str, EncodedImageFrames]) -> dict[str, CameraCalibration]:
        preset = self.source.preset
        if preset.robot_type != "franka_panda_robotiq_2f85":
            return {}
        out = {}
        for image_key, pose_key in preset.camera_extrinsics.items():
            name = self.source._cameras.get(image_key)
            pose = self.example.get(pose_key)
            if name not in cameras or not isinstance(pose, np.ndarray):
                continue
            camera = droid_camera(pose, cameras[name].width, cameras[name].height, origin=pose_key)
            if camera is not None:
                out[name] = camera
        return out

    def build(self, shard: _Shard, record: int, index: int) -> Episode:
        source, preset = self.source, self.source.preset
        steps = self._num_steps()
        if steps == 0:
            raise self._error("steps", "episode has no steps")
        cameras, notes = self._cameras(steps)
        file_path = None
        if preset.file_path_key and preset.file_path_key in self.example:
            paths = self._byte_list(preset.file_path_key, None)
            file_path = self._text(preset.file_path_key, paths[0]) if paths else None
        calibration = self._calibration(cameras)
        episode = Episode(
            episode_id=self.episode_id,
            cameras=dict(cameras),
            action=self._concat(source._action, steps),
            state=self._concat(preset.state, steps),
            gripper=self._gripper(steps),
            instruction=self._instruction(steps),
            fps=preset.fps,
            robot_type=preset.robot_type,
            provenance=Provenance(
                source=str(source.path),
                episode_index=index,
                source_format=source.source_format,
                extra={"split": shard.split, "file_path": file_path, "shard": shard.path.name, "record": record},
            ),
            action_names=source._action_names,
            state_names=preset.state_names,
            ee_pose=None if preset.ee_pose is None else self._concat([preset.ee_pose], steps),
            joint_positions=None if preset.joint_positions is None else self._concat([preset.joint_positions], steps),
            calibration=calibration,
            scene_id=session_from_path(file_path) or scene_from_extrinsics(calibration),
        )
        episode.warnings.extend(f"episode {self.episode_id!r}: {note}" for note in notes)
        return episode
