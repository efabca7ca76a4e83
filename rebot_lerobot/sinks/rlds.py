"""RLDS export: episodes -> a TFDS-format RLDS dataset that Octo's and OpenVLA's loaders read, without TensorFlow.

The layout is TFDS's (and ``../shared/data/bridge_rlds_debug``'s)::

    <out>/<name>/<version>/
        dataset_info.json                              splits, shard lengths, sizes
        features.json                                  the TFDS feature tree
        <name>-<split>.tfrecord-00000-of-0000N         one tf.train.Example per episode

Keys follow BridgeData V2's RLDS (``bridge_dataset``): ``steps/observation/image_<k>`` (JPEG),
``steps/observation/state``, ``steps/action``, ``steps/language_instruction``, ``steps/is_first``,
``steps/is_last``, ``steps/is_terminal``, ``steps/reward``, ``steps/discount``, and
``episode_metadata/{file_path, episode_id, has_image_<k>, has_language}``; plus
``episode_metadata/rebot_provenance`` (the episode's provenance record, JSON text). Camera
``image_<k>`` keeps its name; other cameras take the free ``image_<k>`` slots in order. Bridge's
``language_embedding`` (a Universal Sentence Encoder vector) is not written: it needs that model.

Records are written through kept libraries: ``tfrecord``'s ``TFRecordWriter`` frames them (length,
masked CRC32C) and encodes ``tf.train.Example`` with the ``protobuf`` runtime. The export streams:
one episode is decoded, encoded and written at a time, so memory stays flat in dataset size. It is
written to ``<out>.rebot-partial`` and moved into place when complete.
"""

from __future__ import annotations

import json
import logging
import math
import re
import shutil
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.episode import Episode
from rebot_lerobot.errors import EpisodeError, SinkError

logger = logging.getLogger(__name__)

_TFDS = "tensorflow_datasets.core.features."
FILEPATH_TEMPLATE = "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}"


@dataclass(frozen=True)
class RLDSExportConfig:
    """How an RLDS export is written; each field's help (``metadata``) is also its ``export`` flag's."""

    name: str = field(default="rebot_dataset", metadata={
        "help": "TFDS dataset name, folder and file prefix (default: the dataset folder's name)"})  # fmt: skip
    version: str = field(default="1.0.0", metadata={"help": "TFDS version folder", "cli": False})
    split: str = field(default="train", metadata={"help": "split name of every episode (default train)"})
    jpeg_quality: int = field(default=95, metadata={
        "help": "JPEG quality 1-100 of the frames (default 95: about 40 dB PSNR on video frames)"})  # fmt: skip
    episodes_per_shard: int = field(default=64, metadata={"help": "episodes per TFRecord file (default 64)"})
    overwrite: bool = field(default=False, metadata={"help": "replace an existing export"})


@dataclass(frozen=True)
class RLDSExportSummary:
    """What an export wrote.

    Attributes:
        path: The TFDS version folder (what :class:`~rebot_lerobot.sources.rlds.RLDSSource` opens).
        episodes: Episodes written.
        steps: Steps written.
        num_bytes: Bytes of the TFRecord shards.
        shards: Shard files.
    """

    path: Path
    episodes: int
    steps: int
    num_bytes: int
    shards: int


def camera_keys(cameras: Iterable[str]) -> dict[str, str]:
    """Camera name -> Bridge key ``image_<k>``: ``image_<k>`` names kept, the rest in the free slots in order."""
    names = list(cameras)
    taken = {name for name in names if re.fullmatch(r"image_\d+", name)}
    mapping = {name: name for name in names if name in taken}
    free = (f"image_{k}" for k in range(len(names) + len(taken)) if f"image_{k}" not in taken)
    for name in names:
        if name not in mapping:
            mapping[name] = next(free)
    return {name: mapping[name] for name in names}


def _dims(shape: Iterable[int]) -> dict:
    return {"dimensions": [str(int(d)) for d in shape]}


def _tensor(shape: tuple[int, ...], dtype: str, description: str) -> dict:
    return {
        "pythonClassName": _TFDS + "tensor_feature.Tensor",
        "tensor": {"shape": _dims(shape), "dtype": dtype, "encoding": "none"},
        "description": description,
    }


def _scalar(dtype: str, description: str) -> dict:
    return {
        "pythonClassName": _TFDS + "scalar.Scalar",
        "tensor": {"shape": {}, "dtype": dtype, "encoding": "none"},
        "description": description,
    }


def _image(height: int, width: int, description: str) -> dict:
    return {
        "pythonClassName": _TFDS + "image_feature.Image",
        "image": {"shape": _dims((height, width, 3)), "dtype": "uint8", "encodingFormat": "jpeg"},
        "description": description,
    }


def _text(description: str) -> dict:
    return {"pythonClassName": _TFDS + "text_feature.Text", "text": {}, "description": description}


