"""Closed-loop fidelity: the whole pipeline scored against a ground truth that exists (prints figures).

"Real" episodes are rendered in a lab-looking MuJoCo scene (:mod:`rebot_lerobot.labscene`: textured
table, walls, distractors, a shadow-casting light; cameras the pipeline is not told) and written as a
LeRobot dataset without calibration. Then the pipeline runs as a user runs it, in subprocesses:

* WidowX (640x480, one camera): ``python -m rebot_lerobot.push --source REAL --objects ... --out SYN``
  (``--calibration auto``: each scene registered jointly, starting from SimplerEnv's camera, which the
  true camera is 2-3 cm, 1.5-2.5 degrees and 1-3 % focal away from);
* Panda + Robotiq (320x192, two cameras): the Panda has no preset camera (a global search), so, as the
  README advises, each scene's cameras are registered with ``python -m rebot_lerobot.calibrate REAL
  --episode i --episode j --shared-scene --camera C --init initial.json`` from a ``camera.json`` 2-3 cm
  and 1.5-2.5 degrees off, and ``push --calibration DIR`` composites with them.

The ground truth of each synthetic episode is the same scene and robot motion with the new object, placed
where the variant put it (the pipeline's own seeded +-5 mm / +-15 degree jitter), rendered like the
"real" video. Per episode and camera:

* ``whole``: PSNR (pooled over the video) and SSIM of synthetic vs ground truth over the whole frame;
  ``region``: over the ground truth's robot + object pixels; ``bg``: over the rest;
* ``bg_inpaint``: PSNR of the pipeline's inpainted background (its cache) vs the true robot-free,
  object-free render, whole frame, over the pixels it removed (``bg_removed``), and over the pixels the
  video ever shows (``bg_shown``: not where the real robot stands in every frame, e.g. under a base that never
  moves, which no method can know and the composite covers with the sim robot);
* registration: camera position (cm), rotation (degrees), focal (%), time offset (frames; truth 0);
* which stage costs what: ``oracle``, the pipeline's own replay + composite (``synth.variant``) with the
  TRUE camera over the TRUE background (registration and background removal perfect), scored like the
  synthetic video (with the light push fitted); and ``no_cast_shadow``, the ground truth's background
  region against the true background (what the robot's and object's cast shadows cost when none is drawn);
* light: the angle between the light push fitted (``synth.lighting``) and the true key light, seen from
  the workspace centre (degrees; NaN where no light was fitted), and the fraction of the darkening it explains;
* replay: the object's pose in the gripper (``tcp`` frame) over the carry (grasp to release), pipeline
  replay vs ground truth: position (mm) and rotation (degrees), median over the frames; ``table``: how far
  the table the variant's objects stood on (``calibrate.table`` from the video, else the fingertip rule) is
  from the lab's (mm).

Last line: one JSON object with the medians over episode cameras and the per-episode rows.

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python benchmarks/fidelity.py [--robots widowx panda] [--scenes 2] [--episodes 2]
            [--seed 0] [--out outputs/fidelity] [--strips docs]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # sibling helpers, run as a script or with -m
from commands import run_command
from image_metrics import psnr, psnr_from, squared_error, ssim

from rebot_lerobot.background.episode import episode_stage
from rebot_lerobot.calibrate.light import LightEstimate
from rebot_lerobot.camera import CameraCalibration, pose_error
from rebot_lerobot.cli import quiet_libraries
from rebot_lerobot.labscene import (
    ROBOTS,
    LabLayout,
    lab_episode,
    object_in_tcp,
    render_lab_episode,
    write_lab_dataset,
)
from rebot_lerobot.replay.controller import rotation_error_rad
from rebot_lerobot.replay.env import ReplayEnv, ReplayPlan, plan_replay
from rebot_lerobot.sinks.lerobot import read_provenance
from rebot_lerobot.sources.lerobot import LeRobotSource
from rebot_lerobot.synth.lighting import recorded_shadow_tag
from rebot_lerobot.synth.variant import Variant, synthesize_variant


@dataclass(frozen=True)
class CompositeOptions:
    """What ``synthesize_variant`` reads of a run: push's defaults."""

    tracking: str = "state"
    shadow_strength: float = 0.25
    appearance_match: bool = False
    layer_mesh_faces: int = 2000


