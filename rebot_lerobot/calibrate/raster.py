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

    Andrew's monotone chain over the points sorted by x then y. ``order[start:stop]`` holds a
    permutation of ``start .. stop - 1`` and is left sorted: insertion sort from the order the last
    camera left (a nearby camera's points are nearly in order, so the sort is about linear), the same
    hull whatever order it starts from. ``out_*`` hold ``2 * (stop - start)``. Collinear points are dropped.
    """
    n = stop - start
    for j in range(start + 1, stop):
        i = order[j]
        position = j
        while position > start:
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
            i = order[start + j] if pass_ == 0 else order[stop - 1 - j]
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
    canvas: np.ndarray,
    spans: np.ndarray,
    extent: np.ndarray,
    hx: np.ndarray,
    hy: np.ndarray,
    m: int,
    x0: int,
    y0: int,
    value: np.uint8,
) -> None:
    """Fill the convex polygon ``(hx, hy)[:m]`` (image pixels) into ``canvas``, the window of the image
    whose corner is pixel ``(x0, y0)``: the pixels whose centres lie inside or on the boundary.

    Each edge adds its crossing of the rows it spans (within ``_EPS``) to those rows' extent, so the
    work is the polygon's rows, not rows times edges. ``spans`` ``(rows, 2)`` int: each canvas row's
    first and last filled column so far, widened. ``extent`` ``(rows, 2)`` float: scratch.
    """
    rows, cols = canvas.shape
    y_low, y_high = hy[0], hy[0]
    for j in range(1, m):
        y_low, y_high = min(y_low, hy[j]), max(y_high, hy[j])
    first, last = max(y0, int(np.ceil(y_low - _EPS))), min(y0 + rows - 1, int(np.floor(y_high + _EPS)))
    if first > last:
        return
    left, right = extent[:, 0], extent[:, 1]
    for r in range(last - first + 1):
        left[r], right[r] = np.inf, -np.inf
    for j in range(m):
        ax, ay = hx[j], hy[j]
        bx, by = hx[(j + 1) % m], hy[(j + 1) % m]
        r0 = max(first, int(np.ceil(min(ay, by) - _EPS)))
        r1 = min(last, int(np.floor(max(ay, by) + _EPS)))
        horizontal = abs(by - ay) < _EPS
        for r in range(r0, r1 + 1):
            if horizontal:
                left[r - first], right[r - first] = min(left[r - first], ax, bx), max(right[r - first], ax, bx)
            else:
                x = ax + (r - ay) * (bx - ax) / (by - ay)
                left[r - first], right[r - first] = min(left[r - first], x), max(right[r - first], x)
    for r in range(first, last + 1):
        c0 = max(x0, int(np.ceil(left[r - first] - _EPS)))
        c1 = min(x0 + cols - 1, int(np.floor(right[r - first] + _EPS)))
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
    order = np.arange(u.shape[1])  # each frame's sort starts from the last frame's order
    spans = np.empty((masks.shape[1], 2), dtype=np.int64)  # unused here: masks hold the pixels
    extent = np.empty((masks.shape[1], 2))
    fill_value = np.uint8(value)
    for i in range(len(u)):
        for k in range(len(slices)):
            if draw[i, k]:
                m = _hull(u[i], v[i], slices[k, 0], slices[k, 1], order, hx, hy)
                _fill(masks[i], spans, extent, hx, hy, m, x0, y0, fill_value)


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
def fill_frames(
    us: np.ndarray,
    vs: np.ndarray,
    draw: np.ndarray,
    slices: np.ndarray,
    canvases: np.ndarray,
    spans: np.ndarray,
    orders: np.ndarray,
    first: int,
) -> None:
    """Fill the pieces of frames ``first .. first + len(us)`` into their own canvases (the first step of
    :func:`soft_iou_sums`, one frame range per thread).

    Args:
        us: ``(n, P)`` supersampled pixel columns of those frames' points.
        vs: ``(n, P)`` supersampled pixel rows.
        draw: ``(n, K)`` bool, the pieces to fill.
        slices: ``(K, 2)`` start/stop of each piece's points.
        canvases: ``(F, H, W)`` uint8 supersampled images, all zero where not yet filled.
        spans: ``(F, H, 2)`` int, each canvas row's first and last filled column (``[W, -1]`` when empty);
            widened here.
        orders: ``(F, P)`` int, per frame a permutation of the points that sorts each piece's by image x
            then y: the last evaluation's (any permutation within each piece will do; left sorted).
        first: Index of the first of these frames in ``canvases``.
    """
    widest = 0
    for k in range(len(slices)):
        widest = max(widest, slices[k, 1] - slices[k, 0])
    hx, hy = np.empty(2 * widest + 2), np.empty(2 * widest + 2)
    extent = np.empty((canvases.shape[1], 2))
    one = np.uint8(1)
    for j in range(len(us)):
        for k in range(len(slices)):
            if draw[j, k]:
                m = _hull(us[j], vs[j], slices[k, 0], slices[k, 1], orders[first + j], hx, hy)
                _fill(canvases[first + j], spans[first + j], extent, hx, hy, m, 0, 0, one)


@numba.njit(cache=True, nogil=True)
def accumulate_rows(
    canvases: np.ndarray,
    spans: np.ndarray,
    supersample: int,
    targets: np.ndarray,
    both: np.ndarray,
    extra: np.ndarray,
    cover: np.ndarray,
    row_start: int,
    row_stop: int,
) -> None:
    """Add every frame's soft mask against the target to the per-pixel sums of target rows
    ``row_start .. row_stop`` and clear those canvas rows (the second step of :func:`soft_iou_sums`,
    one row range per thread). Each pixel adds its frames in order, whatever the ranges.

    Args:
        canvases: ``(F, h * ss, w * ss)`` uint8 filled canvases (cleared here).
        spans: ``(F, h * ss, 2)`` their rows' filled columns (reset here).
        supersample: ``ss``.
        targets: ``(F, h, w)`` float32 target masks in [0, 1].
        both: ``(h, w)`` float32 sums of ``min(mask, target)``.
        extra: ``(h, w)`` float32 sums of ``max(mask, target) - target``.
        cover: ``(h, w)`` float32 sums of the soft masks.
        row_start: First target row.
        row_stop: One past the last target row.
    """
    frames, w = targets.shape[0], targets.shape[2]
    ss = supersample
    scale, zero = np.float32(1.0 / (ss * ss)), np.float32(0.0)
    for r in range(row_start, row_stop):
        for i in range(frames):
            canvas, span = canvases[i], spans[i]
            low, high = w * ss, -1
            for a in range(ss):
                low, high = min(low, span[r * ss + a, 0]), max(high, span[r * ss + a, 1])
                span[r * ss + a, 0], span[r * ss + a, 1] = w * ss, -1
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


@numba.njit(cache=True, nogil=True)
def iou_totals(
    both: np.ndarray, extra: np.ndarray, cover: np.ndarray, target_sum: np.ndarray, static_fraction: float, frames: int
) -> tuple[float, float]:
    """Intersection and union over the pixels kept (the last step of :func:`soft_iou_sums`)."""
    h, w = both.shape
    keep_all = static_fraction < 0 or frames < 2
    limit = static_fraction * frames
    inter = union = 0.0
    for r in range(h):
        for c in range(w):
            if keep_all or cover[r, c] < limit:
                inter += both[r, c]
                union += target_sum[r, c] + extra[r, c]
    return inter, union


def empty_canvases(
    frames: int, points: int, height: int, width: int, supersample: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero canvases ``(frames, height * ss, width * ss)`` uint8, empty spans and identity point orders
    ``(frames, points)`` for :func:`fill_frames` (``height`` x ``width``: the targets' size)."""
    rows, cols = height * supersample, width * supersample
    spans = np.empty((frames, rows, 2), dtype=np.int64)
    spans[..., 0], spans[..., 1] = cols, -1
    orders = np.repeat(np.arange(points)[None], frames, axis=0)
    return np.zeros((frames, rows, cols), dtype=np.uint8), spans, orders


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
    One thread; :class:`~rebot_lerobot.calibrate.loss.SilhouetteLoss` runs the same three steps
    (:func:`fill_frames`, :func:`accumulate_rows`, :func:`iou_totals`) on two.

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
    canvases, spans, orders = empty_canvases(frames, us.shape[1], h, w, supersample)
    fill_frames(us, vs, draw, slices, canvases, spans, orders, 0)
    sums = np.zeros((3, h, w), dtype=np.float32)
    accumulate_rows(canvases, spans, supersample, targets, sums[0], sums[1], sums[2], 0, h)
    return iou_totals(sums[0], sums[1], sums[2], target_sum, static_fraction, frames)
