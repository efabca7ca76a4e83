"""Quality figures of the video-only background stage on a real Bridge evaluation video.

Runs :class:`MovingForegroundSegmenter` + :class:`TemporalInpainter` on ``bridge_real_1.mp4`` (640x480,
5 fps, 37 frames; the robot picks up a can and carries it to the left; no actions) and compares with the
hand-made clean plate ``bridge_real_1_cleanup.png``, next to the per-frame ``cv2.inpaint`` (Telea)
baseline run on the same masks in the same process.

Reference. The plate is frame 0 with the robot painted out by hand: it is pixel-identical to frame 0
wherever the robot is not (no colour shift or misalignment against frame 0; the camera is static to
within 0.1 px), but the camera's auto-exposure changes over the video (the scene brightens by about 12
levels while the dark robot is in the middle). Figures are given against the raw plate (``raw``) and
against the plate after a per-frame global per-channel affine colour fit ``a * plate + b`` fitted on the
pixels no mask ever covers (``fit``).

Covered pixels of frame ``t`` (the robot, a moved object, their shadows, in that frame):
``max_c |blur(frame_t) - blur(fit_t)| > 25`` RGB levels, 5x5 Gaussian blur, ``fit_t`` the colour-fitted
plate. The same figure over our own masks is printed too (``mask`` region).

Exclusions (pixels left out of every region, see :func:`exclusion_sets`; figures without them printed
too): ``can``, the can at rest, which the plate keeps while ReBot removes the manipulated object; and
``plate_defects``, where the hand-painted plate contradicts what the video shows once the robot has left
(black pole, eggplant stem, wall texture, a cable and a dark link the painter left in two corners).

Temporal stability: mean absolute frame-to-frame change (RGB levels) over pixels masked (filled) in both
frames of a pair, and over pixels no mask ever covers; the ratio of the two.

Usage::

    python benchmarks/background_quality.py [--video V] [--plate P] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # sibling helpers, run as a script or with -m
from image_metrics import psnr

from rebot_lerobot.background import InpaintResult, MovingForegroundSegmenter, OpenCVInpainter, TemporalInpainter
from rebot_lerobot.background.arrays import fit_channel_affine
from rebot_lerobot.background.masks import disk
from rebot_lerobot.background.object_point import grabcut_from_point
from rebot_lerobot.background.outputs import debug_strip
from rebot_lerobot.frames import VideoFileFrames

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
VIDEO = SHARED / "data/simplerenv/real_video/bridge_real_1.mp4"
PLATE = SHARED / "data/simplerenv/real_video/bridge_real_1_cleanup.png"
COVER_THRESHOLD = 25.0
"""RGB levels (max over channels, after a 5x5 blur) above which a frame differs from the plate: covered."""
CAN_POINT = (235.0, 290.0)
"""``(u, v)`` pixel on the can in frame 0 (picked by eye), seed of the can exclusion."""
CAN_MARGIN = 10
"""Dilation of the can exclusion, pixels (its contact shadow)."""
PAINTED_MARGIN = 15
"""Widening of frame 0's robot area for the plate-defect exclusion, pixels (robot edges left in the plate)."""
KEPT_BOXES = ((0, 400, 140, 480), (560, 0, 640, 80))
"""``(x0, y0, x1, y1)`` corners where the plate kept robot parts (a cable, a dark link), found by eye."""


def blur(image: np.ndarray) -> np.ndarray:
    """5x5 Gaussian blur, float32."""
    return cv2.GaussianBlur(image.astype(np.float32), (5, 5), 0)


def fitted_references(video: np.ndarray, plate: np.ndarray, never_masked: np.ndarray) -> np.ndarray:
    """``(T, H, W, 3)`` uint8: the plate mapped to each frame's colours by a per-channel affine fit."""
    out = np.empty_like(video)
    for t, frame in enumerate(video):
        gain, offset = fit_channel_affine(plate, frame, never_masked)
        out[t] = np.clip(np.round(plate * gain + offset), 0, 255).astype(np.uint8)
    return out


def covered_regions(video: np.ndarray, references: np.ndarray) -> np.ndarray:
    """``(T, H, W)`` bool: frame differs from its reference by more than ``COVER_THRESHOLD``."""
    return np.stack(
        [np.abs(blur(f) - blur(r)).max(axis=-1) > COVER_THRESHOLD for f, r in zip(video, references, strict=True)]
    )


def exclusion_sets(video: np.ndarray, references: np.ndarray, covered: np.ndarray) -> dict[str, np.ndarray]:
    """Pixels where the hand-made plate is not the background ReBot must produce, ``(H, W)`` bool each.

    * ``can``: GrabCut from ``CAN_POINT`` in frame 0, dilated by ``CAN_MARGIN`` px.
    * ``can_plate_defects``: the can, plus the area the plate was made by hand in (frame 0's covered
      pixels widened by ``PAINTED_MARGIN`` px, and ``KEPT_BOXES``) wherever the plate differs from the
      median of the last 10 frames, which show that area free (the robot is then at the far left).
    """
    can = grabcut_from_point(video[0], CAN_POINT, 100, 5)
    can = cv2.dilate(can.astype(np.uint8), disk(CAN_MARGIN)) > 0
    hand_made = cv2.dilate(covered[0].astype(np.uint8), disk(PAINTED_MARGIN)) > 0
    for x0, y0, x1, y1 in KEPT_BOXES:
        hand_made[y0:y1, x0:x1] = True
    late = np.median(video[-10:], axis=0).astype(np.uint8)
    defects = hand_made & covered_regions(late[None], references[-1:])[0]
    return {"none": np.zeros_like(can), "can": can, "can_plate_defects": can | defects}


