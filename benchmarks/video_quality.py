"""Video quality without downloaded weights: real source videos and their synthetic versions side by side.

For every synthetic episode (``meta/rebot_episodes.jsonl`` names its source episode) and camera, the
same figures for the real source video and the synthetic one:

* ``warp``: temporal consistency, the mean absolute error (RGB levels) between frame ``t + 1`` and frame
  ``t`` warped onto it by Farneback optical flow (``cv2.calcOpticalFlowFarneback`` from ``t + 1`` to
  ``t``, on grey frames), over the pixels the flow keeps inside the image; lower is steadier;
* ``flicker``: mean absolute frame-to-frame change (RGB levels) over static background pixels, the
  pixels of the REAL video that never move (every frame within 6 levels of the real video's temporal
  median after a 5x5 blur), the same pixels in both videos (and in the background stage's lossless
  output, read from push's cache, to tell whether flicker is there before compositing and encoding);
* ``consistency``: background consistency over time, VBench's definition (the mean over frames of the
  similarity to the first and to the previous frame) with SSIM on grey frames in place of CLIP features;
* ``edge``: robot edge sharpness, the 90th percentile of the gradient magnitude (3x3 Sobel, grey levels
  per pixel) in a band of 0.5 % of the image diagonal either side of the robot's outline (the twin's mask at
  the composited camera, so the same band for both videos: the real robot and the composited one).

Target (issue 18): synthetic temporal figures (warp, flicker, consistency) within 10 % of the real
videos'. VBench is used only where its package and weights are on this machine; otherwise the line
``vbench: unavailable (...)`` says why.

By default the shared Bridge episodes are converted and synthesized first (``convert`` + ``push``, cold:
a few minutes), or given datasets are compared::

    MENAGERIE_ROOT=../shared/menagerie MUJOCO_GL=egl HF_HUB_OFFLINE=1 \\
        .venv/bin/python benchmarks/video_quality.py [--source REAL --synthetic SYN] [--out outputs/video_quality]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # sibling helpers, run as a script or with -m
from image_metrics import ssim

from rebot_lerobot.background.episode import episode_stage
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.cli import quiet_libraries
from rebot_lerobot.replay.twin_render import render_robot_twin
from rebot_lerobot.sinks.lerobot import read_provenance
from rebot_lerobot.sources.lerobot import LeRobotSource
from rebot_lerobot.synth.lighting import recorded_shadow_tag

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
STATIC_LEVELS = 6.0
"""A real pixel is static when every blurred frame stays within this many RGB levels of the temporal median."""
BAND_FRACTION = 0.005
"""Half width of the robot-outline band, as a fraction of the image diagonal."""
TEMPORAL = ("warp", "flicker", "consistency")
FIGURES = (*TEMPORAL, "edge")


def grey(video: np.ndarray) -> np.ndarray:
    """``(T, H, W)`` uint8 grey frames of ``(T, H, W, 3)`` RGB."""
    return np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in video])


def warp_error(video: np.ndarray) -> float:
    """Mean absolute error (RGB levels) of frame ``t + 1`` against frame ``t`` flow-warped onto it."""
    gray = grey(video)
    H, W = gray.shape[1:]
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    total, count = 0.0, 0
    for t in range(len(video) - 1):
        flow = cv2.calcOpticalFlowFarneback(gray[t + 1], gray[t], None, 0.5, 3, 15, 3, 5, 1.2, 0)
        map_x, map_y = xs + flow[..., 0], ys + flow[..., 1]
        warped = cv2.remap(video[t], map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        inside = (map_x >= 0) & (map_x <= W - 1) & (map_y >= 0) & (map_y <= H - 1)
        diff = np.abs(warped.astype(np.float32) - video[t + 1].astype(np.float32))[inside]
        total += float(diff.sum())
        count += diff.size
    return total / max(count, 1)


def static_pixels(real: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: pixels of the real video that never move (see :data:`STATIC_LEVELS`)."""
    blurred = np.stack([cv2.GaussianBlur(f.astype(np.float32), (5, 5), 0) for f in real])
    median = np.median(blurred, axis=0)
    return (np.abs(blurred - median).max(axis=-1) < STATIC_LEVELS).all(axis=0)


