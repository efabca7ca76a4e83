"""Sim-to-real compositing (ReBot III-C): the simulated robot and new object over the real background.

Per camera and frame: the sim layer (RGB rendered without the table, shadows or reflections) and
its masks from the segmentation pass are merged onto the real background frame with a soft,
anti-aliased alpha: the binary mask is supersampled-looking by feathering its edge over about a
pixel, so the layer does not show stair-stepped borders against a real image. Occlusion between
sim robot and sim object is already resolved by the renderer's depth test. Optional steps:

* appearance matching: scale the layer's colours so their mean brightness matches the real robot's
  appearance statistics (a per-channel gain estimated once per episode), or any reference;
* contact shadow: darken the background under the new object with a soft blob at the object's
  footprint projected from the table plane, fading as the object is lifted;
* cast shadow: darken the background where the sim robot and objects shade the table from the scene's
  fitted key light (:class:`CastShadow`, from :mod:`rebot_lerobot.twin.shadow`), the shadow the
  background stage removed with the real robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class CompositeConfig:
    """Options of :func:`composite_frame`.

    Attributes:
        feather_px: Width of the soft edge, pixels (0 = hard binary edge).
        colour_gain: Per-channel gain (3,) applied to the sim layer (appearance matching), or None.
        shadow_strength: Darkening under the object, 0 (off) .. 1 (black); scales ``ShadowBlob.strength``.
        shadow_blur_px: Blur of the shadow blob, pixels.
    """

    feather_px: float = 1.0
    colour_gain: tuple[float, float, float] | None = None
    shadow_strength: float = 0.0
    shadow_blur_px: float = 9.0


def soft_alpha(mask: np.ndarray, feather_px: float) -> np.ndarray:
    """``(H, W)`` float32 alpha in [0, 1] from a binary mask, with an anti-aliased edge."""
    alpha = mask.astype(np.float32)
    if feather_px <= 0:
        return alpha
    # Blurring the binary mask spreads its edge over ~2 * feather pixels centred on the boundary,
    # the look of a supersampled render; interior pixels stay at 1.
    size = int(2 * np.ceil(2 * feather_px) + 1)
    return cv2.GaussianBlur(alpha, (size, size), feather_px)


@dataclass(frozen=True)
class ShadowBlob:
    """Where a contact shadow falls: an ellipse on the table under the object.

    Attributes:
        center_px: (u, v) of the object's footprint centre projected from the table plane.
        axes_px: Half-axes (a, b) of the footprint ellipse in the image, pixels.
        strength: Darkening at the centre, 0..1 (fades as the object rises).
    """

    center_px: tuple[float, float]
    axes_px: tuple[float, float]
    strength: float


def contact_shadow(shape: tuple[int, int], blob: ShadowBlob, blur_px: float) -> np.ndarray:
    """``(H, W)`` float32 multiplicative shading (1 = unchanged) for a shadow blob."""
    shading = np.ones(shape, dtype=np.float32)
    x0, y0, x1, y1 = _shadow_box(shape, blob, blur_px)
    if x1 > x0 and y1 > y0:
        shading[y0:y1, x0:x1] = _shadow_patch(blob, blur_px, x0, y0, x1, y1)
    return shading


def _kernel_size(sigma_px: float) -> int:
    """Side of the Gaussian kernels here: the blur reaches ``size // 2`` pixels."""
    return int(2 * np.ceil(2 * sigma_px) + 1)


def _shadow_box(shape: tuple[int, int], blob: ShadowBlob, blur_px: float) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)`` pixels the shadow darkens at all: the ellipse's box grown by the blur's reach,
    clipped to the image (empty for no shadow)."""
    if blob.strength <= 0:
        return 0, 0, 0, 0
    (u, v), (a, b) = _ellipse(blob)
    reach = _kernel_size(blur_px) // 2 + 1
    x0, y0 = max(0, u - a - reach), max(0, v - b - reach)
    x1, y1 = min(shape[1], u + a + reach + 1), min(shape[0], v + b + reach + 1)
    return x0, y0, max(x0, x1), max(y0, y1)


def _ellipse(blob: ShadowBlob) -> tuple[tuple[int, int], tuple[int, int]]:
    center = (round(blob.center_px[0]), round(blob.center_px[1]))
    axes = (max(1, round(blob.axes_px[0])), max(1, round(blob.axes_px[1])))
    return center, axes


def _shadow_patch(blob: ShadowBlob, blur_px: float, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    """The shading of the box ``(x0, y0, x1, y1)`` (from :func:`_shadow_box`): the blurred ellipse is
    zero beyond the box, so blurring the box alone (its border reflects zeros) gives the full image's values."""
    image = np.zeros((y1 - y0, x1 - x0), dtype=np.float32)
    (u, v), axes = _ellipse(blob)
    cv2.ellipse(image, (u - x0, v - y0), axes, 0, 0, 360, 1.0, -1)
    size = _kernel_size(blur_px)
    return np.float32(1.0) - blob.strength * cv2.GaussianBlur(image, (size, size), blur_px)


