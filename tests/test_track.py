"""The moving-foreground model behind the real robot region: what the exclusion of the twin buys."""

from __future__ import annotations

import cv2
import numpy as np

from rebot_lerobot.calibrate.track import RegionConfig, moving_foreground, working_lab

SIZE, FRAMES = 96, 20


def _scene() -> tuple[np.ndarray, np.ndarray]:
    """A static textured table and a dark block that rests at one place for 14 frames, then moves away;
    returns the video ``(T, H, W, 3)`` and the block's masks ``(T, H, W)``."""
    rng = np.random.default_rng(0)
    # Lightness that varies across the table (the exposure match fits a gain on it), plus sensor noise.
    coarse = rng.integers(90, 210, size=(6, 6, 3)).astype(np.uint8)
    table = cv2.resize(coarse, (SIZE, SIZE), interpolation=cv2.INTER_CUBIC).astype(np.float64)
    table = np.clip(table + rng.normal(0, 3, size=table.shape), 0, 255).astype(np.uint8)
    video = np.repeat(table[None], FRAMES, axis=0)
    block = np.zeros((FRAMES, SIZE, SIZE), dtype=bool)
    for t in range(FRAMES):
        y, x = (20, 20) if t < 14 else (20 + 4 * (t - 13), 55)
        block[t, y : y + 16, x : x + 16] = True
    video[block] = 30
    return video, block


def test_the_twin_left_out_of_the_background_reveals_a_robot_that_rests() -> None:
    video, block = _scene()
    config = RegionConfig()
    resting = np.arange(FRAMES) < 14
    # Without the exclusion the median holds the resting block: it is background where it rests.
    plain = moving_foreground(video, config)
    assert (plain[resting] & block[resting]).sum() < 0.2 * block[resting].sum()
    # Leaving out where the twin says the robot is (a dilated box) gives the table there.
    exclude = np.zeros_like(block)
    exclude[resting, 14:42, 14:42] = True
    excluded = moving_foreground(video, config, exclude, working_lab(video, config))
    found = excluded & block
    assert found[resting].sum() > 0.9 * block[resting].sum()
    # Little else: the working image's blur widens the block by a pixel or two.
    near = np.stack([cv2.dilate(b.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0 for b in block])
    assert (excluded & ~near).sum() < 0.02 * block.sum()


def test_pixels_left_out_of_every_frame_fall_back_to_the_plain_median() -> None:
    video, block = _scene()
    config = RegionConfig()
    exclude = np.zeros_like(block)
    exclude[:, 60:90, 0:30] = True  # a static corner, left out of every frame: no sample to take a median of
    with_corner = moving_foreground(video, config, exclude)
    assert not with_corner[:, 60:90, 0:30].any()
    assert np.array_equal(with_corner, moving_foreground(video, config, np.zeros_like(block)))


def test_the_masked_median_is_the_median_of_the_valid_samples() -> None:
    from rebot_lerobot.calibrate.track import _masked_median

    rng = np.random.default_rng(1)
    values = rng.normal(50, 20, size=(9, 7, 5, 3)).astype(np.float32)
    values[2, 0, 0] = values[5, 0, 0]  # ties
    valid = rng.uniform(size=(9, 7, 5)) > 0.4
    valid[:, 3, 3] = False  # no valid sample: the fallback
    valid[:, 1, 1] = False
    valid[4, 1, 1] = True  # one sample
    fallback = rng.normal(size=(7, 5, 3)).astype(np.float32)
    median = _masked_median(values, valid, fallback)
    expected = np.empty_like(fallback)
    for y, x in np.ndindex(7, 5):
        samples = values[valid[:, y, x], y, x]
        expected[y, x] = np.median(samples, axis=0) if len(samples) else fallback[y, x]
    assert median.dtype == np.float32
    assert np.allclose(median, expected, atol=1e-5)
    assert np.array_equal(median[1, 1], values[4, 1, 1])
