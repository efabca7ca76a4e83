"""Twin-to-video registration figures over the shared Bridge and DROID episodes.

For every shared Bridge episode (camera ``image_0``, 640x480, initial camera: SimplerEnv's preset) and
every DROID exterior camera (320x192, no preset: global search), prints the silhouette IoU (over all
pixels, and over observable pixels: not where the background has the robot's colour) and the
median gripper reprojection error before (initial camera, no offsets) and after registration, the
fitted time offset, ``confident``, and the wall time at the source resolution. Both figures use the same
evidence for "before" and "after": the real robot region and the gripper track of the final fit (see
``rebot_lerobot.calibrate.fit`` for how they are made). Writes overlays (twin outline in green on six
frames, region outline in yellow, tracked gripper red, fitted tip cyan) and ``camera.json`` files.

Targets: Bridge IoU >= 0.8 and reprojection <= 8 px; DROID IoU >= 0.75 and reprojection <= 6 px.

Usage::

    python benchmarks/registration.py [--out /tmp/calib_overlays] [--only bridge|droid] [--episodes 0 3]
        [--cameras exterior_1_left] [--focal auto|fit|hold] [--static-fraction F]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.calibrate import CalibrationError, RegistrationConfig, register
from rebot_lerobot.calibrate.config import FOCAL_CHOICES
from rebot_lerobot.calibrate.overlay import overlay_frames, tile
from rebot_lerobot.sources.samples import SamplesSource

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
TARGETS = {"bridge": (0.8, 8.0), "droid": (0.75, 6.0)}
"""Per dataset: (minimum IoU, maximum median reprojection px)."""


def runs(only: str | None, episodes: list[int] | None) -> list[tuple[str, SamplesSource, int, str]]:
    """(dataset, source, episode index, camera) for every registration to run."""
    out = []
    if only in (None, "bridge"):
        source = SamplesSource(SHARED / "data/bridge_v2", "bridge")
        out += [("bridge", source, i, "image_0") for i in range(source.num_episodes())]
    if only in (None, "droid"):
        source = SamplesSource(SHARED / "data/droid", "droid")
        for i in range(source.num_episodes()):
            out += [("droid", source, i, camera) for camera in ("exterior_1_left", "exterior_2_left")]
    if episodes is not None:
        out = [r for r in out if r[2] in episodes]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("/tmp/calib_overlays"))
    parser.add_argument("--only", choices=("bridge", "droid"), default=None)
    parser.add_argument("--episodes", type=int, nargs="*", default=None, help="episode positions to run")
    parser.add_argument(
        "--focal", choices=tuple(FOCAL_CHOICES), default="auto", help="RegistrationConfig.fit_focal: None/True/False"
    )
    parser.add_argument(
        "--static-fraction", type=float, default=None, help="RegistrationConfig.static_fraction; <= 0: None"
    )
    parser.add_argument("--cameras", nargs="*", default=None, help="only these camera keys")
    args = parser.parse_args(argv)
    config = RegistrationConfig(fit_focal=FOCAL_CHOICES[args.focal])
    if args.static_fraction is not None:
        config = dataclasses.replace(config, static_fraction=args.static_fraction if args.static_fraction > 0 else None)
    if not SHARED.exists():
        print(f"shared data not found at {SHARED}", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    header = (
        f"{'episode':22s} {'camera':16s} {'IoU before':>10s} {'IoU after':>9s} {'obs before':>10s} {'obs after':>9s} "
        f"{'reproj before':>13s} "
        f"{'reproj after':>12s} {'dt':>5s} {'conf':>5s} {'target':>6s} {'time s':>7s}"
    )
    print(header)
    for dataset, source, index, camera in runs(args.only, args.episodes):
        if args.cameras and camera not in args.cameras:
            continue
        episode = source.load(index)
        name = f"{dataset}_{episode.episode_id.split('/')[-1]}_{camera}"
        start = time.time()
        try:
            result = register(episode, camera, config=config)
        except CalibrationError as exc:
            print(f"{episode.episode_id:22s} {camera:16s} failed: {exc}")
            rows.append({"episode": episode.episode_id, "camera": camera, "error": str(exc)})
            continue
        seconds = time.time() - start
        frames = episode.cameras[camera]
        wanted = set(result.frames[0].tolist())
        video = np.stack([f for i, f in enumerate(frames) if i in wanted])
        sheet = tile(overlay_frames(result, video), label=f"{episode.episode_id} {camera}")
        cv2.imwrite(str(args.out / f"{name}.png"), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
        result.calibration.save(args.out / f"{name}.camera.json")
        min_iou, max_px = TARGETS[dataset]
        met = result.silhouette_iou >= min_iou and result.reprojection_px_median <= max_px
        row = {
            "episode": episode.episode_id,
            "camera": camera,
            "iou_before": round(result.initial_iou, 3),
            "iou_after": round(result.silhouette_iou, 3),
            "iou_observable_before": result.calibration.extra["initial_silhouette_iou_observable"],
            "iou_observable_after": result.calibration.extra["silhouette_iou_observable"],
            "reprojection_before_px": round(result.initial_reprojection_px_median, 1),
            "reprojection_after_px": round(result.reprojection_px_median, 1),
            "time_offset_frames": result.calibration.extra["time_offset_frames"],
            "confident": result.confident,
            "target_met": bool(met),
            "seconds": round(seconds, 1),
            "frames": len(result.frames[0]),
            "resolution": f"{frames.width}x{frames.height}",
        }
        rows.append(row)
        print(
            f"{row['episode']:22s} {camera:16s} {row['iou_before']:10.3f} {row['iou_after']:9.3f} "
            f"{row['iou_observable_before']:10.3f} {row['iou_observable_after']:9.3f} "
            f"{row['reprojection_before_px']:13.1f} {row['reprojection_after_px']:12.1f} "
            f"{row['time_offset_frames']:+5.2f} {result.confident!s:>5s} {'met' if met else 'NOT':>6s} {seconds:7.1f}",
            flush=True,
        )
    (args.out / "registration.json").write_text(json.dumps(rows, indent=2))
    print(f"overlays and camera files in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