def _features_dict(features: dict) -> dict:
    return {"pythonClassName": _TFDS + "features_dict.FeaturesDict", "featuresDict": {"features": features}}


def features_json(episode: Episode, keys: Mapping[str, str]) -> dict:
    """The TFDS ``features.json`` tree of episodes shaped like ``episode`` (Bridge RLDS layout)."""
    images = {
        keys[name]: _image(frames.height, frames.width, f"Camera {name!r} RGB observation.")
        for name, frames in episode.cameras.items()
    }
    state_names = ", ".join(episode.state_names) or f"{episode.state.shape[1]} values"
    action_names = ", ".join(episode.action_names) or f"{episode.action.shape[1]} values"
    step = {
        "action": _tensor((episode.action.shape[1],), "float32", f"Robot action: [{action_names}]."),
        "is_terminal": _scalar("bool", "True on last step of the episode if it is a terminal step, True for demos."),
        "is_last": _scalar("bool", "True on last step of the episode."),
        "language_instruction": _text("Language Instruction."),
        "observation": _features_dict(
            {**images, "state": _tensor((episode.state.shape[1],), "float32", f"Robot state: [{state_names}].")}
        ),
        "is_first": _scalar("bool", "True on first step of the episode."),
        "discount": _scalar("float32", "Discount if provided, default to 1."),
        "reward": _scalar("float32", "Reward if provided, 1 on final step for demos."),
    }
    metadata = {
        **{f"has_{key}": _scalar("bool", f"True if {key} exists in observation.") for key in sorted(images)},
        "file_path": _text("Source dataset and episode id."),
        "has_language": _scalar("bool", "True if language exists in observation, otherwise empty string."),
        "episode_id": _scalar("int32", "Index of the episode in the exported dataset."),
        "rebot_provenance": _text("rebot-lerobot provenance of the episode (JSON)."),
    }
    steps = {
        "pythonClassName": _TFDS + "dataset_feature.Dataset",
        "sequence": {"feature": _features_dict(step), "length": "-1"},
    }
    return _features_dict({"steps": steps, "episode_metadata": _features_dict(metadata)})


def _jpeg(frame: np.ndarray, quality: int, where: str) -> bytes:
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise SinkError(f"{where}: JPEG encoding failed")
    return data.tobytes()


def episode_example(
    episode: Episode, index: int, keys: Mapping[str, str], quality: int, provenance: Mapping[str, object]
) -> dict[str, tuple[object, str]]:
    """One episode as ``tfrecord``'s ``{key: (values, "byte" | "float" | "int")}`` datum.

    Args:
        episode: The episode; its frames are decoded here.
        index: ``episode_metadata/episode_id``.
        keys: Camera name -> Bridge key (:func:`camera_keys`).
        quality: JPEG quality.
        provenance: Stored as JSON in ``episode_metadata/rebot_provenance``.

    Raises:
        EpisodeError: A camera's frame count differs from the episode length.
    """
    length = episode.length
    datum: dict[str, tuple[object, str]] = {}
    for name, frames in episode.cameras.items():
        images = [_jpeg(frame, quality, f"{episode.episode_id} {name}") for frame in frames]
        if len(images) != length:
            raise EpisodeError(
                episode.episode_id, f"observation.images.{name}", f"{len(images)} frames, {length} steps"
            )
        datum[f"steps/observation/{keys[name]}"] = (images, "byte")
        datum[f"episode_metadata/has_{keys[name]}"] = (1, "int")
    flags = np.zeros(length, dtype=np.int64)
    first, last = flags.copy(), flags.copy()
    first[0] = 1
    last[-1] = 1
    reward = last.astype(np.float32)
    text = episode.instruction.encode()
    datum.update(
        {
            "steps/observation/state": (np.asarray(episode.state, np.float32).ravel(), "float"),
            "steps/action": (np.asarray(episode.action, np.float32).ravel(), "float"),
            "steps/language_instruction": ([text] * length, "byte"),
            "steps/is_first": (first, "int"),
            "steps/is_last": (last, "int"),
            "steps/is_terminal": (last, "int"),
            "steps/reward": (reward, "float"),
            "steps/discount": (np.ones(length, np.float32), "float"),
            "episode_metadata/file_path": (f"{episode.provenance.source}/{episode.episode_id}".encode(), "byte"),
            "episode_metadata/episode_id": (index, "int"),
            "episode_metadata/has_language": (int(bool(episode.instruction.strip())), "int"),
            "episode_metadata/rebot_provenance": (json.dumps(dict(provenance), default=str).encode(), "byte"),
        }
    )
    return datum


def _shard_name(config: RLDSExportConfig, shard: int, shards: int) -> str:
    return (
        FILEPATH_TEMPLATE.replace("{DATASET}", config.name)
        .replace("{SPLIT}", config.split)
        .replace("{FILEFORMAT}", "tfrecord")
        .replace("{SHARD_X_OF_Y}", f"{shard:05d}-of-{shards:05d}")
    )


