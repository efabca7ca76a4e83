"""One manipulated object from a prompt point: GrabCut in one frame, then followed through the video.

:func:`grabcut_from_point` segments the object under a pixel; :class:`ObjectPointSegmenter` moves that
mask with the gripper track while grasped, or by masked template matching, and holds it at rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from rebot_lerobot.background import BackgroundError
from rebot_lerobot.background.arrays import VideoLike, as_video, params_of
from rebot_lerobot.background.masks import dilate_masks, fill_small_holes
from rebot_lerobot.background.segment import SegmentHints


def grabcut_from_point(image: np.ndarray, point: tuple[float, float], box_half: int, iterations: int) -> np.ndarray:
    """``(H, W)`` bool mask of the object under ``point`` ``(u, v)`` in ``image`` ``(H, W, 3)`` uint8.

    GrabCut is seeded with a box of half-size ``box_half`` around the point (outside = background),
    a sure-foreground disk at the point and a probable-foreground disk of a third of the box.
    """
    H, W = image.shape[:2]
    u, v = round(point[0]), round(point[1])
    if not (0 <= u < W and 0 <= v < H):
        raise BackgroundError(f"object point {point} is outside the {W}x{H} frame")
    gc = np.full((H, W), cv2.GC_BGD, dtype=np.uint8)
    y0, y1, x0, x1 = max(0, v - box_half), min(H, v + box_half), max(0, u - box_half), min(W, u + box_half)
    gc[y0:y1, x0:x1] = cv2.GC_PR_BGD
    cv2.circle(gc, (u, v), max(2, box_half // 3), cv2.GC_PR_FGD, -1)
    cv2.circle(gc, (u, v), max(1, box_half // 12), cv2.GC_FGD, -1)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.grabCut(image, gc, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
    fg = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
    _, labels = cv2.connectedComponents(fg.astype(np.uint8), connectivity=8)
    fg = labels == labels[v, u]  # the component under the prompt; GrabCut may add stray blobs
    return fill_small_holes(fg, H * W)


def _shift_mask(mask: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """``mask`` translated by ``(dx, dy)`` pixels, zeros shifted in."""
    matrix = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(mask.astype(np.uint8), matrix, mask.shape[::-1], flags=cv2.INTER_NEAREST) > 0


@dataclass
class ObjectPointSegmenter:
    """One manipulated object from a prompt point, followed through the video.

    The object is GrabCut-segmented in ``hints.object_frame`` around ``hints.object_point``; its
    translation in every other frame comes from ``hints.gripper_track`` while grasped (between
    ``grasp_frame`` and ``release_frame``), or else from masked template matching against the prompt
    frame. Outside ``[grasp_frame, release_frame]`` the object rests: the translation is held.

    Attributes:
        box_fraction: GrabCut box half-size as a fraction of the shorter image side.
        grabcut_iterations: GrabCut iterations.
        search_px: Template search radius per frame, pixels.
        stay_tolerance: RMS difference (RGB levels) within which the object counts as still in place.
        lost_tolerance: RMS difference above which no match is trusted (occluded): the position is held.
        margin_px: Final dilation, pixels.
    """

    box_fraction: float = 0.2
    grabcut_iterations: int = 4
    search_px: int = 40
    stay_tolerance: float = 12.0
    lost_tolerance: float = 45.0
    margin_px: int = 4

    def params(self) -> dict[str, Any]:
        """Parameters for the cache key."""
        return params_of(self)

    def segment(self, frames: VideoLike, hints: SegmentHints | None = None) -> np.ndarray:
        """``(T, H, W)`` bool object masks.

        Raises:
            BackgroundError: No ``hints.object_point``, or ``object_frame`` out of range.
        """
        video = as_video(frames)
        T, H, W = video.shape[:3]
        if hints is None or hints.object_point is None:
            raise BackgroundError("ObjectPointSegmenter needs hints.object_point (u, v) in hints.object_frame")
        k = hints.object_frame
        if not 0 <= k < T:
            raise BackgroundError(f"object_frame {k} out of range for {T} frames")
        box_half = max(4, round(self.box_fraction * min(H, W)))
        base = grabcut_from_point(video[k], hints.object_point, box_half, self.grabcut_iterations)
        offsets = self._offsets(video, base, hints)
        masks = np.stack([_shift_mask(base, int(dx), int(dy)) for dx, dy in offsets])
        return dilate_masks(masks, self.margin_px)

    def _offsets(self, video: np.ndarray, base: np.ndarray, hints: SegmentHints) -> np.ndarray:
        """``(T, 2)`` integer translation ``(dx, dy)`` of the object relative to the prompt frame."""
        T = video.shape[0]
        k = hints.object_frame
        first = 0 if hints.grasp_frame is None else hints.grasp_frame
        last = T - 1 if hints.release_frame is None else hints.release_frame
        offsets = np.zeros((T, 2), dtype=int)
        if hints.gripper_track is not None:
            track = np.asarray(hints.gripper_track, dtype=np.float64)
            anchor = track[int(np.clip(k, first, last))]
            for t in range(T):
                offsets[t] = np.round(track[int(np.clip(t, first, last))] - anchor)
            return offsets
        ys, xs = np.nonzero(base)
        if ys.size == 0:
            return offsets
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        template = video[k, y0:y1, x0:x1]
        template_mask = base[y0:y1, x0:x1].astype(np.uint8)
        for order in (range(k + 1, T), range(k - 1, -1, -1)):
            previous = np.zeros(2, dtype=int)
            for t in order:
                if t < first or t > last:  # at rest: hold the translation of the nearest moving frame
                    offsets[t] = previous
                    continue
                previous = self._match(video[t], template, template_mask, (x0, y0), previous)
                offsets[t] = previous
        return offsets

    def _match(
        self, frame: np.ndarray, template: np.ndarray, mask: np.ndarray, origin: tuple[int, int], guess: np.ndarray
    ) -> np.ndarray:
        """Translation of ``template`` in ``frame`` near ``origin + guess`` by masked SSD.

        The object stays at ``guess`` while it still matches there within ``stay_tolerance`` (at rest), and
        keeps ``guess`` when no position matches within ``lost_tolerance`` (hidden by the gripper).
        """
        H, W = frame.shape[:2]
        th, tw = template.shape[:2]
        x0, y0 = origin[0] + int(guess[0]) - self.search_px, origin[1] + int(guess[1]) - self.search_px
        sx0, sy0 = max(0, x0), max(0, y0)
        sx1, sy1 = min(W, x0 + tw + 2 * self.search_px), min(H, y0 + th + 2 * self.search_px)
        if sx1 - sx0 < tw or sy1 - sy0 < th:
            return guess
        result = cv2.matchTemplate(frame[sy0:sy1, sx0:sx1], template, cv2.TM_SQDIFF, mask=mask)
        result /= max(1.0, float(mask.sum()) * template.shape[2])  # mean squared difference per value
        gx, gy = origin[0] + int(guess[0]) - sx0, origin[1] + int(guess[1]) - sy0
        if 0 <= gy < result.shape[0] and 0 <= gx < result.shape[1] and result[gy, gx] <= self.stay_tolerance**2:
            return guess
        lowest, _, best, _ = cv2.minMaxLoc(result)
        if lowest > self.lost_tolerance**2:
            return guess
        return np.array([sx0 + best[0] - origin[0], sy0 + best[1] - origin[1]], dtype=int)
