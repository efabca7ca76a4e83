"""How far off may the starting camera be? Registration's convergence basin, measured against the truth.

**Synthetic part.** Scenes whose camera is known: a scripted WidowX pick-and-place
(``rebot_lerobot.replay.scripted``, pick and place drawn per scene) posed by the twin and rendered by
MuJoCo from a camera placed around the workspace (scene 0: SimplerEnv's Bridge camera; the others: eye
0.45-0.85 m from the workspace centre, 25-60 degrees up, within 75 degrees of the Bridge view's azimuth,
vertical field of view 38-55 degrees), composited over a real robot-free photo (the SimplerEnv
backgrounds in ``../shared/data/simplerenv/backgrounds`` when present, else a procedural table) with
sensor noise. Each scene is registered from its true camera moved by exactly d cm and turned by exactly
a degrees (random directions, :func:`rebot_lerobot.camera.perturbed_camera`) for the levels
5/5, 10/10, 20/20, 40/40; success = within 1 cm and 1 degree of the truth and ``confident``.

**Shared Bridge part** (``--bridge``, needs ``../shared``): every shared Bridge episode registered from
SimplerEnv's preset and from the preset moved 10 cm and turned 10 degrees (given as a ``camera.json``,
as a user would pass ``--init``): IoU and reprojection of both. Target: within 0.02 IoU of the result
from the preset, and confident.

Prints a table per part and, last, one line of JSON with every figure.

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python benchmarks/registration_basin.py [--scenes 3] [--trials 2] [--levels 5:5 10:10 20:20 40:40]
            [--focal-error 0.0] [--size 320x240] [--seed 0] [--bridge] [--overlay /tmp/basin]

Targets (issue 14): >= 90% success up to 20 cm / 20 degrees, >= 50% at 40 cm / 40 degrees.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.calibrate import CalibrationError, RegistrationConfig, register, render_robot
from rebot_lerobot.calibrate.config import FOCAL_CHOICES
from rebot_lerobot.calibrate.overlay import overlay_frames, tile
from rebot_lerobot.camera import CameraCalibration, perturbed_camera, pose_error
from rebot_lerobot.episode import Episode
from rebot_lerobot.frames import ArrayFrames
from rebot_lerobot.replay.controller import track_states
from rebot_lerobot.replay.scripted import scripted_pick_place
from rebot_lerobot.twin.camera import camera_preset, look_at_camera
from rebot_lerobot.twin.scene import Scene, SceneConfig

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
BACKGROUNDS = SHARED / "data" / "simplerenv" / "backgrounds"
WORKSPACE_CENTRE_M = np.array([0.3, 0.0, 0.05])
SUCCESS_POSITION_M, SUCCESS_ROTATION_DEG = 0.01, 1.0


@dataclasses.dataclass
class BasinScene:
    """A synthetic episode and the camera that filmed it."""

    name: str
    episode: Episode
    truth: CameraCalibration


def _procedural_background(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A table-like image: a smooth colour field with a few darker and lighter blocks (distractors)."""
    coarse = rng.integers(90, 200, size=(max(2, height // 40), max(2, width // 40), 3)).astype(np.uint8)
    image = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    for _ in range(5):
        x, y = int(rng.integers(0, width - 20)), int(rng.integers(height // 3, height - 20))
        w, h = int(rng.integers(10, width // 6)), int(rng.integers(10, height // 6))
        colour = tuple(int(c) for c in rng.integers(40, 240, size=3))
        cv2.rectangle(image, (x, y), (x + w, y + h), colour, -1)
    return image


def _backgrounds(rng: np.random.Generator, width: int, height: int, count: int) -> list[np.ndarray]:
    photos = sorted(BACKGROUNDS.glob("*.png")) if BACKGROUNDS.is_dir() else []
    out = []
    for i in range(count):
        if photos:
            image = cv2.cvtColor(cv2.imread(str(photos[i % len(photos)])), cv2.COLOR_BGR2RGB)
            out.append(cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA))
        else:
            out.append(_procedural_background(rng, width, height))
    return out


def _camera(index: int, rng: np.random.Generator, width: int, height: int) -> CameraCalibration:
    """Scene 0: the Bridge preset; others drawn around the workspace (see the module docstring)."""
    preset = camera_preset("simplerenv_bridge").scaled(width, height)
    if index == 0:
        return preset
    offset = preset.T_world_from_camera[:3, 3] - WORKSPACE_CENTRE_M
    azimuth0 = np.arctan2(offset[1], offset[0])
    distance = rng.uniform(0.45, 0.85)
    azimuth = azimuth0 + np.radians(rng.uniform(-75, 75))
    elevation = np.radians(rng.uniform(25, 60))
    eye = WORKSPACE_CENTRE_M + distance * np.array(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
    )
    target = WORKSPACE_CENTRE_M + rng.uniform(-0.05, 0.05, size=3)
    return look_at_camera(eye, target, width, height, rng.uniform(38, 55))


def make_scenes(count: int, seed: int, width: int, height: int) -> list[BasinScene]:
    """``count`` synthetic scenes (camera, background, motion), reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    backgrounds = _backgrounds(rng, width, height, count)
    twin = Scene(SceneConfig("widowx_250s", table_height_m=-10.0))
    scenes = []
    try:
        for index in range(count):
            motion = scripted_pick_place(
                pick_xy_m=(float(rng.uniform(0.26, 0.36)), float(rng.uniform(-0.06, 0.08))),
                place_xy_m=(float(rng.uniform(0.22, 0.32)), float(rng.uniform(-0.16, -0.06))),
            )
            qpos = track_states(twin, motion).qpos
            for _ in range(50):  # a camera that sees the robot in most frames
                truth = _camera(index, rng, width, height)
                masks, rgb = render_robot("widowx_250s", truth, qpos, motion.gripper.astype(float), rgb=True)
                if (masks.reshape(len(masks), -1).mean(axis=1) > 0.01).mean() >= 0.9:
                    break
            assert rgb is not None
            noise = rng.normal(0.0, 2.0, size=rgb.shape)
            video = np.where(masks[..., None], rgb, backgrounds[index][None]) + noise
            episode = dataclasses.replace(
                motion,
                episode_id=f"basin/scene_{index}",
                cameras={"image_0": ArrayFrames(np.clip(video, 0, 255).astype(np.uint8))},
                calibration={},
                warnings=[],
            )
            scenes.append(BasinScene(f"scene_{index}", episode, truth))
    finally:
        twin.close()
    return scenes


def _finite(value: float) -> float | None:
    """``value`` rounded, or None where it is NaN (no tip tracked): JSON has no NaN."""
    return round(float(value), 2) if np.isfinite(value) else None


def _level(text: str) -> tuple[float, float]:
    cm, degrees = text.split(":")
    return float(cm), float(degrees)


def synthetic_part(args: argparse.Namespace, config: RegistrationConfig) -> dict[str, object]:
    width, height = (int(v) for v in args.size.split("x"))
    scenes = make_scenes(args.scenes, args.seed, width, height)
    rng = np.random.default_rng(args.seed + 1)
    rows: list[dict[str, object]] = []
    print(f"{'scene':9s} {'start':>10s} {'pos cm':>7s} {'rot deg':>7s} {'focal %':>7s} {'IoU':>6s} "
          f"{'reproj':>6s} {'conf':>5s} {'ok':>3s} {'s':>6s}")  # fmt: skip
    for cm, degrees in args.levels:
        for trial in range(args.trials):
            for scene in scenes:
                factor = 1.0 + args.focal_error * rng.choice([-1.0, 1.0]) if args.focal_error else 1.0
                start = perturbed_camera(scene.truth, cm / 100.0, degrees, rng, focal_factor=factor)
                started = time.time()
                try:
                    result = register(scene.episode, "image_0", init=start, config=config)
                except CalibrationError as exc:
                    print(f"{scene.name:9s} {cm:4.0f}cm/{degrees:2.0f}d failed: {exc}")
                    rows.append({"scene": scene.name, "cm": cm, "deg": degrees, "trial": trial, "error": str(exc)})
                    continue
                seconds = time.time() - started
                position_m, rotation_deg, focal = pose_error(result.calibration, scene.truth)
                ok = position_m <= SUCCESS_POSITION_M and rotation_deg <= SUCCESS_ROTATION_DEG and result.confident
                row = {
                    "scene": scene.name, "cm": cm, "deg": degrees, "trial": trial, "focal_factor": factor,
                    "position_error_cm": round(100 * position_m, 2), "rotation_error_deg": round(rotation_deg, 2),
                    "focal_error_pct": round(100 * focal, 2), "iou": round(result.silhouette_iou, 3),
                    "reprojection_px": _finite(result.reprojection_px_median), "confident": result.confident,
                    "success": bool(ok), "seconds": round(seconds, 1), "method": result.calibration.extra.get("method"),
                }  # fmt: skip
                rows.append(row)
                print(
                    f"{scene.name:9s} {cm:4.0f}cm/{degrees:2.0f}d {row['position_error_cm']:7.2f} "
                    f"{row['rotation_error_deg']:7.2f} {row['focal_error_pct']:7.2f} {row['iou']:6.3f} "
                    f"{result.reprojection_px_median:6.2f} {result.confident!s:>5s} {'yes' if ok else 'no':>3s} "
                    f"{seconds:6.1f}",
                    flush=True,
                )
                if args.overlay and (cm, degrees) == max(args.levels) and trial == 0:
                    args.overlay.mkdir(parents=True, exist_ok=True)
                    video = np.stack(list(scene.episode.cameras["image_0"]))
                    sheet = tile(
                        overlay_frames(result, video[result.frames[0]]),
                        label=f"{scene.name} from {cm:.0f}cm/{degrees:.0f}d",
                    )
                    cv2.imwrite(
                        str(args.overlay / f"{scene.name}_{cm:.0f}cm.png"), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)
                    )
    print(f"\n{'start':>10s} {'success':>8s} {'median pos cm':>13s} {'median rot deg':>14s} {'median s':>8s}")
    levels = []
    for cm, degrees in args.levels:
        level_rows = [r for r in rows if r["cm"] == cm and r["deg"] == degrees]
        done = [r for r in level_rows if "error" not in r]
        rate = sum(bool(r.get("success")) for r in level_rows) / max(1, len(level_rows))
        summary = {
            "cm": cm, "deg": degrees, "runs": len(level_rows), "success_rate": round(rate, 3),
            "median_position_error_cm": float(np.median([r["position_error_cm"] for r in done])) if done else None,
            "median_rotation_error_deg": float(np.median([r["rotation_error_deg"] for r in done])) if done else None,
            "median_seconds": float(np.median([r["seconds"] for r in done])) if done else None,
        }  # fmt: skip
        levels.append(summary)
        position, rotation, seconds = (
            float("nan") if summary[k] is None else summary[k]
            for k in ("median_position_error_cm", "median_rotation_error_deg", "median_seconds")
        )
        print(f"{cm:4.0f}cm/{degrees:2.0f}d {rate:8.0%} {position:13.2f} {rotation:14.2f} {seconds:8.1f}")
    return {"size": args.size, "scenes": args.scenes, "trials": args.trials, "focal_error": args.focal_error,
            "backgrounds": "simplerenv photos" if BACKGROUNDS.is_dir() else "procedural",
            "levels": levels, "runs": rows}  # fmt: skip


def bridge_part(args: argparse.Namespace, config: RegistrationConfig) -> dict[str, object]:
    from rebot_lerobot.sources.samples import SamplesSource

    source = SamplesSource(SHARED / "data" / "bridge_v2", "bridge")
    rng = np.random.default_rng(args.seed + 2)
    rows = []
    print(f"\n{'episode':22s} {'IoU preset':>10s} {'IoU moved':>9s} {'reproj preset':>13s} {'reproj moved':>12s} "
          f"{'conf':>5s} {'within 0.02':>11s} {'s moved':>7s}")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        for index in range(source.num_episodes()):
            episode = source.load(index)
            frames = episode.cameras["image_0"]
            preset = camera_preset("simplerenv_bridge").scaled(frames.width, frames.height)
            from_preset = register(episode, "image_0", init="preset", config=config)
            moved_path = Path(tmp) / f"moved_{index}.camera.json"
            perturbed_camera(preset, 0.10, 10.0, rng).save(moved_path)
            started = time.time()
            moved = register(episode, "image_0", init=str(moved_path), config=config)
            seconds = time.time() - started
            close = abs(moved.silhouette_iou - from_preset.silhouette_iou) <= 0.02
            row = {
                "episode": episode.episode_id, "iou_preset": round(from_preset.silhouette_iou, 3),
                "iou_moved": round(moved.silhouette_iou, 3),
                "reprojection_preset_px": round(from_preset.reprojection_px_median, 2),
                "reprojection_moved_px": round(moved.reprojection_px_median, 2),
                "confident_moved": moved.confident, "within_0_02": bool(close), "seconds_moved": round(seconds, 1),
            }  # fmt: skip
            rows.append(row)
            print(f"{row['episode']:22s} {row['iou_preset']:10.3f} {row['iou_moved']:9.3f} "
                  f"{row['reprojection_preset_px']:13.2f} {row['reprojection_moved_px']:12.2f} "
                  f"{moved.confident!s:>5s} {'yes' if close else 'no':>11s} {seconds:7.1f}", flush=True)  # fmt: skip
    return {"episodes": rows}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, default=3, help="synthetic scenes (scene 0: the Bridge camera)")
    parser.add_argument("--trials", type=int, default=2, help="random starts per scene and level")
    parser.add_argument("--levels", type=_level, nargs="+", default=[(5, 5), (10, 10), (20, 20), (40, 40)],
                        help="start perturbations as CM:DEGREES")  # fmt: skip
    parser.add_argument("--focal-error", type=float, default=0.0, help="start focal off by this fraction (+ or -)")
    parser.add_argument("--size", default="320x240", help="synthetic frame size WxH")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bridge", action="store_true", help="also the shared Bridge episodes from a moved preset")
    parser.add_argument("--no-synthetic", action="store_true", help="skip the synthetic part")
    parser.add_argument("--overlay", type=Path, default=None, help="write overlays of the farthest starts here")
    parser.add_argument("--focal", choices=sorted(FOCAL_CHOICES), default="auto",
                        help="fit the focal, hold the start's, or auto (as `calibrate --focal`)")  # fmt: skip
    args = parser.parse_args(argv)
    config = RegistrationConfig(fit_focal=FOCAL_CHOICES[args.focal])
    figures: dict[str, object] = {}
    if not args.no_synthetic:
        # The twin renders a grey robot, so the real WidowX's black appearance gate does not apply to
        # these videos (as in tests/test_calibrate.py); the Bridge part keeps it.
        synthetic_config = dataclasses.replace(config, region=dataclasses.replace(config.region, use_appearance=False))
        figures["synthetic"] = synthetic_part(args, synthetic_config)
    if args.bridge:
        if not (SHARED / "data" / "bridge_v2").is_dir():
            print(f"shared data not found at {SHARED}", file=sys.stderr)
            return 1
        figures["bridge"] = bridge_part(args, config)
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
