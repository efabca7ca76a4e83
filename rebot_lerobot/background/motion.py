"""Camera motion between two frames: Farneback optical flow and the global homography fitted to it.

Used by :class:`~rebot_lerobot.background.inpaint.TemporalInpainter` to detect a moving camera and to align
neighbouring frames. Images are gray uint8 at a reduced size; displacements are in pixels of that size.
"""

from __future__ import annotations

import cv2
import numpy as np


def gray_small(frame: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Gray ``(h, w)`` uint8 of RGB ``frame`` resized to ``size`` ``(w, h)`` pixels (area interpolation)."""
    return cv2.resize(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY), size, interpolation=cv2.INTER_AREA)


def _flow(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Farneback flow ``(h, w, 2)`` from gray image ``a`` to ``b``; pyramid and window scaled to the size."""
    side = min(a.shape[:2])
    levels = int(np.clip(np.log2(side / 24.0), 1, 4))
    window = 21 if side >= 200 else 13 if side >= 100 else 9
    return cv2.calcOpticalFlowFarneback(a, b, None, 0.5, levels, window, 3, 5, 1.1, 0)


def global_motion(a: np.ndarray, b: np.ndarray, valid: np.ndarray) -> np.ndarray | None:
    """Homography ``(3, 3)`` mapping pixels of gray ``a`` to ``b``, from Farneback flow on ``valid`` pixels.

    ``None`` when too few pixels are valid or RANSAC fails.
    """
    flow = _flow(a, b)
    step = max(1, min(a.shape[:2]) // 48)
    ys, xs = np.mgrid[0 : a.shape[0] : step, 0 : a.shape[1] : step]
    keep = valid[ys, xs]
    if keep.sum() < 16:
        return None
    src = np.stack([xs[keep], ys[keep]], axis=-1).astype(np.float32)
    dst = src + flow[ys[keep], xs[keep]]
    matrix, _ = cv2.findHomography(src, dst, cv2.RANSAC, 1.0)
    return matrix


def corner_shift(matrix: np.ndarray, width: int, height: int) -> float:
    """Mean displacement in pixels of the image corners under ``matrix``."""
    corners = np.float32([[0, 0], [width - 1, 0], [0, height - 1], [width - 1, height - 1]])[None]
    moved = cv2.perspectiveTransform(corners, matrix)
    return float(np.linalg.norm(moved - corners, axis=-1).mean())
