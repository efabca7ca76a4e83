"""Per-frame helpers of the evidence: frame subsets, a dilation computed only where a mask is, work on two threads."""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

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


def parallel_frames[R](work: Callable[[int], R], count: int) -> list[R]:
    """``[work(t) for t in range(count)]`` on up to two threads (OpenCV releases the GIL; order kept)."""
    workers = min(2, os.cpu_count() or 1, count)
    if workers <= 1:
        return [work(t) for t in range(count)]
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(work, range(count)))


_HELPER: tuple[int, ThreadPoolExecutor] | None = None  # (process id, pool): a forked worker makes its own


def _helper_thread() -> ThreadPoolExecutor:
    global _HELPER
    if _HELPER is None or _HELPER[0] != os.getpid():
        _HELPER = (os.getpid(), ThreadPoolExecutor(1, thread_name_prefix="rebot-split"))
    return _HELPER[1]


def split_in_two(work: Callable[[int, int], None], count: int) -> None:
    """``work(start, stop)`` over ``range(count)`` in two halves at once, the second on a helper thread
    kept for the process (the loss calls this thousands of times: a pool per call would cost more than
    the work). ``work`` must release the GIL (numba ``nogil``, OpenCV) for this to gain. One call when
    the machine has one core or ``count < 2``."""
    if count < 2 or (os.cpu_count() or 1) < 2:
        work(0, count)
        return
    half = count // 2
    second = _helper_thread().submit(work, half, count)
    try:
        work(0, half)
    finally:
        second.result()