@dataclass(frozen=True)
class CastShadow:
    """The sim scene's shadow on the table in one frame, from the fitted light.

    Attributes:
        coverage: ``(h, w)`` float32 in [0, 1], the shadow over the box ``origin`` .. ``origin + (w, h)``
            (sharp: :func:`cast_shadow_box` takes it from the light's view).
        origin: ``(x0, y0)`` pixel of the box's top-left corner.
        strength: Darkening in full shadow, 0..1.
        softness_px: Penumbra, Gaussian sigma in pixels.
    """

    coverage: np.ndarray
    origin: tuple[int, int]
    strength: float
    softness_px: float

    def shading_box(self, shape: tuple[int, int]) -> tuple[tuple[int, int, int, int], np.ndarray] | None:
        """``((x0, y0, x1, y1), (y1 - y0, x1 - x0) float32 shading)``: the penumbra-blurred multiplier over
        the box grown by the blur's reach, clipped to the image; None when nothing is shaded."""
        if self.strength <= 0 or not self.coverage.size:
            return None
        reach = _kernel_size(self.softness_px) // 2 + 1 if self.softness_px > 0 else 0
        H, W = shape
        h, w = self.coverage.shape
        x0, y0 = self.origin
        bx0, by0 = max(0, x0 - reach), max(0, y0 - reach)
        bx1, by1 = min(W, x0 + w + reach), min(H, y0 + h + reach)
        if bx1 <= bx0 or by1 <= by0:
            return None
        grown = np.zeros((h + 2 * reach, w + 2 * reach), dtype=np.float32)  # zeros beyond: the blur is exact
        grown[reach : reach + h, reach : reach + w] = self.coverage
        if self.softness_px > 0:
            grown = _penumbra(grown, self.softness_px)
        ox, oy = bx0 - (x0 - reach), by0 - (y0 - reach)
        patch = grown[oy : oy + by1 - by0, ox : ox + bx1 - bx0]
        return (bx0, by0, bx1, by1), np.float32(1.0) - np.float32(self.strength) * patch


