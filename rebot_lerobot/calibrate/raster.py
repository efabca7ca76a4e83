"""Compiled convex-piece rasterisation: the inner loop of every silhouette the registration scores.

A silhouette is the union of filled 2D convex hulls, one per robot piece and frame (see
:mod:`rebot_lerobot.calibrate.silhouette`). Registration fills millions of them (the loss at every
Nelder-Mead step, the view search's grid), and one ``cv2.convexHull`` + ``cv2.fillConvexPoly`` call
pair per piece cost more in Python call overhead than in filling. Here one numba-compiled call fills
every piece of every frame: the hull by Andrew's monotone chain, the fill by scanlines.

Fill rule: a pixel is filled when its centre (integer coordinates, OpenCV's convention) lies inside
the hull or on its boundary, so a hull covers its area in pixels (supersampled, its coverage converges
to the exact area). ``cv2.fillConvexPoly`` (used before) also fills every pixel its 8-connected edges
touch, about half a pixel wider all round: against MuJoCo's segmentation of Bridge episode 0 from
SimplerEnv's camera, the fine pieces' IoU at 160x120 / 320x240 / 640x480 is 0.927 / 0.969 / 0.979 with
this rule, 0.872 / 0.944 / 0.955 with OpenCV's.
"""

from __future__ import annotations

import numba
import numpy as np

_EPS = 1e-9


@numba.njit(cache=True, nogil=True)
def _hull(
    xs: np.ndarray, ys: np.ndarray, start: int, stop: int, order: np.ndarray, out_x: np.ndarray, out_y: np.ndarray
) -> int:
    """Convex hull of the points ``(xs, ys)[start:stop]`` into ``out_*`` (in order round it); its size.

    Andrew's monotone chain over the points sorted by x then y (insertion sort: pieces hold tens of
    points); ``order`` is scratch of ``stop - start`` entries, ``out_*`` of ``2 * (stop - start)``.
    Collinear points are dropped.
    """
    n = stop - start
    for j in range(n):
        i = start + j
        position = j
        while position > 0:
            other = order[position - 1]
            if xs[other] < xs[i] or (xs[other] == xs[i] and ys[other] <= ys[i]):
                break
            order[position] = other
            position -= 1
        order[position] = i
    size = 0
    for pass_ in range(2):
        chain_start = size
        for j in range(n):
            i = order[j] if pass_ == 0 else order[n - 1 - j]
            x, y = xs[i], ys[i]
            while size >= chain_start + 2:
                ax, ay = out_x[size - 2], out_y[size - 2]
                bx, by = out_x[size - 1], out_y[size - 1]
                if (bx - ax) * (y - ay) - (by - ay) * (x - ax) > _EPS:
                    break
                size -= 1
            out_x[size], out_y[size] = x, y
            size += 1
        size -= 1  # each chain's last point is the other's first
    return max(size, 1)


@numba.njit(cache=True, nogil=True)
def _fill(
    canvas: np.ndarray, spans: np.ndarray, hx: np.ndarray, hy: np.ndarray, m: int, x0: int, y0: int, value: np.uint8
) -> None:
    """Fill the convex polygon ``(hx, hy)[:m]`` (image pixels) into ``canvas``, the window of the image
    whose corner is pixel ``(x0, y0)``: the pixels whose centres lie inside or on the boundary.
    ``spans`` ``(rows, 2)`` int: each canvas row's first and last filled column so far, widened."""
    rows, cols = canvas.shape
    y_low, y_high = hy[0], hy[0]
    for j in range(1, m):
        y_low, y_high = min(y_low, hy[j]), max(y_high, hy[j])
    first, last = max(y0, int(np.ceil(y_low - _EPS))), min(y0 + rows - 1, int(np.floor(y_high + _EPS)))
    for r in range(first, last + 1):
        left, right = np.inf, -np.inf
        for j in range(m):
            ax, ay = hx[j], hy[j]
            bx, by = hx[(j + 1) % m], hy[(j + 1) % m]
            if (ay - _EPS <= r <= by + _EPS) or (by - _EPS <= r <= ay + _EPS):
                if abs(by - ay) < _EPS:
                    left, right = min(left, ax, bx), max(right, ax, bx)
                else:
                    x = ax + (r - ay) * (bx - ax) / (by - ay)
                    left, right = min(left, x), max(right, x)
        c0, c1 = max(x0, int(np.ceil(left - _EPS))), min(x0 + cols - 1, int(np.floor(right + _EPS)))
        if c0 <= c1:
            canvas[r - y0, c0 - x0 : c1 - x0 + 1] = value
            spans[r - y0, 0] = min(spans[r - y0, 0], c0 - x0)
            spans[r - y0, 1] = max(spans[r - y0, 1], c1 - x0)