NEW_OBJECTS = {"widowx": "green_cube,cylinder:0.018x0.05:yellow", "panda": "cube:0.05:green,cylinder:0.025x0.08:blue"}
"""The objects the synthetic episodes carry in place of the original (a red cube), cycled over episodes."""
TARGETS = {"whole_psnr_db": 30.0, "whole_ssim": 0.9, "region_psnr_db": 24.0, "background_psnr_db": 32.0,
           "camera_position_error_cm": 1.0, "camera_rotation_error_deg": 1.0}  # fmt: skip
"""The issue's targets (>= for image figures, <= for camera errors)."""
LAB_TABLE_TOP_M = 0.0
"""Where the lab scene's table top is (``labscene``: the robot base's height)."""


def synthesize(
    robot: str, real: Path, synth: Path, truth: Path, layouts: list[LabLayout], workers: int, accept_by_hand: bool
) -> None:
    """Run the pipeline on ``real`` as a user would (see the module docstring).

    ``accept_by_hand``: a Panda camera whose registration is not confident is passed to push all the same
    (marked ``accepted_by_hand``); otherwise push rejects its episodes ("uncalibrated camera").
    """
    python = sys.executable
    push = [python, "-m", "rebot_lerobot.push", "--source", str(real), "--objects", NEW_OBJECTS[robot],
            "--per-episode", "1", "--out", str(synth), "--overwrite", "--no-progress",
            "--workers", str(workers)]  # fmt: skip
    if robot == "panda":
        calibration = synth.parent / "calibration"
        layout_truth = json.loads((truth / "layouts.json").read_text())
        for layout in layouts:
            indices = [e["episode_index"] for e in layout_truth["episodes"] if e["scene"] == layout.scene]
            for camera in layout.cameras:
                out = synth.parent / "registration" / f"scene_{layout.scene}" / camera
                command = [python, "-m", "rebot_lerobot.calibrate", str(real), *[f"--episode={i}" for i in indices],
                           "--shared-scene", "--camera", camera, "--out", str(out), "--quiet",
                           "--init", str(truth / "initial" / f"scene_{layout.scene}" / f"{camera}.json")]  # fmt: skip
                out.mkdir(parents=True, exist_ok=True)
                code = run_command(command, out / "log.txt")
                fitted = json.loads((out / "camera.json").read_text())
                if code == 2 and accept_by_hand:
                    # push refuses a camera.json marked not confident; the image figures are then scored with
                    # it accepted by hand (as a user who judged its overlay would), and the rows say so.
                    fitted["confident"], fitted["accepted_by_hand"] = True, True
                    print(f"  {camera} of scene {layout.scene}: not confident; accepted by hand to score the images")
                for index in indices:  # push reads DIR/<episode id with / as _>/<camera>/camera.json
                    target = calibration / f"{real.name}_episode_{index}" / camera
                    target.mkdir(parents=True, exist_ok=True)
                    (target / "camera.json").write_text(json.dumps(fitted, indent=2))
        push += ["--calibration", str(calibration)]
    run_command(push, synth.parent / "push_log.txt")


def pipeline_object_in_tcp(episode: object, obj: str, seed: int, plan: ReplayPlan) -> np.ndarray:
    """``(T, 4, 4)`` the object in the gripper in a variant's replay, built as ``synth.variant`` builds it."""
    env = ReplayEnv(episode, object=obj, tracking="state", obs_mode="state", randomize_object=True,
                    plan=plan)  # type: ignore[arg-type]  # fmt: skip
    poses: list[np.ndarray] = []
    env.replay(seed=seed, frame_callback=lambda t, obs: poses.append(object_in_tcp(env.scene)))
    env.close()
    return np.stack(poses)


