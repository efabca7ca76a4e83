"""Joint registration over episodes of one scene against each episode alone (prints figures).

The project's own sample episodes (:mod:`rebot_lerobot.sample`: scripted WidowX pick-and-place over a
textured table, 320x240, all filmed by SimplerEnv's Bridge camera, so one scene with a known camera)
are registered from a camera 3 cm and 2 degrees off with a 4% longer focal length: every episode
alone, then the first ``--joint`` episodes together, as ``push --scenes`` does for a scene. Printed:
camera position and rotation error against the true camera, focal error, IoU, reprojection, seconds.
No ``../shared`` data is needed (only the robot model: ``MENAGERIE_ROOT``).

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python benchmarks/registration_scenes.py [--episodes 4] [--joint 2 4]

The sample's twin-rendered robot is not the real WidowX's black, so the robot appearance gate is off
(``RegionConfig(use_appearance=False)``); the evidence is otherwise what real episodes get.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from rebot_lerobot.calibrate import CameraModel, RegionConfig, RegistrationConfig, register
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.sample import SAMPLE_IMAGE_SIZE, sample_episode
from rebot_lerobot.twin.camera import camera_preset

OFFSET = np.array([0.02, -0.025, 0.012, 0.018, -0.02, 0.008, np.log(1.04), 0.0])
"""Initial camera as a perturbation of the truth: rotation vector (rad), camera centre shift (m), log focal
factor, log aspect: 2.0 degrees, 2.8 cm, +4%."""


def errors(found: CameraCalibration, truth: CameraCalibration) -> tuple[float, float, float]:
    """Position error (m), rotation error (degrees) and focal error (fraction) of ``found``."""
    position = float(np.linalg.norm(found.T_world_from_camera[:3, 3] - truth.T_world_from_camera[:3, 3]))
    delta = found.T_world_from_camera[:3, :3].T @ truth.T_world_from_camera[:3, :3]
    angle = float(np.degrees(np.arccos(np.clip((np.trace(delta) - 1) / 2, -1, 1))))
    return position, angle, float(found.K[0, 0] / truth.K[0, 0] - 1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=4, help="sample episodes to render")
    parser.add_argument("--joint", type=int, nargs="*", default=[2, 4], help="episodes per joint fit")
    args = parser.parse_args(argv)
    truth = camera_preset("simplerenv_bridge").scaled(*SAMPLE_IMAGE_SIZE)
    initial = CameraModel(truth).calibration(OFFSET)
    config = RegistrationConfig(region=RegionConfig(use_appearance=False))
    started = time.perf_counter()
    episodes = [dataclasses.replace(sample_episode(i), calibration={}) for i in range(args.episodes)]
    print(f"rendered {len(episodes)} sample episodes in {time.perf_counter() - started:.1f} s")
    position, angle, focal = errors(initial, truth)
    print(f"initial camera: {100 * position:.2f} cm, {angle:.2f} deg, focal {100 * focal:+.1f}%")
    print(f"{'fit':16s} {'position cm':>11s} {'rotation deg':>12s} {'focal %':>8s} {'IoU':>6s} {'reproj px':>9s} "
          f"{'dt':>5s} {'s':>6s}")  # fmt: skip
    groups = [[e] for e in episodes] + [episodes[:n] for n in args.joint if 1 < n <= len(episodes)]
    for group in groups:
        result = register(group, "image_0", initial, config=config)
        position, angle, focal = errors(result.calibration, truth)
        name = group[0].episode_id.split("/")[-1] if len(group) == 1 else f"joint x{len(group)}"
        print(
            f"{name:16s} {100 * position:11.2f} {angle:12.2f} {100 * focal:+8.1f} {result.silhouette_iou:6.3f} "
            f"{result.reprojection_px_median:9.2f} {result.calibration.extra['time_offset_frames']:+5.2f} "
            f"{result.seconds:6.1f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
