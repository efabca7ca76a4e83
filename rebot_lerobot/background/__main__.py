"""Remove the robot and moved objects from one real video: ``python -m rebot_lerobot.background``.

Usage::

    python -m rebot_lerobot.background video.mp4 --out /tmp/bg
    python -m rebot_lerobot.background /data/my_lerobot_dataset --episode 3 --camera image_0 --out /tmp/bg

``SRC`` is a video file (any format FFmpeg reads) or a LeRobot dataset folder (``meta/info.json``).
A video file is segmented from the video alone (moving foreground). A dataset episode is segmented as
the synthesis pipeline does it (``--guide twin``, the default): the robot-only twin is replayed from the
recorded states and rendered with the camera's calibration (the dataset's own; else a registration
made now, ``--calibration auto``, the default; ``preset`` for the robot's preset camera; or a folder of
``camera.json`` files), and its masks, the object prompt at the grasp and the gripper track guide
:class:`TwinGuidedSegmenter`. ``--guide video`` ignores the robot data. A camera without a calibration
(a wrist camera) falls back to the video-only path.
Writes into ``--out``:

* ``background.mp4``: the background video (libx264, yuv420p, crf 18; lossy, for viewing);
* ``background/%05d.png``: the same frames, lossless;
* ``masks/%05d.png``: removed pixels, white = removed;
* ``meta.json``: parameters, never-seen (spatially filled) fractions, timings;
* ``debug_strip.png``: original | mask overlay | background for five evenly spaced frames.

Exit codes: 0 done; 1 bad input (missing path, corrupt video, unknown camera) or a failed write.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.background import BackgroundError
from rebot_lerobot.background.cache import BackgroundCache, BackgroundStage
from rebot_lerobot.background.segment import SegmentHints
from rebot_lerobot.background.twin_guided import TwinGuidedSegmenter
from rebot_lerobot.episode import Episode
from rebot_lerobot.errors import RebotError, SourceError
from rebot_lerobot.frames import VideoFileFrames
from rebot_lerobot.video import write_mp4

STRIP_FRAMES = 5
STRIP_TILE_WIDTH = 320
"""Width in pixels of one tile of the debug strip (frames are downscaled to it)."""


def load_frames(source: Path, episode: int, camera: str | None) -> tuple[np.ndarray, float, str, str, Episode | None]:
    """Frames of ``source``.

    Args:
        source: Video file or LeRobot dataset folder.
        episode: Episode index (datasets only).
        camera: Camera key (datasets only), with or without the ``observation.images.`` prefix;
            ``None`` takes the first camera.

    Returns:
        ``(frames (T, H, W, 3) uint8, fps, episode id, camera key, the episode or None for a video file)``.

    Raises:
        SourceError: The path does not exist, or the camera is unknown.
        EpisodeError: The video cannot be decoded.
    """
    if source.is_file():
        frames = VideoFileFrames(source, episode=source.stem, field="video")
        return np.stack(list(frames)), float(frames.fps), source.stem, "video", None
    if source.is_dir():
        if not (source / "meta" / "info.json").is_file():  # checked before the (slow) lerobot import
            raise SourceError(f"{source} is not a LeRobot dataset (no meta/info.json)")
        from rebot_lerobot.sources.lerobot import LeRobotSource

        dataset = LeRobotSource(source)
        if not 0 <= episode < dataset.num_episodes():
            raise SourceError(f"episode {episode} out of range: {source} has {dataset.num_episodes()} episodes")
        loaded = dataset.load(episode)
        if not loaded.cameras:
            raise SourceError(f"{source} episode {episode} has no cameras")
        key = next(iter(loaded.cameras)) if camera is None else camera.removeprefix("observation.images.")
        if key not in loaded.cameras:
            raise SourceError(f"camera {camera!r} not in {source}; cameras: {', '.join(loaded.cameras)}")
        return np.stack(list(loaded.cameras[key])), float(loaded.fps), loaded.episode_id, key, loaded
    raise SourceError(f"source not found: {source} is neither a video file nor a LeRobot dataset folder")


def twin_guidance(
    episode: Episode, camera: str, calibration: str | None, cache_dir: Path | None = None
) -> SegmentHints | None:
    """Segmentation hints from the robot-only twin for one camera, or None when it has no calibration."""
    from rebot_lerobot.background.episode import background_hints
    from rebot_lerobot.calibrate.cameras import resolve_cameras
    from rebot_lerobot.replay.twin_render import render_robot_twin

    cameras = resolve_cameras(episode, calibration, cache_dir)
    if camera not in cameras:
        return None
    twin = render_robot_twin(episode, {camera: cameras[camera]}, "state")
    return background_hints(cameras[camera], twin, camera)


def overlay(frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``frame`` with ``mask`` tinted red and outlined (for eyes, not for data)."""
    out = frame.copy()
    tint = np.array([255, 0, 0], dtype=np.float32)
    out[mask] = (0.5 * out[mask].astype(np.float32) + 0.5 * tint).astype(np.uint8)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, (255, 255, 0), 1)
    return out


