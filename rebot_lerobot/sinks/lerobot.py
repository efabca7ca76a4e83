"""The one LeRobot v3 writer: atomic, resumable, shardable by episode.

Episodes are first written as small LeRobot datasets (*shards*: one episode each, or several, e.g. one
source episode's variants, :meth:`LeRobotSink.shard`) inside a staging folder next to the output,
``<out>.rebot-partial/shards/<order>/`` (or under another folder, ``staging_root``, e.g. storage every
node of a cluster mounts), through lerobot's own
``LeRobotDataset.create / add_frame / save_episode / finalize``. A shard is written under a temporary
name (``shards/.<order>.tmp-<unique>/``), gets its marker ``rebot_shard.json`` after ``finalize``, and
only then is renamed to ``shards/<order>/``: a shard under its final name is always complete, and when
two attempts write the same episode (a retried task whose first attempt was not dead after all), the
first rename wins and the other copy is dropped. :meth:`LeRobotSink.finalize` merges the finished
shards in order with lerobot's ``aggregate_datasets`` (videos are concatenated by stream copy, not
re-encoded; each shard's metadata is loaded through ``datasets``: 0.10-0.15 s for a shard of one Bridge
episode and the same for three, hence shards of several episodes), writes their markers as
``meta/rebot_episodes.jsonl`` (one record per merged episode, with its episode index), checks that the
result loads, and only then moves it to ``<out>``.

Consequences:
    * An interrupted run never leaves anything at ``<out>``: at worst a staging folder, which
      ``--resume`` continues from (finished shards are kept, a half-written one is redone) and
      ``--overwrite`` discards.
    * An existing dataset at ``<out>`` is replaced only after the new one is complete.
    * Shards are independent, so worker processes (or Ray tasks on other machines) can write them in
      parallel and one process finalizes.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import queue
import shutil
import time
import uuid
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Literal

import numpy as np

from rebot_lerobot.episode import Episode
from rebot_lerobot.errors import EpisodeError, SinkError
from rebot_lerobot.paths import json_default, write_json_atomic

logger = logging.getLogger(__name__)

WriteMode = Literal["new", "overwrite", "resume"]
STAGING_SUFFIX = ".rebot-partial"
SHARD_MARKER = "rebot_shard.json"
PROVENANCE_FILE = "meta/rebot_episodes.jsonl"
"""Per-episode provenance of the final dataset, one JSON object per line, in episode order."""
ENCODER_WAIT_S = 120.0
"""Longest wait for the streaming encoder to take a frame (seconds); lerobot's own close waits as long."""


def _streaming_encoder(dataset: object) -> object | None:
    """A LeRobot dataset's streaming encoder: lerobot 0.6.1's private ``writer._streaming_encoder`` (the version
    ``pyproject.toml`` pins; ``tests/test_sink.py`` checks its queues are found, so an upgrade that moves them
    fails a test, not a dataset)."""
    return getattr(getattr(dataset, "writer", None), "_streaming_encoder", None)


def encoder_queues(dataset: object) -> list[queue.Queue]:
    """The per-camera frame queues of a LeRobot dataset's streaming encoder during an episode ([] otherwise)."""
    return list(getattr(_streaming_encoder(dataset), "_frame_queues", {}).values())


def wait_for_encoder(dataset: object, timeout_s: float = ENCODER_WAIT_S) -> None:
    """Return once every camera's streaming-encoder queue has room for a frame (or after ``timeout_s``).

    lerobot's ``StreamingVideoEncoder.feed_frame`` puts each frame into a per-camera queue of 30 with a 0.1 s
    timeout and, when the queue stays full, drops the frame with a warning and goes on. An episode's frames
    are all in memory here and come far faster than they are encoded, so a slow moment of the encoder (a loaded
    machine) cost frames: a lab Panda episode's video was written with 31 of its 32 frames, a dataset that
    loaded until a reader reached the gap. Waiting here before each frame, its put never meets a full queue;
    the memory stays lerobot's 30 frames a camera. An encoder thread that died is not waited for (lerobot's
    next put raises).
    """
    threads = list(getattr(_streaming_encoder(dataset), "_threads", {}).values())
    queues = encoder_queues(dataset)
    deadline = time.monotonic() + timeout_s
    while any(q.full() for q in queues) and all(t.is_alive() for t in threads) and time.monotonic() < deadline:
        time.sleep(0.002)