@numba.njit(cache=True, nogil=True)
def fill_pieces(
    u: np.ndarray,
    v: np.ndarray,
    draw: np.ndarray,
    slices: np.ndarray,
    masks: np.ndarray,
    x0: int,
    y0: int,
    value: int,
) -> None:
    """Fill every drawn piece of every frame into ``masks``.

    Args:
        u: ``(F, P)`` pixel columns of all pieces' points.
        v: ``(F, P)`` pixel rows.
        draw: ``(F, K)`` bool, which pieces to fill per frame.
        slices: ``(K, 2)`` int start/stop of each piece's points along ``P``.
        masks: ``(F, rows, cols)`` uint8 window of the image whose corner is pixel ``(x0, y0)``.
        x0: Column of the window's corner.
        y0: Row of the window's corner.
        value: Value of filled pixels.
    """
    widest = 0
    for k in range(len(slices)):
        widest = max(widest, slices[k, 1] - slices[k, 0])
    hx, hy = np.empty(2 * widest + 2), np.empty(2 * widest + 2)
    order = np.empty(widest, dtype=np.int64)
    spans = np.empty((masks.shape[1], 2), dtype=np.int64)  # unused here: masks hold the pixels
    fill_value = np.uint8(value)
    for i in range(len(u)):
        for k in range(len(slices)):
            if draw[i, k]:
                m = _hull(u[i], v[i], slices[k, 0], slices[k, 1], order, hx, hy)
                _fill(masks[i], spans, hx, hy, m, x0, y0, fill_value)


