"""Compositing sim layers over real backgrounds."""

from __future__ import annotations

import numpy as np
import pytest

from rebot_lerobot.synth.composite import (
    CastShadow,
    CompositeConfig,
    ShadowBlob,
    appearance_gain,
    composite_frame,
    contact_shadow,
    soft_alpha,
)


def square_mask(size: int = 40) -> np.ndarray:
    mask = np.zeros((size, size), dtype=bool)
    mask[10:30, 10:30] = True
    return mask


def test_soft_alpha_is_one_inside_zero_outside_and_soft_at_the_edge() -> None:
    alpha = soft_alpha(square_mask(), 1.0)
    assert alpha[20, 20] == pytest.approx(1.0) and alpha[0, 0] == 0.0
    edge = alpha[20, 8:12]
    assert 0 < edge[1] < edge[2] < 1  # a ramp across the boundary, not a step
    np.testing.assert_array_equal(soft_alpha(square_mask(), 0.0), square_mask().astype(np.float32))


def test_composite_takes_the_layer_inside_and_the_background_outside() -> None:
    background = np.full((40, 40, 3), 200, dtype=np.uint8)
    layer = np.full((40, 40, 3), 10, dtype=np.uint8)
    out = composite_frame(background, layer, square_mask(), config=CompositeConfig(feather_px=0.5))
    assert (out[20, 20] == 10).all() and (out[2, 2] == 200).all()
    with pytest.raises(ValueError, match="differ in size"):
        composite_frame(background, layer[:20], square_mask())


def test_shadow_darkens_only_around_the_footprint() -> None:
    blob = ShadowBlob((20.0, 30.0), (6.0, 3.0), 0.5)
    shading = contact_shadow((40, 40), blob, blur_px=2.0)
    assert shading[30, 20] < 0.7 and shading[2, 2] == pytest.approx(1.0)
    background = np.full((40, 40, 3), 200, dtype=np.uint8)
    config = CompositeConfig(shadow_strength=1, shadow_blur_px=2.0)
    out = composite_frame(background, background, np.zeros((40, 40), bool), blob, config)
    assert out[30, 20, 0] < 150 and out[2, 2, 0] == 200


def test_appearance_gain_maps_means() -> None:
    sim = np.full((10, 10, 3), 50, dtype=np.uint8)
    real = np.full((10, 10, 3), 100, dtype=np.uint8)
    mask = np.ones((10, 10), bool)
    np.testing.assert_allclose(appearance_gain(sim, mask, real, mask), [2.0, 2.0, 2.0])


