"""Sim-to-real compositing (ReBot III-C): the simulated robot and new object over the real background.

Per camera and frame: the sim layer (RGB rendered without the table, shadows or reflections) and
its masks from the segmentation pass are merged onto the real background frame with a soft,
anti-aliased alpha: the binary mask is supersampled-looking by feathering its edge over about a
pixel, so the layer does not show stair-stepped borders against a real image. Occlusion between
sim robot and sim object is already resolved by the renderer's depth test. Optional steps:

* appearance matching: scale the layer's colours so their mean brightness matches the real robot's
  appearance statistics (a per-channel gain estimated once per episode), or any reference;
* contact shadow: darken the background under the new object with a soft blob at the object's
  footprint projected from the table plane, fading as the object is lifted.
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
    if blob.strength <= 0:
        return shading
    image = np.zeros(shape, dtype=np.float32)
    center = (round(blob.center_px[0]), round(blob.center_px[1]))
    axes = (max(1, round(blob.axes_px[0])), max(1, round(blob.axes_px[1])))
    cv2.ellipse(image, center, axes, 0, 0, 360, 1.0, -1)
    size = int(2 * np.ceil(2 * blur_px) + 1)
    return shading - blob.strength * cv2.GaussianBlur(image, (size, size), blur_px)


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
) -> np.ndarray:
    """Merge one sim layer onto one real background frame.

    Args:
        background: ``(H, W, 3)`` uint8 real background (robot and object removed).
        sim_rgb: ``(H, W, 3)`` uint8 sim render of the same camera.
        layer_mask: ``(H, W)`` bool pixels of the sim layer to keep (robot | object | container).
        shadow: Contact shadow of the new object (drawn when ``config.shadow_strength`` > 0).
        config: Options.

    Returns:
        ``(H, W, 3)`` uint8 composited frame.
    """
    config = config or CompositeConfig()
    if background.shape != sim_rgb.shape:
        raise ValueError(f"background {background.shape} and sim layer {sim_rgb.shape} differ in size")
    base = background.astype(np.float32)
    if config.shadow_strength > 0 and shadow is not None:
        scaled = ShadowBlob(shadow.center_px, shadow.axes_px, shadow.strength * config.shadow_strength)
        base *= contact_shadow(background.shape[:2], scaled, config.shadow_blur_px)[..., None]
    layer = sim_rgb.astype(np.float32)
    if config.colour_gain is not None:
        layer *= np.asarray(config.colour_gain, dtype=np.float32)
    alpha = soft_alpha(layer_mask, config.feather_px)[..., None]
    out = alpha * layer + (1.0 - alpha) * base
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)