def debug_strip(video: np.ndarray, masks: np.ndarray, background: np.ndarray, count: int = STRIP_FRAMES) -> np.ndarray:
    """RGB image: one row per evenly spaced frame, original | mask overlay | background, frame index drawn."""
    T, H, W = masks.shape
    scale = min(1.0, STRIP_TILE_WIDTH / W)
    size = (max(1, round(W * scale)), max(1, round(H * scale)))
    rows = []
    for t in np.unique(np.linspace(0, T - 1, count).round().astype(int)):
        tiles = [video[t], overlay(video[t], masks[t]), background[t]]
        row = np.concatenate([cv2.resize(tile, size, interpolation=cv2.INTER_AREA) for tile in tiles], axis=1)
        cv2.putText(row, f"t={t}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1, cv2.LINE_AA)
        rows.append(row)
    return np.concatenate(rows, axis=0)


def write_pngs(folder: Path, images: np.ndarray, rgb: bool) -> None:
    """``folder/%05d.png`` for each image (RGB ``(H, W, 3)`` or gray ``(H, W)`` uint8)."""
    folder.mkdir(parents=True, exist_ok=True)
    for t, image in enumerate(images):
        data = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if rgb else image
        if not cv2.imwrite(str(folder / f"{t:05d}.png"), data):
            raise BackgroundError(f"cannot write {folder / f'{t:05d}.png'}")


def write_outputs(
    out: Path, video: np.ndarray, background: np.ndarray, masks: np.ndarray, meta: dict, fps: float
) -> None:
    """All CLI outputs into ``out`` (see the module docstring)."""
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    write_mp4(out / "background.mp4", background, fps)
    write_pngs(out / "background", background, rgb=True)
    write_pngs(out / "masks", masks.astype(np.uint8) * 255, rgb=False)
    strip = debug_strip(video, masks, background)
    cv2.imwrite(str(out / "debug_strip.png"), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))
    meta["timings"]["write_s"] = round(time.perf_counter() - start, 4)
    (out / "meta.json").write_text(json.dumps(meta, indent=2))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m rebot_lerobot.background",
        description="Remove the real robot and the objects it moves from a real robot video.",
    )
    parser.add_argument("source", type=Path, help="video file, or LeRobot dataset folder")
    parser.add_argument("--episode", type=int, default=0, help="episode index (datasets; default 0)")
    parser.add_argument("--camera", default=None, help="camera key (datasets; default: the first camera)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--cache", type=Path, default=None, help="background cache folder (reused across runs)")
    parser.add_argument(
        "--guide", choices=("twin", "video"), default="twin",
        help="datasets: guide segmentation by the replayed twin (default) or use the video alone",
    )  # fmt: skip
    parser.add_argument(
        "--calibration", default="auto",
        help="datasets, --guide twin: 'auto' (default: register cameras the dataset does not calibrate), "
        "'preset' (the robot's preset camera) or a folder of camera.json files",
    )  # fmt: skip
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        start = time.perf_counter()
        video, fps, episode_id, camera, episode = load_frames(args.source, args.episode, args.camera)
        decoded = time.perf_counter() - start
        hints = None
        if episode is not None and args.guide == "twin":
            registrations = args.cache / "calibration" if args.cache else None
            hints = twin_guidance(episode, camera, args.calibration, registrations)
            if hints is None:
                print(f"note: camera {camera!r} has no calibration (a wrist camera?): video-only segmentation")
        cache = BackgroundCache(args.cache) if args.cache else None
        stage = BackgroundStage(cache=cache) if hints is None else BackgroundStage(TwinGuidedSegmenter(), cache=cache)
        result = stage.run(video, episode=episode_id, camera=camera, hints=hints)
        meta = {**result.meta, "source": str(args.source), "fps": fps, "guide": "twin" if hints else "video"}
        meta.setdefault("timings", {})["decode_s"] = round(decoded, 4)
        write_outputs(args.out, video, result.background, result.masks, meta, fps)
    except RebotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"error: cannot write {args.out}: {exc}", file=sys.stderr)
        return 1
    frac = meta.get("never_seen_fraction_max", 0.0)
    print(f"wrote {args.out} ({len(video)} frames, never-seen fraction max {frac:.4f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
