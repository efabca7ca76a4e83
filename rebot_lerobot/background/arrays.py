"""Array helpers shared by every segmenter and inpainter of the background stage.

The frames they accept (:data:`VideoLike`) and their shape checks, the parameter dict that goes into the
background cache key, even frame sampling, and the exposure and colour helpers (a robust per-channel
affine fit that follows the camera's auto-exposure, RGB to CIE Lab).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from rebot_lerobot.background import BackgroundError
from rebot_lerobot.frames import Frames

VideoLike = np.ndarray | Sequence[np.ndarray] | Frames
"""Frames accepted by the background stage: an array ``(T, H, W, 3)`` uint8 or a sequence of frames."""


def params_of(obj: Any) -> dict[str, Any]:
    """``{"type": class name, **fields}`` of a parameter dataclass, paths as strings."""
    values = {key: (str(value) if isinstance(value, Path) else value) for key, value in asdict(obj).items()}
    return {"type": type(obj).__name__, **values}


def evenly_spaced(count: int, limit: int) -> np.ndarray:
    """Up to ``limit`` indices spread evenly over ``range(count)``."""
    if count <= limit:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, limit).round().astype(int))


def as_video(frames: VideoLike) -> np.ndarray:
    """Stack frames into one ``(T, H, W, 3)`` uint8 array.

    Raises:
        BackgroundError: No frames, or frames that are not ``(H, W, 3)`` uint8 of one size.
    """
    if isinstance(frames, np.ndarray):
        video = frames
    else:
        listed = list(frames)
        if not listed:
            raise BackgroundError("no frames given")
        shapes = {np.asarray(f).shape for f in listed}
        if len(shapes) != 1:
            raise BackgroundError(f"frames differ in shape: {sorted(shapes)}")
        video = np.stack([np.asarray(f) for f in listed])
    if video.ndim != 4 or video.shape[-1] != 3 or video.shape[0] == 0:
        raise BackgroundError(f"expected frames (T, H, W, 3), got shape {video.shape}")
    if video.dtype != np.uint8:
        raise BackgroundError(f"expected uint8 frames, got {video.dtype}")
    return video


def check_masks(masks: np.ndarray, video: np.ndarray, name: str = "masks") -> np.ndarray:
    """``masks`` as ``(T, H, W)`` bool matching ``video`` ``(T, H, W, 3)``; raises BackgroundError otherwise."""
    masks = np.asarray(masks)
    if masks.shape != video.shape[:3]:
        raise BackgroundError(f"{name} shape {masks.shape} does not match frames {video.shape[:3]}")
    return masks.astype(bool, copy=False)


def fit_channel_affine(
    src: np.ndarray, dst: np.ndarray, valid: np.ndarray, max_samples: int = 20000, trim: float = 0.2
) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel ``dst ≈ gain * src + offset`` fitted on ``valid`` pixels, robust to outliers.

    Used to follow auto-exposure: the real camera brightens when the dark robot leaves the view.

    Args:
        src: ``(H, W, C)`` image, any numeric dtype.
        dst: ``(H, W, C)`` image of the same shape.
        valid: ``(H, W)`` bool, pixels where ``src`` and ``dst`` show the same surface.
        max_samples: Pixels used (an even subsample): the fit is global, a few thousand suffice.
        trim: Fraction of the largest residuals dropped before the second, final fit.

    Returns:
        ``(gain, offset)``, each ``(C,)`` float64. Identity when fewer than 64 valid pixels.
    """
    channels = src.shape[-1]
    index = np.flatnonzero(valid.ravel())
    if index.size < 64:
        return np.ones(channels), np.zeros(channels)
    if index.size > max_samples:
        index = index[:: index.size // max_samples]
    x = src.reshape(-1, channels)[index].astype(np.float64)
    y = dst.reshape(-1, channels)[index].astype(np.float64)
    gain, offset = np.ones(channels), np.zeros(channels)
    for c in range(channels):
        keep = np.ones(x.shape[0], dtype=bool)
        for _ in range(2):
            xc, yc = x[keep, c], y[keep, c]
            var = float(np.var(xc))
            if var < 1e-6:  # a flat channel carries no gain information: fit the offset only
                g, o = 1.0, float(np.mean(yc - xc))
            else:
                g = float(np.mean((xc - xc.mean()) * (yc - yc.mean())) / var)
                o = float(yc.mean() - g * xc.mean())
            residual = np.abs(y[:, c] - (g * x[:, c] + o))
            keep = residual <= np.quantile(residual, 1.0 - trim)
        gain[c], offset[c] = g, o
    return gain, offset


def rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """CIE Lab (L in 0..100, a/b about -128..127) of RGB values in 0..255, any leading shape, float32."""
    flat = rgb.reshape(-1, 1, 3).astype(np.float32)
    flat /= 255.0
    if rgb.dtype != np.uint8:  # uint8 / 255 is in [0, 1] already
        np.clip(flat, 0.0, 1.0, out=flat)
    return cv2.cvtColor(flat, cv2.COLOR_RGB2Lab).reshape(rgb.shape)