@numba.njit(cache=True, nogil=True)
def project_pieces(
    points: np.ndarray,
    slices: np.ndarray,
    K: np.ndarray,
    T_camera_from_world: np.ndarray,
    width: int,
    height: int,
    wanted: np.ndarray,
    min_depth: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Project every piece's points, decide which pieces to draw, and bound what is drawn.

    Args:
        points: ``(F, P, 3)`` world points (metres).
        slices: ``(K, 2)`` start/stop of each piece's points along ``P``.
        K: Intrinsics (3, 3) of a ``width`` x ``height`` image.
        T_camera_from_world: Camera pose (4, 4).
        width: Image width, pixels.
        height: Image height, pixels.
        wanted: ``(K,)`` bool, the pieces that may be drawn.
        min_depth: Pieces with a point closer to the camera plane than this (metres) are not drawn.

    Returns:
        Pixel columns and rows ``(F, P)``, which pieces to draw ``(F, K)`` bool (wanted, in front of
        the camera, overlapping the image), and the bounds ``[u_min, v_min, u_max, v_max]`` of the
        drawn pieces' points (``[inf, inf, -inf, -inf]`` when none is drawn).
    """
    frames, count = points.shape[0], points.shape[1]
    us, vs = np.empty((frames, count)), np.empty((frames, count))
    draw = np.zeros((frames, len(slices)), dtype=np.bool_)
    bounds = np.array([np.inf, np.inf, -np.inf, -np.inf])
    for i in range(frames):
        for k in range(len(slices)):
            near, u_low, u_high, v_low, v_high = np.inf, np.inf, -np.inf, np.inf, -np.inf
            for j in range(slices[k, 0], slices[k, 1]):
                x, y, z = points[i, j, 0], points[i, j, 1], points[i, j, 2]
                cx = T_camera_from_world[0, 0] * x + T_camera_from_world[0, 1] * y + T_camera_from_world[0, 2] * z
                cy = T_camera_from_world[1, 0] * x + T_camera_from_world[1, 1] * y + T_camera_from_world[1, 2] * z
                cz = T_camera_from_world[2, 0] * x + T_camera_from_world[2, 1] * y + T_camera_from_world[2, 2] * z
                cx += T_camera_from_world[0, 3]
                cy += T_camera_from_world[1, 3]
                cz += T_camera_from_world[2, 3]
                near = min(near, cz)
                if cz <= 0.0:
                    us[i, j] = vs[i, j] = 0.0
                    continue
                u = K[0, 0] * cx / cz + K[0, 2]
                v = K[1, 1] * cy / cz + K[1, 2]
                us[i, j], vs[i, j] = u, v
                u_low, u_high, v_low, v_high = min(u_low, u), max(u_high, u), min(v_low, v), max(v_high, v)
            if wanted[k] and near >= min_depth and u_high >= 0 and u_low < width and v_high >= 0 and v_low < height:
                draw[i, k] = True
                bounds[0], bounds[1] = min(bounds[0], u_low), min(bounds[1], v_low)
                bounds[2], bounds[3] = max(bounds[2], u_high), max(bounds[3], v_high)
    return us, vs, draw, bounds


@numba.njit(cache=True, nogil=True)
def soft_iou_sums(
    us: np.ndarray,
    vs: np.ndarray,
    draw: np.ndarray,
    slices: np.ndarray,
    supersample: int,
    targets: np.ndarray,
    target_sum: np.ndarray,
    static_fraction: float,
) -> tuple[float, float]:
    """Intersection and union, summed over frames, of the twin's soft masks and the targets.

    Each frame's pieces are filled into a binary image ``supersample`` times the targets' size
    (``us`` / ``vs`` are pixels of that image); a target pixel's soft mask is the fraction of its
    ``supersample`` x ``supersample`` block that is filled. Pixels where the soft masks' mean over
    frames reaches ``static_fraction`` are left out (negative: none; also none with one frame).

    Args:
        us: ``(F, P)`` supersampled pixel columns of the pieces' points.
        vs: ``(F, P)`` supersampled pixel rows.
        draw: ``(F, K)`` bool, the pieces to fill (see :func:`project_pieces`).
        slices: ``(K, 2)`` start/stop of each piece's points.
        supersample: Supersampling factor.
        targets: ``(F, h, w)`` float32 target masks in [0, 1].
        target_sum: ``(h, w)`` float32, ``targets.sum(axis=0)``.
        static_fraction: See above.

    Returns:
        ``(sum of min(mask, target), sum of max(mask, target))`` over the pixels kept.
    """
    frames, h, w = targets.shape
    ss = supersample
    canvas = np.zeros((h * ss, w * ss), dtype=np.uint8)
    both = np.zeros((h, w), dtype=np.float32)
    extra = np.zeros((h, w), dtype=np.float32)  # max(mask, target) - target
    cover = np.zeros((h, w), dtype=np.float32)
    widest = 0
    for k in range(len(slices)):
        widest = max(widest, slices[k, 1] - slices[k, 0])
    hx, hy = np.empty(2 * widest + 2), np.empty(2 * widest + 2)
    order = np.empty(widest, dtype=np.int64)
    spans = np.empty((h * ss, 2), dtype=np.int64)
    spans[:, 0], spans[:, 1] = w * ss, -1
    one, scale, zero = np.uint8(1), np.float32(1.0 / (ss * ss)), np.float32(0.0)
    for i in range(frames):
        for k in range(len(slices)):
            if draw[i, k]:
                m = _hull(us[i], vs[i], slices[k, 0], slices[k, 1], order, hx, hy)
                _fill(canvas, spans, hx, hy, m, 0, 0, one)
        # Each target row, over the filled columns of its canvas rows; the canvas is cleared after.
        for r in range(h):
            low, high = w * ss, -1
            for a in range(ss):
                low, high = min(low, spans[r * ss + a, 0]), max(high, spans[r * ss + a, 1])
                spans[r * ss + a, 0], spans[r * ss + a, 1] = w * ss, -1
            for c in range(low // ss, high // ss + 1):
                filled = 0
                for a in range(ss):
                    for b in range(ss):
                        filled += canvas[r * ss + a, c * ss + b]
                        canvas[r * ss + a, c * ss + b] = 0
                if filled:
                    mask = filled * scale
                    target = targets[i, r, c]
                    both[r, c] += min(mask, target)
                    extra[r, c] += max(mask - target, zero)
                    cover[r, c] += mask
    keep_all = static_fraction < 0 or frames < 2
    limit = static_fraction * frames
    inter = union = 0.0
    for r in range(h):
        for c in range(w):
            if keep_all or cover[r, c] < limit:
                inter += both[r, c]
                union += target_sum[r, c] + extra[r, c]
    return inter, union
