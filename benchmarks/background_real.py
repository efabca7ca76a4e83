"""Real-data background score without hand-chosen regions, on ``bridge_real_1.mp4`` (prints figures).

The video's own robot-free pixels are the truth: behind the robot's frame-0 region, the same pixels in
the frames where the robot (and the can it carries away) has left them. Which frames, by a rule in code:

* the segmenter's masks (:class:`MovingForegroundSegmenter`, the video-only segmentation every method is
  given) mark where the robot, the can and their shadows are in each frame; a frame counts for a pixel
  when the pixel is at least :data:`MARGIN_PX` from that frame's mask (shadow edges, mask slack),
* and when it is motion-free there: after a 5x5 blur, within :data:`MOTION_LEVELS` RGB levels of the
  previous and the next frame (no moving thing passing, no compression flicker);
* each such frame is first mapped to frame 0's colours by a per-channel affine fit on the pixels no mask
  ever covers (the camera's auto-exposure moves by about 12 levels over the video); the truth is the
  per-pixel median over at least :data:`MIN_FRAMES` of them; pixels with fewer are left out and counted.

Scored over frame 0's region (the robot at the start) and over every frame's own masked region (the truth
mapped to that frame's colours), for the temporal inpainter (ours), per-frame ``cv2.inpaint`` (Telea) and
the temporal median of the masked frames (each pixel's median over the frames where it is not masked;
``cv2.inpaint`` where it never is), all on the same masks. Caveat: the truth comes from the same frames a
temporal method copies from, so this measures how well it picks and colour-matches them, not a held-out
guess; ``cv2.inpaint`` sees none of them.

The plate-based figure is printed too, with the reason it is not the truth: SimplerEnv's
``bridge_real_1_cleanup.png`` equals frame 0 outside the robot but is painted by hand behind it, and there
it disagrees with the video's own robot-free pixels (``plate vs truth``).

    python benchmarks/background_real.py [--video V] [--plate P] [--out outputs/background_real]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # sibling helpers, run as a script or with -m
from image_metrics import psnr, psnr_from, squared_error

from rebot_lerobot.background import MovingForegroundSegmenter, OpenCVInpainter, TemporalInpainter
from rebot_lerobot.background.arrays import fit_channel_affine
from rebot_lerobot.background.masks import disk
from rebot_lerobot.frames import VideoFileFrames

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
VIDEO = SHARED / "data/simplerenv/real_video/bridge_real_1.mp4"
PLATE = SHARED / "data/simplerenv/real_video/bridge_real_1_cleanup.png"
MARGIN_PX = 10
"""A frame shows a pixel's background only this far (pixels) from that frame's mask."""
MOTION_LEVELS = 8.0
"""Largest blurred RGB change to the previous and next frame for a frame to count as motion-free there."""
MIN_FRAMES = 3
"""Fewest truth frames per pixel."""


def blurred(video: np.ndarray) -> np.ndarray:
    """``(T, H, W, 3)`` float32, each frame 5x5 Gaussian blurred."""
    return np.stack([cv2.GaussianBlur(f.astype(np.float32), (5, 5), 0) for f in video])


def truth_from_video(video: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The video's own robot-free background in frame 0's colours (see the module docstring).

    Returns:
        ``(truth (H, W, 3) float64, valid (H, W) bool, frames used per pixel (H, W) int)``.
    """
    T = len(video)
    never = ~masks.any(axis=0)
    kernel = disk(MARGIN_PX)
    smooth = blurred(video)
    step = np.abs(np.diff(smooth, axis=0)).max(axis=-1)  # (T-1, H, W): change from t to t+1
    aligned = np.empty(video.shape, dtype=np.float32)
    usable = np.zeros(masks.shape, dtype=bool)
    for t in range(T):
        gain, offset = fit_channel_affine(video[t], video[0], never)
        aligned[t] = video[t] * gain + offset
        far = ~(cv2.dilate(masks[t].astype(np.uint8), kernel) > 0)
        still = np.ones(masks.shape[1:], dtype=bool)
        if t > 0:
            still &= step[t - 1] < MOTION_LEVELS
        if t < T - 1:
            still &= step[t] < MOTION_LEVELS
        usable[t] = far & still
    stacked = np.where(usable[..., None], aligned, np.nan)
    counts = usable.sum(axis=0)
    valid = counts >= MIN_FRAMES
    with warnings.catch_warnings():  # pixels no frame shows are all-NaN: left out by ``valid``
        warnings.simplefilter("ignore", RuntimeWarning)
        truth = np.nanmedian(stacked, axis=0)
    return np.where(valid[..., None], truth, 0.0), valid, counts