def video_frame_counts(root: Path) -> dict[str, int]:
    """Per video feature of the LeRobot dataset at ``root``, the frames its MP4 files hold (from their index)."""
    import av

    counts: dict[str, int] = {}
    for folder in sorted(p for p in (Path(root) / "videos").glob("*") if p.is_dir()):
        total = 0
        for video in sorted(folder.rglob("*.mp4")):
            with av.open(str(video)) as container:
                stream = container.streams.video[0]
                total += stream.frames or sum(1 for packet in container.demux(stream) if packet.size)
        counts[folder.name] = total
    return counts


def check_video_frames(root: Path, expected: int, what: str) -> None:
    """Raise :class:`SinkError` unless every video feature of the dataset at ``root`` holds ``expected`` frames.

    A video short of its rows loads as a dataset and fails (or, with a gap inside, feeds shifted frames) only
    when a reader reaches the gap, so the writer checks the frame counts before a shard or dataset is kept.

    Args:
        root: A LeRobot dataset folder.
        expected: Its rows (frames of every episode).
        what: What it is, and what becomes of it, for the message.
    """
    for key, count in video_frame_counts(root).items():
        if count != expected:
            raise SinkError(f"{what}: the video of {key} holds {count} frames for {expected} rows")


@contextmanager
def quiet_merge() -> Iterator[None]:
    """Silence lerobot's merge: its two ``tqdm`` bars and FFmpeg's "moving the moov atom" line per video.

    The concatenation in ``aggregate_datasets`` opens its outputs with FFmpeg's default INFO level, one
    line per merged video (80 for an 80-episode run), after the run's own progress bar has finished. A
    user's own ``TQDM_DISABLE`` wins; FFmpeg's level is put back afterwards.
    """
    import tqdm

    original_tqdm = tqdm.tqdm
    # lerobot calls ``tqdm.tqdm`` through the module at run time; TQDM_DISABLE is read only at import.
    tqdm.tqdm = partial(original_tqdm, disable=True) if "TQDM_DISABLE" not in os.environ else original_tqdm
    try:
        with ffmpeg_errors_only():
            yield
    finally:
        tqdm.tqdm = original_tqdm


@contextmanager
def ffmpeg_errors_only() -> Iterator[None]:
    """FFmpeg's own log level at ERROR, back to its default INFO after. Its own level, not PyAV's: lerobot
    restores FFmpeg's default printer, so PyAV's ``set_level`` does not reach it."""
    import av

    av.logging.set_libav_level(av.logging.ERROR)
    try:
        yield
    finally:
        av.logging.set_libav_level(av.logging.INFO)


def staging_dir_for(out: Path, root: str | Path | None = None) -> Path:
    """The staging folder used while writing ``out``: next to it, or in ``root`` when given."""
    if root is None:
        return out.with_name(out.name + STAGING_SUFFIX)
    return Path(root).expanduser().absolute() / (out.name + STAGING_SUFFIX)


def is_lerobot_dataset(path: Path) -> bool:
    """Whether ``path`` looks like a finished LeRobot dataset (has ``meta/info.json``)."""
    return (path / "meta" / "info.json").is_file()


SMALL_FRAME_PX = 160
"""Frames smaller than this on their short side get a lower default CRF (see :class:`VideoSettings`)."""


@dataclass(frozen=True)
class VideoSettings:
    """Video encoding of camera features (passed to lerobot's encoder).

    Attributes:
        vcodec: FFmpeg codec name: ``"libsvtav1"`` (lerobot's default, AV1) or ``"h264"``.
        crf: Constant rate factor; lower is better quality and larger files. ``None`` picks lerobot's
            30, or 24 for frames under 160 px on their short side: measured on the 64x64 Bridge RLDS
            sample, AV1 at 30 gives a worst frame of 29.3 dB PSNR against the source, at 24 31.6 dB.
        gop: Keyframe interval in frames (small values make random access cheap for training).
    """

    vcodec: str = "libsvtav1"
    crf: int | None = None
    gop: int = 2

    def encoder(self, short_side_px: int) -> object:
        from lerobot.configs.video import RGBEncoderConfig

        crf = self.crf if self.crf is not None else (30 if short_side_px >= SMALL_FRAME_PX else 24)
        return RGBEncoderConfig(vcodec=self.vcodec, crf=crf, g=self.gop)


