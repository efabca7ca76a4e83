"""Compositing sim layers over real backgrounds."""

from __future__ import annotations

import numpy as np
import pytest

from rebot_lerobot.synth.composite import (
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
