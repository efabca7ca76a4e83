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
import sys
import time
from pathlib import Path

import numpy as np

from rebot_lerobot.background.cache import BackgroundCache, BackgroundStage
from rebot_lerobot.background.episode import twin_guidance
from rebot_lerobot.background.outputs import write_outputs
from rebot_lerobot.background.twin_guided import TwinGuidedSegmenter
from rebot_lerobot.episode import Episode
from rebot_lerobot.errors import RebotError, SourceError
from rebot_lerobot.frames import VideoFileFrames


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
