"""Registration on a synthetic DROID view whose camera is known (prints figures).

The recorded joints of a shared DROID episode pose the Panda twin, rendered by MuJoCo from a known
look-at camera (eye 0.35, 0.55, 0.55 m looking at 0.5, 0.0, 0.15 m; ZED 2 intrinsics at 320x192)
over a smooth random texture, and registered back with ``init="search"``, as a DROID exterior camera
without extrinsics is (``--init truth``: a local fit from the true camera). The evidence is ideal (no
clutter, no people, no white-on-white), so what this measures is the global search and the fit:
camera position and rotation error, focal length, IoU, reprojection, seconds.

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python benchmarks/registration_synthetic.py [--episode 6] [--init search|truth]
            [--focal auto|fit|hold] [--static-fraction F]

By default the ZED 2 focal length is held (search and fit), as for every DROID camera
(``calibrate.config.KNOWN_INTRINSICS_ROBOTS``); ``--focal fit`` frees it. ``--static-fraction 0`` scores
the pixels where the twin never moves too (``RegistrationConfig.static_fraction = None``). ``--init
truth`` starts a local fit from the true camera, as from a DROID episode's own extrinsics.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.calibrate import RegionConfig, RegistrationConfig, RobotSilhouette, register, render_robot
from rebot_lerobot.calibrate.config import FOCAL_CHOICES
from rebot_lerobot.camera import CameraCalibration, pose_error, zed2_intrinsics
from rebot_lerobot.frames import ArrayFrames
from rebot_lerobot.replay.controller import track_states
from rebot_lerobot.sources.samples import SamplesSource
from rebot_lerobot.twin.camera import look_at_camera
from rebot_lerobot.twin.scene import Scene, SceneConfig

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "droid"
WIDTH, HEIGHT = 320, 192
EYE_M, TARGET_M = np.array([0.35, 0.55, 0.55]), np.array([0.5, 0.0, 0.15])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episode", type=int, default=6, help="shared DROID episode whose joints are replayed")
    parser.add_argument(
        "--init",
        choices=("search", "truth"),
        default="search",
        help="search: no initial camera (a DROID camera without extrinsics); truth: a local fit from the true camera",
    )
    parser.add_argument(
        "--focal", choices=tuple(FOCAL_CHOICES), default="auto", help="RegistrationConfig.fit_focal: None/True/False"
    )
    parser.add_argument(
        "--static-fraction", type=float, default=None, help="RegistrationConfig.static_fraction; <= 0: None"
    )
    args = parser.parse_args(argv)
    if not SHARED.exists():
        print(f"shared data not found at {SHARED}", file=sys.stderr)
        return 1
    episode = SamplesSource(SHARED, "droid").load(args.episode)
    scene = Scene(SceneConfig("franka_panda_robotiq_2f85", table_height_m=-10.0))
    qpos = track_states(scene, episode).qpos
    look = look_at_camera(EYE_M, TARGET_M, WIDTH, HEIGHT, 60.0)
    truth = CameraCalibration(WIDTH, HEIGHT, zed2_intrinsics(WIDTH, HEIGHT), look.T_world_from_camera)
    masks, rgb = render_robot(
        "franka_panda_robotiq_2f85", truth, qpos, episode.gripper.astype(float), RobotSilhouette(scene), rgb=True
    )
    scene.close()
    assert rgb is not None
    rng = np.random.default_rng(3)
    coarse = rng.integers(60, 200, size=(HEIGHT // 12, WIDTH // 12, 3)).astype(np.uint8)
    background = cv2.resize(coarse, (WIDTH, HEIGHT), interpolation=cv2.INTER_CUBIC)
    video = np.where(masks[..., None], rgb, background[None]).astype(np.uint8)
    synthetic = dataclasses.replace(
        episode, cameras={"exterior_1_left": ArrayFrames(video)}, calibration={}, warnings=[]
    )
    # The twin renders a grey robot: the real Panda's appearance gate does not apply.
    config = RegistrationConfig(region=RegionConfig(use_appearance=False))
    config = dataclasses.replace(config, fit_focal=FOCAL_CHOICES[args.focal])
    if args.static_fraction is not None:
        config = dataclasses.replace(config, static_fraction=args.static_fraction if args.static_fraction > 0 else None)
    started = time.time()
    result = register(synthetic, "exterior_1_left", init=truth if args.init == "truth" else "search", config=config)
    seconds = time.time() - started
    position_error, rotation_error, _ = pose_error(result.calibration, truth)
    print(f"episode {episode.episode_id}: {episode.length} frames, robot {masks.mean():.1%} of the image")
    print(f"camera position error   {position_error:.3f} m")
    print(f"camera rotation error   {rotation_error:.2f} deg")
    print(f"focal fx                {result.calibration.K[0, 0]:.1f} px (truth {truth.K[0, 0]:.1f})")
    print(f"silhouette IoU          {result.silhouette_iou:.3f}")
    print(f"reprojection median     {result.reprojection_px_median:.2f} px")
    print(f"confident               {result.confident}")
    print(f"seconds                 {seconds:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
