"""The compiled rasteriser against brute force: hulls, fills, and the silhouette loss's sums."""

from __future__ import annotations

import numpy as np
import pytest

from rebot_lerobot.calibrate.raster import empty_canvases, fill_frames, fill_pieces, project_pieces, soft_iou_sums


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


def test_a_hull_does_not_depend_on_the_order_its_sort_starts_from() -> None:
    # The loss keeps each piece's sorted point order from the last camera; any starting order must fill
    # the same pixels (ties of equal points included).
    rng = np.random.default_rng(3)
    points, slices = _pieces(rng, 8, 3.0)
    points[0, 5] = points[0, 4]  # an exact duplicate point
    u, v = points[..., 0].copy(), points[..., 1].copy()
    draw = np.ones((1, len(slices)), dtype=bool)
    canvases, spans, orders = empty_canvases(1, u.shape[1], 40, 48, 1)
    fill_frames(u, v, draw, slices, canvases, spans, orders, 0)
    reference = canvases.copy()
    for start, stop in slices:
        assert np.all(np.diff(u[0, orders[0, start:stop]]) >= 0)  # left sorted by x
    shuffled = orders.copy()
    for start, stop in slices:
        shuffled[0, start:stop] = rng.permutation(shuffled[0, start:stop])
    canvases[:] = 0
    fill_frames(u, v, draw, slices, canvases, spans, shuffled, 0)
    assert reference.any() and np.array_equal(canvases, reference)


def test_the_loss_on_two_threads_equals_the_one_thread_sums() -> None:
    from rebot_lerobot.calibrate.loss import SilhouetteLoss
    from rebot_lerobot.calibrate.pnp import CameraModel
    from rebot_lerobot.calibrate.silhouette import MIN_DEPTH_M, PosedRobot
    from rebot_lerobot.camera import CameraCalibration

    rng = np.random.default_rng(4)
    frames, per_piece, pieces = 9, 12, 6
    # Boxes of points 0.6-1.0 m in front of a camera at the origin.
    centres = rng.uniform([-0.15, -0.1, 0.6], [0.15, 0.1, 1.0], size=(frames, pieces, 1, 3))
    points = (centres + rng.normal(0, 0.03, size=(frames, pieces, per_piece, 3))).reshape(frames, -1, 3)
    slices = np.array([[k * per_piece, (k + 1) * per_piece] for k in range(pieces)])
    posed = PosedRobot(points=np.ascontiguousarray(points), piece_slices=slices, tcp=points[:, 0], ee=None,
                       ee_rotation=None)  # fmt: skip
    camera = CameraCalibration(64, 48, np.array([[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]]), np.eye(4), {})
    regions = rng.uniform(size=(frames, 48, 64)) > 0.7
    for static in (None, 0.5):
        loss = SilhouetteLoss(CameraModel(camera), [posed], [regions], 64, static_fraction=static)
        for _ in range(3):  # the kept canvases and orders are clean after each evaluation
            x = rng.normal(0, 0.02, 8) * np.r_[np.ones(7), 0.0]
            K_level, T = loss._level_camera(x)
            u, v, draw, _ = project_pieces(
                posed.points, slices, K_level, T, 128, 96, np.ones(pieces, dtype=bool), MIN_DEPTH_M
            )
            inter, union = soft_iou_sums(
                u, v, draw, slices, 2, loss.targets[0], loss.target_sums[0], -1.0 if static is None else static
            )
            assert draw.any() and loss(x) == 1.0 - inter / max(union, 1.0)