def score_episode(
    robot: str, record: dict, frames: dict[str, np.ndarray], layout: LabLayout, truth_index: int,
    real_episode: object, cache_root: Path,
) -> tuple[list[dict], dict[str, np.ndarray]]:  # fmt: skip
    """Rows (one per camera) of figures for one synthetic episode, and its ground-truth frames."""
    extra = record["source_extra"]
    obj, seed = str(extra["object"]), int(extra["seed"])
    gt = render_lab_episode(layout, lab_episode(layout, truth_index), obj, jitter_seed=seed)
    # the replay plan the variant had: its table from the video where push found one (calibrate.table)
    plan = plan_replay(real_episode, extra.get("table_height_m"))  # type: ignore[arg-type]
    replayed = pipeline_object_in_tcp(real_episode, obj, seed, plan)
    carry = slice(gt.t_grasp, gt.t_release)
    relative = [np.linalg.inv(a) @ b for a, b in zip(gt.object_in_tcp[carry], replayed[carry], strict=True)]
    carry_mm = float(np.median([np.linalg.norm(r[:3, 3]) for r in relative]) * 1000)
    carry_deg = float(np.degrees(np.median([rotation_error_rad(r[:3, :3], np.eye(3)) for r in relative])))
    oracle_episode = dataclasses.replace(real_episode, calibration={})  # type: ignore[type-var]
    true_backgrounds = {c: np.broadcast_to(b, gt.frames[c].shape).copy() for c, b in gt.background.items()}
    light = LightEstimate.from_json(extra["light"]) if extra.get("light") else None
    oracle, _, _ = synthesize_variant(oracle_episode, Variant(0, obj, None, seed), layout.cameras, true_backgrounds,
                                      true_backgrounds, CompositeOptions(), plan=plan, light=light)  # fmt: skip
    light_error_deg = float("nan")
    if light is not None and light.position_m is not None:
        found_direction = np.subtract(light.position_m, light.target_m)
        true_direction = np.subtract(layout.key_light_m, light.target_m)
        cosine = found_direction @ true_direction / np.linalg.norm(found_direction) / np.linalg.norm(true_direction)
        light_error_deg = float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))
    stage = episode_stage(cache_root / "backgrounds")
    rows = []
    for camera, synthetic in frames.items():
        truth_frames = gt.frames[camera]
        region = gt.robot_masks[camera] | gt.object_masks[camera]
        found = CameraCalibration.from_json(record["calibration"][camera])
        position_m, rotation_deg, focal = pose_error(found, layout.cameras[camera])
        # the background the variant was composited over: with the real robot's cast shadow removed too
        # where a light was fitted (pipeline.process_episode)
        tag = recorded_shadow_tag(extra.get("light"), camera)
        cached = stage.cache.read(stage.key(record["source_extra"]["source_episode_id"], camera, tag))  # type: ignore[union-attr]
        true_bg = np.broadcast_to(gt.background[camera], cached.background.shape)
        ideal = None if oracle is None else oracle_frames(oracle, camera)
        rows.append({
            "robot": robot, "episode": int(record["episode_index"]), "scene": layout.scene, "camera": camera,
            "object": obj, "frames": len(synthetic),
            "whole_psnr_db": psnr(synthetic, truth_frames), "whole_ssim": ssim(synthetic, truth_frames),
            "region_psnr_db": psnr(synthetic, truth_frames, region),
            "region_ssim": ssim(synthetic, truth_frames, region),
            "bg_psnr_db": psnr(synthetic, truth_frames, ~region), "bg_ssim": ssim(synthetic, truth_frames, ~region),
            "background_psnr_db": psnr(cached.background, true_bg),
            "background_removed_psnr_db": psnr(cached.background, true_bg, cached.masks),
            "background_shown_psnr_db": psnr(cached.background, true_bg, np.broadcast_to(
                ~gt.robot_masks[camera].all(axis=0), cached.background.shape[:3])),
            "real_vs_background_psnr_db": psnr_from(*squared_error(
                np.stack(list(real_episode.cameras[camera])), true_bg, ~cached.masks)),  # type: ignore[attr-defined]
            "camera_position_error_cm": position_m * 100, "camera_rotation_error_deg": rotation_deg,
            "focal_error_pct": abs(focal) * 100,
            "time_offset_frames": abs(float(found.extra.get("time_offset_frames", 0.0) or 0.0)),
            "silhouette_iou": float(found.extra.get("silhouette_iou", float("nan")) or float("nan")),
            "confident": not found.extra.get("accepted_by_hand", False),
            "carry_position_error_mm": carry_mm, "carry_rotation_error_deg": carry_deg,
            "oracle_whole_psnr_db": psnr(ideal, truth_frames) if ideal is not None else float("nan"),
            "oracle_region_psnr_db": psnr(ideal, truth_frames, region) if ideal is not None else float("nan"),
            "oracle_bg_psnr_db": psnr(ideal, truth_frames, ~region) if ideal is not None else float("nan"),
            "no_cast_shadow_psnr_db": psnr(true_bg[: len(truth_frames)], truth_frames, ~region),
            "light_error_deg": light_error_deg,
            "light_explained": light.explained if light is not None else float("nan"),
            "table_error_mm": abs(plan.table_height_m - LAB_TABLE_TOP_M) * 1000,
        })  # fmt: skip
    return rows, gt.frames


