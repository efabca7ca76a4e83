"""Table height from two or more cameras: a plane sweep over their robot-free backgrounds.

The table top is a plane ``z = h`` (world, the robot base frame). Where a pixel of camera *a* looks at the
table, its ray meets that plane at a point that camera *b* shows at the point's projection, so at the right
``h`` camera *b*'s image warped into *a* through the plane matches *a*'s image wherever the table has texture,
and at any other height it is displaced along the epipolar lines. For heights from
``below_fingertips_m`` under the fingertips at the grasp to just above them, every ordered pair of cameras is
scored by the zero-mean normalised cross-correlation (ZNCC) of grey windows (the cameras' exposures and white
balance may differ), block by block of *a*'s image, over the textured pixels whose ray meets the plane within
``radius_m`` of the grasp point. Each block votes for its best height (a parabola through the best three);
the table is the median vote, its standard error the votes' spread (1.4826 MAD) over the square root of
their count. Walls, distractors and what stands on the table match at no one height and vote apart or not at
all; a plain, untextured table gives no votes, and then there is no height here
(:func:`~rebot_lerobot.calibrate.table.episode_table` falls back to the object, then to the fingertip rule).

Unlike the object's lowest point (:mod:`rebot_lerobot.calibrate.table`), whose row is a whole pixel (about
8 mm on the table at DROID's 320x192), thousands of table pixels vote, so it is precise at small frames. It
measures the table around the grasp, not what the object stood on: an object picked from a box or a shelf
is put on the table (the fingertip bound below refuses a table above the fingertips). It needs the cameras
registered to a few millimetres relative to each other: a camera 2-3 cm off moves the plane by centimetres
with votes that still agree, so only cameras that :func:`~rebot_lerobot.calibrate.table.precise_enough`
accepts are passed.

Measured (README, "Replay in the digital twin"): the lab Panda's four fidelity episodes (scenes 0-1, two
cameras at 320x192, the table at z = 0), with the TRUE cameras and robot-free renders: 0.03-0.05 mm; with the
registered cameras (0.2-0.6 cm, 0.12-0.49 degrees off) and the inpainted backgrounds: -0.4 to -1.0 mm (seed 0;
seed 1: -0.1 to +0.8 mm), where the fingertip rule is 17.6 mm high.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rebot_lerobot.calibrate.framewise import evenly_spaced
from rebot_lerobot.camera import CameraCalibration


@dataclass(frozen=True)
class StereoTableConfig:
    """Options of :func:`stereo_table_height`.

    Attributes:
        step_m: Height step of the sweep, metres.
        below_fingertips_m: The sweep starts this far below the lowest fingertip point at the grasp (metres).
        above_fingertips_m: The table may lie at most this far above it.
        sweep_above_m: The sweep ends this far above the fingertips: a table higher than allowed is found
            there and refused, where a sweep that ended below it would let the side lobe of a periodic
            texture (wood grain, tiles) win inside the range.
        radius_m: The table is scored within this horizontal distance of the grasp point, metres.
        window_px: Side of the ZNCC window, pixels (odd).
        block_px: Side of a voting block of the first camera's image, pixels.
        min_texture_levels: A window counts only where both images vary by this standard deviation (grey
            levels, 0-255): a flat patch matches at every height.
        min_valid_fraction: A block is scored at a height only where this fraction of its pixels counts there
            (and votes only where it is scored at half the heights, its best and both neighbours among them).
        min_block_score: A block votes only where its best mean ZNCC reaches this...
        min_peak_margin: ...and exceeds, by this much, its best other local maximum more than...
        distinct_m: ...this far (metres) from its best height.
        min_votes: Votes needed over all camera pairs.
        max_sigma_m: The height's standard error must be below this (metres).
        median_frames: Frames of each camera's backgrounds whose per-pixel median is matched (the arm's
            moving shadow and the inpainting's per-frame guesses average out).
    """

    step_m: float = 0.0005
    below_fingertips_m: float = 0.15
    above_fingertips_m: float = 0.002
    sweep_above_m: float = 0.05
    radius_m: float = 0.35
    window_px: int = 7
    block_px: int = 16
    min_texture_levels: float = 2.0
    min_valid_fraction: float = 0.5
    min_block_score: float = 0.5
    min_peak_margin: float = 0.05
    distinct_m: float = 0.004
    min_votes: int = 8
    max_sigma_m: float = 0.002
    median_frames: int = 9

    def __post_init__(self) -> None:
        if self.step_m <= 0 or self.below_fingertips_m <= 0 or self.radius_m <= 0 or self.max_sigma_m <= 0:
            raise ValueError("step_m, below_fingertips_m, radius_m and max_sigma_m must be > 0")
        if self.window_px < 3 or self.window_px % 2 == 0:
            raise ValueError(f"window_px must be odd and >= 3, got {self.window_px}")
        if self.block_px < self.window_px:
            raise ValueError(f"block_px ({self.block_px}) must be at least window_px ({self.window_px})")
        if not 0 < self.min_valid_fraction <= 1 or not -1 < self.min_block_score < 1:
            raise ValueError("min_valid_fraction must be in (0, 1] and min_block_score in (-1, 1)")
        if self.min_votes < 1 or self.median_frames < 1:
            raise ValueError("min_votes and median_frames must be >= 1")


@dataclass(frozen=True)
class StereoTable:
    """A plane sweep's table height, or why there is none.

    Attributes:
        table_height_m: Table top height (world, metres), or None.
        sigma_m: Its standard error (metres; NaN with fewer than ``min_votes`` votes).
        votes: Blocks that voted, over all camera pairs.
        reason: Why there is no height (None when there is).
    """

    table_height_m: float | None
    sigma_m: float
    votes: int
    reason: str | None


def static_image(backgrounds: np.ndarray, frames: int) -> np.ndarray:
    """``(H, W, 3)`` uint8: the per-pixel median of ``frames`` evenly spaced frames of ``backgrounds``
    (``(T, H, W, 3)``; an ``(H, W, 3)`` image is returned as it is)."""
    backgrounds = np.asarray(backgrounds)
    if backgrounds.ndim == 3:
        return backgrounds
    picks = evenly_spaced(np.arange(len(backgrounds)), frames)
    return np.median(backgrounds[picks], axis=0).round().astype(np.uint8)


def _masked_zncc(a: np.ndarray, b: np.ndarray, valid: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """ZNCC of ``a`` and ``b`` (float32 grey) over ``window`` boxes of ``valid`` pixels, and each box's smaller
    variance (grey levels squared)."""
    weight = valid.astype(np.float32)
    box = (window, window)
    count = cv2.boxFilter(weight, -1, box, normalize=False, borderType=cv2.BORDER_CONSTANT)
    count = np.maximum(count, 1.0)

    def mean(x: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(x * weight, -1, box, normalize=False, borderType=cv2.BORDER_CONSTANT) / count

    mean_a, mean_b = mean(a), mean(b)
    var_a, var_b = mean(a * a) - mean_a**2, mean(b * b) - mean_b**2
    covariance = mean(a * b) - mean_a * mean_b
    zncc = covariance / np.sqrt(np.maximum(var_a, 1e-6) * np.maximum(var_b, 1e-6))
    return zncc, np.minimum(var_a, var_b)


def _pair_scores(
    grey_a: np.ndarray,
    grey_b: np.ndarray,
    camera_a: CameraCalibration,
    camera_b: CameraCalibration,
    heights_m: np.ndarray,
    centre_m: np.ndarray,
    config: StereoTableConfig,
) -> np.ndarray:
    """``(n_heights, n_blocks)`` mean ZNCC of each block of camera a's grey image (float32; NaN at the heights
    where a block has too few counted pixels), camera b's warped into a through the plane at each height.

    The pixels scored are those whose ray meets the horizontal plane through ``centre_m`` (the grasp) within
    ``radius_m`` of it: one set for every height, so a block's scores compare like with like."""
    H, W = camera_a.height, camera_a.width
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))  # centres at integers
    rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(camera_a.K).T
    rays = rays @ camera_a.T_world_from_camera[:3, :3].T  # world directions
    origin = camera_a.T_world_from_camera[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        per_height = 1.0 / rays[..., 2]

    s = (centre_m[2] - origin[2]) * per_height
    point_xy = origin[:2] + s[..., None] * rays[..., :2]
    region = (s > 0) & (np.hypot(*(point_xy - centre_m[:2]).transpose(2, 0, 1)) < config.radius_m)
    block = config.block_px
    # Only the block rows and columns that see the region.
    ys, xs = np.nonzero(region)
    if len(ys) == 0:
        return np.full((len(heights_m), 0), np.nan)
    y0, x0 = ys.min() // block * block, xs.min() // block * block
    y1, x1 = min(H, -(-(ys.max() + 1) // block) * block), min(W, -(-(xs.max() + 1) // block) * block)
    rows, cols = (y1 - y0) // block, (x1 - x0) // block
    y1, x1 = y0 + rows * block, x0 + cols * block
    if rows == 0 or cols == 0:
        return np.full((len(heights_m), 0), np.nan)
    rays, per_height, region = rays[y0:y1, x0:x1], per_height[y0:y1, x0:x1], region[y0:y1, x0:x1]
    T_b = np.linalg.inv(camera_b.T_world_from_camera)
    # b's homogeneous pixel of the plane point along each ray: start + s * along, s the distance parameter
    start = camera_b.K @ (T_b[:3, :3] @ origin + T_b[:3, 3])
    along = rays @ (camera_b.K @ T_b[:3, :3]).T
    grey_a = grey_a[y0:y1, x0:x1]
    min_variance = config.min_texture_levels**2
    scores = np.full((len(heights_m), rows * cols), np.nan)
    for i, height in enumerate(heights_m):
        s = (height - origin[2]) * per_height
        pixel = start + s[..., None] * along
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = pixel[..., :2] / pixel[..., 2:3]
        inside = (region & (s > 0) & (pixel[..., 2] > 0) & (uv[..., 0] >= 0) & (uv[..., 1] >= 0)
                  & (uv[..., 0] <= camera_b.width - 1) & (uv[..., 1] <= camera_b.height - 1))  # fmt: skip
        maps = np.where(inside[..., None], uv, -1.0).astype(np.float32)
        warped = cv2.remap(grey_b, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        zncc, variance = _masked_zncc(grey_a, warped, inside, config.window_px)
        good = inside & (variance > min_variance)
        total = np.where(good, zncc, 0.0).reshape(rows, block, cols, block).sum(axis=(1, 3))
        count = good.reshape(rows, block, cols, block).sum(axis=(1, 3))
        with np.errstate(divide="ignore", invalid="ignore"):
            scores[i] = np.where(count >= config.min_valid_fraction * block**2, total / count, np.nan).ravel()
    return scores


def _votes(scores: np.ndarray, heights_m: np.ndarray, config: StereoTableConfig) -> np.ndarray:
    """Each block's best height (parabola-refined), for the blocks whose best lies inside the
    sweep, reaches ``min_block_score`` and stands ``min_peak_margin`` above every other local maximum more
    than ``distinct_m`` from it (a periodic texture's side lobes: such a block could vote for either)."""
    scores = scores[:, np.isfinite(scores).mean(axis=0) >= 0.5]
    if scores.size == 0:
        return np.zeros(0)
    scores = np.where(np.isfinite(scores), scores, -np.inf)
    columns = np.arange(scores.shape[1])
    best = scores.argmax(axis=0)
    peak = scores[best, columns]
    padded = np.pad(scores, ((1, 1), (0, 0)), constant_values=-np.inf)
    local = (scores >= padded[:-2]) & (scores >= padded[2:])
    far = np.abs(heights_m[:, None] - heights_m[best][None]) > config.distinct_m
    second = np.where(local & far, scores, -np.inf).max(axis=0)
    inside = (best > 0) & (best < len(heights_m) - 1)
    neighbours = inside & np.isfinite(
        scores[np.maximum(best - 1, 0), columns] + scores[np.minimum(best + 1, len(heights_m) - 1), columns]
    )
    keep = neighbours & (peak >= config.min_block_score) & (peak - second >= config.min_peak_margin)
    best, peak, columns = best[keep], peak[keep], columns[keep]
    left, right = scores[best - 1, columns], scores[best + 1, columns]
    curvature = left - 2 * peak + right
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(curvature < 0, 0.5 * (left - right) / curvature, 0.0)
    step = heights_m[1] - heights_m[0]
    return heights_m[best] + np.clip(shift, -0.5, 0.5) * step


def stereo_table_height(
    backgrounds: dict[str, np.ndarray],
    cameras: dict[str, CameraCalibration],
    grasp_point_m: np.ndarray,
    fingertip_z_m: float,
    config: StereoTableConfig | None = None,
) -> StereoTable:
    """The table's height from a plane sweep over two or more cameras (see the module docstring).

    Args:
        backgrounds: Camera -> ``(T, H, W, 3)`` (or ``(H, W, 3)``) uint8 robot-free, object-free images.
        cameras: Camera -> its calibration at the images' size (two or more).
        grasp_point_m: ``(3,)`` the tcp at the grasp (world, metres): the table is scored around it.
        fingertip_z_m: Lowest fingertip point at the grasp, metres: the sweep's upper end.
        config: Options.
    """
    config = config or StereoTableConfig()
    names = sorted(cameras)
    if len(names) < 2:
        return StereoTable(None, float("nan"), 0, f"needs two cameras, got {len(names)}")
    images = {}
    for name in names:
        image = static_image(backgrounds[name], config.median_frames)
        if image.shape != (cameras[name].height, cameras[name].width, 3):
            raise ValueError(f"{name}: background {image.shape[:2]} is not the camera's "
                             f"{cameras[name].height}x{cameras[name].width}")  # fmt: skip
        images[name] = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    low = fingertip_z_m - config.below_fingertips_m
    top = fingertip_z_m + max(config.sweep_above_m, config.above_fingertips_m + config.step_m)
    grasp = np.asarray(grasp_point_m, dtype=np.float64)

    def sweep(heights: np.ndarray) -> np.ndarray:
        """Every ordered camera pair's votes."""
        votes = []
        for a, b in ((a, b) for a in names for b in names if a != b):
            scores = _pair_scores(images[a], images[b], cameras[a], cameras[b], heights, grasp, config)
            votes.append(_votes(scores, heights, config))
        return np.concatenate(votes)

    # Coarse to fine: every block votes over the whole range at COARSE steps, then again at step_m within
    # a few coarse steps of their median (about a third of the work of one fine sweep).
    coarse_step = COARSE * config.step_m
    vote = sweep(np.arange(low, top + 0.5 * coarse_step, coarse_step))
    sigma, reason = _spread(vote, coarse_step, config)
    if reason is None:
        middle = float(np.median(vote))
        fine = np.arange(max(low, middle - 4 * coarse_step), min(top, middle + 4 * coarse_step) + 0.5 * config.step_m,
                         config.step_m)  # fmt: skip
        vote = sweep(fine)
        sigma, reason = _spread(vote, config.step_m, config)
    if reason is not None:
        return StereoTable(None, sigma, len(vote), reason)
    height = float(np.median(vote))
    if height > fingertip_z_m + config.above_fingertips_m:
        reason = (f"{height:.3f} m is above the fingertips at the grasp ({fingertip_z_m:.3f} m): "
                  "the plane found is not the table under the grasp")  # fmt: skip
        return StereoTable(None, sigma, len(vote), reason)
    return StereoTable(height, sigma, len(vote), None)


COARSE = 4
"""The coarse sweep's step, in fine steps."""


def _sigma(votes: np.ndarray, step_m: float) -> float:
    """Standard error of the votes' median: their robust spread over the root of their count, at least the
    rounding of votes on a grid of ``step_m``."""
    spread = 1.4826 * float(np.median(np.abs(votes - np.median(votes))))
    return max(spread, step_m / np.sqrt(12)) / float(np.sqrt(len(votes)))


def _spread(votes: np.ndarray, step_m: float, config: StereoTableConfig) -> tuple[float, str | None]:
    """The votes' standard error (NaN with too few), and why they are refused (None where they are not)."""
    if len(votes) < config.min_votes:
        return float("nan"), (f"{len(votes)} textured table blocks agree with a height (needs {config.min_votes}): "
                              "the table near the grasp is plain or hidden")  # fmt: skip
    sigma = _sigma(votes, step_m)
    if sigma > config.max_sigma_m:
        return sigma, (f"the blocks disagree: height uncertain to {sigma * 1000:.1f} mm "
                       f"(> {config.max_sigma_m * 1000:.1f} mm)")  # fmt: skip
    return sigma, None