def flicker(video: np.ndarray, static: np.ndarray) -> float:
    """Mean absolute frame-to-frame change (RGB levels) over ``static`` pixels."""
    steps = np.abs(np.diff(video.astype(np.float32), axis=0))
    return float(steps[:, static].mean()) if static.any() else float("nan")


def consistency(video: np.ndarray) -> float:
    """Mean over frames ``t >= 1`` of (SSIM to frame 0 + SSIM to frame ``t - 1``) / 2, grey frames."""
    gray = grey(video)
    return float(np.mean([(ssim(gray[t], gray[0]) + ssim(gray[t], gray[t - 1])) / 2 for t in range(1, len(gray))]))


def edge_sharpness(video: np.ndarray, masks: np.ndarray) -> float:
    """90th percentile of the Sobel gradient magnitude in the band around the robot masks ``(T, H, W)``."""
    H, W = masks.shape[1:]
    radius = max(1, round(BAND_FRACTION * np.hypot(H, W)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    values = []
    for frame, mask in zip(grey(video), masks, strict=True):
        m = mask.astype(np.uint8)
        band = (cv2.dilate(m, kernel) > 0) & ~(cv2.erode(m, kernel) > 0)
        if not band.any():
            continue
        gx = cv2.Sobel(frame.astype(np.float32), cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(frame.astype(np.float32), cv2.CV_32F, 0, 1, ksize=3)
        values.append(np.hypot(gx, gy)[band] / 8.0)  # a 3x3 Sobel is 8 times the gradient in levels per pixel
    return float(np.percentile(np.concatenate(values), 90)) if values else float("nan")


def vbench_status() -> str:
    """Whether VBench can run here, and why not."""
    if importlib.util.find_spec("vbench") is None:
        return (
            "unavailable (the vbench package is not installed; its metrics need downloaded weights: CLIP, DINO, RAFT)"
        )
    weights = Path.home() / ".cache" / "vbench"
    if not weights.is_dir() or not any(weights.iterdir()):
        return f"unavailable (vbench is installed but no weights in {weights}; they are not downloaded here)"
    return f"available (weights in {weights}); not run by this benchmark yet"


def figures(real: np.ndarray, synthetic: np.ndarray, robot_masks: np.ndarray) -> dict[str, dict[str, float]]:
    """``{"real": {...}, "synthetic": {...}}`` of every figure (see the module docstring)."""
    static = static_pixels(real)
    return {
        name: {
            "warp": warp_error(video),
            "flicker": flicker(video, static),
            "consistency": consistency(video),
            "edge": edge_sharpness(video, robot_masks),
            "static_fraction": float(static.mean()),
        }
        for name, video in (("real", real), ("synthetic", synthetic))
    }


def prepare_bridge(out: Path) -> tuple[Path, Path]:
    """Convert the shared Bridge episodes and synthesize them (cold), as the README's main job does."""
    real, synthetic = out / "bridge_real", out / "bridge_synth"
    commands = [
        [sys.executable, "-m", "rebot_lerobot.convert", "samples", str(SHARED / "data" / "bridge_v2"),
         "--out", str(real), "--overwrite"],
        [sys.executable, "-m", "rebot_lerobot.push", "--source", str(real), "--objects", "carrot,green_cube",
         "--per-episode", "1", "--out", str(synthetic), "--overwrite", "--no-progress"],
    ]  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    for command in commands:
        print("$ " + " ".join(command), flush=True)
        started = time.perf_counter()
        result = subprocess.run(command, capture_output=True, text=True)
        lines = (result.stdout + result.stderr).strip().splitlines()
        summary = [line for line in lines if line.startswith("episodes read")] or lines[-1:] or [""]
        print(f"  exit {result.returncode} in {time.perf_counter() - started:.0f} s: {summary[-1]}")
        if result.returncode != 0:
            raise SystemExit(1)
    return real, synthetic


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--source", type=Path, help="the real source dataset (default: the shared Bridge episodes)")
    parser.add_argument("--synthetic", type=Path, help="push's output for --source")
    parser.add_argument("--out", type=Path, default=Path("outputs/video_quality"))
    args = parser.parse_args(argv)
    quiet_libraries()  # the convert and push subprocesses inherit it
    if (args.source is None) != (args.synthetic is None):
        print("error: give both --source and --synthetic, or neither", file=sys.stderr)
        return 1
    if args.source is None:
        if not (SHARED / "data" / "bridge_v2").is_dir():
            print(f"error: needs {SHARED / 'data' / 'bridge_v2'} (../shared)", file=sys.stderr)
            return 1
        args.source, args.synthetic = prepare_bridge(args.out)
    source, output = LeRobotSource(str(args.source)), LeRobotSource(str(args.synthetic))
    stage = episode_stage(Path(str(args.synthetic) + ".rebot-cache") / "backgrounds")
    cache = stage.cache
    assert cache is not None
    rows = []
    for record in read_provenance(args.synthetic):
        episode = source.load(int(record["source_episode_index"]))
        synthetic = output.load(int(record["episode_index"]))
        cameras = {n: CameraCalibration.from_json(c) for n, c in record["calibration"].items()}
        masks = render_robot_twin(episode, cameras, "state").robot_masks
        for camera in synthetic.cameras:
            real = np.stack(list(episode.cameras[camera]))
            fake = np.stack(list(synthetic.cameras[camera]))
            found = figures(real, fake, masks[camera])
            flat = {f"{kind}_{name}": value for kind, values in found.items() for name, value in values.items()}
            # the background the variants were composited over (the real robot's shadow removed where a light was)
            tag = recorded_shadow_tag(record["source_extra"].get("light"), camera)
            key = stage.key(episode.episode_id, camera, tag)
            # The background stage's own output (lossless): is the flicker there already, or added after it?
            flat["background_flicker"] = (flicker(cache.read(key).background, static_pixels(real)) if cache.has(key)
                                          else float("nan"))  # fmt: skip
            rows.append({"episode": int(record["episode_index"]), "source_episode": episode.episode_id,
                         "camera": camera, **flat})  # fmt: skip
    if not rows:
        print("error: no synthetic episode", file=sys.stderr)
        return 1
    print(f"\n{'episode':>7s} {'camera':16s} " + " ".join(f"{f + ' real':>16s} {f + ' syn':>15s}" for f in FIGURES))
    for row in rows:
        values = " ".join(f"{row[f'real_{f}']:16.3f} {row[f'synthetic_{f}']:15.3f}" for f in FIGURES)
        print(f"{row['episode']:7d} {row['camera']:16s} {values}")
    medians = {f"{k}_{f}": float(np.nanmedian([r[f"{k}_{f}"] for r in rows])) for k in ("real", "synthetic")
               for f in (*FIGURES, "static_fraction")}  # fmt: skip
    values = " ".join(f"{medians[f'real_{f}']:16.3f} {medians[f'synthetic_{f}']:15.3f}" for f in FIGURES)
    print(f"{'median':>7s} {'':16s} {values}")
    medians["background_flicker"] = float(np.nanmedian([r["background_flicker"] for r in rows]))
    print(f"flicker of the background stage's lossless output (push's cache), same pixels: "
          f"{medians['background_flicker']:.3f}")  # fmt: skip
    ratios = {f: medians[f"synthetic_{f}"] / medians[f"real_{f}"] for f in FIGURES}
    within = {f: bool(abs(ratios[f] - 1) <= 0.1) for f in TEMPORAL}
    print("synthetic / real: " + ", ".join(f"{f} {r:.3f}" for f, r in ratios.items()))
    print("temporal figures within 10% of the real videos': " + ", ".join(
        f"{f} {'yes' if ok else 'NO'}" for f, ok in within.items()))  # fmt: skip
    status = vbench_status()
    print(f"vbench: {status}")
    summary = {**{k: round(v, 4) for k, v in medians.items()}, **{f"ratio_{f}": round(r, 4) for f, r in ratios.items()},
               "within_10pct": within, "vbench": status, "videos": len(rows), "source": str(args.source),
               "synthetic": str(args.synthetic)}  # fmt: skip
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
