"""The inpainter interface and the default inpainter: fill masked pixels with the background behind them.

* :class:`InpaintResult` and the :class:`Inpainter` protocol: what every inpainter returns and provides.
* :class:`TemporalInpainter` (default): a masked pixel is filled from the frames in which the same
  scene point is visible (static camera: one clean plate, the per-pixel median of visible samples;
  moving camera: neighbouring frames aligned with Farneback optical flow, see
  :mod:`~rebot_lerobot.background.motion`). Only pixels never visible in any frame are filled spatially
  (``cv2.inpaint`` Telea), and this is reported in the result. A per-frame per-channel gain/offset,
  fitted on unmasked pixels, makes the fill follow the camera's auto-exposure, so filled regions flicker
  no more than the real background.

The baselines it is measured against (per-frame ``cv2.inpaint``, optional ProPainter) are in
:mod:`~rebot_lerobot.background.inpaint_baselines`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from rebot_lerobot.background.arrays import (
    VideoLike,
    as_video,
    check_masks,
    evenly_spaced,
    fit_channel_affine,
    params_of,
)
from rebot_lerobot.background.motion import corner_shift, global_motion, gray_small


@dataclass
class InpaintResult:
    """Background video and what was needed to make it.

    Attributes:
        background: ``(T, H, W, 3)`` uint8 RGB, the video without robot and objects.
        never_seen: ``(T, H, W)`` bool, masked pixels that no frame shows and were filled spatially.
        spatial_fill_used: Whether any pixel was filled spatially (a guess, not an observation).
        camera_moving: Whether camera motion was detected (flow-aligned filling used).
        gains: ``(T, 3, 2)`` per-frame per-channel ``(gain, offset)`` applied to the fill, or ``None``.
        info: Extra JSON-serialisable diagnostics.
    """

    background: np.ndarray
    never_seen: np.ndarray
    spatial_fill_used: bool
    camera_moving: bool = False
    gains: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def never_seen_count(self) -> np.ndarray:
        """``(T,)`` int, spatially filled pixels per frame."""
        return self.never_seen.reshape(self.never_seen.shape[0], -1).sum(axis=1)

    @property
    def never_seen_fraction(self) -> np.ndarray:
        """``(T,)`` float, spatially filled pixels per frame as a fraction of the frame area."""
        H, W = self.never_seen.shape[1:]
        return self.never_seen_count / float(H * W)

    def summary(self) -> dict[str, Any]:
        """JSON-serialisable metadata (for ``meta.json`` and the cache)."""
        fraction = self.never_seen_fraction
        return {
            "spatial_fill_used": bool(self.spatial_fill_used),
            "camera_moving": bool(self.camera_moving),
            "never_seen_fraction_max": float(fraction.max(initial=0.0)),
            "never_seen_fraction_mean": float(fraction.mean()) if fraction.size else 0.0,
            "never_seen_fraction": [round(float(f), 6) for f in fraction],
            "never_seen_count": [int(c) for c in self.never_seen_count],
            **self.info,
        }


@runtime_checkable
class Inpainter(Protocol):
    """Removes masked content from a video."""

    def inpaint(self, frames: VideoLike, masks: np.ndarray) -> InpaintResult:
        """Background video.

        Args:
            frames: ``(T, H, W, 3)`` uint8 RGB.
            masks: ``(T, H, W)`` bool, ``True`` = fill.

        Returns:
            The filled video and its metadata.
        """
        ...

    def params(self) -> dict[str, Any]:
        """JSON-serialisable parameters; part of the background cache key."""
        ...


# --------------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------------


def masked_median(values: np.ndarray, valid: np.ndarray, rows: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel median of the valid samples.

    Values are quantised to 1/16 of a level in uint16 (invalid samples sort last as 65535): sorting
    uint16 is several times faster than ``np.nanmedian`` and the error is far below one level.

    Args:
        values: ``(N, H, W, C)`` samples in 0..4095 (uint8 frames or exposure-normalised floats).
        valid: ``(N, H, W)`` bool.
        rows: Image rows per block (bounds memory).

    Returns:
        ``(median, seen)``: ``(H, W, C)`` float32 (0 where unseen) and ``(H, W)`` bool.
    """
    H, W, C = values.shape[1:]
    median = np.zeros((H, W, C), dtype=np.float32)
    seen = valid.any(axis=0)
    for y0 in range(0, H, rows):
        block = np.clip(np.round(values[:, y0 : y0 + rows].astype(np.float32) * 16.0), 0, 65534).astype(np.uint16)
        ok = valid[:, y0 : y0 + rows]
        block[~ok] = 65535
        block.sort(axis=0)
        n = ok.sum(axis=0)
        lo = np.maximum((n - 1) // 2, 0)[None, :, :, None].repeat(C, axis=-1)
        hi = np.maximum(n // 2, 0)[None, :, :, None].repeat(C, axis=-1)
        pair = np.take_along_axis(block, lo, 0)[0].astype(np.float32) + np.take_along_axis(block, hi, 0)[0]
        median[y0 : y0 + rows] = np.where((n > 0)[..., None], pair / 32.0, 0.0)
    return median, seen


def feather_alpha(mask: np.ndarray, width: float) -> np.ndarray:
    """``(H, W)`` float32 blend weight of the fill: 1 in ``mask``, ramping to 0 over ``width`` px outside it.

    The whole mask is replaced (its edge may still hold robot pixels); the ramp lies on unmasked pixels,
    which are background in both the frame and the fill, so blending them only hides the seam.
    """
    if width <= 0:
        return mask.astype(np.float32)
    outside = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 3)
    return np.clip(1.0 - (outside - 1.0) / float(width), 0.0, 1.0).astype(np.float32)


def telea(image: np.ndarray, hole: np.ndarray, radius: int) -> np.ndarray:
    """``cv2.inpaint`` (Telea) of ``hole`` ``(H, W)`` bool in ``image`` ``(H, W, 3)`` uint8."""
    if not hole.any():
        return image.copy()
    return cv2.inpaint(np.ascontiguousarray(image), hole.astype(np.uint8) * 255, radius, cv2.INPAINT_TELEA)


# --------------------------------------------------------------------------------------------------
# Temporal inpainter
# --------------------------------------------------------------------------------------------------


@dataclass
class TemporalInpainter:
    """Fill from other frames first, spatially only where nothing was ever visible.

    Static camera (the common case for robot datasets): the fill is one clean plate, the per-pixel median
    of the exposure-normalised visible samples, so it cannot flicker; each frame gets the plate through
    its own per-channel gain/offset (fitted on its unmasked pixels) so that it follows auto-exposure.
    Pixels masked in every frame are filled on the plate with Telea, once, hence identically in all frames.

    Moving camera (detected with Farneback flow on unmasked pixels): each frame is filled from its
    ``flow_window`` neighbours on either side, warped by per-frame homographies estimated from the flow
    (RANSAC on unmasked pixels), gain-matched and median-combined; remaining holes use Telea per frame
    (this path has no temporal smoothing: its spatial fill may flicker, and it is flagged per frame).

    The whole mask is replaced; a ``feather_px`` ramp outside it blends fill and frame to hide the seam.

    Attributes:
        telea_radius: ``cv2.inpaint`` neighbourhood radius for never-seen pixels, pixels.
        feather_px: Width of the blend ramp outside the mask, pixels.
        max_plate_frames: Frames sampled evenly for the clean plate (others only fill what these miss).
        gain_correction: Fit and apply per-frame per-channel gain/offset.
        motion_threshold_px: Camera displacement (full-resolution pixels, image corners under the global
            motion fitted to unmasked flow, see :meth:`camera_motion`) above which the camera counts as moving.
        flow_long_side: Long side of the images flow is computed on, pixels.
        flow_window: Neighbouring frames on each side used with a moving camera.
        local_gain_sigma_px: Scale (Gaussian sigma, full-resolution pixels) of the smooth spatial gain that
            follows local illumination changes; 0 disables it.
    """

    telea_radius: int = 5
    feather_px: float = 3.0
    max_plate_frames: int = 64
    gain_correction: bool = True
    motion_threshold_px: float = 0.75
    flow_long_side: int = 320
    flow_window: int = 6
    local_gain_sigma_px: float = 0.0

    def params(self) -> dict[str, Any]:
        """Parameters for the cache key."""
        return params_of(self)

    def inpaint(self, frames: VideoLike, masks: np.ndarray) -> InpaintResult:
        """Background video; see the class docstring.

        Raises:
            BackgroundError: Frames or masks of the wrong shape.
        """
        video = as_video(frames)
        masks = check_masks(masks, video)
        motion = self.camera_motion(video, masks)
        if motion > self.motion_threshold_px:
            result = self._inpaint_moving(video, masks)
        else:
            result = self._inpaint_static(video, masks)
        result.info["camera_motion_px"] = round(float(motion), 3)
        return result

    # -- camera motion ------------------------------------------------------------------------------

    def _flow_size(self, height: int, width: int) -> tuple[int, int]:
        scale = min(1.0, self.flow_long_side / max(height, width))
        return max(16, round(width * scale)), max(16, round(height * scale))

    def camera_motion(self, video: np.ndarray, masks: np.ndarray, samples: int = 8) -> float:
        """Largest camera displacement (full-resolution px) between sampled frames and their predecessor or frame 0.

        A global homography is fitted to the Farneback flow of pixels unmasked in both frames (so the
        robot's own motion is ignored), and kept only if warping with it explains the images better
        than no motion: flow near moving objects or in flat areas then cannot fake a moving camera.
        Comparing with frame 0, not the previous frame, also catches slow drift.
        """
        T, H, W = masks.shape
        if T < 2:
            return 0.0
        size = self._flow_size(H, W)
        scale = W / size[0]
        largest = 0.0
        sampled = evenly_spaced(T, samples + 1)[1:]
        # Consecutive pairs measure fast motion (small steps, easy for flow), pairs with frame 0 slow drift.
        for a, b in [(t - 1, t) for t in sampled] + [(0, t) for t in sampled]:
            first, other = gray_small(video[a], size), gray_small(video[b], size)
            valid = cv2.resize((~(masks[a] | masks[b])).astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
            if valid.sum() < 64:
                continue
            gain, offset = fit_channel_affine(other[..., None], first[..., None], valid)  # exposure changes
            other = np.clip(other * gain[0] + offset[0], 0, 255).astype(np.uint8)
            matrix = global_motion(first, other, valid)
            if matrix is None or not self._motion_explains(first, other, valid, matrix):
                continue
            largest = max(largest, corner_shift(matrix, *size) * scale)
        return largest

    @staticmethod
    def _motion_explains(first: np.ndarray, other: np.ndarray, valid: np.ndarray, matrix: np.ndarray) -> bool:
        """Whether ``other`` warped back by ``matrix`` matches ``first`` clearly better than ``other`` itself."""
        h, w = first.shape
        back = cv2.warpPerspective(other, np.linalg.inv(matrix), (w, h), flags=cv2.INTER_LINEAR)
        inside = cv2.warpPerspective(np.ones_like(other), np.linalg.inv(matrix), (w, h)) > 0
        both = valid & inside
        if both.sum() < 64:
            return False
        still = float(np.mean(np.abs(first[both].astype(np.float32) - other[both])))
        moved = float(np.mean(np.abs(first[both].astype(np.float32) - back[both])))
        return moved < 0.8 * still

    # -- static camera ------------------------------------------------------------------------------

    def _plate(self, video: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Clean plate ``(H, W, 3)`` float32 at the plate's exposure, ``seen (H, W)``, gains ``(T, 3, 2)``."""
        T = video.shape[0]
        idx = evenly_spaced(T, self.max_plate_frames)
        plate, seen = masked_median(video[idx], valid[idx])
        gains = self._gains(video, valid, plate, seen)
        if self.gain_correction:
            # Second pass on exposure-normalised samples, so bright and dark frames agree in the median.
            plate, seen = masked_median(self._normalise(video[idx], gains[idx]), valid[idx])
            gains = self._gains(video, valid, plate, seen)
        rest = np.setdiff1d(np.arange(T), idx)
        if rest.size:  # pixels the sampled frames never show but other frames do: their mean
            total = np.zeros_like(plate)
            count = np.zeros(plate.shape[:2], dtype=np.float32)
            for t in rest:
                new = valid[t] & ~seen
                if new.any():
                    total[new] += self._normalise(video[t : t + 1], gains[t : t + 1])[0][new]
                    count[new] += 1
            extra = count > 0
            plate[extra] = total[extra] / count[extra, None]
            seen |= extra
        return plate, seen, gains

    def _gains(self, video: np.ndarray, valid: np.ndarray, plate: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """``(T, 3, 2)`` per-frame ``frame ≈ gain * plate + offset`` on visible, plate-covered pixels."""
        gains = np.zeros((video.shape[0], 3, 2))
        gains[:, :, 0] = 1.0
        if not self.gain_correction:
            return gains
        for t in range(video.shape[0]):
            gain, offset = fit_channel_affine(plate, video[t], valid[t] & seen)
            gains[t, :, 0], gains[t, :, 1] = gain, offset
        return gains

    def _local_gain(self, frame: np.ndarray, fill: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """``(H, W, 3)`` float32 smooth multiplicative correction of ``fill`` towards ``frame``.

        The global gain misses illumination that changes across the image as the robot moves (its shade,
        light bounced off it) and the camera's non-linear tone response: the per-channel log ratio
        ``frame / fill`` on ``valid`` pixels is smoothed by normalised convolution (Gaussian of
        ``local_gain_sigma_px``), which also extends it into the masked area. Saturated pixels are ignored.
        """
        H, W = valid.shape
        step = max(1, round(self.local_gain_sigma_px / 4))  # coarse grid: the field is low-frequency
        size = (max(1, W // step), max(1, H // step))
        ok = valid & (frame.max(axis=-1) < 250) & (frame.min(axis=-1) > 5)
        ratio = np.log((frame.astype(np.float32) + 1.0) / (np.maximum(fill, 0.0) + 1.0))
        weight = cv2.resize(ok.astype(np.float32), size, interpolation=cv2.INTER_AREA)
        field = cv2.resize(ratio * ok[..., None], size, interpolation=cv2.INTER_AREA)
        sigma = self.local_gain_sigma_px / step
        weight = cv2.GaussianBlur(weight, (0, 0), sigma)
        field = cv2.GaussianBlur(field, (0, 0), sigma) / np.maximum(weight, 1e-3)[..., None]
        field *= np.clip(weight / 0.05, 0.0, 1.0)[..., None]  # fade to the global gain far from evidence
        field = cv2.resize(np.clip(field, -0.4, 0.4), (W, H), interpolation=cv2.INTER_LINEAR)
        return np.exp(field).astype(np.float32)

    @staticmethod
    def _normalise(frames: np.ndarray, gains: np.ndarray) -> np.ndarray:
        """Frames ``(N, H, W, 3)`` mapped to the plate exposure by inverting their gains ``(N, 3, 2)``."""
        gain = gains[:, None, None, :, 0].astype(np.float32)
        offset = gains[:, None, None, :, 1].astype(np.float32)
        out = frames.astype(np.float32)  # in place from here: frames are large, temporaries cost more
        out -= offset
        out /= np.maximum(gain, 1e-3)
        return np.clip(out, 0.0, 4095.0, out=out)

    def _inpaint_static(self, video: np.ndarray, masks: np.ndarray) -> InpaintResult:
        T, H, W = masks.shape
        valid = ~masks
        plate, seen, gains = self._plate(video, valid)
        never = ~seen
        plate_u8 = telea(np.clip(np.round(plate), 0, 255).astype(np.uint8), never, self.telea_radius)
        plate = np.where(never[..., None], plate_u8.astype(np.float32), plate)
        background = np.empty_like(video)
        for t in range(T):
            fill = plate * gains[t, :, 0].astype(np.float32) + gains[t, :, 1].astype(np.float32)
            if self.gain_correction and self.local_gain_sigma_px > 0:
                fill *= self._local_gain(video[t], fill, ~masks[t] & seen)
            alpha = feather_alpha(masks[t], self.feather_px)[..., None]
            blended = video[t].astype(np.float32) * (1.0 - alpha) + fill * alpha
            background[t] = np.clip(np.round(blended), 0, 255).astype(np.uint8)
        never_seen = np.broadcast_to(never, (T, H, W)) & masks
        return InpaintResult(
            background=background,
            never_seen=np.ascontiguousarray(never_seen),
            spatial_fill_used=bool(never_seen.any()),
            camera_moving=False,
            gains=gains,
            info={"method": "static_plate"},
        )

    # -- moving camera ------------------------------------------------------------------------------

    def _homographies(self, video: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """``(T, 3, 3)`` maps from frame ``t`` pixels to frame 0 pixels (chained consecutive estimates)."""
        T, H, W = masks.shape
        size = self._flow_size(H, W)
        sx, sy = W / size[0], H / size[1]
        to_full = np.diag([sx, sy, 1.0])
        grays = [gray_small(f, size) for f in video]
        valid = [cv2.resize((~m).astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0 for m in masks]
        out = np.tile(np.eye(3), (T, 1, 1))
        for t in range(1, T):
            found = global_motion(grays[t], grays[t - 1], valid[t] & valid[t - 1])
            step = np.eye(3) if found is None else to_full @ found @ np.linalg.inv(to_full)
            out[t] = out[t - 1] @ step
        return out

    def _inpaint_moving(self, video: np.ndarray, masks: np.ndarray) -> InpaintResult:
        T, H, W = masks.shape
        homographies = self._homographies(video, masks)
        background = np.empty_like(video)
        never_seen = np.zeros((T, H, W), dtype=bool)
        for t in range(T):
            sources = [s for s in range(max(0, t - self.flow_window), min(T, t + self.flow_window + 1)) if s != t]
            warped, warped_valid = [], []
            for s in sources:
                matrix = np.linalg.inv(homographies[t]) @ homographies[s]
                image = cv2.warpPerspective(video[s], matrix, (W, H), flags=cv2.INTER_LINEAR)
                ok = cv2.warpPerspective((~masks[s]).astype(np.uint8), matrix, (W, H), flags=cv2.INTER_NEAREST) > 0
                if self.gain_correction:  # match each source to this frame's exposure
                    gain, offset = fit_channel_affine(image, video[t], ok & ~masks[t], max_samples=5000)
                    image = np.clip(image * gain + offset, 0, 255)
                warped.append(image)
                warped_valid.append(ok)
            if warped:
                fill, seen = masked_median(np.stack(warped), np.stack(warped_valid))
            else:
                fill, seen = np.zeros((H, W, 3), np.float32), np.zeros((H, W), bool)
            alpha = feather_alpha(masks[t], self.feather_px)
            alpha[~masks[t] & ~seen] = 0.0  # the seam ramp only where the neighbours show the scene
            blended = video[t].astype(np.float32) * (1.0 - alpha[..., None]) + fill * alpha[..., None]
            frame = np.clip(np.round(blended), 0, 255).astype(np.uint8)
            never_seen[t] = masks[t] & ~seen
            background[t] = telea(frame, never_seen[t], self.telea_radius)
        return InpaintResult(
            background=background,
            never_seen=never_seen,
            spatial_fill_used=bool(never_seen.any()),
            camera_moving=True,
            gains=None,  # per source frame, not per output frame
            info={"method": "flow_aligned", "flow_window": self.flow_window},
        )
