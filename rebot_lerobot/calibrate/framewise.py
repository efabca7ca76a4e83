"""Per-frame helpers of the evidence: frame subsets, image sizes, a dilation computed only where a mask is."""

from __future__ import annotations

import cv2
import numpy as np


def level_size(width: int, height: int, long_side: int) -> tuple[int, int]:
    """Width and height (pixels) of a ``width`` x ``height`` image scaled to ``long_side`` (never up, at least 8)."""
    scale = min(1.0, long_side / max(width, height))
    return max(8, round(width * scale)), max(8, round(height * scale))


def evenly_spaced(items: np.ndarray, count: int) -> np.ndarray:
    """At most ``count`` of ``items`` (1-D), evenly spread, the first and the last included, in order."""
    if len(items) <= count:
        return items
    return items[np.unique(np.linspace(0, len(items) - 1, count).round().astype(int))]


def dilate_sparse(mask: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: ``cv2.dilate`` of a bool mask by ``kernel``, computed only around the mask's pixels.

    Exactly the full-image dilation: outside the mask's bounding box grown by the kernel's reach nothing is
    set, and inside it every output pixel sees the same input (what lies beyond is empty either way).
    """
    out = np.zeros(mask.shape, dtype=bool)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if not len(rows):
        return out
    ry, rx = kernel.shape[0] // 2 + 1, kernel.shape[1] // 2 + 1
    y0, y1 = max(0, rows[0] - ry), min(mask.shape[0], rows[-1] + ry + 1)
    x0, x1 = max(0, cols[0] - rx), min(mask.shape[1], cols[-1] + rx + 1)
    out[y0:y1, x0:x1] = cv2.dilate(mask[y0:y1, x0:x1].astype(np.uint8), kernel) > 0
    return out
