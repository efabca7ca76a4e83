"""Two sets of registered cameras scored against the same evidence (prints figures).

Registration quality figures (``benchmarks/registration.py``) are measured against a real robot
region that is remade around each fit's own twin, so two fits of one camera are scored against
different evidence. To tell which of two camera sets is better without ground truth, this scores
both against one twin-independent region: the moving foreground gated by the robot's appearance
(:func:`rebot_lerobot.calibrate.track.segment_robot_region`, no twin left out, no nearness test), over
the pixels where neither twin stays in at least ``RegistrationConfig.static_fraction`` (0.9) of the
frames (moving foreground cannot see robot parts that never move). The region holds whatever else moved, alike for both.

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python -m benchmarks.registration_compare OLD_DIR NEW_DIR [--only droid] [--episodes 0 4]

``OLD_DIR`` and ``NEW_DIR`` hold ``<dataset>_<episode>_<camera>.camera.json`` as
``benchmarks/registration.py --out`` writes them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from benchmarks.registration import SHARED, runs
from rebot_lerobot.calibrate.config import RegistrationConfig
from rebot_lerobot.calibrate.loss import twin_moves
from rebot_lerobot.calibrate.quality import twin_masks_for
from rebot_lerobot.calibrate.track import segment_robot_region
from rebot_lerobot.camera import CameraCalibration


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--only", choices=("bridge", "droid"), default=None)
    parser.add_argument("--episodes", type=int, nargs="*", default=None, help="episode positions to run")
    args = parser.parse_args(argv)
    if not SHARED.exists():
        print(f"shared data not found at {SHARED}", file=sys.stderr)
        return 1
    print(f"{'episode':22s} {'camera':16s} {'region %':>8s} {'IoU old':>8s} {'IoU new':>8s} {'better':>7s}")
    wins = losses = 0
    static_fraction = RegistrationConfig().static_fraction
    for dataset, source, index, camera in runs(args.only, args.episodes):
        episode = source.load(index)
        name = f"{dataset}_{episode.episode_id.split('/')[-1]}_{camera}.camera.json"
        if not (args.old / name).exists() or not (args.new / name).exists():
            continue
        masks = {}
        for label, folder in (("old", args.old), ("new", args.new)):
            frames, masks[label] = twin_masks_for(episode, CameraCalibration.load(folder / name))
        wanted = set(frames.tolist())
        video = np.stack([f for i, f in enumerate(episode.cameras[camera]) if i in wanted])
        region = segment_robot_region(video, episode.robot_type)
        moving = np.logical_and(*(twin_moves(m, static_fraction) for m in masks.values()))
        iou = {}
        for label, m in masks.items():
            twin, real = m[:, moving], region[:, moving]
            iou[label] = float((twin & real).sum() / max(1, (twin | real).sum()))
        better = "new" if iou["new"] > iou["old"] + 0.005 else "old" if iou["old"] > iou["new"] + 0.005 else "same"
        wins, losses = wins + (better == "new"), losses + (better == "old")
        print(
            f"{episode.episode_id:22s} {camera:16s} {100 * region[:, moving].mean():8.1f} "
            f"{iou['old']:8.3f} {iou['new']:8.3f} {better:>7s}",
            flush=True,
        )
    print(f"new better on {wins}, old better on {losses} (by more than 0.005 IoU)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
