"""The silhouette objective and its minimisation: ``1 - soft IoU`` of twin and real region, Nelder-Mead."""

from __future__ import annotations

import cv2
import numpy as np

from rebot_lerobot.calibrate.framewise import level_size
from rebot_lerobot.calibrate.pnp import CameraModel, nelder_mead, orbit_basis
from rebot_lerobot.calibrate.raster import accumulate_rows, empty_canvases, fill_frames, iou_totals, project_pieces
from rebot_lerobot.calibrate.silhouette import MIN_DEPTH_M, PosedRobot
from rebot_lerobot.threads import split_in_two


class SilhouetteLoss:
    """``1 - soft IoU`` between the twin's silhouettes and the real regions, at one resolution."""

    def __init__(
        self,
        model: CameraModel,
        posed: list[PosedRobot],
        regions: list[np.ndarray],
        long_side: int,
        supersample: int = 2,
        static_fraction: float | None = None,
    ) -> None:
        self.model = model
        self.static_fraction = static_fraction
        self.posed = posed
        W, H = model.base.width, model.base.height
        self.width, self.height = level_size(W, H, long_side)
        self.scale = np.diag([self.width / W, self.height / H, 1.0])
        self.ss = supersample
        self.targets = [
            np.stack(
                [cv2.resize(m.astype(np.float32), (self.width, self.height), interpolation=cv2.INTER_AREA) for m in r]
            )
            for r in regions
        ]
        self.target_sums = [target.sum(axis=0) for target in self.targets]
        self._scratch_canvases: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def rebased(self, model: CameraModel) -> SilhouetteLoss:
        """The same loss (same frames, size and targets) around another base camera of the same size."""
        other = SilhouetteLoss.__new__(SilhouetteLoss)
        other.__dict__.update(self.__dict__)
        other.model = model
        return other

    def _level_camera(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Intrinsics of the supersampled level image and the camera pose (4, 4) for camera ``x``."""
        K, T = self.model.matrices(x)
        ss = self.ss
        K_level = np.diag([ss, ss, 1.0]) @ self.scale @ K
        K_level[0, 2] += (ss - 1) / 2  # supersampled pixel centres
        K_level[1, 2] += (ss - 1) / 2
        return K_level, T

    def __call__(self, x: np.ndarray) -> float:
        K_level, T = self._level_camera(x)
        static = -1.0 if self.static_fraction is None else float(self.static_fraction)
        inter = union = 0.0
        for posed, target, target_sum in zip(self.posed, self.targets, self.target_sums, strict=True):
            both, either = self._sums(posed, target, target_sum, K_level, T, static)
            inter += both
            union += either
        return 1.0 - inter / max(union, 1.0)

    def _sums(
        self,
        posed: PosedRobot,
        target: np.ndarray,
        target_sum: np.ndarray,
        K_level: np.ndarray,
        T: np.ndarray,
        static: float,
    ) -> tuple[float, float]:
        """:func:`~rebot_lerobot.calibrate.raster.soft_iou_sums` of one episode on two threads: the frames'
        pieces projected and filled in two halves, then the target rows summed in two halves (each pixel
        still adds its frames in order: the same value as on one thread)."""
        key = (len(target), posed.points.shape[1])
        canvases, spans, orders = self._scratch(*key)
        wanted = np.ones(len(posed.piece_slices), dtype=bool)
        sums = np.zeros((3, self.height, self.width), dtype=np.float32)
        ss = self.ss

        def fill(start: int, stop: int) -> None:
            u, v, draw, _ = project_pieces(
                posed.points[start:stop], posed.piece_slices, K_level, T, self.width * ss, self.height * ss,
                wanted, MIN_DEPTH_M,
            )  # fmt: skip
            fill_frames(u, v, draw, posed.piece_slices, canvases, spans, orders, start)

        def accumulate(start: int, stop: int) -> None:
            accumulate_rows(canvases, spans, ss, target, sums[0], sums[1], sums[2], start, stop)

        try:
            split_in_two(fill, len(target))
            split_in_two(accumulate, self.height)
        except BaseException:
            self._scratch_canvases.pop(key, None)  # left part-filled: made anew when next needed
            raise
        return iou_totals(sums[0], sums[1], sums[2], target_sum, static, len(target))

    def _scratch(self, frames: int, points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Zero canvases, empty spans and the last point orders for ``frames`` frames of ``points`` points
        (every evaluation leaves the canvases zero), kept between evaluations: the finest level's canvases
        are several MB, and the last camera's orders make the hulls' sort about linear."""
        key = (frames, points)
        if key not in self._scratch_canvases:
            self._scratch_canvases[key] = empty_canvases(frames, points, self.height, self.width, self.ss)
        return self._scratch_canvases[key]


def twin_moves(masks: np.ndarray, static_fraction: float | None) -> np.ndarray:
    """``(H, W)`` bool: pixels the twin's masks ``(T, H, W)`` (bool or soft) cover in fewer than
    ``static_fraction`` of the frames, where moving foreground can see the robot (all True for None)."""
    if static_fraction is None or len(masks) < 2:
        return np.ones(masks.shape[1:], dtype=bool)
    return masks.mean(axis=0) < static_fraction


def simplex_steps(model: CameraModel, target: np.ndarray, free: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Nelder-Mead's initial steps of the ``free`` parameters, times ``scale``: rotation 0.03 rad, camera
    centre 3% of its distance (m) to ``target``, log focal 0.06, log aspect 0.03."""
    distance = model.distance_scale(target)
    step = np.array([0.03, 0.03, 0.03, 0.03 * distance, 0.03 * distance, 0.03 * distance, 0.06, 0.03]) * scale
    return step[free]


def refine_camera(
    loss: SilhouetteLoss,
    x0: np.ndarray,
    free: np.ndarray,
    steps: np.ndarray,
    evals: int,
    restarts: int = 2,
    target: np.ndarray | None = None,
    stall_evals: int | None = None,
    stall_tolerance: float = 1e-4,
) -> tuple[np.ndarray, float]:
    """Nelder-Mead over the free parameters, restarted from the best point with a smaller simplex.

    Args:
        loss: The loss to minimise (its ``model`` parametrises ``x``).
        x0: Start (8,).
        free: Which parameters move (8,) bool.
        steps: Initial simplex edges of the free parameters (:func:`simplex_steps`).
        evals: Evaluation budget.
        restarts: Restarts from the best point, each with half the simplex.
        target: Where given (3,) (metres; the workspace centre), the simplex moves along
            :func:`~rebot_lerobot.calibrate.pnp.orbit_basis` about it (re-derived at each restart):
            coordinate ``j`` of ``free`` is that basis's motion ``j`` (a centre step becomes an orbit
            or a move along the axis, a focal step a dolly zoom), each with the same step. None =
            the plain parameters.
        stall_evals: Where given, the fit (restarts included) ends once its best value has fallen by less
            than ``stall_tolerance`` over the last this many evaluations: the budget is for a start that is
            still walking, not for one that has arrived. None spends the budget.
        stall_tolerance: That least fall of the loss (``1 - soft IoU``).
    """
    x_best = x0.copy()
    f_best = loss(x_best)
    budget = evals
    running_best: list[float] = [f_best]  # after each evaluation, across restarts

    def stalled() -> bool:
        return (
            stall_evals is not None
            and len(running_best) > stall_evals
            and running_best[-1 - stall_evals] - running_best[-1] < stall_tolerance
        )

    for attempt in range(restarts + 1):
        if budget <= 2 * free.sum() + 2 or stalled():
            break
        # Nelder-Mead moves theta, the step along each direction; plain = the free parameters' axes.
        directions = (orbit_basis(loss.model, x_best, target) if target is not None else np.eye(len(x_best)))[:, free]

        def objective(theta: np.ndarray, base: np.ndarray = x_best, directions: np.ndarray = directions) -> float:
            value = loss(base + directions @ theta)
            running_best.append(min(value, running_best[-1]))
            return value

        theta, value, used = nelder_mead(
            objective,
            np.zeros(int(free.sum())),
            steps * (0.5**attempt),
            max_evals=max(budget // (restarts + 1 - attempt), 20),
            stop=stalled,
        )
        budget -= used
        if value < f_best:
            x_best = x_best + directions @ theta
            f_best = value
    return x_best, f_best
