"""Twin-guided background removal on the shared Bridge and DROID episodes (prints figures).

For every episode and composited camera: the removal mask (twin-guided segmentation: the rendered
twin's robot masks, widened, plus attached image evidence and the prompted object), the share of
moving-foreground pixels (video-only segmentation) left OUTSIDE that mask (target <= 1 %), and the
seconds per frame of segmentation and inpainting. The residue is given twice: over all moving
foreground, and over the moving foreground within ``--near-fraction`` of the image diagonal of that
frame's removal mask. The second is the robot or object left over (a mis-registered arm, a missed
part of the object: they touch what was removed); the first also counts what else moved in the
scene (a person, a pushed distractor at the border, a cloth), which no robot or object mask should
cover. Writes debug strips (original | mask | background) to outputs/background_residue/.

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python benchmarks/background_residue.py [--calibration DIR] [--episodes 0:2]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.background.__main__ import debug_strip
from rebot_lerobot.background.cache import BackgroundStage
from rebot_lerobot.background.segment import MovingForegroundSegmenter, TwinGuidedSegmenter
from rebot_lerobot.pipeline import background_hints, render_robot_twin, resolve_cameras
from rebot_lerobot.sources.samples import SamplesSource

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--calibration", default=None, help="'auto' or a camera.json folder (rebot_lerobot.calibrate)")
    parser.add_argument("--datasets", default="bridge,droid", help="which shared samples: bridge, droid or both")
    parser.add_argument("--episodes", default=None)
    parser.add_argument("--out", type=Path, default=Path("outputs/background_residue"))
    parser.add_argument("--near-fraction", type=float, default=0.05, help="'near the mask': this share of the diagonal")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    from rebot_lerobot.sources.base import parse_episode_selection

    selection = parse_episode_selection(args.episodes)
    print(
        "episode                 camera            removed %  residue %  near mask %  segment s/frame  inpaint s/frame"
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
                radius = max(1, round(args.near_fraction * float(np.hypot(*frames.shape[1:3]))))
                disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
                near = np.stack([cv2.dilate(m.astype(np.uint8), disk) > 0 for m in result.masks])
                residue_near = float((left & near).sum() / max(1, moving.sum()))
                timings = result.meta["timings"]
                print(
                    f"{episode.episode_id:23s} {name:17s} {100 * result.masks.mean():8.1f}  {100 * residue:8.2f}"
                    f"  {100 * residue_near:10.2f}  {timings['segment_s_per_frame']:15.3f}"
                    f"  {timings['inpaint_s_per_frame']:15.3f}"
                    f"   ({elapsed:.1f} s)"
                )
                strip = debug_strip(frames, result.masks, result.background)
                path = args.out / f"{episode.episode_id.replace('/', '_')}_{name}.png"
                cv2.imwrite(str(path), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))


if __name__ == "__main__":
    main()