@dataclass
class DatasetSpec:
    """The shape of a LeRobot dataset: what every episode written to it must match.

    Attributes:
        repo_id: ``"<user>/<name>"``; ``"local/<name>"`` for datasets that stay local.
        fps: Frame rate in Hz (LeRobot stores an integer).
        robot_type: Stored in ``meta/info.json``.
        features: LeRobot feature dict (without the default index/timestamp features).
    """

    repo_id: str
    fps: int
    robot_type: str
    features: dict[str, dict] = field(default_factory=dict)

    @classmethod
    def from_episode(cls, episode: Episode, repo_id: str) -> DatasetSpec:
        """The spec of a dataset holding episodes shaped like ``episode``."""
        if abs(episode.fps - round(episode.fps)) > 1e-6:
            raise EpisodeError(episode.episode_id, "fps", f"LeRobot stores integer fps, got {episode.fps}")
        features: dict[str, dict] = {}
        for camera, frames in episode.cameras.items():
            features[f"observation.images.{camera}"] = {
                "dtype": "video",
                "shape": (frames.height, frames.width, 3),
                "names": ["height", "width", "channels"],
            }
        features["observation.state"] = _vector(episode.state_names)
        features["action"] = _vector(episode.action_names)
        features["observation.gripper"] = _vector(["closure"])
        if episode.ee_pose is not None:
            features["observation.ee_pose"] = _vector(["x", "y", "z", "roll", "pitch", "yaw"])
        if episode.joint_positions is not None:
            features["observation.joint_positions"] = _vector(
                [f"joint_{i}" for i in range(1, episode.joint_positions.shape[1] + 1)]
            )
        return cls(repo_id=repo_id, fps=round(episode.fps), robot_type=episode.robot_type, features=features)

    def to_json(self) -> dict:
        return {
            "repo_id": self.repo_id,
            "fps": self.fps,
            "robot_type": self.robot_type,
            "features": {k: {**v, "shape": list(v["shape"])} for k, v in self.features.items()},
        }

    def check_episode(self, episode: Episode) -> None:
        """Raise :class:`EpisodeError` naming the field where ``episode`` does not fit this dataset."""
        other = DatasetSpec.from_episode(episode, self.repo_id)
        if other.fps != self.fps:
            raise EpisodeError(episode.episode_id, "fps", f"{other.fps} Hz, the dataset is {self.fps} Hz")
        if other.robot_type != self.robot_type:
            raise EpisodeError(
                episode.episode_id, "robot_type", f"{other.robot_type!r}, the dataset is {self.robot_type!r}"
            )
        for key in sorted(set(self.features) | set(other.features)):
            mine, theirs = self.features.get(key), other.features.get(key)
            if mine is None or theirs is None:
                where = "is missing from this episode" if theirs is None else "is not in the dataset"
                raise EpisodeError(episode.episode_id, key, f"feature {where}")
            if tuple(mine["shape"]) != tuple(theirs["shape"]) or list(mine["names"]) != list(theirs["names"]):
                raise EpisodeError(
                    episode.episode_id, key, f"shape {tuple(theirs['shape'])}, the dataset has {tuple(mine['shape'])}"
                )


def _short_side(spec: DatasetSpec) -> int:
    sides = [min(v["shape"][:2]) for v in spec.features.values() if v["dtype"] == "video"]
    return int(min(sides)) if sides else 0


def _vector(names: list[str] | tuple[str, ...] | object) -> dict:
    names = list(names)  # type: ignore[call-overload]
    return {"dtype": "float32", "shape": (len(names),), "names": names}


