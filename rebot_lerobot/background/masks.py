"""Mask morphology of the background stage: structuring disks, dilation, hysteresis and clean-up.

Masks are bool arrays, ``(H, W)`` for one frame or ``(T, H, W)`` for a video, ``True`` = remove;
radii and areas are in pixels.
"""

from __future__ import annotations

import cv2
import numpy as np


def disk(radius: int) -> np.ndarray:
    """Elliptical structuring element of the given radius in pixels (``2r + 1`` square)."""
    radius = max(0, int(radius))
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def dilate_masks(masks: np.ndarray, radius: int) -> np.ndarray:
    """Dilate each ``(H, W)`` mask of ``(T, H, W)`` bool ``masks`` by ``radius`` pixels."""
    if radius <= 0:
        return masks.copy()
    kernel = disk(radius)
    return np.stack([cv2.dilate(m.astype(np.uint8), kernel) > 0 for m in masks])


def hysteresis(score: np.ndarray, low: float, high: float) -> np.ndarray:
    """Pixels above ``low`` connected (8-neighbourhood) to a pixel above ``high``; ``(H, W)`` bool."""
    weak = (score > low).astype(np.uint8)
    count, labels = cv2.connectedComponents(weak, connectivity=8)
    keep = np.zeros(count, dtype=bool)
    keep[np.unique(labels[score > high])] = True
    keep[0] = False
    return keep[labels]


def remove_small_components(mask: np.ndarray, min_area: int) -> np.ndarray:
    """``mask`` without 8-connected components smaller than ``min_area`` pixels."""
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = stats[:, cv2.CC_STAT_AREA] >= min_area
    keep[0] = False
    return keep[labels]


def fill_small_holes(mask: np.ndarray, max_area: int) -> np.ndarray:
    """``mask`` with enclosed background holes up to ``max_area`` pixels filled (gaps inside the robot)."""
    _, labels, stats, _ = cv2.connectedComponentsWithStats((~mask).astype(np.uint8), connectivity=4)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    small = stats[:, cv2.CC_STAT_AREA] <= max_area
    small[border] = False
    small[0] = False  # label 0 is the mask itself
    return mask | small[labels]


def temporal_close(masks: np.ndarray) -> np.ndarray:
    """Fill one-frame drop-outs: a pixel masked in both neighbours of frame ``t`` is masked in ``t``."""
    closed = masks.copy()
    if masks.shape[0] >= 3:
        closed[1:-1] |= masks[:-2] & masks[2:]
    return closed


def add_seen_elsewhere(masks: np.ndarray, extra: np.ndarray) -> np.ndarray:
    """``masks | extra``, ``(T, H, W)`` bool, except at pixels the union would hide in every frame that
    ``masks`` alone leaves visible in some: there the extra pixels are dropped, since a temporal fill
    has nothing to put in their place (a shadow that never leaves a pixel is part of what is seen there).
    """
    union = masks | extra
    keep_visible = union.all(axis=0) & ~masks.all(axis=0)
    if keep_visible.any():
        union[:, keep_visible] = masks[:, keep_visible]
    return union