def region_psnr(background: np.ndarray, reference: np.ndarray, regions: np.ndarray, exclude: np.ndarray) -> float:
    """Mean over frames of the per-frame PSNR (dB) on ``regions[t] & ~exclude`` (frames with pixels only)."""
    values = [
        psnr(background[t], reference[t], regions[t] & ~exclude)
        for t in range(len(background))
        if (regions[t] & ~exclude).any()
    ]
    return float(np.mean(values))


def stability(background: np.ndarray, video: np.ndarray, masks: np.ndarray) -> tuple[float, float]:
    """``(filled, unmasked)`` mean absolute frame-to-frame change in RGB levels."""
    filled_sum, filled_n, still_sum, still_n = 0.0, 0, 0.0, 0
    never = ~masks.any(axis=0)
    for t in range(len(video) - 1):
        both = masks[t] & masks[t + 1]
        step = np.abs(background[t + 1].astype(np.float32) - background[t].astype(np.float32))
        filled_sum += float(step[both].sum())
        filled_n += int(both.sum()) * 3
        raw = np.abs(video[t + 1].astype(np.float32) - video[t].astype(np.float32))
        still_sum += float(raw[never].sum())
        still_n += int(never.sum()) * 3
    return filled_sum / max(filled_n, 1), still_sum / max(still_n, 1)


def method_figures(
    result: InpaintResult,
    video: np.ndarray,
    masks: np.ndarray,
    references: dict[str, np.ndarray],
    covered: np.ndarray,
    exclusions: dict[str, np.ndarray],
) -> dict[str, float]:
    """PSNR (every reference x region x exclusion) and stability figures of one inpainting result."""
    out: dict[str, float] = {}
    for ref_name, reference in references.items():
        for exclusion_name, exclude in exclusions.items():
            out[f"psnr_covered_{ref_name}_{exclusion_name}"] = region_psnr(
                result.background, reference, covered, exclude
            )
            out[f"psnr_mask_{ref_name}_{exclusion_name}"] = region_psnr(result.background, reference, masks, exclude)
            whole = np.ones_like(masks)
            out[f"psnr_whole_{ref_name}_{exclusion_name}"] = region_psnr(result.background, reference, whole, exclude)
    filled, still = stability(result.background, video, masks)
    out.update({"stability_filled": filled, "stability_unmasked": still, "stability_ratio": filled / still})
    return out


def print_table(figures: dict, ours: dict[str, float], baseline: dict[str, float]) -> None:
    """Human-readable summary on stdout."""
    for key, value in figures.items():
        print(f"{key:34s} {value:.4f}" if isinstance(value, float) else f"{key:34s} {value}")
    print(f"\n{'figure':44s} {'temporal (ours)':>16s} {'cv2.inpaint':>12s}")
    for key in ours:
        print(f"{key:44s} {ours[key]:16.3f} {baseline[key]:12.3f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--video", type=Path, default=VIDEO)
    parser.add_argument("--plate", type=Path, default=PLATE)
    parser.add_argument("--out", type=Path, default=Path("outputs/background_quality"))
    args = parser.parse_args(argv)
    if not args.video.is_file() or not args.plate.is_file():
        print(f"error: needs {args.video} and {args.plate} (../shared)", file=sys.stderr)
        return 1
    video = np.stack(list(VideoFileFrames(args.video)))
    plate = cv2.cvtColor(cv2.imread(str(args.plate)), cv2.COLOR_BGR2RGB)
    T, H, W = video.shape[:3]

    start = time.perf_counter()
    masks = MovingForegroundSegmenter().segment(video)
    t_segment = time.perf_counter() - start
    start = time.perf_counter()
    ours = TemporalInpainter().inpaint(video, masks)
    t_ours = time.perf_counter() - start
    start = time.perf_counter()
    baseline = OpenCVInpainter().inpaint(video, masks)
    t_baseline = time.perf_counter() - start

    references = {"raw": np.broadcast_to(plate, video.shape), "fit": None}
    references["fit"] = fitted_references(video, plate, ~masks.any(axis=0))
    covered = covered_regions(video, references["fit"])
    exclusions = exclusion_sets(video, references["fit"], covered)
    excluded = exclusions["can_plate_defects"]
    figures = {
        "video": f"{args.video.name} {W}x{H} x {T} frames",
        "mask_fraction_mean": float(masks.mean()),
        "covered_fraction_mean": float(covered.mean()),
        "covered_not_masked_fraction": float(
            (covered & ~masks & ~excluded).sum() / max((covered & ~excluded).sum(), 1)
        ),
        "excluded_can_px": int(exclusions["can"].sum()),
        "excluded_plate_defect_px": int((excluded & ~exclusions["can"]).sum()),
        "never_seen_fraction_max": float(ours.never_seen_fraction.max()),
        "spatial_fill_used": bool(ours.spatial_fill_used),
        "camera_motion_px": float(ours.info.get("camera_motion_px", 0.0)),
        "segment_s_per_frame": t_segment / T,
        "inpaint_s_per_frame_ours": t_ours / T,
        "inpaint_s_per_frame_baseline": t_baseline / T,
    }
    ours_figures = method_figures(ours, video, masks, references, covered, exclusions)
    baseline_figures = method_figures(baseline, video, masks, references, covered, exclusions)

    args.out.mkdir(parents=True, exist_ok=True)
    for name, result in (("ours", ours), ("baseline", baseline)):
        strip = debug_strip(video, masks, result.background)
        cv2.imwrite(str(args.out / f"debug_strip_{name}.png"), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))
    report = {**figures, "ours": ours_figures, "baseline": baseline_figures}
    (args.out / "figures.json").write_text(json.dumps(report, indent=2))
    print_table(figures, ours_figures, baseline_figures)
    print(f"\ndebug strips and figures.json in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