def episode_frames(episode: Episode, spec: DatasetSpec) -> Iterator[dict]:
    """The frame dicts ``add_frame`` takes for ``episode``, decoding each camera once, in order."""
    camera_iters = {camera: iter(frames) for camera, frames in episode.cameras.items()}
    optional = {
        "observation.ee_pose": episode.ee_pose,
        "observation.joint_positions": episode.joint_positions,
    }
    for t in range(episode.length):
        frame: dict[str, object] = {
            "observation.state": episode.state[t],
            "action": episode.action[t],
            "observation.gripper": episode.gripper[t : t + 1].astype(np.float32),
            "task": episode.instruction,
        }
        for key, array in optional.items():
            if key in spec.features and array is not None:
                frame[key] = array[t]
        for camera, iterator in camera_iters.items():
            try:
                frame[f"observation.images.{camera}"] = next(iterator)
            except StopIteration as exc:
                raise EpisodeError(episode.episode_id, f"observation.images.{camera}", f"ended at frame {t}") from exc
        yield frame


def _disk_full_message(path: Path, what: str) -> str:
    return (
        f"no space left on the device while {what} ({path}). Finished episodes are kept in "
        f"{path}; free some space and run again with --resume."
    )


class LeRobotSink:
    """Writes episodes into a LeRobot v3 dataset at ``out``, atomically and resumably.

    Args:
        out: Final dataset folder.
        repo_id: Dataset repo id stored in the metadata (``"local/<name>"`` if it stays local).
        mode: ``"new"`` refuses an existing ``out`` or staging folder; ``"overwrite"`` discards a
            staging folder and replaces ``out`` once the new dataset is complete; ``"resume"``
            continues a staging folder, keeping its finished episodes.
        video: Video encoding settings.
        run_info: What produced the episodes (source, selection, options). Stored in the staging
            folder; ``resume`` refuses a staging folder started with different ``run_info``, since
            mixing the episodes of two runs would give a dataset neither run asked for.
        staging_root: Folder that holds the staging folder ``<out name>.rebot-partial`` (default:
            ``out``'s parent). Every process writing shards must see the same folder.

    Raises:
        SinkError: ``out`` or a staging folder exists and ``mode`` does not say what to do with it,
            or ``out`` exists but is not a LeRobot dataset (never deleted without ``overwrite``).
    """

    def __init__(
        self,
        out: str | Path,
        repo_id: str | None = None,
        mode: WriteMode = "new",
        video: VideoSettings | None = None,
        run_info: Mapping[str, object] | None = None,
        staging_root: str | Path | None = None,
    ) -> None:
        self.out = Path(out).expanduser().absolute()
        self.repo_id = repo_id or f"local/{self.out.name}"
        self.mode = mode
        self.video = video or VideoSettings()
        self.run_info = json.loads(json.dumps(dict(run_info or {}), default=json_default))
        self.staging = staging_dir_for(self.out, staging_root)
        self.shards_dir = self.staging / "shards"
        self.spec: DatasetSpec | None = None
        self.already_complete = False
        if mode not in ("new", "overwrite", "resume"):
            raise SinkError(f"unknown write mode {mode!r}")
        if "/" not in self.repo_id:
            raise SinkError(f"repo id must look like 'user/name', got {self.repo_id!r}")
        self._prepare()

    def _prepare(self) -> None:
        out_exists, staging_exists = self.out.exists(), self.staging.exists()
        if self.mode == "new":
            if out_exists:
                raise SinkError(f"{self.out} already exists; pass --overwrite to replace it or --resume to continue it")
            if staging_exists:
                raise SinkError(
                    f"an interrupted run left {self.staging}; pass --resume to continue it or --overwrite to start over"
                )
        elif self.mode == "overwrite":
            if out_exists and not is_lerobot_dataset(self.out) and any(self.out.iterdir()):
                raise SinkError(f"{self.out} exists and is not a LeRobot dataset; refusing to replace it")
            if staging_exists:
                shutil.rmtree(self.staging)
        else:  # resume
            if out_exists and not staging_exists:
                if not is_lerobot_dataset(self.out):
                    raise SinkError(f"{self.out} exists and is not a LeRobot dataset; nothing to resume")
                self.already_complete = True
                return
            if staging_exists:
                manifest = self.staging / "manifest.json"
                if manifest.is_file():
                    data = json.loads(manifest.read_text())
                    self.spec = DatasetSpec(data["repo_id"], data["fps"], data["robot_type"], data["features"])
                    if self.spec.repo_id != self.repo_id:
                        raise SinkError(
                            f"{self.staging} was started for repo id {self.spec.repo_id!r}, not {self.repo_id!r}"
                        )
                    started = data.get("run", {})
                    if self.run_info and started != self.run_info:
                        differing = sorted(
                            k for k in {*started, *self.run_info}
                            if k not in started or k not in self.run_info or started[k] != self.run_info[k]
                        )  # fmt: skip
                        changes = "; ".join(
                            f"{k}: {started.get(k, 'not recorded')!r} -> {self.run_info.get(k, 'not given')!r}"
                            for k in differing
                        )
                        raise SinkError(
                            f"{self.staging} was started by a different run ({changes}). Resume with the same "
                            "options, or use --overwrite to start over."
                        )
        try:
            self.shards_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SinkError(f"cannot create staging folder {self.staging}: {exc}") from exc

    # -- shards ---------------------------------------------------------------------------------

    def shard_dir(self, order: int) -> Path:
        return self.shards_dir / f"{order:08d}"

    def is_finished(self, order: int) -> bool:
        """Whether the shard at position ``order`` was written (by this or an earlier run): its episode, or
        what became of the positions it was opened for (:meth:`shard`: episodes, and rejections): a resumed
        run need not redo it."""
        return self.already_complete or (self.shard_dir(order) / SHARD_MARKER).is_file()

    def skipped_records(self) -> list[dict]:
        """Positions that produced no episode, with why (:meth:`ShardWriter.skip`), in order."""
        return sorted((r for _, _, skipped in self._finished_shards() for r in skipped), key=lambda r: r["order"])

    def finished_orders(self) -> list[int]:
        """Positions of the episodes written so far (by this or an earlier run), in order."""
        return sorted(int(record["order"]) for _, records, _ in self._finished_shards() for record in records)

    def _finished_shards(self) -> list[tuple[Path, list[dict], list[dict]]]:
        """``(folder, episode records, skipped records)`` of every finished shard, in position order."""
        if not self.shards_dir.is_dir():
            return []
        # Only final names (digits): a shard still being written has a temporary ".<order>.tmp-*" name.
        folders = sorted(p for p in self.shards_dir.iterdir() if p.name.isdigit() and (p / SHARD_MARKER).is_file())
        shards = []
        for folder in folders:
            marker = json.loads((folder / SHARD_MARKER).read_text())
            if "episodes" not in marker:  # one episode's record (written before shards held several)
                marker = {"episodes": [marker], "skipped": []}
            shards.append((folder, marker["episodes"], marker["skipped"]))
        return shards

    def _ensure_spec(self, episode: Episode) -> DatasetSpec:
        if self.spec is None:
            self.spec = DatasetSpec.from_episode(episode, self.repo_id)
            write_json_atomic(self.staging / "manifest.json", {**self.spec.to_json(), "run": self.run_info})
        else:
            self.spec.check_episode(episode)
        return self.spec

    def write(self, episode: Episode, order: int, metadata: Mapping[str, object] | None = None) -> int:
        """Write ``episode`` as the episode at position ``order`` of the dataset, as a shard of its own.

        Args:
            episode: The episode; its frames are decoded here, once.
            order: Position of the episode in the final dataset (unique per episode).
            metadata: Extra JSON-serialisable provenance stored in ``meta/rebot_episodes.jsonl``.

        Returns:
            Number of frames written.

        Raises:
            EpisodeError: The episode does not fit the dataset or its frames cannot be decoded; no
                trace of it is left, and earlier episodes are untouched.
            SinkError: The disk is full or the folder is not writable.
        """
        with self.shard(order) as shard:
            return shard.add(episode, order, metadata)

    @contextmanager
    def shard(self, order: int) -> Iterator[ShardWriter]:
        """A shard at position ``order`` that holds several episodes (one source episode's variants).

        Episodes added to it (:meth:`ShardWriter.add`, each with its own position, ``order`` or after)
        go into one LeRobot dataset, so the merge reads one shard's metadata for all of them; rejected
        positions are recorded in it (:meth:`ShardWriter.skip`). It is renamed to its final name when
        the block ends; an exception discards all of it (a resumed run redoes the whole shard).
        """
        if self.already_complete:
            raise SinkError(f"{self.out} is already complete")
        writer = ShardWriter(self, order)
        try:
            yield writer
        except BaseException:
            writer.discard()
            raise
        writer.commit()

    @staticmethod
    def _move_shard_into_place(shard: Path, final: Path) -> None:
        """Rename a complete shard to its final name; keep the first copy if another attempt won."""
        if final.exists() and not (final / SHARD_MARKER).is_file():
            shutil.rmtree(final, ignore_errors=True)  # left by an older version, which wrote in place
        try:
            os.rename(shard, final)
        except OSError as exc:
            if not (final / SHARD_MARKER).is_file():
                raise
            logger.info("%s was written by another attempt too; keeping the first (%s)", final.name, exc)
            shutil.rmtree(shard, ignore_errors=True)

    # -- finalize -------------------------------------------------------------------------------

    def finalize(self) -> Path:
        """Merge the finished shards into ``out`` and remove the staging folder.

        Returns:
            ``out``.

        Raises:
            SinkError: No episode was written, or the merged dataset does not load.
        """
        from lerobot.datasets import LeRobotDataset
        from lerobot.datasets.aggregate import aggregate_datasets

        if self.already_complete:
            return self.out
        written = [(shard, records) for shard, records, _ in self._finished_shards() if records]
        if not written:
            raise SinkError(f"no episode was written; nothing to finalize (staging folder {self.staging} kept)")
        assembling = self.staging / "assembled"
        if assembling.exists():
            shutil.rmtree(assembling)
        shards = [shard for shard, _ in written]
        records = [record for _, shard_records in written for record in shard_records]
        started = time.perf_counter()
        logger.info("merging %d episodes (%d shards) into %s", len(records), len(shards), self.out)
        try:
            with quiet_merge():
                aggregate_datasets(
                    repo_ids=[self.repo_id] * len(shards), aggr_repo_id=self.repo_id, roots=shards, aggr_root=assembling
                )
            with (assembling / PROVENANCE_FILE).open("w") as stream:
                for index, record in enumerate(records):
                    stream.write(json.dumps({"episode_index": index, **record}, default=json_default) + "\n")
        except OSError as exc:
            shutil.rmtree(assembling, ignore_errors=True)
            if exc.errno == errno.ENOSPC:
                raise SinkError(_disk_full_message(self.staging, "merging episodes")) from exc
            raise SinkError(f"cannot merge episodes into {assembling}: {exc}") from exc
        try:
            check = LeRobotDataset(self.repo_id, root=assembling)
            if check.meta.total_episodes != len(records):
                raise SinkError(f"merged dataset holds {check.meta.total_episodes} episodes, expected {len(records)}")
            frames = sum(int(r["num_frames"]) for r in records)
            check_video_frames(assembling, frames, f"merged dataset {assembling} (not moved to {self.out})")
        except SinkError:
            raise
        except Exception as exc:  # lerobot raises many kinds; any of them means "not valid"
            raise SinkError(f"merged dataset in {assembling} does not load: {exc}") from exc
        logger.info("merged %d episodes in %.1f s", len(records), time.perf_counter() - started)
        self._move_into_place(assembling)
        shutil.rmtree(self.staging, ignore_errors=True)
        return self.out

    def _move_into_place(self, assembled: Path) -> None:
        old = self.out.with_name(self.out.name + ".rebot-old")
        if old.exists():
            shutil.rmtree(old)
        if self.out.exists():
            os.replace(self.out, old)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(assembled), str(self.out))
        shutil.rmtree(old, ignore_errors=True)


