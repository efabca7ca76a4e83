"""Image evidence for registration: the real robot region and the gripper tip, from the video alone.

Real robot region (what the twin's silhouette is fitted to and scored against):

1. Moving foreground (:func:`moving_foreground`): a per-pixel temporal median in CIE Lab, each frame's
   exposure matched to it, ΔE with hysteresis (10 / 20), closing, small holes filled, iterated once
   with the foreground left out of the median; no safety margin, so the mask follows the outline.
2. Robot appearance gate: the robots are achromatic. WidowX 250 (Bridge) is black: pixels darker
   than ``max_lightness`` (L*). Panda + Robotiq 2F-85 (DROID): white links, black joints and
   gripper: pixels whose chroma (√(a*² + b*²)) is below ``max_chroma``. This drops what moves with
   the robot but does not look like it: coloured objects, their ghosts where they rested, shadows
   on bright surfaces (Bridge).
3. A closing inside the foreground re-attaches specular highlights and labels cut out by the gate,
   an opening removes thin structures the twin does not have (cables), and components smaller than
   ``min_area_fraction`` of the frame are dropped.
4. (In :func:`~rebot_lerobot.calibrate.evidence.update_region`) only components that come within 10% of the image
   diagonal of the fitted twin are kept, whole: ghosts of objects elsewhere, people, exposure changes far away.

Gripper: :func:`track_gripper` slides the twin's gripper silhouette shape (a matched filter) over the
real robot region near the prior and moves the prior tip point by the best shift.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numba
import numpy as np

from rebot_lerobot.calibrate.framewise import dilate_sparse, level_size
from rebot_lerobot.errors import RebotError
from rebot_lerobot.threads import parallel_frames, split_in_two


class CalibrationError(RebotError, ValueError):
    """Registration cannot run (no frames, no robot motion, unknown robot) or failed outright."""


@dataclass(frozen=True)
class RobotAppearance:
    """Colour prior of a robot: pixels outside it are not counted as robot.

    Attributes:
        max_lightness: Upper bound on L* (0..100), or None.
        max_chroma: Upper bound on chroma √(a*² + b*²), or None.
    """

    max_lightness: float | None = None
    max_chroma: float | None = None


ROBOT_APPEARANCE: dict[str, RobotAppearance] = {
    "widowx_250s": RobotAppearance(max_lightness=25.0, max_chroma=16.0),
    "franka_panda_robotiq_2f85": RobotAppearance(max_chroma=16.0),
}
"""Appearance prior per robot type. Measured on the shared Bridge episodes inside the fitted twin: WidowX
pixels have L* median 5.5, 90th percentile 18, chroma median 4, 90th percentile 10; what moves with it
(pots, a plush toy, shadows) has L* median 28 and chroma 16."""


@dataclass(frozen=True)
class RegionConfig:
    """Parameters of the real robot region.

    Attributes:
        work_long_side: Working resolution of the moving-foreground model (long side, pixels).
        model_frames: Frames (evenly spaced) in the temporal median.
        low_threshold: Hysteresis low threshold, ΔE (CIE76).
        high_threshold: Hysteresis high threshold, ΔE.
        max_hole_fraction: Holes up to this fraction of the frame are filled in the foreground.
        close_fraction: Closing radius inside the foreground, fraction of the image diagonal.
        open_fraction: Opening radius (removes cables and other thin structures the twin lacks).
        min_area_fraction: Smallest component kept, fraction of the frame area.
        use_appearance: Apply the robot appearance gate.
    """

    work_long_side: int = 320
    model_frames: int = 48
    low_threshold: float = 10.0
    high_threshold: float = 20.0
    max_hole_fraction: float = 0.0005
    close_fraction: float = 0.008
    open_fraction: float = 0.006
    min_area_fraction: float = 0.0008
    use_appearance: bool = True

    def params(self) -> dict[str, object]:
        return asdict(self)


def _lab(frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """L* (0..100) and chroma of an RGB uint8 frame."""
    lab = cv2.cvtColor(frame, cv2.COLOR_RGB2LAB).astype(np.float32)
    return lab[..., 0] * (100.0 / 255.0), np.hypot(lab[..., 1] - 128.0, lab[..., 2] - 128.0)


def working_lab(video: np.ndarray, config: RegionConfig) -> np.ndarray:
    """``(T, h, w, 3)`` float32 CIE Lab of a video at the moving-foreground model's working resolution
    (``work_long_side``), lightly blurred: the same for every background model of one video, so
    registration computes it once (:class:`~rebot_lerobot.calibrate.evidence.EpisodeData`)."""
    T, H, W = video.shape[:3]
    w, h = level_size(W, H, config.work_long_side)
    lab = np.empty((T, h, w, 3), dtype=np.float32)
    for t in range(T):
        small = cv2.resize(video[t], (w, h), interpolation=cv2.INTER_AREA)
        small = cv2.GaussianBlur(small, (3, 3), 0).astype(np.float32) / 255.0
        lab[t] = cv2.cvtColor(small, cv2.COLOR_RGB2LAB)
    return lab


def moving_foreground(
    video: np.ndarray, config: RegionConfig, exclude: np.ndarray | None = None, lab: np.ndarray | None = None
) -> np.ndarray:
    """``(T, H, W)`` bool moving foreground of a static-camera video ``(T, H, W, 3)`` uint8.

    A per-pixel temporal median in CIE Lab, each frame's exposure matched to it (auto-exposure changes
    as the dark robot moves), ΔE (CIE76) with hysteresis, then a second round with the first round's
    foreground left out of the median.

    Args:
        video: Frames of a static camera.
        config: Parameters.
        exclude: Optional ``(T, H, W)`` bool samples to leave out of the background median (where the
            twin, generously dilated, says the robot may be): without it the median holds the robot
            wherever the robot stays for more than half of the frames.
        lab: The video's :func:`working_lab` where already computed.
    """
    T, H, W = video.shape[:3]
    lab = working_lab(video, config) if lab is None else lab
    h, w = lab.shape[1:3]
    model = np.unique(np.linspace(0, T - 1, min(T, config.model_frames)).round().astype(int))
    samples = lab[model]  # the background model's frames (a copy: taken once)
    if exclude is not None:
        small_exclude = np.stack(
            [cv2.resize(e.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0 for e in exclude[model]]
        )
        # The plain median only where every sample is left out (it is the masked median's fallback there).
        everywhere = small_exclude.all(axis=0)
        fallback = np.zeros((h, w, 3), dtype=np.float32)
        if everywhere.any():
            fallback[everywhere] = np.median(samples[:, everywhere], axis=0)
        background = _masked_median(samples, ~small_exclude, fallback)
    else:
        background = np.median(samples, axis=0)
        small_exclude = np.zeros((len(model), h, w), dtype=bool)
    masks = np.zeros((T, h, w), dtype=bool)
    area = h * w
    close = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))

    def segment(t: int) -> np.ndarray:
        delta = _exposure_matched_delta(lab[t], background, ~masks[t])
        mask = _hysteresis(delta, config.low_threshold, config.high_threshold)
        mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, close) > 0
        mask = _fill_holes(mask, int(config.max_hole_fraction * area))
        return remove_small_components(mask, max(1, int(config.min_area_fraction * area)))

    for round_ in range(2):
        if round_:
            excluded = np.stack([cv2.dilate(m.astype(np.uint8), grow) > 0 for m in masks[model]]) | small_exclude
            background = _masked_median(samples, ~excluded, background)
        # Frames are independent within a round (each reads only its own last mask).
        masks = np.stack(parallel_frames(segment, T))
    return np.stack([cv2.resize(m.astype(np.uint8) * 255, (W, H), interpolation=cv2.INTER_LINEAR) > 127 for m in masks])


def _masked_median(values: np.ndarray, valid: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Per-pixel median ``(h, w, 3)`` float32 of the valid samples of ``values`` ``(N, h, w, 3)``
    (``valid`` ``(N, h, w)`` bool); ``fallback`` ``(h, w, 3)`` where none is valid. The mean of the two
    middle values for an even count. Compiled, on two threads (the numpy sort it replaces took most of a
    region refresh)."""
    values = np.ascontiguousarray(values, dtype=np.float32)
    valid = np.ascontiguousarray(valid, dtype=np.bool_)
    fallback = np.ascontiguousarray(fallback, dtype=np.float32)
    out = np.empty(values.shape[1:], dtype=np.float32)
    split_in_two(lambda start, stop: _masked_median_rows(values, valid, fallback, out, start, stop), out.shape[0])
    return out


