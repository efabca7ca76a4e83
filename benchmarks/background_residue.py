"""Twin-guided background removal on the shared Bridge and DROID episodes (prints figures).

For every episode and composited camera: the removal mask (twin-guided segmentation: the rendered
twin's robot masks, widened, plus attached image evidence and the prompted object), the share of
moving-foreground pixels (video-only segmentation) left OUTSIDE that mask (target <= 1 %), and the
seconds per frame of segmentation and inpainting. The residue is given twice: over all moving
foreground, and over the moving foreground within ``--near-fraction`` of the image diagonal of where
the robot or the object is (the twin's robot mask of that frame, the gripper's track, the grasp point
and the release point). The second is the robot or object left over (a mis-registered arm, a missed
part of the object); the first also counts what else moved in the scene (a person, a distractor
pushed at the image border, a cloth, a flash of exposure), which no robot or object mask should cover.
Writes debug strips (original | mask | background) to outputs/background_residue/.

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python benchmarks/background_residue.py [--calibration DIR] [--episodes 0:2]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.background.cache import BackgroundStage
from rebot_lerobot.background.episode import background_hints
from rebot_lerobot.background.moving import MovingForegroundSegmenter
from rebot_lerobot.background.outputs import debug_strip
from rebot_lerobot.background.segment import SegmentHints
from rebot_lerobot.background.twin_guided import TwinGuidedSegmenter
from rebot_lerobot.calibrate.cameras import resolve_cameras
from rebot_lerobot.replay.twin_render import render_robot_twin
from rebot_lerobot.sources.samples import SamplesSource

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def robot_or_object_zone(hints: SegmentHints, shape: tuple[int, int, int], near_fraction: float) -> np.ndarray:
    """``(T, H, W)`` bool: within ``near_fraction`` of the diagonal of the robot or the object, frame by frame.

    The robot: the twin's mask of the frame. The object: the gripper's track in the frame, and in every
    frame the grasp point (where it rested before) and the release point (where it rests after).
    """
    T, H, W = shape
    radius = max(1, round(near_fraction * float(np.hypot(H, W))))
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    zone = np.zeros((T, H, W), dtype=np.uint8)
    if hints.robot_masks is not None:
        zone |= hints.robot_masks.astype(np.uint8)
    track = hints.gripper_track
    fixed = [hints.object_point]
    if track is not None and hints.release_frame is not None and np.isfinite(track[hints.release_frame]).all():
        fixed.append(tuple(track[hints.release_frame]))
    for t in range(T):
        points = [p for p in fixed if p is not None]
        if track is not None and np.isfinite(track[t]).all():
            points.append(tuple(track[t]))
        for u, v in points:
            cv2.circle(zone[t], (round(u), round(v)), 1, 1, -1)
    return np.stack([cv2.dilate(z, disk) > 0 for z in zone])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--calibration", default=None, help="'auto' or a camera.json folder (rebot_lerobot.calibrate)")
    parser.add_argument("--datasets", default="bridge,droid", help="which shared samples: bridge, droid or both")
    parser.add_argument("--episodes", default=None)
    parser.add_argument("--out", type=Path, default=Path("outputs/background_residue"))
    parser.add_argument("--near-fraction", type=float, default=0.05, help="'near': this share of the diagonal")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    from rebot_lerobot.sources.base import parse_episode_selection

    selection = parse_episode_selection(args.episodes)
    print(
        "episode                 camera            removed %  residue %  near robot/object %"
        "  segment s/frame  inpaint s/frame"
    )
    wanted = args.datasets.split(",")
    for root, preset in ((SHARED / "bridge_v2", "bridge"), (SHARED / "droid", "droid")):
        if preset not in wanted:
            continue
        source = SamplesSource(root, preset, selection)
        for index in source.episode_indices():
            episode = source.load(index)
            cameras = resolve_cameras(episode, args.calibration)
            twin = render_robot_twin(episode, cameras, "state")
            for name, calibration in cameras.items():
                frames = np.stack(list(episode.cameras[name]))
                hints = background_hints(calibration, twin, name)
                stage = BackgroundStage(segmenter=TwinGuidedSegmenter())
                started = time.perf_counter()
                result = stage.run(frames, episode.episode_id, name, hints)
                elapsed = time.perf_counter() - started
                moving = MovingForegroundSegmenter().segment(frames)
                left = moving & ~result.masks
                residue = float(left.sum() / max(1, moving.sum()))
                near = robot_or_object_zone(hints, frames.shape[:3], args.near_fraction)
                residue_near = float((left & near).sum() / max(1, moving.sum()))
                timings = result.meta["timings"]
                print(
                    f"{episode.episode_id:23s} {name:17s} {100 * result.masks.mean():8.1f}  {100 * residue:8.2f}"
                    f"  {100 * residue_near:18.2f}  {timings['segment_s_per_frame']:15.3f}"
                    f"  {timings['inpaint_s_per_frame']:15.3f}"
                    f"   ({elapsed:.1f} s)"
                )
                strip = debug_strip(frames, result.masks, result.background)
                path = args.out / f"{episode.episode_id.replace('/', '_')}_{name}.png"
                cv2.imwrite(str(path), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))


if __name__ == "__main__":
    main()
