"""One background per source episode and camera, computed once and kept on disk.

A background depends on the episode's frames, the camera and every parameter of the segmenter and the
inpainter, so the cache key is ``(episode id, camera, hash of the parameters)``. Entries are lossless
(``npz``: RGB frames and bit-packed masks, plus JSON metadata) and written atomically: to a temporary
file in the same folder, then renamed, so an interrupted run never leaves a half-written entry.

Layout: ``ROOT/<episode>/<camera>/<hash>.npz``, with ``/`` in episode ids kept as sub-folders.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from rebot_lerobot.background import BackgroundError
from rebot_lerobot.background.arrays import VideoLike, as_video
from rebot_lerobot.background.inpaint import Inpainter, TemporalInpainter
from rebot_lerobot.background.masks import add_seen_elsewhere
from rebot_lerobot.background.moving import MovingForegroundSegmenter
from rebot_lerobot.background.segment import Segmenter, SegmentHints
from rebot_lerobot.paths import episode_folder, safe_component
from rebot_lerobot.timing import stage

CACHE_VERSION = 1
"""Bumped when the stored format or the algorithms change in a way parameters do not capture."""


def params_hash(segmenter: Segmenter, inpainter: Inpainter) -> str:
    """16 hex digits identifying the segmenter and inpainter parameters (and the cache version)."""
    blob = json.dumps(
        {"version": CACHE_VERSION, "segmenter": segmenter.params(), "inpainter": inpainter.params()},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class CacheKey:
    """Identifies one cached background.

    Attributes:
        episode: Episode id, e.g. ``"bridge/episode_3"``.
        camera: Camera key, e.g. ``"image_0"``.
        params_hash: :func:`params_hash` of the segmenter and inpainter.
    """

    episode: str
    camera: str
    params_hash: str

    def relative_path(self) -> Path:
        """Path of the entry under the cache root."""
        return episode_folder(self.episode) / safe_component(self.camera) / f"{safe_component(self.params_hash)}.npz"


@dataclass
class CachedBackground:
    """A background read from (or just written to) the cache.

    Attributes:
        background: ``(T, H, W, 3)`` uint8 RGB.
        masks: ``(T, H, W)`` bool, the removed pixels.
        meta: JSON metadata (parameters, never-seen fractions, timings).
    """

    background: np.ndarray
    masks: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)


class BackgroundCache:
    """Backgrounds on disk under ``root``.

    Args:
        root: Cache folder (created on the first write).
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, key: CacheKey) -> Path:
        """File of ``key`` (whether or not it exists)."""
        return self.root / key.relative_path()

    def has(self, key: CacheKey) -> bool:
        """Whether ``key`` is stored."""
        return self.path(key).is_file()

    def write(self, key: CacheKey, background: np.ndarray, masks: np.ndarray, meta: dict[str, Any]) -> Path:
        """Store one entry atomically; returns its path.

        Args:
            key: Entry key.
            background: ``(T, H, W, 3)`` uint8.
            masks: ``(T, H, W)`` bool.
            meta: JSON-serialisable metadata.

        Raises:
            BackgroundError: Wrong shapes or dtypes.
        """
        background = np.asarray(background)
        masks = np.asarray(masks, dtype=bool)
        if background.ndim != 4 or background.shape[-1] != 3 or background.dtype != np.uint8:
            raise BackgroundError(f"background must be (T, H, W, 3) uint8, got {background.shape} {background.dtype}")
        if masks.shape != background.shape[:3]:
            raise BackgroundError(f"masks {masks.shape} do not match background {background.shape[:3]}")
        target = self.path(key)
        target.parent.mkdir(parents=True, exist_ok=True)
        full_meta = {**meta, "key": {"episode": key.episode, "camera": key.camera, "params_hash": key.params_hash}}
        handle, temporary = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".tmp", dir=target.parent)
        try:
            with os.fdopen(handle, "wb") as stream:
                _write_npz(
                    stream,
                    background=background,
                    masks=np.packbits(masks, axis=-1),
                    mask_width=np.int64(masks.shape[-1]),
                    meta=np.array(json.dumps(full_meta, default=str)),
                )
            os.replace(temporary, target)  # atomic on POSIX: readers see the old entry or the new one
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise
        return target

    def read(self, key: CacheKey) -> CachedBackground:
        """Load one entry.

        Raises:
            BackgroundError: The entry is missing or unreadable.
        """
        path = self.path(key)
        if not path.is_file():
            raise BackgroundError(f"no cached background for {key} at {path}")
        try:
            with np.load(path, allow_pickle=False) as data:
                background = data["background"]
                width = int(data["mask_width"])
                masks = np.unpackbits(data["masks"], axis=-1, count=width).astype(bool)
                meta = json.loads(str(data["meta"]))
        except (OSError, ValueError, KeyError) as exc:
            raise BackgroundError(f"cached background {path} is unreadable: {exc}") from exc
        return CachedBackground(background=background, masks=masks, meta=meta)


NPZ_COMPRESS_LEVEL = 1
"""zlib level of a cache entry: a 49-frame 640x480 background takes 1.06 s and 23.5 MB at 1, 1.71 s and 21.9 MB
at ``np.savez_compressed``'s 6 (reading 0.38 / 0.30 s)."""