class RLDSSink:
    """Writes episodes, one at a time, as a TFDS RLDS dataset at ``<out>/<name>/<version>``.

    Args:
        out: Output root folder.
        num_episodes: Episodes that will be written (fixes the shard count, which TFDS file names carry).
        config: Export settings.

    Raises:
        SinkError: ``out`` exists (without ``overwrite``) or cannot be written.
    """

    def __init__(self, out: str | Path, num_episodes: int, config: RLDSExportConfig | None = None) -> None:
        from tfrecord.writer import TFRecordWriter

        self._writer_class = TFRecordWriter
        self.config = config or RLDSExportConfig()
        self.out = Path(out)
        if self.out.exists() and not self.config.overwrite:
            raise SinkError(f"{self.out} exists; pass overwrite to replace it")
        if num_episodes < 1:
            raise SinkError("nothing to export: no episodes")
        self.num_episodes = num_episodes
        self.shards = math.ceil(num_episodes / self.config.episodes_per_shard)
        self.staging = self.out.with_name(self.out.name + ".rebot-partial")
        shutil.rmtree(self.staging, ignore_errors=True)
        self.version_dir = self.staging / self.config.name / self.config.version
        self.version_dir.mkdir(parents=True)
        self._writer = None
        self._lengths: list[int] = []
        self._features: dict | None = None
        self._keys: dict[str, str] = {}
        self._shape: tuple | None = None
        self.written = 0
        self.steps = 0

    def write(self, episode: Episode, provenance: Mapping[str, object] | None = None) -> None:
        """Append ``episode`` (decoded, JPEG-encoded, written, then dropped).

        Raises:
            EpisodeError: The episode's cameras or vector widths differ from the first episode's.
            SinkError: More episodes than announced, or a write failed.
        """
        if self.written >= self.num_episodes:
            raise SinkError(f"{self.num_episodes} episodes were announced; got more")
        shape = (
            tuple(sorted((n, f.height, f.width) for n, f in episode.cameras.items())),
            episode.state.shape[1],
            episode.action.shape[1],
        )
        if self._features is None:
            self._keys = camera_keys(episode.cameras)
            self._features = features_json(episode, self._keys)
            self._shape = shape
        elif shape != self._shape:
            raise EpisodeError(
                episode.episode_id, "features", f"cameras/state/action {shape} differ from {self._shape}"
            )
        shard = self.written // self.config.episodes_per_shard
        if self.written % self.config.episodes_per_shard == 0:
            self._close_shard()
            self._writer = self._writer_class(str(self.version_dir / _shard_name(self.config, shard, self.shards)))
            self._lengths.append(0)
        datum = episode_example(episode, self.written, self._keys, self.config.jpeg_quality, provenance or {})
        try:
            self._writer.write(datum)  # type: ignore[union-attr]
        except OSError as exc:
            raise SinkError(f"cannot write episode {episode.episode_id!r} to {self.version_dir}: {exc}") from exc
        self._lengths[-1] += 1
        self.written += 1
        self.steps += episode.length

    def _close_shard(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def finalize(self) -> RLDSExportSummary:
        """Write ``features.json`` and ``dataset_info.json`` and move the export into place.

        Raises:
            SinkError: Fewer episodes were written than announced.
        """
        self._close_shard()
        if self.written != self.num_episodes:
            raise SinkError(f"{self.written} episodes written, {self.num_episodes} announced")
        num_bytes = sum(p.stat().st_size for p in self.version_dir.glob("*.tfrecord-*"))
        info = {
            "citation": "",
            "description": "Exported by rebot-lerobot (python -m rebot_lerobot.export rlds).",
            "fileFormat": "tfrecord",
            "moduleName": f"{self.config.name}.{self.config.name}_dataset_builder",
            "name": self.config.name,
            "releaseNotes": {self.config.version: "Exported by rebot-lerobot."},
            "splits": [
                {
                    "filepathTemplate": FILEPATH_TEMPLATE,
                    "name": self.config.split,
                    "numBytes": str(num_bytes),
                    "shardLengths": [str(n) for n in self._lengths],
                }
            ],
            "version": self.config.version,
        }
        (self.version_dir / "dataset_info.json").write_text(json.dumps(info, indent=2) + "\n")
        (self.version_dir / "features.json").write_text(json.dumps(self._features, indent=2) + "\n")
        if self.out.exists():
            shutil.rmtree(self.out)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(self.staging), str(self.out))
        path = self.out / self.config.name / self.config.version
        return RLDSExportSummary(path, self.written, self.steps, num_bytes, len(self._lengths))

    def abort(self) -> None:
        """Drop everything written so far."""
        self._close_shard()
        shutil.rmtree(self.staging, ignore_errors=True)
