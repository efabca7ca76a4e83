"""Image figures shared by the fidelity, video-quality and real-background benchmarks (no weights, no skimage).

PSNR pools the squared error over every pixel and channel of a region (over a whole video when given
one), so a video's figure is not a mean of per-frame dBs. SSIM is Wang et al.'s (2004) standard
formula with an 11x11 Gaussian window (sigma 1.5), K1 = 0.01, K2 = 0.03, L = 255, computed per RGB
channel with ``cv2.GaussianBlur`` and averaged over channels, then over the region's pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

SSIM_C1 = (0.01 * 255) ** 2
SSIM_C2 = (0.03 * 255) ** 2


def squared_error(a: np.ndarray, b: np.ndarray, region: np.ndarray | None = None) -> tuple[float, int]:
    """Sum of squared differences and the number of values, of uint8 images ``(..., H, W, 3)``.

    ``region``: bool ``(..., H, W)`` of the same leading shape, or None for every pixel.
    """
    diff = a.astype(np.float64) - b.astype(np.float64)
    if region is not None:
        diff = diff[region]
    return float(np.square(diff).sum()), int(diff.size)


def psnr_from(total: float, count: int) -> float:
    """PSNR in dB of a pooled squared error (``inf`` when exact, ``nan`` when empty)."""
    if count == 0:
        return float("nan")
    mse = total / count
    return float("inf") if mse == 0 else float(10.0 * np.log10(255.0**2 / mse))


def psnr(a: np.ndarray, b: np.ndarray, region: np.ndarray | None = None) -> float:
    """PSNR (dB) of uint8 images or videos ``(..., H, W, 3)`` over ``region`` (bool ``(..., H, W)``)."""
    return psnr_from(*squared_error(a, b, region))


def ssim_map(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(H, W)`` float64 SSIM map of two uint8 images ``(H, W, 3)`` or ``(H, W)``, channel mean."""
    x, y = a.astype(np.float64), b.astype(np.float64)
    if x.ndim == 2:
        x, y = x[..., None], y[..., None]
    maps = []
    for c in range(x.shape[-1]):
        xc, yc = x[..., c], y[..., c]

        def blur(image: np.ndarray) -> np.ndarray:
            return cv2.GaussianBlur(image, (11, 11), 1.5, borderType=cv2.BORDER_REFLECT)

        mx, my = blur(xc), blur(yc)
        vx, vy, cxy = blur(xc * xc) - mx * mx, blur(yc * yc) - my * my, blur(xc * yc) - mx * my
        maps.append(
            ((2 * mx * my + SSIM_C1) * (2 * cxy + SSIM_C2)) / ((mx * mx + my * my + SSIM_C1) * (vx + vy + SSIM_C2))
        )
    return np.mean(maps, axis=0)


def ssim(a: np.ndarray, b: np.ndarray, region: np.ndarray | None = None) -> float:
    """Mean SSIM of two images over ``region`` (bool ``(H, W)``), or over a video's frames ``(T, H, W, 3)``."""
    if a.ndim == 4 or (a.ndim == 3 and a.shape[-1] != 3):
        values = [ssim(a[t], b[t], None if region is None else region[t]) for t in range(len(a))]
        values = [v for v in values if np.isfinite(v)]
        return float(np.mean(values)) if values else float("nan")
    full = ssim_map(a, b)
    if region is None:
        return float(full.mean())
    return float(full[region].mean()) if region.any() else float("nan")