def _write_npz(stream: BinaryIO, **arrays: np.ndarray) -> None:
    """``np.savez_compressed`` at :data:`NPZ_COMPRESS_LEVEL` (``np.load`` reads it as any ``.npz``)."""
    with zipfile.ZipFile(stream, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=NPZ_COMPRESS_LEVEL) as archive:
        for name, array in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)


@dataclass
class BackgroundStage:
    """Segment, inpaint and (optionally) cache the background of one episode camera.

    Attributes:
        segmenter: Finds the robot and objects; video-only by default.
        inpainter: Fills them; temporal by default.
        cache: Where backgrounds are kept; ``None`` computes every time.
    """

    segmenter: Segmenter = field(default_factory=MovingForegroundSegmenter)
    inpainter: Inpainter = field(default_factory=TemporalInpainter)
    cache: BackgroundCache | None = None

    def key(self, episode: str, camera: str, tag: str | None = None) -> CacheKey:
        """Cache key of ``(episode, camera)`` under this stage's parameters (of :meth:`rerun`'s ``tag``, if given)."""
        hashed = params_hash(self.segmenter, self.inpainter)
        return CacheKey(episode, camera, hashed if tag is None else f"{hashed}-{safe_component(tag)}")

    def params(self) -> dict[str, Any]:
        """Segmenter and inpainter parameters."""
        return {"segmenter": self.segmenter.params(), "inpainter": self.inpainter.params()}

    def run(
        self,
        frames: VideoLike,
        episode: str = "?",
        camera: str = "?",
        hints: SegmentHints | Callable[[], SegmentHints] | None = None,
    ) -> CachedBackground:
        """The background of ``frames``, from the cache when present.

        Args:
            frames: ``(T, H, W, 3)`` uint8 RGB frames of one camera of one episode.
            episode: Episode id (cache key).
            camera: Camera key (cache key).
            hints: Segmentation hints, or a function that makes them (called only when the background
                is computed: a cached one needs no twin rendered). They are not part of the key: pass
                the same hints for one episode.

        Returns:
            Background, masks and metadata (``meta["timings"]`` in seconds).
        """
        key = self.key(episode, camera)
        if self.cache is not None and self.cache.has(key):
            return self.cache.read(key)
        video = as_video(frames)
        if callable(hints):
            hints = hints()
        start = time.perf_counter()
        with stage("segmentation"):
            masks = self.segmenter.segment(video, hints)
        segmented = time.perf_counter()
        with stage("inpainting"):
            result = self.inpainter.inpaint(video, masks)
        done = time.perf_counter()
        T, H, W = masks.shape
        meta = {
            "episode": episode,
            "camera": camera,
            "frames": T,
            "height": H,
            "width": W,
            "params": self.params(),
            "params_hash": key.params_hash,
            "mask_fraction_mean": float(masks.mean()),
            **result.summary(),
            "timings": {
                "segment_s": round(segmented - start, 4),
                "inpaint_s": round(done - segmented, 4),
                "segment_s_per_frame": round((segmented - start) / T, 5),
                "inpaint_s_per_frame": round((done - segmented) / T, 5),
            },
        }
        if self.cache is not None:
            self.cache.write(key, result.background, masks, meta)
        return CachedBackground(background=result.background, masks=masks, meta=meta)

    def rerun(
        self,
        frames: VideoLike | Callable[[], VideoLike],
        base: CachedBackground,
        also_remove: Callable[[], np.ndarray],
        tag: str,
        episode: str = "?",
        camera: str = "?",
    ) -> CachedBackground:
        """The background with more removed than the segmenter found, from the cache when present.

        Args:
            frames: The frames ``base`` was made of (or made to look as they would without what
                ``also_remove`` gives: a shadow relit), or a function that makes them (called only when
                computed).
            base: This stage's background of the frames (:meth:`run`).
            also_remove: Makes ``(T, H, W)`` bool pixels to remove as well (called only when computed); kept
                only where the fill can see behind them (:func:`~rebot_lerobot.background.masks.add_seen_elsewhere`).
            tag: Names what ``also_remove`` gives (cache key, with the stage's parameters): the same tag
                must mean the same pixels.
        """
        key = self.key(episode, camera, tag)
        if self.cache is not None and self.cache.has(key):
            return self.cache.read(key)
        video = as_video(frames() if callable(frames) else frames)
        extra = np.asarray(also_remove(), dtype=bool)
        if extra.shape != base.masks.shape:
            raise BackgroundError(f"{episode} {camera}: extra masks {extra.shape} != masks {base.masks.shape}")
        masks = add_seen_elsewhere(base.masks, extra)
        start = time.perf_counter()
        with stage("inpainting"):
            result = self.inpainter.inpaint(video, masks)
        meta = {
            **{name: value for name, value in base.meta.items() if name != "key"},  # the write adds this entry's
            "params_hash": key.params_hash,
            "also_removed": tag,
            "also_removed_fraction_mean": float((masks & ~base.masks).mean()),
            "mask_fraction_mean": float(masks.mean()),
            **result.summary(),
            "timings": {**base.meta.get("timings", {}), "reinpaint_s": round(time.perf_counter() - start, 4)},
        }
        if self.cache is not None:
            self.cache.write(key, result.background, masks, meta)
        return CachedBackground(background=result.background, masks=masks, meta=meta)
