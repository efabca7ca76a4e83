"""``python -m rebot_lerobot.calibrate DATASET --episode N [--camera KEY] [--init auto|preset|search|NAME] --out DIR``.

Registers the twin to one camera of one episode (or, with several ``--episode`` values and
``--shared-scene``, of episodes that share a scene; or, with ``--evaluate camera.json``, only scores
that camera on the episodes, as the pipeline checks a scene's camera), writes ``camera.json`` and ``overlay.png`` (the
twin's silhouette outline in green on a few real frames, the real robot region's outline in yellow,
the tracked gripper tip as a red dot and the fitted tip point as a cyan cross), optionally
``overlay.mp4``, and prints the quality figures. Exit code 0 when the fit is confident, 2 when it is not,
1 on errors.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.calibrate.config import FOCAL_CHOICES, RegistrationConfig
from rebot_lerobot.calibrate.fit import default_static_camera, evaluate, register
from rebot_lerobot.calibrate.overlay import draw_overlay, overlay_frames, tile
from rebot_lerobot.calibrate.quality import twin_masks_for
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode
from rebot_lerobot.errors import RebotError
from rebot_lerobot.video import write_mp4


def initial_camera(episode: Episode, camera: str | None, init: str) -> str | CameraCalibration:
    """What ``--init`` means for ``episode``: ``"auto"`` is the episode's own calibration of ``camera``
    (the first non-wrist camera when None) when it has one, else ``"preset"``; anything else as given."""
    if init != "auto":
        return init
    name = camera or default_static_camera(episode)
    given = episode.calibration.get(name) if name is not None else None
    return given if given is not None else "preset"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m rebot_lerobot.calibrate", description=__doc__.split("\n\n")[1])
    parser.add_argument("dataset", help="dataset path or Hub repo id (anything open_source reads)")
    parser.add_argument("--episode", type=int, action="append", required=True, help="episode index (repeatable)")
    parser.add_argument("--camera", default=None, help="camera key (default: the first non-wrist camera)")
    parser.add_argument(
        "--init",
        default="auto",
        help="auto (the dataset's own calibration of the camera, e.g. DROID's extrinsics, else preset), "
        "preset (the robot's default: SimplerEnv's camera for Bridge, a global search for DROID), search, "
        "a preset name or a camera.json",
    )
    parser.add_argument(
        "--focal",
        choices=tuple(FOCAL_CHOICES),
        default="auto",
        help="fit or hold the initial camera's focal length; auto holds it where the intrinsics are known "
        "(DROID's ZED 2) and fits it elsewhere (RegistrationConfig.fit_focal)",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--preset", choices=("bridge", "droid"), default=None, help="for RLDS and sample folders")
    parser.add_argument("--shared-scene", action="store_true", help="the episodes share one camera: fit jointly")
    parser.add_argument(
        "--evaluate",
        type=Path,
        default=None,
        metavar="CAMERA_JSON",
        help="fit nothing: score this camera.json on the episodes (scaled to their frames) with the same figures",
    )
    parser.add_argument("--cache", type=Path, default=None, help="cache folder (default: none)")
    parser.add_argument("--mp4", action="store_true", help="also write overlay.mp4 of every frame")
    parser.add_argument("--quiet", action="store_true", help="no progress messages")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from rebot_lerobot.sources.auto import open_source

    try:
        source = open_source(args.dataset, preset=args.preset)
        episodes = [source.load(i) for i in args.episode]
        if len(episodes) > 1 and not args.shared_scene:
            print("several --episode values need --shared-scene (one camera for all)", file=sys.stderr)
            return 1
        config = RegistrationConfig(fit_focal=FOCAL_CHOICES[args.focal])
        if args.evaluate is not None:
            given = CameraCalibration.load(args.evaluate)
            key = args.camera or default_static_camera(episodes[0])
            frames = episodes[0].cameras.get(key) if key is not None else None
            if frames is not None and (given.width, given.height) != (frames.width, frames.height):
                given = given.scaled(frames.width, frames.height)
            result = evaluate(episodes, given, key, config, args.cache, log=not args.quiet)
        else:
            init = initial_camera(episodes[0], args.camera, args.init)
            result = register(episodes, args.camera, init, config, args.cache, log=not args.quiet)
        args.out.mkdir(parents=True, exist_ok=True)
        result.calibration.save(args.out / "camera.json")
        camera = str(result.calibration.extra.get("camera") or args.camera)
        sheets = []
        for k, episode in enumerate(episodes):
            frames = episode.cameras[camera]
            if result.twin_masks:
                index, masks = result.frames[k], None
            else:  # answered from the cache: render the twin again (no region or gripper evidence)
                index, masks = twin_masks_for(episode, result.calibration)
            wanted = set(index.tolist())
            video = np.stack([f for i, f in enumerate(frames) if i in wanted])
            if masks is None:
                overlays = overlay_frames(result, video, k)
            else:
                overlays = np.stack([draw_overlay(f, m) for f, m in zip(video, masks, strict=True)])
            sheets.append(tile(overlays, label=episode.episode_id))
            if args.mp4:
                name = f"overlay_{k}.mp4" if len(episodes) > 1 else "overlay.mp4"
                write_mp4(args.out / name, overlays, episode.fps)
        sheet = np.vstack(sheets) if len({s.shape[1] for s in sheets}) == 1 else sheets[0]
        cv2.imwrite(str(args.out / "overlay.png"), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    except RebotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps({**result.summary(), "per_episode": result.per_episode}, indent=2, default=float))
    if not result.confident:
        print("registration NOT confident: " + "; ".join(result.reasons), file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