def _penumbra(coverage: np.ndarray, softness_px: float) -> np.ndarray:
    """``coverage`` blurred by a Gaussian of ``softness_px`` (2-sigma kernel, zeros beyond its border).

    A wide penumbra is smooth: from 6 px on it is blurred at 1 / f of the resolution (f = softness / 3, at
    most 4) and brought back, within 0.015 of the full blur's shading and 0.004 on average at strength 0.5
    (``tests/test_composite.py``), at a fraction of the cost (a 10 px penumbra on a 400x550 box: a 41-tap
    kernel over every pixel otherwise).
    """
    factor = min(4, int(softness_px // 3)) if softness_px >= 6 else 1
    if factor == 1:
        size = _kernel_size(softness_px)
        return cv2.GaussianBlur(coverage, (size, size), softness_px, borderType=cv2.BORDER_CONSTANT)
    h, w = coverage.shape
    small = cv2.resize(coverage, (max(1, -(-w // factor)), max(1, -(-h // factor))), interpolation=cv2.INTER_AREA)
    sigma = softness_px / factor
    size = _kernel_size(sigma)
    small = cv2.GaussianBlur(small, (size, size), sigma, borderType=cv2.BORDER_CONSTANT)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def appearance_gain(
    sim_rgb: np.ndarray, sim_mask: np.ndarray, real_rgb: np.ndarray, real_mask: np.ndarray
) -> np.ndarray:
    """Per-channel gain (3,) that maps the sim layer's mean colour to the real region's mean colour."""
    if not sim_mask.any() or not real_mask.any():
        return np.ones(3, dtype=np.float32)
    sim_mean = sim_rgb[sim_mask].reshape(-1, 3).astype(np.float64).mean(axis=0)
    real_mean = real_rgb[real_mask].reshape(-1, 3).astype(np.float64).mean(axis=0)
    return np.clip(real_mean / np.maximum(sim_mean, 1.0), 0.5, 2.0).astype(np.float32)


def composite_frame(
    background: np.ndarray,
    sim_rgb: np.ndarray,
    layer_mask: np.ndarray,
    shadow: ShadowBlob | None = None,
    config: CompositeConfig | None = None,
    cast: CastShadow | None = None,
) -> np.ndarray:
    """Merge one sim layer onto one real background frame.

    Args:
        background: ``(H, W, 3)`` uint8 real background (robot and object removed).
        sim_rgb: ``(H, W, 3)`` uint8 sim render of the same camera.
        layer_mask: ``(H, W)`` bool pixels of the sim layer to keep (robot | object | container).
        shadow: Contact shadow of the new object (drawn when ``config.shadow_strength`` > 0).
        config: Options.
        cast: Cast shadow of the sim robot and objects (from the scene's fitted light), or None.

    Returns:
        ``(H, W, 3)`` uint8 composited frame.
    """
    config = config or CompositeConfig()
    if background.shape != sim_rgb.shape:
        raise ValueError(f"background {background.shape} and sim layer {sim_rgb.shape} differ in size")
    # Only a box changes: the layer's pixels and its soft edge, and the shadow. Elsewhere the alpha is 0
    # and the shading 1, so the frame is the background. (Inside, OpenCV's blur of the box can round the
    # last bit unlike a blur of the whole frame: one level on a few pixels.)
    H, W = layer_mask.shape
    boxes, shaded = [], None
    if config.shadow_strength > 0 and shadow is not None:
        scaled = ShadowBlob(shadow.center_px, shadow.axes_px, shadow.strength * config.shadow_strength)
        sx0, sy0, sx1, sy1 = _shadow_box((H, W), scaled, config.shadow_blur_px)
        if sx1 > sx0 and sy1 > sy0:
            shaded = (scaled, (sx0, sy0, sx1, sy1))
            boxes.append((sx0, sy0, sx1, sy1))
    rows, cols = np.flatnonzero(layer_mask.any(axis=1)), np.flatnonzero(layer_mask.any(axis=0))
    if len(rows):
        reach = _kernel_size(config.feather_px) // 2 + 1 if config.feather_px > 0 else 0
        boxes.append((max(0, cols[0] - reach), max(0, rows[0] - reach),
                      min(W, cols[-1] + reach + 1), min(H, rows[-1] + reach + 1)))  # fmt: skip
    out = background.copy()
    cast_shading = cast.shading_box((H, W)) if cast is not None else None
    if cast_shading is not None:
        # The cast shadow darkens the background before the layer goes over it, in its own box: it spans the
        # robot's whole shadow, and blending the layer over that union box cost 17 ms a 640x480 frame.
        (cx0, cy0, cx1, cy1), patch = cast_shading
        shaded_box = out[cy0:cy1, cx0:cx1].astype(np.float32) * patch[..., None]
        out[cy0:cy1, cx0:cx1] = np.clip(shaded_box + 0.5, 0, 255).astype(np.uint8)
    if not boxes:
        return out
    x0, y0 = min(b[0] for b in boxes), min(b[1] for b in boxes)
    x1, y1 = max(b[2] for b in boxes), max(b[3] for b in boxes)
    base = out[y0:y1, x0:x1].astype(np.float32)
    if shaded is not None:
        scaled, (sx0, sy0, sx1, sy1) = shaded
        patch = _shadow_patch(scaled, config.shadow_blur_px, sx0, sy0, sx1, sy1)
        base[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] *= patch[..., None]
    layer = sim_rgb[y0:y1, x0:x1].astype(np.float32)
    if config.colour_gain is not None:
        layer *= np.asarray(config.colour_gain, dtype=np.float32)
    alpha = soft_alpha(layer_mask[y0:y1, x0:x1], config.feather_px)[..., None]
    blended = alpha * layer + (1.0 - alpha) * base
    out[y0:y1, x0:x1] = np.clip(blended + 0.5, 0, 255).astype(np.uint8)
    return out