@numba.njit(cache=True, nogil=True)
def _masked_median_rows(
    values: np.ndarray, valid: np.ndarray, fallback: np.ndarray, out: np.ndarray, row_start: int, row_stop: int
) -> None:
    """:func:`_masked_median` of rows ``row_start .. row_stop`` into ``out`` (insertion sort per pixel:
    a few tens of samples)."""
    count, _, w, channels = values.shape
    sorted_ = np.empty(count, dtype=np.float32)
    half = np.float32(0.5)
    for y in range(row_start, row_stop):
        for x in range(w):
            for c in range(channels):
                n = 0
                for i in range(count):
                    if valid[i, y, x]:
                        value = values[i, y, x, c]
                        j = n
                        while j > 0 and sorted_[j - 1] > value:
                            sorted_[j] = sorted_[j - 1]
                            j -= 1
                        sorted_[j] = value
                        n += 1
                out[y, x, c] = fallback[y, x, c] if n == 0 else half * (sorted_[(n - 1) // 2] + sorted_[n // 2])


def _exposure_matched_delta(frame: np.ndarray, background: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``(h, w)`` float32 ΔE (CIE76) of ``frame`` (Lab) to the background after the frame's exposure is
    matched to it on ``valid`` pixels: L* mapped affinely, a* and b* shifted (fitted on the pixels that
    already agree: the moving robot is not exposure)."""
    ys, xs = np.nonzero(valid)
    gain, offset, shift = 1.0, 0.0, np.zeros(2, dtype=np.float32)  # unmatched: the identity, exactly
    if len(ys) >= 100:
        step = max(1, len(ys) // 6000)
        ys, xs = ys[::step], xs[::step]
        f, g = frame[ys, xs], background[ys, xs]
        close = np.sqrt(np.square(f - g).sum(axis=1)) < 20.0
        if close.sum() >= 50:
            f, g = f[close], g[close]
            A = np.stack([f[:, 0], np.ones(len(f))], axis=1)
            gain, offset = np.linalg.lstsq(A, g[:, 0], rcond=None)[0]
            shift = (g[:, 1:] - f[:, 1:]).mean(axis=0)
    delta = np.empty(frame.shape[:2], dtype=np.float32)
    _delta_kernel(frame, background, float(gain), float(offset), shift.astype(np.float32), delta)
    return delta


@numba.njit(cache=True, nogil=True)
def _delta_kernel(
    frame: np.ndarray,
    background: np.ndarray,
    gain: float,
    offset: float,
    shift: np.ndarray,
    delta: np.ndarray,
) -> None:
    """``delta`` = ΔE of the matched frame, in one pass (the arithmetic of the numpy expression it replaced:
    L* in float64 rounded to float32, a* / b* shifted in float32, the squares summed in channel order)."""
    h, w = delta.shape
    for y in range(h):
        for x in range(w):
            lightness = np.float32(np.float64(frame[y, x, 0]) * gain + offset)
            a, b = frame[y, x, 1] + shift[0], frame[y, x, 2] + shift[1]
            d0 = lightness - background[y, x, 0]
            d1 = a - background[y, x, 1]
            d2 = b - background[y, x, 2]
            delta[y, x] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


def _hysteresis(score: np.ndarray, low: float, high: float) -> np.ndarray:
    """Pixels above ``low`` 8-connected to a pixel above ``high``."""
    count, labels = cv2.connectedComponents((score > low).astype(np.uint8), connectivity=8)
    keep = np.zeros(count, dtype=bool)
    keep[np.unique(labels[score > high])] = True
    keep[0] = False
    return keep[labels]


def _fill_holes(mask: np.ndarray, max_area: int) -> np.ndarray:
    """``mask`` with enclosed background components up to ``max_area`` pixels filled."""
    if max_area <= 0:
        return mask
    inverse = (~mask).astype(np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(inverse, connectivity=4)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    small = stats[:, cv2.CC_STAT_AREA] <= max_area
    small[border] = False  # open background, not a hole
    small[0] = False  # label 0 is the mask itself
    return mask | small[labels]


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def robot_coloured(frame: np.ndarray, robot_type: str) -> np.ndarray:
    """``(H, W)`` bool: pixels of an RGB frame inside the robot's appearance prior (all True if it has none)."""
    appearance = ROBOT_APPEARANCE.get(robot_type)
    lightness, chroma = _lab(frame)
    out = np.ones(frame.shape[:2], dtype=bool)
    if appearance is not None and appearance.max_lightness is not None:
        out &= lightness <= appearance.max_lightness
    if appearance is not None and appearance.max_chroma is not None:
        out &= chroma <= appearance.max_chroma
    return out


def colour_gates(video: np.ndarray, robot_type: str, config: RegionConfig) -> np.ndarray | None:
    """``(T, H, W)`` bool :func:`robot_coloured` of every frame, or None where the region is not gated by
    colour (``use_appearance`` off, or a robot without an appearance prior)."""
    if not config.use_appearance or robot_type not in ROBOT_APPEARANCE:
        return None
    return np.stack([robot_coloured(frame, robot_type) for frame in video])


def remove_small_components(mask: np.ndarray, min_area: int) -> np.ndarray:
    """``mask`` without its 8-connected components smaller than ``min_area`` pixels."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = np.zeros(count, dtype=bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area
    return keep[labels]


def segment_robot_region(
    video: np.ndarray,
    robot_type: str,
    config: RegionConfig | None = None,
    foreground: np.ndarray | None = None,
    exclude: np.ndarray | None = None,
    lab: np.ndarray | None = None,
    coloured: np.ndarray | None = None,
) -> np.ndarray:
    """The real robot region of every frame, from the video alone (see the module docstring).

    Args:
        video: ``(T, H, W, 3)`` uint8 RGB frames of a static camera.
        robot_type: Selects the appearance prior (:data:`ROBOT_APPEARANCE`).
        config: Parameters.
        foreground: Precomputed ``(T, H, W)`` bool moving foreground (else computed here).
        exclude: Samples left out of the background model (see :func:`moving_foreground`).
        lab: The video's :func:`working_lab` where already computed.
        coloured: The video's :func:`colour_gates` where already computed.

    Returns:
        ``(T, H, W)`` bool, True = robot.
    """
    config = config or RegionConfig()
    if video.ndim != 4 or video.shape[0] < 2:
        raise CalibrationError(f"need a video (T >= 2, H, W, 3), got shape {video.shape}")
    fg = moving_foreground(video, config, exclude, lab) if foreground is None else np.asarray(foreground, dtype=bool)
    coloured = colour_gates(video, robot_type, config) if coloured is None else coloured
    if coloured is None:
        return fg
    T, H, W = fg.shape
    diagonal = float(np.hypot(H, W))
    kernel = _disk(max(1, round(config.close_fraction * diagonal)))
    radius = round(config.open_fraction * diagonal)
    opening = _disk(radius) if radius else None
    min_area = max(1, int(config.min_area_fraction * H * W))
    out = np.empty_like(fg)
    for t in range(T):
        gate = fg[t] & coloured[t]
        closed = (cv2.morphologyEx(gate.astype(np.uint8), cv2.MORPH_CLOSE, kernel) > 0) & fg[t]
        if opening is not None:
            closed = cv2.morphologyEx(closed.astype(np.uint8), cv2.MORPH_OPEN, opening) > 0
        out[t] = remove_small_components(closed, min_area)
    return out


def refine_robot_region(
    video: np.ndarray,
    region: np.ndarray,
    twin_masks: np.ndarray,
    robot_type: str,
    band_fraction: float = 0.03,
    iterations: int = 2,
) -> np.ndarray:
    """The real robot region refined by colour: GrabCut in a band around the twin, per frame.

    The motion evidence (``region``) misses the robot where it is still or passes over a similar colour,
    and bleeds into motion blur and shadows. GrabCut learns colour models of robot and scene in each
    frame and puts the boundary on the image's colour edges: outside the twin dilated by
    ``band_fraction`` of the image diagonal is background for sure; inside, the motion evidence and the
    twin's pixels that have the robot's colour start as "probably robot", the rest as "probably scene".
    The twin only says where to look and where to start: every pixel is decided by the image.

    Args:
        video: ``(T, H, W, 3)`` uint8 RGB frames.
        region: ``(T, H, W)`` bool motion evidence (:func:`segment_robot_region`).
        twin_masks: ``(T, H, W)`` bool twin silhouettes at the registered camera.
        robot_type: Selects the appearance prior.
        band_fraction: Half width of the search band around the twin, fraction of the image diagonal.
        iterations: GrabCut iterations.

    Returns:
        ``(T, H, W)`` bool refined region.
    """
    T, H, W = region.shape
    band_px = max(2, round(band_fraction * float(np.hypot(H, W))))
    kernel = _disk(band_px)

    def refine(t: int) -> np.ndarray:
        if not twin_masks[t].any():
            return region[t]
        band = dilate_sparse(twin_masks[t], kernel)
        seed = band & (region[t] | (twin_masks[t] & robot_coloured(video[t], robot_type)))
        if seed.sum() < 20 or (band & ~seed).sum() < 20:
            return region[t] & band
        ys, xs = np.nonzero(band)
        y0, y1 = max(0, ys.min() - 4), min(H, ys.max() + 5)
        x0, x1 = max(0, xs.min() - 4), min(W, xs.max() + 5)
        labels = np.full((y1 - y0, x1 - x0), cv2.GC_BGD, dtype=np.uint8)
        labels[band[y0:y1, x0:x1]] = cv2.GC_PR_BGD
        labels[seed[y0:y1, x0:x1]] = cv2.GC_PR_FGD
        image = np.ascontiguousarray(video[t, y0:y1, x0:x1, ::-1])
        background_model, foreground_model = np.zeros((1, 65)), np.zeros((1, 65))
        # GrabCut's k-means start draws from OpenCV's RNG, which is per thread: seeded here, in the
        # thread that runs it, the same input gives the same region.
        cv2.setRNGSeed(t)
        cv2.grabCut(image, labels, None, background_model, foreground_model, iterations, cv2.GC_INIT_WITH_MASK)
        out = np.zeros((H, W), dtype=bool)
        out[y0:y1, x0:x1] = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
        return out

    if T == 0:
        return np.zeros_like(region)
    # GrabCut dominates and releases the GIL: two frames at a time.
    return np.stack(parallel_frames(refine, T)).astype(region.dtype, copy=False)


def unobservable_mask(
    video: np.ndarray, twin_masks: np.ndarray, robot_type: str, margin_fraction: float = 0.04
) -> np.ndarray:
    """``(H, W)`` bool: where the robot-free background itself has the robot's colour (black on black).

    There, no image evidence can tell the robot from the scene; quality figures can leave these pixels
    out (a "void" label) instead of scoring the twin against a guess. The background is the per-pixel
    temporal median of the frames with the twin (dilated by ``margin_fraction`` of the diagonal) left out.
    """
    H, W = twin_masks.shape[1:]
    kernel = _disk(max(1, round(margin_fraction * float(np.hypot(H, W)))))
    w, h = level_size(W, H, 320)
    small = np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA) for f in video]).astype(np.float32)
    hidden = np.stack([cv2.resize(dilate_sparse(m, kernel).astype(np.uint8), (w, h)) > 0 for m in twin_masks])
    seen = ~hidden.all(axis=0)
    background = _masked_median(small, ~hidden, np.full((h, w, 3), 255.0, dtype=np.float32))
    void = robot_coloured(background.round().astype(np.uint8), robot_type) & seen
    return cv2.resize(void.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) > 0


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of the gripper tracker (lengths as fractions of the image diagonal).

    Attributes:
        search_fraction: Largest shift searched in each direction.
        ring_fraction: Width of the background ring around the gripper template.
        min_score: Lowest matched-filter score (template on robot minus ring on robot, -1..1) accepted.
        min_pixels: Fewest template pixels (gripper visible enough) for a valid frame.
    """

    search_fraction: float = 0.08
    ring_fraction: float = 0.012
    min_score: float = 0.35
    min_pixels: int = 30


@dataclass
class GripperTrack:
    """Tracked gripper per frame.

    Attributes:
        uv: ``(T, 2)`` pixel (column, row) of the tracked tip point; NaN where invalid.
        valid: ``(T,)`` bool.
        score: ``(T,)`` matched-filter score at the peak (NaN where not evaluated).
        reason: Per frame, why it is invalid (empty string when valid).
    """

    uv: np.ndarray
    valid: np.ndarray
    score: np.ndarray
    reason: list[str]


def keep_components_near(region: np.ndarray, near: np.ndarray, distance_px: float) -> np.ndarray:
    """Components of ``region`` (H, W) that come within ``distance_px`` of ``near`` (H, W), kept whole."""
    if not near.any():
        return np.zeros_like(region)
    distance = cv2.distanceTransform((~near).astype(np.uint8), cv2.DIST_L2, 3)
    count, labels = cv2.connectedComponents(region.astype(np.uint8), connectivity=8)
    close = np.unique(labels[(distance <= distance_px) & region])
    keep = np.zeros(count, dtype=bool)
    keep[close[close > 0]] = True
    return keep[labels]


def _subpixel(response: np.ndarray, row: int, col: int) -> tuple[float, float]:
    """Parabolic refinement of a peak of ``response`` at (row, col): (drow, dcol) in -0.5..0.5."""
    out = []
    for axis in (0, 1):
        if axis == 0 and 0 < row < response.shape[0] - 1:
            a, b, c = response[row - 1, col], response[row, col], response[row + 1, col]
        elif axis == 1 and 0 < col < response.shape[1] - 1:
            a, b, c = response[row, col - 1], response[row, col], response[row, col + 1]
        else:
            out.append(0.0)
            continue
        denominator = a - 2 * b + c
        out.append(float(np.clip(0.5 * (a - c) / denominator, -0.5, 0.5)) if denominator < 0 else 0.0)
    return out[0], out[1]


def track_gripper(
    region: np.ndarray,
    gripper_masks: np.ndarray,
    robot_masks: np.ndarray,
    prior_uv: np.ndarray,
    config: TrackerConfig | None = None,
) -> GripperTrack:
    """Track the gripper by matching the twin's gripper silhouette to the real robot region.

    In each frame a matched filter (+1 on the twin's gripper, -1 on a ring of background around it
    that is not robot in the twin either, 0 elsewhere) is slid over the real region within the
    search window; the best shift moves the prior tip point onto the real gripper. The filter only
    uses the silhouette's *shape*: where the real gripper is comes from the image. Frames whose best
    score is low (gripper hidden or not segmented), or whose best shift is on the window's border
    (the search was clamped), are invalid.

    Args:
        region: ``(T, H, W)`` bool real robot region.
        gripper_masks: ``(T, H, W)`` bool twin gripper silhouette at the current camera.
        robot_masks: ``(T, H, W)`` bool twin robot silhouette at the current camera.
        prior_uv: ``(T, 2)`` the tip point projected by the current camera.
        config: Parameters.

    Returns:
        The tip per frame: ``prior_uv`` + the shift found, with validity.
    """
    config = config or TrackerConfig()
    T, H, W = region.shape
    diagonal = float(np.hypot(H, W))
    search = max(2, round(config.search_fraction * diagonal))
    ring = max(1, round(config.ring_fraction * diagonal))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * ring + 1, 2 * ring + 1))
    uv = np.full((T, 2), np.nan)
    score = np.full(T, np.nan)
    valid = np.zeros(T, dtype=bool)
    reasons = [""] * T
    padded = np.zeros((H + 2 * (search + ring), W + 2 * (search + ring)), dtype=np.float32)
    pad = search + ring
    for t in range(T):
        gripper = gripper_masks[t]
        if gripper.sum() < config.min_pixels or not np.isfinite(prior_uv[t]).all():
            reasons[t] = "gripper not in view"
            continue
        ys, xs = np.nonzero(gripper)
        y0, y1 = max(0, ys.min() - ring), min(H, ys.max() + ring + 1)
        x0, x1 = max(0, xs.min() - ring), min(W, xs.max() + ring + 1)
        crop = gripper[y0:y1, x0:x1].astype(np.uint8)
        around = (cv2.dilate(crop, kernel) > 0) & ~robot_masks[t, y0:y1, x0:x1]
        template = np.where(crop > 0, 1.0 / crop.sum(), 0.0).astype(np.float32)
        if around.any():
            template[around] = -1.0 / around.sum()
        padded[:] = 0
        padded[pad : pad + H, pad : pad + W] = region[t]
        window = padded[y0 + pad - search : y1 + pad + search, x0 + pad - search : x1 + pad + search]
        response = cv2.matchTemplate(window, template, cv2.TM_CCORR)
        row, col = np.unravel_index(int(np.argmax(response)), response.shape)
        score[t] = float(response[row, col])
        if score[t] < config.min_score:
            reasons[t] = f"weak match ({score[t]:.2f})"
            continue
        if row in (0, response.shape[0] - 1) or col in (0, response.shape[1] - 1):
            reasons[t] = "best shift on the search border"
            continue
        drow, dcol = _subpixel(response, int(row), int(col))
        uv[t] = prior_uv[t] + np.array([col + dcol - search, row + drow - search])
        valid[t] = True
    return GripperTrack(uv, valid, score, reasons)