class ShardWriter:
    """One shard being written: episodes go into one LeRobot dataset under a temporary name.

    Made by :meth:`LeRobotSink.shard`, which commits or discards it. :meth:`add` may run on another thread
    than the one that made it, one call at a time.
    """

    def __init__(self, sink: LeRobotSink, order: int) -> None:
        self.sink = sink
        self.final = sink.shard_dir(order)
        self.path = sink.shards_dir / f".{order:08d}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self.records: list[dict] = []
        self.skipped: list[dict] = []
        self._dataset: object | None = None

    def add(self, episode: Episode, order: int, metadata: Mapping[str, object] | None = None) -> int:
        """Append ``episode`` at position ``order``; returns its number of frames.

        Raises:
            EpisodeError: The episode does not fit the dataset or its frames cannot be decoded.
            SinkError: The disk is full or the folder is not writable.
            (Either way the shard is discarded, with the episodes added before.)
        """
        from lerobot.datasets import LeRobotDataset

        spec = self.sink._ensure_spec(episode)
        # The streaming encoder closes each video with FFmpeg's INFO summary (libx264 prints a dozen lines).
        with ffmpeg_errors_only():
            try:
                if self._dataset is None:
                    self._dataset = LeRobotDataset.create(
                        repo_id=spec.repo_id,
                        fps=spec.fps,
                        features={k: {**v, "shape": tuple(v["shape"])} for k, v in spec.features.items()},
                        root=self.path,
                        robot_type=spec.robot_type,
                        use_videos=True,
                        rgb_encoder=self.sink.video.encoder(_short_side(spec)),
                        # Frames go to the encoder as they come (no PNG per frame, no second pass to read them
                        # back): the same decoded frames, 3.5x faster on 120 Bridge frames at 640x480.
                        streaming_encoding=True,
                    )
                count = 0
                for frame in episode_frames(episode, spec):
                    wait_for_encoder(self._dataset)  # lerobot drops a frame it cannot queue within 0.1 s
                    self._dataset.add_frame(frame)  # type: ignore[attr-defined]
                    count += 1
                self._dataset.save_episode()  # type: ignore[attr-defined]
            except OSError as exc:
                self.discard()
                if exc.errno == errno.ENOSPC:
                    raise SinkError(
                        _disk_full_message(self.sink.staging, f"writing episode {episode.episode_id!r}")
                    ) from exc
                raise SinkError(f"cannot write episode {episode.episode_id!r} to {self.path}: {exc}") from exc
            except BaseException:
                self.discard()
                raise
        self.records.append({
            "order": order,
            "episode_id": episode.episode_id,
            "num_frames": count,
            "task": episode.instruction,
            "source": episode.provenance.source,
            "source_episode_index": episode.provenance.episode_index,
            "source_format": episode.provenance.source_format,
            "source_extra": dict(episode.provenance.extra),
            "warnings": list(episode.warnings),
            "calibration": {name: c.to_json() for name, c in episode.calibration.items()},
            "scene_id": episode.scene_id,
            **dict(metadata or {}),
        })  # fmt: skip
        return count

    def skip(self, order: int, record: Mapping[str, object]) -> None:
        """Record that position ``order`` produced no episode (and why)."""
        self.skipped.append(json.loads(json.dumps({"order": order, **dict(record)}, default=json_default)))

    def commit(self) -> None:
        """Close the dataset, write the marker, rename the shard to its final name."""
        try:
            if self._dataset is not None:
                with ffmpeg_errors_only():
                    self._dataset.finalize()  # type: ignore[attr-defined]
                self._dataset = None
                frames = sum(int(r["num_frames"]) for r in self.records)
                check_video_frames(self.path, frames, f"shard {self.final.name} (discarded: --resume writes it again)")
            self.path.mkdir(parents=True, exist_ok=True)  # a shard of skipped positions only
            write_json_atomic(self.path / SHARD_MARKER, {"episodes": self.records, "skipped": self.skipped})
            self.sink._move_shard_into_place(self.path, self.final)
        except OSError as exc:
            self.discard()
            if exc.errno == errno.ENOSPC:
                raise SinkError(_disk_full_message(self.sink.staging, f"closing shard {self.final.name}")) from exc
            raise SinkError(f"cannot write shard {self.path}: {exc}") from exc
        except BaseException:
            self.discard()
            raise

    def discard(self) -> None:
        """Drop the shard and everything added to it."""
        if self._dataset is not None:
            dataset, self._dataset = self._dataset, None
            try:
                with ffmpeg_errors_only():
                    dataset.finalize()  # type: ignore[attr-defined]  # closes its writers and encoder threads
            except Exception:  # the shard is dropped either way
                logger.debug("closing a discarded shard failed", exc_info=True)
        shutil.rmtree(self.path, ignore_errors=True)


def read_provenance(root: str | Path) -> list[dict]:
    """The per-episode provenance records of a dataset written by :class:`LeRobotSink`."""
    path = Path(root) / PROVENANCE_FILE
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
