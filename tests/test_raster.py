"""The compiled rasteriser against brute force: hulls, fills, and the silhouette loss's sums."""

from __future__ import annotations

import numpy as np
import pytest

from rebot_lerobot.calibrate.raster import fill_pieces, project_pieces, soft_iou_sums


def _inside_convex(points: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """``(rows, cols)`` bool: pixel centres inside or on the convex hull of ``points`` (N, 2), by brute force."""
    import cv2

    hull = cv2.convexHull(points.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float64)
    inside = np.ones((rows, cols), dtype=bool)
    orientation = np.sign(np.cross(hull[1] - hull[0], hull[2] - hull[0])) if len(hull) >= 3 else 1.0
    for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True):
        edge = b - a
        cross = edge[0] * (yy - a[1]) - edge[1] * (xx - a[0])
        inside &= orientation * cross >= -1e-6
    return inside


def _pieces(rng: np.random.Generator, count: int, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Random pieces' points ``(1, P, 2)`` (pixels) and their slices ``(K, 2)``."""
    parts, slices, start = [], [], 0
    for _ in range(count):
        n = int(rng.integers(3, 30))
        centre = rng.uniform(-5, 45, size=2)
        parts.append(centre + rng.normal(0, size, size=(n, 2)))
        slices.append((start, start + n))
        start += n
    return np.concatenate(parts)[None], np.array(slices)


def test_filled_pieces_are_the_union_of_their_hulls() -> None:
    rng = np.random.default_rng(0)
    points, slices = _pieces(rng, 12, 4.0)
    rows, cols = 40, 48
    masks = np.zeros((1, rows, cols), dtype=np.uint8)
    draw = np.ones((1, len(slices)), dtype=bool)
    fill_pieces(points[..., 0].copy(), points[..., 1].copy(), draw, slices, masks, 0, 0, 1)
    expected = np.zeros((rows, cols), dtype=bool)
    for start, stop in slices:
        expected |= _inside_convex(points[0, start:stop], rows, cols)
    assert expected.sum() > 100
    # Pixel centres exactly on an edge may go either way in floating point: allow a handful.
    assert (masks[0].astype(bool) ^ expected).sum() <= 3


def test_a_window_holds_the_same_pixels_as_the_full_image() -> None:
    rng = np.random.default_rng(1)
    points, slices = _pieces(rng, 6, 3.0)
    u, v = points[..., 0].copy(), points[..., 1].copy()
    draw = np.ones((1, len(slices)), dtype=bool)
    full = np.zeros((1, 40, 48), dtype=np.uint8)
    fill_pieces(u, v, draw, slices, full, 0, 0, 1)
    window = np.zeros((1, 20, 25), dtype=np.uint8)
    fill_pieces(u, v, draw, slices, window, 10, 12, 1)
    assert np.array_equal(window[0], full[0, 12:32, 10:35])


def test_projection_culls_pieces_behind_the_camera_and_outside_the_image() -> None:
    K = np.array([[100.0, 0, 20], [0, 100.0, 15], [0, 0, 1]])
    square = np.array([[0.0, 0.0], [0.02, 0.0], [0.02, 0.02], [0.0, 0.02]])
    pieces = [
        np.c_[square, np.ones(4)],  # in view, 1 m away
        np.c_[square, -np.ones(4)],  # behind the camera
        np.c_[square + 5.0, np.ones(4)],  # far outside the image
        np.c_[square, np.full(4, 0.01)],  # closer than the minimum depth
    ]
    points = np.concatenate(pieces)[None]
    slices = np.array([[4 * k, 4 * k + 4] for k in range(4)])
    u, v, draw, bounds = project_pieces(points, slices, K, np.eye(4), 40, 30, np.ones(4, dtype=bool), 0.05)
    assert draw[0].tolist() == [True, False, False, False]
    assert u[0, 2] == pytest.approx(22.0) and v[0, 2] == pytest.approx(17.0)
    assert bounds.tolist() == pytest.approx([20.0, 15.0, 22.0, 17.0])
    _, _, unwanted, _ = project_pieces(points, slices, K, np.eye(4), 40, 30, np.zeros(4, dtype=bool), 0.05)
    assert not unwanted.any()


@pytest.mark.parametrize("static_fraction", [-1.0, 0.5])
def test_soft_iou_sums_match_a_reference(static_fraction: float) -> None:
    rng = np.random.default_rng(2)
    frames, h, w, ss = 3, 20, 24, 2
    us, vs, slices = [], [], None
    for _ in range(frames):
        points, slices = _pieces(rng, 5, 4.0)
        us.append(points[0, :, 0] * ss / 2)
        vs.append(points[0, :, 1] * ss / 2)
    # Every frame has the same piece layout (the loss's case): one slices array.
    n = min(len(x) for x in us)
    slices = slices[slices[:, 1] <= n]
    u, v = np.stack([x[:n] for x in us]), np.stack([x[:n] for x in vs])
    draw = np.ones((frames, len(slices)), dtype=bool)
    targets = (rng.uniform(size=(frames, h, w)) > 0.6).astype(np.float32) * rng.uniform(size=(frames, h, w)).astype(
        np.float32
    )
    inter, union = soft_iou_sums(u, v, draw, slices, ss, targets, targets.sum(axis=0), static_fraction)
    hard = np.zeros((frames, h * ss, w * ss), dtype=np.uint8)
    fill_pieces(u, v, draw, slices, hard, 0, 0, 1)
    soft = hard.reshape(frames, h, ss, w, ss).mean(axis=(2, 4)).astype(np.float32)
    keep = np.ones((h, w), dtype=bool) if static_fraction < 0 else soft.mean(axis=0) < static_fraction
    assert soft.any() and (static_fraction < 0 or not keep.all())
    assert inter == pytest.approx(np.minimum(soft, targets).sum(axis=0)[keep].sum(), rel=1e-5)
    assert union == pytest.approx(np.maximum(soft, targets).sum(axis=0)[keep].sum(), rel=1e-5)