def oracle_frames(episode: object, camera: str) -> np.ndarray:
    """``(T, H, W, 3)`` frames of one camera of an in-memory synthetic episode."""
    return np.stack(list(episode.cameras[camera]))  # type: ignore[attr-defined]


def strip(synthetic: np.ndarray, truth: np.ndarray, count: int = 3, tile_width: int = 224) -> np.ndarray:
    """RGB image: one row per evenly spaced frame, synthetic | ground truth | absolute difference."""
    T, H, W = synthetic.shape[:3]
    size = (tile_width, round(H * tile_width / W))
    rows = []
    for t in np.linspace(0, T - 1, count + 2).round().astype(int)[1:-1]:
        diff = np.abs(synthetic[t].astype(np.int16) - truth[t].astype(np.int16)).astype(np.uint8)
        tiles = [cv2.resize(x, size, interpolation=cv2.INTER_AREA) for x in (synthetic[t], truth[t], diff)]
        row = np.concatenate(tiles, axis=1)
        cv2.putText(row, f"t={t}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1, cv2.LINE_AA)
        rows.append(row)
    return np.concatenate(rows, axis=0)


KEYS = ("whole_psnr_db", "whole_ssim", "region_psnr_db", "region_ssim", "bg_psnr_db", "bg_ssim",
        "background_psnr_db", "background_removed_psnr_db", "background_shown_psnr_db", "real_vs_background_psnr_db",
        "camera_position_error_cm", "camera_rotation_error_deg", "focal_error_pct", "time_offset_frames",
        "silhouette_iou", "carry_position_error_mm", "carry_rotation_error_deg", "oracle_whole_psnr_db",
        "oracle_region_psnr_db", "oracle_bg_psnr_db", "no_cast_shadow_psnr_db", "light_error_deg",
        "light_explained", "table_error_mm")  # fmt: skip
SHORT = ("whole dB", "SSIM", "region dB", "reg SSIM", "bg dB", "bg SSIM", "inpaint dB", "removed dB",
         "shown dB", "real-bg dB", "cam cm", "cam deg", "focal %", "dt fr", "IoU", "carry mm", "carry deg", "orc whole",
         "orc region", "orc bg", "noshadow", "light deg", "light expl", "table mm")  # fmt: skip


def print_table(rows: list[dict]) -> None:
    """Per-episode rows and the medians, on stdout."""
    header = f"{'robot':7s} {'ep':>2s} {'sc':>2s} {'camera':16s} " + " ".join(f"{s:>10s}" for s in SHORT)
    print(header)
    for row in rows:
        values = " ".join(f"{row[k]:10.3f}" for k in KEYS)
        mark = "" if row["confident"] else "  (registration not confident: camera accepted by hand)"
        print(f"{row['robot']:7s} {row['episode']:2d} {row['scene']:2d} {row['camera']:16s} {values}{mark}")
    for robot in [*sorted({r["robot"] for r in rows}), "all"]:
        chosen = [r for r in rows if robot in ("all", r["robot"])]
        values = " ".join(f"{np.nanmedian([r[k] for r in chosen]):10.3f}" for k in KEYS)
        print(f"{'median':7s} {'':2s} {'':2s} {robot:16s} {values}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", nargs="+", choices=tuple(ROBOTS), default=["widowx", "panda"])
    parser.add_argument("--scenes", type=int, default=2, help="scenes per robot")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per scene")
    parser.add_argument("--seed", type=int, default=0, help="changes the scenes and motions")
    parser.add_argument("--workers", type=int, default=1, help="push --workers")
    parser.add_argument("--out", type=Path, default=Path("outputs/fidelity"))
    parser.add_argument(
        "--strict",
        action="store_true",
        help="never accept a camera whose registration is not confident (push then rejects it)",
    )
    parser.add_argument("--strips", type=Path, default=None, help="write fidelity_<robot>.png strips here (docs)")
    args = parser.parse_args(argv)
    quiet_libraries()  # the push subprocesses inherit it
    started = time.perf_counter()
    rows: list[dict] = []
    for robot in args.robots:
        root = args.out / robot
        real, synth = root / "real", root / "synth"
        truth = Path(str(real) + ".truth")
        for stale in (root / "calibration", root / "registration", Path(str(synth) + ".rebot-cache")):
            shutil.rmtree(stale, ignore_errors=True)  # every run cold: nothing from another seed is reused
        t0 = time.perf_counter()
        _, layouts = write_lab_dataset(real, robot, args.scenes, args.episodes, args.seed, overwrite=True)
        print(f"{robot}: {args.scenes * args.episodes} real episodes rendered in {time.perf_counter() - t0:.0f} s")
        synthesize(robot, real, synth, truth, layouts, args.workers, not args.strict)
        if not (synth / "meta" / "info.json").is_file():
            print(f"{robot}: push wrote no dataset (see {root / 'push_log.txt'})")
            continue
        episodes = json.loads((truth / "layouts.json").read_text())["episodes"]
        source, output = LeRobotSource(str(real)), LeRobotSource(str(synth))
        robot_rows = []
        for record in read_provenance(synth):
            index = int(record["source_episode_index"])
            entry = episodes[index]
            synthetic = output.load(int(record["episode_index"]))
            frames = {name: np.stack(list(f)) for name, f in synthetic.cameras.items()}
            cache = Path(str(synth) + ".rebot-cache")
            episode_rows, truth_frames = score_episode(
                robot, record, frames, layouts[entry["scene"]], entry["index"], source.load(index), cache
            )
            for row in episode_rows:
                row["strip"] = (frames[row["camera"]], truth_frames[row["camera"]])
            robot_rows += episode_rows
        if args.strips is not None and robot_rows:
            median = np.median([r["whole_psnr_db"] for r in robot_rows])
            chosen = min(robot_rows, key=lambda r: abs(r["whole_psnr_db"] - median))
            args.strips.mkdir(parents=True, exist_ok=True)
            image = strip(*chosen["strip"])
            path = args.strips / f"fidelity_{robot}.png"
            cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
            print(f"strip: {path} (episode {chosen['episode']} {chosen['camera']}, the median whole-frame PSNR)")
        for row in robot_rows:
            row.pop("strip")
        rows += robot_rows
    if not rows:
        print("error: no synthetic episode to score", file=sys.stderr)
        return 1
    print()
    print_table(rows)
    medians = {k: float(np.nanmedian([r[k] for r in rows])) for k in KEYS}
    met = {k: (medians[k] <= v if k.startswith("camera") else medians[k] >= v) for k, v in TARGETS.items()}
    print("\ntargets (median over episode cameras): " + ", ".join(
        f"{k} {medians[k]:.3f} {'met' if ok else 'MISSED'} ({'<=' if k.startswith('camera') else '>='} {TARGETS[k]})"
        for k, ok in met.items()))  # fmt: skip
    summary = {**{k: round(v, 4) for k, v in medians.items()}, "targets_met": met, "episode_cameras": len(rows),
               "episodes": len({(r["robot"], r["episode"]) for r in rows}), "seed": args.seed,
               "seconds": round(time.perf_counter() - started, 1),
               "rows": [{k: round(v, 4) if isinstance(v, float) else v for k, v in r.items()}
                        for r in rows]}  # fmt: skip
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