def _whole_frame_composite(background, sim_rgb, mask, shadow, config):  # type: ignore[no-untyped-def]
    """The blend over every pixel (what composite_frame computes only where something changes)."""
    import cv2

    base = background.astype(np.float32)
    if config.shadow_strength > 0 and shadow is not None:
        image = np.zeros(mask.shape, dtype=np.float32)
        center = (round(shadow.center_px[0]), round(shadow.center_px[1]))
        axes = (max(1, round(shadow.axes_px[0])), max(1, round(shadow.axes_px[1])))
        cv2.ellipse(image, center, axes, 0, 0, 360, 1.0, -1)
        size = int(2 * np.ceil(2 * config.shadow_blur_px) + 1)
        strength = shadow.strength * config.shadow_strength
        base *= (1.0 - strength * cv2.GaussianBlur(image, (size, size), config.shadow_blur_px))[..., None]
    alpha = soft_alpha(mask, config.feather_px)[..., None]
    return np.clip(alpha * sim_rgb.astype(np.float32) + (1.0 - alpha) * base + 0.5, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("seed", range(6))
def test_the_boxed_composite_matches_a_whole_frame_blend(seed: int) -> None:
    rng = np.random.default_rng(seed)
    H, W = 120, 160
    background = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    sim = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    mask = np.zeros((H, W), dtype=bool)
    y, x, h, w = rng.integers(-10, H), rng.integers(-10, W), rng.integers(5, 60), rng.integers(5, 80)
    mask[max(0, y) : y + h, max(0, x) : x + w] = True
    mask[0, :5] = seed % 2 == 0  # touching the image border
    shadow = ShadowBlob((float(rng.uniform(-20, W + 20)), float(rng.uniform(-20, H + 20))), (25.0, 12.0), 0.8)
    config = CompositeConfig(shadow_strength=0.7, feather_px=1.0)
    out = composite_frame(background, sim, mask, shadow, config)
    reference = _whole_frame_composite(background, sim, mask, shadow, config)
    # OpenCV's blur of a box and of the whole frame can round the last bit differently: one level at most.
    assert np.abs(out.astype(int) - reference).max() <= 1
    assert (out != reference).mean() < 0.01
    assert np.array_equal(composite_frame(background, sim, np.zeros((H, W), dtype=bool)), background)


@pytest.mark.parametrize("origin", [(20, 15), (-6, -4), (50, 40)])
def test_cast_shadow_box_is_the_whole_frame_shading(origin: tuple[int, int]) -> None:
    import cv2

    rng = np.random.default_rng(3)
    coverage = (rng.random((18, 25)) > 0.4).astype(np.float32)
    H, W = 60, 70
    whole = np.zeros((H + 80, W + 80), dtype=np.float32)  # the coverage placed in a frame with room around it
    x0, y0 = origin
    whole[40 + y0 : 40 + y0 + 18, 40 + x0 : 40 + x0 + 25] = coverage
    blurred = cv2.GaussianBlur(whole, (9, 9), 2.0, borderType=cv2.BORDER_CONSTANT)[40 : 40 + H, 40 : 40 + W]  # 2 sigma
    expected = 1.0 - 0.4 * blurred
    (bx0, by0, bx1, by1), shading = CastShadow(coverage, origin, 0.4, 2.0).shading_box((H, W))
    full = np.ones((H, W), dtype=np.float32)
    full[by0:by1, bx0:bx1] = shading
    np.testing.assert_allclose(full, expected, atol=2e-3)
    background = np.full((H, W, 3), 200, dtype=np.uint8)
    out = composite_frame(background, background, np.zeros((H, W), dtype=bool),
                          cast=CastShadow(coverage, origin, 0.4, 2.0))  # fmt: skip
    np.testing.assert_allclose(out[..., 0].astype(np.float32), np.clip(200 * expected + 0.5, 0, 255).astype(np.uint8),
                               atol=1)  # fmt: skip


def test_cast_shadow_lies_under_the_layer() -> None:
    background = np.full((40, 40, 3), 200, dtype=np.uint8)
    layer = np.full((40, 40, 3), 50, dtype=np.uint8)
    mask = square_mask()
    cast = CastShadow(np.ones((40, 40), dtype=np.float32), (0, 0), 0.5, 0.0)
    out = composite_frame(background, layer, mask, config=CompositeConfig(feather_px=0), cast=cast)
    assert (out[mask] == 50).all() and (out[~mask] == 100).all()


def test_a_wide_penumbra_blurred_at_low_resolution_matches_the_full_blur() -> None:
    import cv2

    rng = np.random.default_rng(4)
    coverage = cv2.resize((rng.random((12, 16)) > 0.5).astype(np.float32), (160, 120), interpolation=cv2.INTER_NEAREST)
    for softness in (6.0, 9.6, 14.0):
        (x0, y0, x1, y1), shading = CastShadow(coverage, (40, 30), 0.5, softness).shading_box((300, 300))
        whole = np.zeros((300, 300), dtype=np.float32)
        whole[30:150, 40:200] = coverage
        size = int(2 * np.ceil(2 * softness) + 1)
        expected = 1.0 - 0.5 * cv2.GaussianBlur(whole, (size, size), softness, borderType=cv2.BORDER_CONSTANT)
        error = np.abs(shading - expected[y0:y1, x0:x1])
        assert error.max() < 0.015 and error.mean() < 0.004, (softness, error.max(), error.mean())
