"""A wide search around a rough camera: viewpoints about the workspace, each aimed and scaled by the video.

The silhouette loss has a narrow basin (about 5 cm / 5 degrees, ``benchmarks/registration_basin.py``):
from a start farther off the twin lies beside the real robot and no local step brings them together.
Most of a start's error, though, lies in what the real region measures without any camera: where the
robot is in the image. So each candidate viewpoint is **aimed** before it is scored: turned about
its centre until the twin's mean centroid (its moving pixels, over the frames) lands on the real
region's (:attr:`ViewSearchConfig.aim_rounds` rounds). What is left to search is where the workspace
is seen from and the roll about the line of sight: a grid of azimuth (about the world vertical) and
elevation (about the start camera's horizontal axis) of the camera centre about the workspace centre,
its distance to it, and roll, each scored by the soft IoU of Gaussian-blurred silhouettes against the
blurred real region (the whole grid on a few frames first, its best on all); the best few are
refined by Nelder-Mead in those four numbers, then in the full pose with the plain silhouette loss.
(The distance is searched, not read from the region's size: where
the image border cuts the arm, as in the Bridge view, a camera moved back sees more of the arm and the
twin's spread grows, not shrinks.) The start itself is refined too and competes. The focal length
stays the start's: silhouettes barely tell distance from focal length (the basin benchmark's
scene 2 ended confident 12 cm off with the focal 22% short).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from rebot_lerobot.calibrate.framewise import evenly_spaced, level_size
from rebot_lerobot.calibrate.loss import SilhouetteLoss, refine_camera, simplex_steps
from rebot_lerobot.calibrate.pnp import NUM_PARAMS, POSE, CameraModel, nelder_mead, rotation_matrix
from rebot_lerobot.calibrate.silhouette import PosedRobot, rasterize
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.threads import parallel_frames


@dataclass
class ViewSearchResult:
    """What :func:`view_search` found.

    Attributes:
        start: The rough camera the search began from.
        start_loss: The start's loss after the same pose refinement as the candidates'.
        candidates: ``(loss, camera)`` of the pose-refined candidates, best first (``1 - soft IoU``).
        replaced_start: Whether the best candidate beat the refined start by ``min_gain``.
    """

    start: CameraCalibration
    start_loss: float
    candidates: list[tuple[float, CameraCalibration]]
    replaced_start: bool

    @property
    def camera(self) -> CameraCalibration:
        """The camera to continue from: the best candidate where it replaced the start, else the start
        itself (unrefined)."""
        return self.candidates[0][1] if self.replaced_start else self.start


@dataclass(frozen=True)
class ViewSearchConfig:
    """Parameters of :func:`view_search`.

    Attributes:
        long_side: Long side (pixels) of the images candidates are scored at.
        blur_sigma_px: Gaussian blur of both silhouettes there (pixels): a candidate a few degrees off
            still overlaps the region.
        azimuth_deg: Camera-centre azimuths about the workspace centre, relative to the start's (degrees).
        elevation_deg: Elevations likewise, about the start camera's horizontal axis (degrees).
        roll_deg: Rolls about the line of sight, relative to the start's up direction (degrees).
        distance_factors: Distances to the workspace centre, as factors of the start's.
        aim_rounds: Re-aim rounds per candidate.
        prepass_frames: The whole grid is first scored on this many of the frames (evenly spaced over
            the episodes), and only the best ``prepass_keep`` on all of them; None scores the grid on all.
            Rendering is most of the search's cost.
        prepass_keep: Grid candidates rescored on every frame after the pre-pass.
        keep: Grid candidates refined in (azimuth, elevation, roll, log distance).
        angle_step_deg: Nelder-Mead's initial step there in the angles (degrees) ...
        log_distance_step: ... and in the log of the distance.
        view_evals: Evaluations per refined candidate there.
        pose_keep: Of those, the best refined in the full pose (with the start).
        pose_long_side: Long side (pixels) of that refinement's silhouette loss.
        pose_evals: Evaluations per candidate there.
        min_gain: A candidate replaces the start only when its IoU there beats the refined start's by this.
    """

    long_side: int = 64
    blur_sigma_px: float = 2.0
    azimuth_deg: tuple[float, ...] = (-40.0, -20.0, 0.0, 20.0, 40.0)
    elevation_deg: tuple[float, ...] = (-40.0, -20.0, 0.0, 20.0, 40.0)
    roll_deg: tuple[float, ...] = (-45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0)
    distance_factors: tuple[float, ...] = (0.7, 0.85, 1.0, 1.2, 1.45)
    aim_rounds: int = 2
    prepass_frames: int | None = 4
    prepass_keep: int = 60
    keep: int = 4
    angle_step_deg: float = 8.0
    log_distance_step: float = 0.1
    view_evals: int = 50
    pose_keep: int = 2
    pose_long_side: int = 80
    pose_evals: int = 150
    min_gain: float = 0.02

    def __post_init__(self) -> None:
        if self.long_side < 16 or self.pose_long_side < 16:
            raise ValueError("long_side and pose_long_side must be at least 16 pixels")
        if not (self.azimuth_deg and self.elevation_deg and self.roll_deg and self.distance_factors):
            raise ValueError("azimuth_deg, elevation_deg, roll_deg and distance_factors need at least one value each")
        if min(self.distance_factors) <= 0:
            raise ValueError(f"distance_factors must be positive, got {self.distance_factors}")
        if self.aim_rounds < 1 or self.keep < 1 or self.pose_keep < 1 or self.prepass_keep < self.keep:
            raise ValueError("aim_rounds, keep and pose_keep must be at least 1, and prepass_keep at least keep")
        if self.prepass_frames is not None and self.prepass_frames < 3:
            raise ValueError(f"prepass_frames must be at least 3 (the aim needs 3 frames), got {self.prepass_frames}")


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking direction ``a`` to direction ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    sine = float(np.linalg.norm(axis))
    if sine < 1e-12:
        return np.eye(3)
    return rotation_matrix(axis / sine * np.arctan2(sine, float(a @ b)))


def _centroids(masks: np.ndarray) -> np.ndarray:
    """Centroid ``(F, 2)`` (x, y, pixels) per frame of ``(F, h, w)`` bool; NaN where a frame has fewer than 3 pixels."""
    centroids = np.full((len(masks), 2), np.nan)
    for index, mask in enumerate(masks):
        ys, xs = np.nonzero(mask)
        if len(xs) >= 3:
            centroids[index] = xs.mean(), ys.mean()
    return centroids


def _blurred(masks: np.ndarray, sigma: float) -> np.ndarray:
    return np.stack([cv2.GaussianBlur(m.astype(np.float32), (0, 0), sigma) for m in masks])


class _Scorer:
    """Renders, aligns and scores candidate cameras at the search resolution."""

    def __init__(
        self,
        posed: Sequence[PosedRobot],
        regions: Sequence[np.ndarray],
        start: CameraCalibration,
        config: ViewSearchConfig,
        static_fraction: float | None,
    ) -> None:
        self.posed, self.start, self.config, self.static_fraction = list(posed), start, config, static_fraction
        self.width, self.height = level_size(start.width, start.height, config.long_side)
        self.K = np.diag([self.width / start.width, self.height / start.height, 1.0]) @ start.K
        self.K_inverse = np.linalg.inv(self.K)
        size = (self.width, self.height)
        small = [
            np.stack([cv2.resize(m.astype(np.uint8), size, interpolation=cv2.INTER_AREA) for m in r]) > 0
            for r in regions
        ]
        self.targets = [_blurred(s, config.blur_sigma_px) for s in small]
        self.centroids = np.concatenate([_centroids(s) for s in small])
        self.centre = np.median(np.concatenate([p.tcp for p in self.posed]), axis=0)

    def render(self, R_cw: np.ndarray, centre: np.ndarray) -> list[np.ndarray]:
        """The twin's moving pixels ``(F, h, w)`` bool per episode (pixels covered in at least
        ``static_fraction`` of the frames left out, as the moving-foreground region cannot hold them)."""
        T = np.eye(4)
        T[:3, :3] = R_cw
        T[:3, 3] = -R_cw @ centre
        out = []
        for posed in self.posed:
            masks = rasterize(posed, self.K, T, self.width, self.height)
            if self.static_fraction is not None and len(masks) > 1:
                masks &= (masks.mean(axis=0) < self.static_fraction)[None]
            out.append(masks)
        return out

    def aim(self, R_cw: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]] | None:
        """The camera turned about its centre onto the region, and its masks; None when the twin and the
        region share fewer than 3 frames with pixels."""
        for _ in range(self.config.aim_rounds):
            centroids = _centroids(np.concatenate(self.render(R_cw, centre)))
            both = np.isfinite(centroids[:, 0]) & np.isfinite(self.centroids[:, 0])
            if both.sum() < 3:
                return None
            twin_ray = self.K_inverse @ np.r_[centroids[both].mean(axis=0), 1.0]
            region_ray = self.K_inverse @ np.r_[self.centroids[both].mean(axis=0), 1.0]
            R_cw = _rotation_between(twin_ray, region_ray) @ R_cw
        return R_cw, self.render(R_cw, centre)

    def score(self, masks: list[np.ndarray]) -> float:
        """``1 -`` soft IoU of the blurred twin masks and the blurred regions, over every frame."""
        inter = union = 0.0
        for mask, target in zip(masks, self.targets, strict=True):
            soft = _blurred(mask, self.config.blur_sigma_px)
            inter += float(np.minimum(soft, target).sum())
            union += float(np.maximum(soft, target).sum())
        return 1.0 - inter / max(union, 1e-6)


def _prepass_scorer(
    posed: Sequence[PosedRobot],
    regions: Sequence[np.ndarray],
    start: CameraCalibration,
    config: ViewSearchConfig,
    static_fraction: float | None,
) -> _Scorer | None:
    """A scorer on ``config.prepass_frames`` of the frames (evenly spaced, per episode in proportion), or
    None where the pre-pass is off or would not use fewer frames."""
    total = sum(len(r) for r in regions)
    if config.prepass_frames is None or config.prepass_frames >= total:
        return None
    picked = [evenly_spaced(np.arange(len(r)), max(1, round(config.prepass_frames * len(r) / total))) for r in regions]
    return _Scorer(
        [p.subset(i) for p, i in zip(posed, picked, strict=True)],
        [r[i] for r, i in zip(regions, picked, strict=True)],
        start,
        config,
        static_fraction,
    )


def view_search(
    posed: Sequence[PosedRobot],
    regions: Sequence[np.ndarray],
    start: CameraCalibration,
    config: ViewSearchConfig | None = None,
    static_fraction: float | None = None,
) -> ViewSearchResult:
    """A camera near the real one from a rough ``start`` (see the module docstring).

    Args:
        posed: The twin posed at the frames of ``regions``, per episode (one shared camera).
        regions: Camera-free real robot regions ``(F, H, W)`` bool per episode, at the start's size.
        start: The rough camera: its focal length is kept; its pose sets the middle of the grid.
        config: Parameters.
        static_fraction: Twin pixels covered in at least this fraction of the frames are not scored.

    Returns:
        The camera to continue from, the candidates and the refined start's loss.
    """
    config = config or ViewSearchConfig()
    scorer = _Scorer(posed, regions, start, config, static_fraction)
    R_cw0 = np.linalg.inv(start.T_world_from_camera)[:3, :3]
    centre0 = start.T_world_from_camera[:3, 3]
    up, horizontal = -R_cw0[1], R_cw0[0]
    workspace = scorer.centre

    def candidate(view: np.ndarray, scorer: _Scorer = scorer) -> tuple[float, CameraCalibration | None]:
        """Score and camera of ``view`` = (azimuth, elevation, roll) degrees and the log distance factor."""
        azimuth, elevation, roll = np.radians(view[:3])
        rig = rotation_matrix(np.array([0.0, 0.0, azimuth])) @ rotation_matrix(horizontal * elevation)
        centre = workspace + rig @ (centre0 - workspace) * np.exp(view[3])
        forward = workspace - centre
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, up)
        if np.linalg.norm(right) < 1e-3:  # looking straight along the start's up: no roll reference
            return 1.0, None
        right /= np.linalg.norm(right)
        R_cw = rotation_matrix(np.array([0.0, 0.0, roll])) @ np.stack([right, np.cross(forward, right), forward])
        aimed = scorer.aim(R_cw, centre)
        if aimed is None:
            return 1.0, None
        R_cw, masks = aimed
        T_world_from_camera = np.eye(4)
        T_world_from_camera[:3, :3] = R_cw.T
        T_world_from_camera[:3, 3] = centre
        camera = CameraCalibration(start.width, start.height, start.K.copy(), T_world_from_camera, {})
        return scorer.score(masks), camera

    grid = [
        np.array([a, e, r, np.log(d)])
        for a in config.azimuth_deg for e in config.elevation_deg for r in config.roll_deg
        for d in config.distance_factors
    ]  # fmt: skip
    # Candidates are independent and mostly compiled or OpenCV work (the GIL released): two threads.
    quick = _prepass_scorer(posed, regions, start, config, static_fraction)
    values = parallel_frames(lambda i: candidate(grid[i], quick or scorer)[0], len(grid))
    scored = sorted(zip(values, range(len(grid)), strict=True), key=lambda s: s[0])
    if quick is not None:
        kept = [i for _, i in scored[: config.prepass_keep]]
        values = parallel_frames(lambda j: candidate(grid[kept[j]])[0], len(kept))
        scored = sorted(zip(values, kept, strict=True), key=lambda s: s[0])
    steps = np.array([config.angle_step_deg] * 3 + [config.log_distance_step])

    def refine_view(index: int) -> tuple[float, CameraCalibration | None]:
        view, _, _ = nelder_mead(lambda v: candidate(v)[0], grid[index], steps, max_evals=config.view_evals)
        return candidate(view)

    best = [index for value, index in itertools.takewhile(lambda s: s[0] < 1.0, scored[: config.keep])]
    views = parallel_frames(lambda j: refine_view(best[j]), len(best))
    refined = sorted(((value, camera) for value, camera in views if camera is not None), key=lambda r: r[0])

    def pose_refined(camera: CameraCalibration) -> tuple[float, CameraCalibration]:
        model = CameraModel(camera)
        loss = SilhouetteLoss(model, list(posed), list(regions), config.pose_long_side, static_fraction=static_fraction)
        x, value = refine_camera(
            loss, np.zeros(NUM_PARAMS), POSE, simplex_steps(model, workspace, POSE, 1.0), config.pose_evals
        )
        return value, model.calibration(x)

    cameras = [camera for _, camera in refined[: config.pose_keep]] + [start]
    *candidates, (start_loss, _) = parallel_frames(lambda j: pose_refined(cameras[j]), len(cameras))
    candidates.sort(key=lambda r: r[0])
    replaced = bool(candidates) and candidates[0][0] < start_loss - config.min_gain
    return ViewSearchResult(start, start_loss, candidates, replaced)