def median_baseline(video: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """``(T, H, W, 3)`` uint8: each pixel's temporal median over its unmasked frames, the same for every frame."""
    stacked = np.where(masks[..., None], np.nan, video.astype(np.float32))
    with warnings.catch_warnings():  # pixels masked in every frame are all-NaN: filled below
        warnings.simplefilter("ignore", RuntimeWarning)
        median = np.nanmedian(stacked, axis=0)
    never = np.isnan(median).any(axis=-1)
    plate = np.nan_to_num(median).round().astype(np.uint8)
    if never.any():
        plate = cv2.inpaint(plate, never.astype(np.uint8), 3, cv2.INPAINT_TELEA)
    return np.broadcast_to(plate, video.shape).copy()


def scores(
    background: np.ndarray, video: np.ndarray, masks: np.ndarray, truth: np.ndarray, valid: np.ndarray
) -> dict[str, float]:
    """PSNR (dB) of one method's background against the truth: frame 0's region and every frame's own."""
    out = {"psnr_frame0_db": psnr(background[0], np.round(truth).astype(np.uint8), masks[0] & valid)}
    never = ~masks.any(axis=0)
    total, count = 0.0, 0
    for t in range(len(video)):
        region = masks[t] & valid
        if not region.any():
            continue
        gain, offset = fit_channel_affine(video[0], video[t], never)  # the truth in frame t's colours
        expected = np.clip(np.round(truth * gain + offset), 0, 255).astype(np.uint8)
        part, n = squared_error(background[t], expected, region)
        total, count = total + part, count + n
    out["psnr_all_frames_db"] = psnr_from(total, count)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--video", type=Path, default=VIDEO)
    parser.add_argument("--plate", type=Path, default=PLATE)
    parser.add_argument("--out", type=Path, default=Path("outputs/background_real"))
    args = parser.parse_args(argv)
    if not args.video.is_file() or not args.plate.is_file():
        print(f"error: needs {args.video} and {args.plate} (../shared)", file=sys.stderr)
        return 1
    video = np.stack(list(VideoFileFrames(args.video)))
    plate = cv2.cvtColor(cv2.imread(str(args.plate)), cv2.COLOR_BGR2RGB)
    T, H, W = video.shape[:3]
    masks = MovingForegroundSegmenter().segment(video)
    truth, valid, counts = truth_from_video(video, masks)
    region = masks[0] & valid
    methods: dict[str, np.ndarray] = {}
    seconds: dict[str, float] = {}
    for name, run in (("temporal (ours)", lambda: TemporalInpainter().inpaint(video, masks).background),
                      ("cv2.inpaint", lambda: OpenCVInpainter().inpaint(video, masks).background),
                      ("temporal median", lambda: median_baseline(video, masks))):  # fmt: skip
        started = time.perf_counter()
        methods[name] = run()
        seconds[name] = time.perf_counter() - started
    figures = {name: scores(bg, video, masks, truth, valid) for name, bg in methods.items()}
    truth_u8 = np.round(truth).astype(np.uint8)
    plate_vs_truth = psnr(plate, truth_u8, region)
    ours_vs_plate = psnr(methods["temporal (ours)"][0], plate, masks[0])
    print(f"video {args.video.name} {W}x{H} x {T} frames; frame-0 region {int(masks[0].sum())} px, "
          f"with a truth {int(region.sum())} px ({region.sum() / max(masks[0].sum(), 1):.1%}), "
          f"median {np.median(counts[region]):.0f} truth frames per pixel")  # fmt: skip
    print(f"\n{'method':18s} {'frame 0 dB':>11s} {'all frames dB':>14s} {'s/frame':>8s}")
    for name, values in figures.items():
        print(f"{name:18s} {values['psnr_frame0_db']:11.2f} {values['psnr_all_frames_db']:14.2f} "
              f"{seconds[name] / T:8.3f}")  # fmt: skip
    print(f"\nplate-based: ours frame 0 vs bridge_real_1_cleanup.png over frame 0's mask {ours_vs_plate:.2f} dB; "
          f"not the truth: the plate itself scores {plate_vs_truth:.2f} dB against the video's own robot-free "
          "pixels there (hand-painted behind the arm)")  # fmt: skip
    ours = figures["temporal (ours)"]["psnr_frame0_db"]
    beats = all(ours > v["psnr_frame0_db"] for k, v in figures.items() if k != "temporal (ours)")
    print(f"target >= 32 dB and above both baselines (frame 0): {'met' if ours >= 32 and beats else 'MISSED'}")
    args.out.mkdir(parents=True, exist_ok=True)
    tiles = [video[0], np.where(valid[..., None], truth_u8, 0).astype(np.uint8), *(m[0] for m in methods.values())]
    sheet = np.concatenate([cv2.resize(x, (320, 240)) for x in tiles], axis=1)
    cv2.imwrite(str(args.out / "frame0_truth_methods.png"), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    summary = {
        "ours_psnr_frame0_db": round(ours, 3),
        "cv2_inpaint_psnr_frame0_db": round(figures["cv2.inpaint"]["psnr_frame0_db"], 3),
        "median_psnr_frame0_db": round(figures["temporal median"]["psnr_frame0_db"], 3),
        "ours_psnr_all_frames_db": round(figures["temporal (ours)"]["psnr_all_frames_db"], 3),
        "cv2_inpaint_psnr_all_frames_db": round(figures["cv2.inpaint"]["psnr_all_frames_db"], 3),
        "median_psnr_all_frames_db": round(figures["temporal median"]["psnr_all_frames_db"], 3),
        "ours_vs_plate_psnr_db": round(ours_vs_plate, 3),
        "plate_vs_truth_psnr_db": round(plate_vs_truth, 3),
        "region_px": int(masks[0].sum()),
        "region_with_truth_fraction": round(float(region.sum() / max(masks[0].sum(), 1)), 4),
        "target_met": bool(ours >= 32 and beats),
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
