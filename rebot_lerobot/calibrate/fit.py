"""Register the digital twin to a real video: camera pose and focal, tip offset, time offset, quality.

Pipeline for one camera of one or several episodes (several = one scene, one shared camera):

1. **Evidence.** The twin posed at every frame from the recorded states
   (:func:`rebot_lerobot.replay.controller.track_states`: 6D IK for Bridge, recorded joints for DROID),
   as convex pieces that rasterise for any camera in about a millisecond
   (:class:`~rebot_lerobot.calibrate.silhouette.RobotSilhouette`), and the real robot region of every
   frame (:func:`~rebot_lerobot.calibrate.track.segment_robot_region`, see :data:`ROBOT_REGION_DESCRIPTION`),
   recomputed at every stage with the current twin: its background model leaves the dilated twin
   out and only components near the twin are kept.
2. **Initial camera.** A preset (Bridge: SimplerEnv's camera), a given calibration, or, where there is
   none (DROID's exterior cameras), :func:`global_search`: look-at cameras on a grid around the
   workspace plus RANSAC PnP of the dark (gripper) blob's track, shortlisted cheaply, ranked by
   silhouette IoU, the best few refined.
3. **Gripper + PnP.** The gripper is tracked in the real region by matching the twin's gripper
   silhouette (:func:`~rebot_lerobot.calibrate.track.track_gripper`) with the initial camera as prior,
   and a RANSAC PnP + robust Levenberg-Marquardt fits pose, focal and a small correction of the
   fingertip point (regularised, sigma 1 cm). Kept only if its silhouette score is better.
4. **Silhouette refinement + time offset.** Nelder-Mead on ``1 - soft IoU`` between the twin's
   silhouette and the real region over up to ``loss_frames`` frames (leaving out pixels the twin covers
   in almost every frame: the moving-foreground region cannot see robot parts that never move),
   coarse to fine (80, 160, 320 px long side), pose + focal (+ pixel aspect after a global search; the
   focal is held where the cameras' intrinsics are known: DROID's ZED 2). After the coarse level the loss
   is evaluated for each video-to-state offset in ``time_offsets`` (frames; states interpolated in
   joint space), the best ``offset_candidates`` get a short coarse fit each, and the finer levels run
   at the best of those; ``subframe_step`` either side is tried last.
5. **Quality.** The twin is rendered by MuJoCo (segmentation pass) at the source resolution for every
   frame: IoU against the real region (summed over frames; for the WidowX the region is first refined
   by colour, :func:`~rebot_lerobot.calibrate.track.refine_robot_region`), over all pixels and over the
   observable ones (:func:`~rebot_lerobot.calibrate.track.unobservable_mask`: not where the background
   itself has the robot's colour, nor where the twin never moves away: ``static_fraction``);
   ``confident`` uses the all-pixel IoU; the gripper tracked with the final camera as prior, the
   fingertip correction (``ee_offset_m``) fitted with the camera fixed, and the median reprojection
   error of the corrected fingertip point. The initial camera is scored against the same region and
   track. IoU, reprojection and the tracked fraction must pass their thresholds for ``confident``;
   failures are reported (``confident: false`` with reasons), never silently used.

Results are cached on disk per episode(s) + camera + video identity + parameters (:class:`RegistrationCache`).
:func:`evaluate` runs steps 1 and 5 only, for a given camera (one fitted to other episodes of the scene).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.calibrate.pnp import (
    ALL,
    NUM_PARAMS,
    POSE,
    POSE_FOCAL,
    CameraModel,
    fit_camera_to_tip,
    nelder_mead,
    reprojection_residuals,
    tip_points,
)
from rebot_lerobot.calibrate.silhouette import (
    PosedRobot,
    RobotSilhouette,
    project_points,
    rasterize,
    render_robot_masks,
)
from rebot_lerobot.calibrate.track import (
    CalibrationError,
    GripperTrack,
    RegionConfig,
    TrackerConfig,
    keep_components_near,
    refine_robot_region,
    segment_robot_region,
    track_gripper,
    unobservable_mask,
)
from rebot_lerobot.episode import Episode
from rebot_lerobot.replay.controller import track_states
from rebot_lerobot.twin.camera import (
    CameraCalibration,
    CameraError,
    camera_preset,
    look_at_camera,
    zed2_intrinsics,
)
from rebot_lerobot.twin.scene import Scene, SceneConfig

ROBOT_REGION_DESCRIPTION = (
    "moving foreground (temporal median in Lab leaving out the twin dilated by 4% of the diagonal, "
    "exposure matched, dE hysteresis 10/20) gated by the robot's appearance "
    "(WidowX: L* <= 25 and chroma <= 16; Panda: chroma <= 16), closed inside the foreground, opened "
    "(thin cables removed), connected components within 10% of the image diagonal of the fitted twin kept whole; "
    "WidowX: then refined by GrabCut in a band of 3% of the diagonal around the twin (motion evidence and "
    "robot-coloured twin pixels start as probable robot). IoU is reported over all pixels and over observable "
    "pixels (leaving out where the robot-free background has the robot's colour: black on black, and "
    "where the twin stays in at least 90% of the frames: robot parts that never move are not moving foreground)"
)

REFINE_ROBOTS = ("widowx_250s",)
"""Robots whose real region is refined by colour by default (see ``RegistrationConfig.refine_region``).
On the shared DROID episodes it made IoU worse: ep0 exterior_1 0.36 -> 0.19, ep5 exterior_2 0.70 -> 0.45."""

CACHE_VERSION = 4
"""Bumped when results change in ways the parameters do not capture."""

KNOWN_INTRINSICS_ROBOTS = ("franka_panda_robotiq_2f85",)
"""Robots whose datasets' cameras have known intrinsics, so the focal length is held by default
(``RegistrationConfig.fit_focal=None``): DROID's ZED 2 (:func:`~rebot_lerobot.twin.camera.zed2_intrinsics`).
On the synthetic DROID view (``benchmarks/registration_synthetic.py``) the free focal trades against
the distance (0.18 m, 7.5 deg off, fx 200 against 131); held, the search lands 1.1 cm and 1.7 deg off."""

DEFAULT_PRESETS: dict[str, str | None] = {"widowx_250s": "simplerenv_bridge", "franka_panda_robotiq_2f85": None}
"""Initial camera per robot type; None = global search (DROID's exterior cameras move between scenes)."""


@dataclass(frozen=True)
class RegistrationConfig:
    """Parameters of a registration.

    Attributes:
        levels: Long sides (pixels) of the coarse-to-fine silhouette levels.
        evals: Nelder-Mead evaluations per level.
        loss_frames: Frames in the silhouette loss (evenly spaced over frames with robot pixels).
        search_frames: Of those, the frames that score a global search's candidates.
        max_frames: Frames read per episode (evenly spaced) when it is longer.
        fit_focal: Fit the focal length; False holds the initial camera's focal and pixel aspect
            everywhere (the global search tries only its focal guess); None = hold them for robots whose
            cameras have known intrinsics (:data:`KNOWN_INTRINSICS_ROBOTS`), fit them otherwise.
        fit_aspect: Fit fy/fx as well (when the focal is fitted); None = only when the initial camera
            came from a global search.
        time_offsets: Video-to-state offsets tried (frames); empty = assume 0.
        offset_candidates: The best this many offsets (scored with the camera fitted at offset 0) are
            each fitted briefly at the coarsest level to choose one by: the camera fitted at 0 absorbs
            part of a real offset (the synthetic test video, one frame late, scored 0 best when fitted jointly
            over two episodes with 5 loss frames each).
        tip_offset_sigma_m: Prior sigma of the tip point's correction (the ``ee_offset_m``).
        search_focal_factors: Focal factors tried by the global search around its focal guess (when the
            focal is fitted).
        min_iou: ``confident`` needs at least this silhouette IoU.
        max_reprojection_fraction: ... and at most this median reprojection error, as a fraction of the
            image diagonal (0.0125: 10 px at 640x480, 4.7 px at 320x192).
        min_tracked_fraction: ... and the tip tracked in at least this fraction of the frames.
        region: Real robot region parameters.
        tracker: Gripper tracker parameters.
        near_fraction: Components of the gated foreground farther than this fraction of the image
            diagonal from the twin are not robot (ghosts of moved objects, people, exposure changes).
        exclude_fraction: The background model leaves out the twin dilated by this fraction of the
            image diagonal (else it holds the robot wherever the robot stays most of the time).
        subframe_step: After the whole-frame search, offsets this far either side are tried.
        refine_region: Refine the real region by colour (:func:`refine_robot_region`) at the finest
            level and before the quality figures; None = for robots with a distinctive colour only
            (:data:`REFINE_ROBOTS`: the black WidowX; the white-and-black Panda on white tables is not).
        refine_band_fraction: Half width of that refinement's band around the twin (diagonal fraction).
        static_fraction: Pixels the twin covers in at least this fraction of the frames are left out
            of the silhouette loss and of the observable IoU: the real region is moving foreground, which
            cannot see robot parts that never move (a DROID camera's view of the Panda's base and
            shoulder). Scored there, IoU prefers a farther camera that shrinks the twin onto the moving
            links (synthetic DROID view, focal held: 4.5 cm / 6.8 deg off with them scored, 1.1 cm /
            1.7 deg without). None scores every pixel.
    """

    levels: tuple[int, ...] = (80, 160, 320)
    evals: tuple[int, ...] = (350, 300, 300)
    loss_frames: int = 30
    search_frames: int = 12
    max_frames: int = 160
    fit_focal: bool | None = None
    fit_aspect: bool | None = None
    time_offsets: tuple[float, ...] = (-2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0)
    offset_candidates: int = 3
    tip_offset_sigma_m: float = 0.01
    search_focal_factors: tuple[float, ...] = (0.85, 1.15)
    min_iou: float = 0.75
    max_reprojection_fraction: float = 0.0125
    min_tracked_fraction: float = 0.25
    region: RegionConfig = field(default_factory=RegionConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    near_fraction: float = 0.1
    exclude_fraction: float = 0.04
    subframe_step: float = 0.25
    refine_region: bool | None = None
    refine_band_fraction: float = 0.03
    static_fraction: float | None = 0.9

    def params(self) -> dict[str, object]:
        return asdict(self)


@dataclass
class Registration:
    """A registration result.

    Attributes:
        calibration: The fitted camera, at the source resolution, ``extra`` holding ``ee_offset_m``,
            ``time_offset_frames``, ``silhouette_iou``, ``reprojection_px_median``, ``confident``,
            ``method``, ``init`` and more (see :func:`register`).
        initial: The initial camera.
        silhouette_iou: IoU of the twin's rendered robot mask and the real robot region, over all frames.
        reprojection_px_median: Median tip reprojection error over tracked frames, pixels.
        initial_iou: The same IoU for the initial camera (tip offset 0, time offset 0).
        initial_reprojection_px_median: Tip reprojection error of the initial camera.
        confident: Whether every quality threshold passed.
        reasons: Why it is not confident (empty when it is).
        seconds: Wall time of the registration.
        episodes: Ids of the registered episodes.
        per_episode: Per-episode quality figures (IoU, reprojection, tracked frames).
        frames: Per episode, the indices of the frames used (a subsample of long episodes).
        twin_masks: Per episode, ``(T, H, W)`` bool rendered twin masks of the final camera (absent
            when loaded from the cache).
        region_masks: Per episode, the real robot region (absent when loaded from the cache).
        tracks: Per episode, the tracked tip with the final camera as prior.
        projected_tip: Per episode, ``(T, 2)`` the fitted tip point projected by the final camera.
    """

    calibration: CameraCalibration
    initial: CameraCalibration
    silhouette_iou: float
    reprojection_px_median: float
    initial_iou: float
    initial_reprojection_px_median: float
    confident: bool
    reasons: list[str]
    seconds: float
    episodes: list[str]
    per_episode: list[dict[str, object]] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    twin_masks: list[np.ndarray] = field(default_factory=list)
    region_masks: list[np.ndarray] = field(default_factory=list)
    tracks: list[GripperTrack] = field(default_factory=list)
    projected_tip: list[np.ndarray] = field(default_factory=list)
    cached: bool = False

    def summary(self) -> dict[str, object]:
        """The quality figures as a JSON-serialisable dict."""
        return {
            "episodes": self.episodes,
            "silhouette_iou": round(self.silhouette_iou, 4),
            "silhouette_iou_observable": self.calibration.extra.get("silhouette_iou_observable"),
            "reprojection_px_median": round(self.reprojection_px_median, 2),
            "initial_iou": round(self.initial_iou, 4),
            "initial_iou_observable": self.calibration.extra.get("initial_silhouette_iou_observable"),
            "initial_reprojection_px_median": round(self.initial_reprojection_px_median, 2),
            "confident": self.confident,
            "reasons": self.reasons,
            "seconds": round(self.seconds, 1),
            "time_offset_frames": self.calibration.extra.get("time_offset_frames"),
            "ee_offset_m": self.calibration.extra.get("ee_offset_m"),
            "cached": self.cached,
        }


# --------------------------------------------------------------------------------------------------
# Evidence
# --------------------------------------------------------------------------------------------------


@dataclass
class _EpisodeData:
    """Everything registration needs from one episode, at the source resolution."""

    episode_id: str
    frames: np.ndarray  # (T,) indices into the episode
    video: np.ndarray  # (T, H, W, 3) uint8
    region_raw: np.ndarray  # (T, H, W) bool gated moving foreground
    region: np.ndarray  # (T, H, W) bool: the components of region_raw near the twin
    qpos: np.ndarray  # (N, J) tracked arm joints for all N episode frames
    gripper: np.ndarray  # (N,)


def _read_video(episode: Episode, camera: str, max_frames: int) -> tuple[np.ndarray, np.ndarray]:
    if camera not in episode.cameras:
        raise CalibrationError(
            f"episode {episode.episode_id!r} has no camera {camera!r}; it has {', '.join(episode.cameras)}"
        )
    frames = episode.cameras[camera]
    n = len(frames)
    index = np.arange(n) if n <= max_frames else np.unique(np.linspace(0, n - 1, max_frames).round().astype(int))
    wanted = set(index.tolist())
    video = [frame for i, frame in enumerate(frames) if i in wanted]
    return index, np.stack(video)


def interpolate_rows(values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Rows of ``values`` (N, D) at fractional ``times`` (clamped to the recording)."""
    grid = np.arange(len(values))
    times = np.clip(times, 0, len(values) - 1)
    return np.stack([np.interp(times, grid, values[:, d]) for d in range(values.shape[1])], axis=1)


class _Twin:
    """The twin of one robot type: kinematics, coarse/fine silhouettes, tip model point."""

    def __init__(self, robot_type: str) -> None:
        self.robot_type = robot_type
        self.scene = Scene(SceneConfig(robot_type, table_height_m=-10.0))
        small = robot_type == "widowx_250s"
        self.fine = RobotSilhouette(self.scene, chunk_m=0.025 if small else 0.04)
        # The WidowX's parts are non-convex at the scale of its cells (the open gripper): keep its
        # coarse model connected; the Panda's links are convex enough to merge per body and cell.
        self.coarse = RobotSilhouette(
            self.scene, chunk_m=0.05 if small else 0.06, connected=small, directions=48, min_piece_extent_m=0.01
        )
        self.tip_m, self.axis_m = self._tip_model()

    def _tip_model(self) -> tuple[np.ndarray, np.ndarray]:
        """Fingertip centre (3,) and approach axis (3,) in the end-effector frame, gripper half open."""
        posed = self.fine.pose(np.array([self.scene.robot.home_qpos]), np.array([0.5]))
        ee, rotation = posed.ee[0], posed.ee_rotation[0]
        axis_world = posed.tcp[0] - ee
        axis_world /= np.linalg.norm(axis_world)
        tips = [posed.points[0, start:stop] for start, stop in self.fine.piece_slices[self.fine.finger_pieces]]
        points = np.concatenate(tips) if tips else posed.tcp[:1]
        along = (points - ee) @ axis_world
        end = points[along >= along.max() - 0.005]
        # The tip along the axis, on the axis (both fingers' tips averaged onto the gripper's centre line).
        tip_world = ee + axis_world * float(np.mean((end - ee) @ axis_world))
        centre_line = posed.tcp[0] - axis_world * float((posed.tcp[0] - ee) @ axis_world) - ee
        tip_world = tip_world + centre_line
        return rotation.T @ (tip_world - ee), rotation.T @ axis_world

    def close(self) -> None:
        self.scene.close()


def _fingerprint(episode: Episode, camera: str) -> str:
    """Identity of an episode's video: file path, size and mtime when it is a file, else its length."""
    frames = episode.cameras.get(camera)
    parts = [episode.episode_id, camera, str(len(frames) if frames is not None else 0)]
    path = getattr(frames, "path", None)
    if path is not None and Path(path).is_file():
        stat = Path(path).stat()
        parts += [str(Path(path).resolve()), str(stat.st_size), str(stat.st_mtime_ns)]
    extra = episode.provenance.extra
    parts += [str(episode.provenance.source), str(episode.provenance.episode_index), str(extra.get("folder", ""))]
    digest = hashlib.sha256(np.ascontiguousarray(episode.state).tobytes()).hexdigest()[:16]
    return "|".join([*parts, digest])


# --------------------------------------------------------------------------------------------------
# Silhouette objective
# --------------------------------------------------------------------------------------------------


def _level_size(width: int, height: int, long_side: int) -> tuple[int, int]:
    scale = min(1.0, long_side / max(width, height))
    return max(8, round(width * scale)), max(8, round(height * scale))


class _SilhouetteLoss:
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
        self.width, self.height = _level_size(W, H, long_side)
        self.scale = np.diag([self.width / W, self.height / H, 1.0])
        self.ss = supersample
        self.targets = [
            np.stack(
                [cv2.resize(m.astype(np.float32), (self.width, self.height), interpolation=cv2.INTER_AREA) for m in r]
            )
            for r in regions
        ]

    def rebased(self, model: CameraModel) -> _SilhouetteLoss:
        """The same loss (same frames, size and targets) around another base camera of the same size."""
        other = _SilhouetteLoss.__new__(_SilhouetteLoss)
        other.__dict__.update(self.__dict__)
        other.model = model
        return other

    def masks(self, x: np.ndarray) -> list[np.ndarray]:
        """Soft twin masks ``(F, h, w)`` float per episode."""
        K, T = self.model.matrices(x)
        ss = self.ss
        K_level = np.diag([ss, ss, 1.0]) @ self.scale @ K
        K_level[0, 2] += (ss - 1) / 2  # supersampled pixel centres
        K_level[1, 2] += (ss - 1) / 2
        out = []
        for posed in self.posed:
            hard = rasterize(posed, K_level, T, self.width * ss, self.height * ss)
            if ss == 1:
                out.append(hard.astype(np.float32))
                continue
            size = (self.width, self.height)
            # Area downsampling of the supersampled raster: fractional coverage per pixel.
            coverage = [cv2.resize(m.view(np.uint8) * 255, size, interpolation=cv2.INTER_AREA) for m in hard]
            out.append(np.stack(coverage).astype(np.float32) * (1.0 / 255.0))
        return out

    def __call__(self, x: np.ndarray) -> float:
        inter = union = 0.0
        for mask, target in zip(self.masks(x), self.targets, strict=True):
            # Summed over frames first: the (h, w) sums are cheap to mask on this hot path.
            moving = twin_moves(mask, self.static_fraction)
            inter += float(np.minimum(mask, target).sum(axis=0)[moving].sum())
            union += float(np.maximum(mask, target).sum(axis=0)[moving].sum())
        return 1.0 - inter / max(union, 1.0)


def twin_moves(masks: np.ndarray, static_fraction: float | None) -> np.ndarray:
    """``(H, W)`` bool: pixels the twin's masks ``(T, H, W)`` (bool or soft) cover in fewer than
    ``static_fraction`` of the frames, where moving foreground can see the robot (all True for None)."""
    if static_fraction is None or len(masks) < 2:
        return np.ones(masks.shape[1:], dtype=bool)
    return masks.mean(axis=0) < static_fraction


def _steps(model: CameraModel, target: np.ndarray, free: np.ndarray, scale: float = 1.0) -> np.ndarray:
    distance = model.distance_scale(target)
    step = np.array([0.03, 0.03, 0.03, 0.03 * distance, 0.03 * distance, 0.03 * distance, 0.06, 0.03]) * scale
    return step[free]


def _refine(
    loss: _SilhouetteLoss, x0: np.ndarray, free: np.ndarray, steps: np.ndarray, evals: int, restarts: int = 2
) -> tuple[np.ndarray, float]:
    """Nelder-Mead over the free parameters, restarted from the best point with a smaller simplex."""
    x_best = x0.copy()
    f_best = loss(x_best)
    budget = evals
    for attempt in range(restarts + 1):
        if budget <= 2 * free.sum() + 2:
            break

        def objective(theta: np.ndarray, base: np.ndarray = x_best) -> float:
            x = base.copy()
            x[free] = theta
            return loss(x)

        theta, value, used = nelder_mead(
            objective, x_best[free], steps * (0.5**attempt), max_evals=max(budget // (restarts + 1 - attempt), 20)
        )
        budget -= used
        if value < f_best:
            x_best = x_best.copy()
            x_best[free] = theta
            f_best = value
    return x_best, f_best


# --------------------------------------------------------------------------------------------------
# Initial camera
# --------------------------------------------------------------------------------------------------


def _initial_intrinsics(robot_type: str, width: int, height: int) -> np.ndarray:
    if robot_type == "franka_panda_robotiq_2f85":
        return zed2_intrinsics(width, height)
    fx = fy = 0.5 * height / np.tan(np.radians(45.0) / 2)
    return np.array([[fx, 0, (width - 1) / 2], [0, fy, (height - 1) / 2], [0, 0, 1.0]])


def _look_at(eye: np.ndarray, target: np.ndarray, K: np.ndarray, width: int, height: int) -> CameraCalibration:
    camera = look_at_camera(eye, target, width, height, 60.0)
    return CameraCalibration(width, height, K, camera.T_world_from_camera)


def global_search(
    posed: list[PosedRobot],
    regions: list[np.ndarray],
    robot_type: str,
    width: int,
    height: int,
    focal_factors: Sequence[float] = (0.85, 1.15),
    shortlist: int = 2000,
    keep: int = 5,
    evals: int = 200,
    blob_track: tuple[np.ndarray, np.ndarray] | None = None,
    fit_focal: bool = True,
    static_fraction: float | None = None,
) -> CameraCalibration:
    """A coarse camera with no prior: look-at cameras all around the workspace.

    Candidates: eyes on a grid around the robot (x -0.4..1.4 m, y -1.4..1.4 m every 0.2 m, z 0.15..1.05 m
    every 0.3 m, outside 0.35 m of the grasp centre), each looking at one of five points (the median
    grasp centre and 0.25 m beside it), at each focal factor. A cheap score (the grasp centre and the
    end-effector projected onto the dilated real region, frame by frame) shortlists ``shortlist``; silhouette
    IoU at 64 px ranks them; the best ``keep`` are refined by Nelder-Mead at 80 px.

    Args:
        posed: Coarse posed robot per episode (the loss frames).
        regions: Real robot regions of those frames, source resolution.
        robot_type: Sets the focal guess (:func:`_initial_intrinsics`).
        width: Source image width.
        height: Source image height.
        focal_factors: Focal factors tried.
        shortlist: Candidates scored by silhouette IoU. The cheap score saturates: on a synthetic DROID
            view (``benchmarks/registration_synthetic.py``) 1431 of 5850 candidates scored 1.0, and a
            shortlist of 150 of them missed the true camera's basin (found 0.66 m / 73 deg off; with
            2000: 0.19 m / 12 deg). Costs about 25 ms per candidate at 12 frames.
        keep: Candidates refined.
        evals: Evaluations per refined candidate.
        blob_track: Optional ``(points (N, 3), uv (N, 2))``: the gripper's centre per frame and the centroid
            of the dark moving blob (the black gripper) in the image, NaN where none; a RANSAC PnP of
            it at each focal factor adds candidates.
        fit_focal: Refine the focal length of the best candidates too (else pose only).

    Returns:
        The best camera found.
    """
    tcp = np.concatenate([p.tcp for p in posed])
    points = np.concatenate([tcp, np.concatenate([p.ee for p in posed])])
    centre = np.median(tcp, axis=0)
    offsets = [np.zeros(3), *(np.array(v) for v in ([0.25, 0, 0], [-0.25, 0, 0], [0, 0.25, 0], [0, -0.25, 0]))]
    targets = [centre + o for o in offsets]
    K0 = _initial_intrinsics(robot_type, width, height)
    radius = max(2, round(0.03 * float(np.hypot(width, height))))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    dilated = np.concatenate([np.stack([cv2.dilate(m.astype(np.uint8), kernel) for m in r]) for r in regions])
    frame_of_point = np.tile(np.arange(len(tcp)), 2)
    eyes = np.array(
        [
            [x, y, z]
            for x in np.arange(-0.4, 1.41, 0.2)
            for y in np.arange(-1.4, 1.41, 0.2)
            for z in (0.15, 0.45, 0.75, 1.05)
        ]
    )
    eyes = eyes[np.linalg.norm(eyes - centre, axis=1) > 0.35]
    candidates: list[CameraCalibration] = []
    cheap: list[float] = []
    for factor in focal_factors:
        K = K0.copy()
        K[0, 0] *= factor
        K[1, 1] *= factor
        for eye in eyes:
            for target in targets:
                camera = _look_at(eye, target, K, width, height)
                T = np.linalg.inv(camera.T_world_from_camera)
                uv, z = project_points(points, K, T)
                inside = (z > 0.1) & (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
                hits = np.zeros(len(points))
                u, v = uv[inside, 0].astype(int), uv[inside, 1].astype(int)
                hits[inside] = dilated[frame_of_point[inside], v, u]
                candidates.append(camera)
                cheap.append(float(hits.mean()))
    order = list(np.argsort(cheap)[::-1][:shortlist])
    if blob_track is not None:
        # PnP of the dark-blob track (the black gripper) gives candidates of its own, not on the grid.
        for camera in _blob_pnp_candidates(*blob_track, K0, width, height, focal_factors):
            order.append(len(candidates))
            candidates.append(camera)
    order = np.array(order)
    probe = _SilhouetteLoss(
        CameraModel(candidates[int(order[0])]), posed, regions, 64, supersample=1, static_fraction=static_fraction
    )
    scores = np.array([probe.rebased(CameraModel(candidates[int(i)]))(np.zeros(NUM_PARAMS)) for i in order])
    best, best_value = candidates[int(order[0])], float("inf")
    for index in order[np.argsort(scores)[:keep]]:
        model = CameraModel(candidates[int(index)])
        loss = _SilhouetteLoss(model, posed, regions, 80, static_fraction=static_fraction)
        free = POSE_FOCAL if fit_focal else POSE
        x, value = _refine(loss, np.zeros(NUM_PARAMS), free, _steps(model, centre, free, 2.0), evals)
        if value < best_value:
            best, best_value = model.calibration(x), value
    return best


def dark_blob_track(video: np.ndarray, region_raw: np.ndarray, max_lightness: float = 30.0) -> np.ndarray:
    """``(T, 2)`` centroid of the largest dark (L* <= ``max_lightness``) moving blob per frame, NaN where none.

    Both twins' grippers are black (WidowX: the whole arm; Robotiq 2F-85 on the white Panda: the
    gripper alone), so with no camera at all this is a rough gripper track for PnP.
    """
    T, H, W = region_raw.shape
    uv = np.full((T, 2), np.nan)
    min_area = max(4, int(0.0007 * H * W))
    for t in range(T):
        lightness = cv2.cvtColor(video[t], cv2.COLOR_RGB2LAB)[..., 0].astype(np.float32) * (100.0 / 255.0)
        dark = region_raw[t] & (lightness <= max_lightness)
        count, _, stats, centroids = cv2.connectedComponentsWithStats(dark.astype(np.uint8), connectivity=8)
        if count > 1:
            largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            if stats[largest, cv2.CC_STAT_AREA] >= min_area:
                uv[t] = centroids[largest]
    return uv


def _blob_pnp_candidates(
    points: np.ndarray, uv: np.ndarray, K0: np.ndarray, width: int, height: int, focal_factors: Sequence[float]
) -> list[CameraCalibration]:
    """Cameras from a RANSAC PnP of 3D gripper centres against 2D blob centroids, one per focal factor."""
    ok = np.isfinite(uv).all(axis=1)
    if ok.sum() < 8:
        return []
    threshold = 0.04 * float(np.hypot(width, height))
    out = []
    for factor in (*focal_factors, 1.0):
        K = K0.copy()
        K[0, 0] *= factor
        K[1, 1] *= factor
        found, rvec, tvec, inliers = cv2.solvePnPRansac(
            points[ok].astype(np.float64), uv[ok].astype(np.float64), K, None,
            iterationsCount=1000, reprojectionError=threshold, confidence=0.999, flags=cv2.SOLVEPNP_EPNP,
        )  # fmt: skip
        if not found or inliers is None or len(inliers) < 6:
            continue
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.ravel()
        out.append(CameraCalibration(width, height, K, np.linalg.inv(T)))
    return out


def resolve_init(
    init: str | CameraCalibration | None, robot_type: str, width: int, height: int
) -> tuple[CameraCalibration | None, str]:
    """The initial camera (None = global search) and a label for it.

    Args:
        init: None or ``"preset"`` (the robot type's default), ``"search"``, a preset name, a
            ``camera.json`` path, or a calibration.
        robot_type: Robot type of the episodes.
        width: Source width (the initial camera is scaled to it).
        height: Source height.
    """
    if isinstance(init, CameraCalibration):
        return init.scaled(width, height), str(init.extra.get("preset", "given"))
    if init in (None, "preset"):
        name = DEFAULT_PRESETS.get(robot_type)
        if name is None:
            return None, "search"
        init = name
    if init == "search":
        return None, "search"
    path = Path(str(init))
    if path.suffix == ".json" and path.is_file():
        return CameraCalibration.load(path).scaled(width, height), str(path)
    try:
        camera = camera_preset(str(init))
    except CameraError as exc:
        raise CalibrationError(f"unknown initial camera {init!r}: not a preset and not a camera.json file") from exc
    if abs(camera.width / camera.height - width / height) > 0.02:
        raise CalibrationError(
            f"initial camera {init!r} is {camera.width}x{camera.height}, the video {width}x{height}: aspect differs"
        )
    return camera.scaled(width, height), str(init)


# --------------------------------------------------------------------------------------------------
# Registration
# --------------------------------------------------------------------------------------------------


def evenly_spaced(items: np.ndarray, count: int) -> np.ndarray:
    """At most ``count`` of ``items`` (1-D), evenly spread, the first and the last included, in order."""
    if len(items) <= count:
        return items
    return items[np.unique(np.linspace(0, len(items) - 1, count).round().astype(int))]


def _track(
    twin: _Twin,
    model: CameraModel,
    x: np.ndarray,
    posed: PosedRobot,
    region: np.ndarray,
    offset_m: np.ndarray,
    config: TrackerConfig,
) -> GripperTrack:
    """Track the gripper in ``region`` with the camera ``x`` and the tip offset as prior."""
    K, T = model.matrices(x)
    H, W = region.shape[1:]
    robot = rasterize(posed, K, T, W, H)
    gripper = rasterize(posed, K, T, W, H, pieces=twin.fine.gripper_pieces)
    tip = tip_points(posed.ee, posed.ee_rotation, twin.tip_m + offset_m)
    camera_tip = tip @ T[:3, :3].T + T[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        prior = (camera_tip @ K.T)[:, :2] / camera_tip[:, 2:3]
    prior[camera_tip[:, 2] <= 0.05] = np.nan
    return track_gripper(region, gripper, robot, prior, config)


def _near_twin(
    model: CameraModel, x: np.ndarray, posed: PosedRobot, region_raw: np.ndarray, fraction: float
) -> np.ndarray:
    """The region's components within ``fraction`` of the image diagonal of the twin at camera ``x``."""
    K, T = model.matrices(x)
    H, W = region_raw.shape[1:]
    twin = rasterize(posed, K, T, W, H)
    distance = fraction * float(np.hypot(H, W))
    return np.stack([keep_components_near(r, m, distance) for r, m in zip(region_raw, twin, strict=True)])


def _posed_at(silhouette: RobotSilhouette, data: _EpisodeData, frames: np.ndarray, shift: float) -> PosedRobot:
    """The twin posed at video frames ``frames`` (indices into ``data.frames``) shifted by ``shift`` frames."""
    times = data.frames[frames].astype(np.float64) + shift
    qpos = interpolate_rows(data.qpos, times)
    gripper = interpolate_rows(data.gripper[:, None], times)[:, 0]
    return silhouette.pose(qpos, gripper)


def default_static_camera(episode: Episode) -> str | None:
    """The first camera that does not move with the gripper (not ``wrist*``), or None."""
    return next((c for c in episode.cameras if not c.startswith("wrist")), None)


def _checked(episodes: Episode | Sequence[Episode], camera: str | None) -> tuple[list[Episode], str]:
    """The episodes as a list and the camera key, after the checks every registration needs."""
    episodes = [episodes] if isinstance(episodes, Episode) else list(episodes)
    if not episodes:
        raise CalibrationError("no episodes to register")
    robot_types = {e.robot_type for e in episodes}
    if len(robot_types) != 1:
        raise CalibrationError(f"episodes of one scene must share a robot type, got {sorted(robot_types)}")
    camera = camera or default_static_camera(episodes[0])
    if camera is None:
        raise CalibrationError(f"episode {episodes[0].episode_id!r} has only wrist cameras")
    if camera.startswith("wrist"):
        raise CalibrationError(f"camera {camera!r} moves with the gripper: registration needs a static camera")
    for episode in episodes:
        if camera not in episode.cameras:
            raise CalibrationError(
                f"episode {episode.episode_id!r} has no camera {camera!r}; it has {', '.join(episode.cameras)}"
            )
    sizes = {(e.cameras[camera].width, e.cameras[camera].height) for e in episodes}
    if len(sizes) > 1:
        raise CalibrationError(f"episodes of one scene must share the frame size, got {sorted(sizes)}")
    return episodes, camera


def _cached_run(
    episodes: list[Episode],
    camera: str,
    init_label: object,
    config: RegistrationConfig,
    cache_dir: str | Path | None,
    log: bool,
    work: Callable[[_Twin, Callable[[str], None]], Registration],
) -> Registration:
    """``work(twin, say)`` timed, answered from / written to the cache in ``cache_dir`` when given."""
    start_time = time.time()
    cache = RegistrationCache(cache_dir) if cache_dir is not None else None
    key = None
    if cache is not None:
        key = cache.key([_fingerprint(e, camera) for e in episodes], camera, init_label, config)
        hit = cache.read(key)
        if hit is not None:
            return hit

    def say(message: str) -> None:
        if log:
            print(f"[calibrate {time.time() - start_time:6.1f}s] {message}", flush=True)

    twin = _Twin(episodes[0].robot_type)
    try:
        result = work(twin, say)
    finally:
        twin.close()
    result.seconds = time.time() - start_time
    result.calibration.extra["seconds"] = round(result.seconds, 1)
    if cache is not None and key is not None:
        cache.write(key, result)
    return result


def register(
    episodes: Episode | Sequence[Episode],
    camera: str | None = None,
    init: str | CameraCalibration | None = None,
    config: RegistrationConfig | None = None,
    cache_dir: str | Path | None = None,
    log: bool = False,
) -> Registration:
    """Register the twin to one camera of one episode, or of several episodes of one scene.

    Args:
        episodes: One episode, or several that share the camera (one scene, one rig).
        camera: Camera key (default: the first non-wrist camera).
        init: Initial camera (see :func:`resolve_init`).
        config: Parameters.
        cache_dir: Cache folder; None = no cache.
        log: Print progress.

    Returns:
        The registration, ``calibration.extra`` holding the fitted offsets and quality figures.

    Raises:
        CalibrationError: No such camera, mixed robot types or frame sizes, no robot motion to fit.
    """
    config = config or RegistrationConfig()
    episodes, camera = _checked(episodes, camera)
    width, height = episodes[0].cameras[camera].width, episodes[0].cameras[camera].height
    resolve_init(init, episodes[0].robot_type, width, height)  # fail early on a bad --init, before any work
    init_label = init.to_json() if isinstance(init, CameraCalibration) else init
    return _cached_run(
        episodes, camera, init_label, config, cache_dir, log,
        lambda twin, say: _register(episodes, camera, init, config, twin, say),
    )  # fmt: skip


def evaluate(
    episodes: Episode | Sequence[Episode],
    calibration: CameraCalibration,
    camera: str | None = None,
    config: RegistrationConfig | None = None,
    cache_dir: str | Path | None = None,
    log: bool = False,
) -> Registration:
    """The quality figures of a given camera on episodes, without fitting the camera.

    The same evidence, figures and ``confident`` rule as :func:`register`'s, so a camera fitted to other
    episodes of one scene can be checked on each episode before it is used there. The camera's
    ``time_offset_frames`` is kept; the tip point's correction (``ee_offset_m``) is fitted again with the
    camera fixed, as the last step of :func:`register` does.

    Args:
        episodes: One episode, or several filmed by this camera.
        calibration: The camera, at the episodes' frame size.
        camera: Camera key (default: the first non-wrist camera).
        config: Parameters (its evidence and thresholds; nothing is fitted).
        cache_dir: Cache folder; None = no cache.
        log: Print progress.

    Raises:
        CalibrationError: As :func:`register`, or the camera's frame size is not the episodes'.
    """
    config = config or RegistrationConfig()
    episodes, camera = _checked(episodes, camera)
    size = (episodes[0].cameras[camera].width, episodes[0].cameras[camera].height)
    if (calibration.width, calibration.height) != size:
        raise CalibrationError(
            f"camera {camera!r} of episode {episodes[0].episode_id!r} is {size[0]}x{size[1]}, the calibration "
            f"{calibration.width}x{calibration.height}: scale it first (CameraCalibration.scaled)"
        )

    def work(twin: _Twin, say: Callable[[str], None]) -> Registration:
        data = _episode_data(episodes, camera, config, twin, say)
        shift = float(calibration.extra.get("time_offset_frames", 0.0) or 0.0)
        return _quality(
            data, camera, twin, CameraModel(calibration), np.zeros(NUM_PARAMS), shift, calibration, "given",
            ["evaluate"], config, say,
        )  # fmt: skip

    return _cached_run(episodes, camera, {"evaluate": calibration.to_json()}, config, cache_dir, log, work)


def _episode_data(
    episodes: list[Episode], camera: str, config: RegistrationConfig, twin: _Twin, say: Callable[[str], None]
) -> list[_EpisodeData]:
    """Video, real robot region and tracked joints of every episode."""
    data = []
    for episode in episodes:
        frames, video = _read_video(episode, camera, config.max_frames)
        region = segment_robot_region(video, twin.robot_type, config.region)
        qpos = track_states(twin.scene, episode).qpos
        gripper = episode.gripper.astype(np.float64)
        data.append(_EpisodeData(episode.episode_id, frames, video, region, region, qpos, gripper))
        say(f"{episode.episode_id}: {len(frames)} frames, robot region {region.mean():.3f} of the image")
    return data


def _register(
    episodes: list[Episode],
    camera: str,
    init: str | CameraCalibration | None,
    config: RegistrationConfig,
    twin: _Twin,
    say: Callable[[str], None],
) -> Registration:
    robot_type = twin.robot_type
    data = _episode_data(episodes, camera, config, twin, say)
    H, W = data[0].video.shape[1:3]
    with_robot = [np.flatnonzero(d.region_raw.reshape(len(d.region_raw), -1).mean(axis=1) > 5e-4) for d in data]
    if sum(len(w) for w in with_robot) < 3:
        raise CalibrationError(f"camera {camera!r}: fewer than 3 frames show a moving robot; nothing to register")
    per_episode_frames = max(3, config.loss_frames // len(data))
    loss_frames = [evenly_spaced(w, per_episode_frames) for w in with_robot]

    def posed_list(silhouette: RobotSilhouette, shift: float) -> list[PosedRobot]:
        return [_posed_at(silhouette, d, f, shift) for d, f in zip(data, loss_frames, strict=True)]

    def refresh(x: np.ndarray, shift: float, refine: bool = False) -> list[np.ndarray]:
        # The real region again with the current twin: its background model leaves out where the
        # twin (dilated) may be, and only components near the twin are kept. Loss-frame regions,
        # refined by colour at the finest level (where the fit is close enough for the band).
        out = []
        for d, f in zip(data, loss_frames, strict=True):
            posed = _posed_at(twin.coarse, d, np.arange(len(d.frames)), shift)
            K, T = model.matrices(x)
            masks = rasterize(posed, K, T, W, H)
            _update_region(d, masks, robot_type, config)
            region = d.region[f]
            if refine and _refines(config, robot_type):
                region = refine_robot_region(d.video[f], region, masks[f], robot_type, config.refine_band_fraction)
            out.append(region)
        return out

    coarse = posed_list(twin.coarse, 0.0)
    centre = np.median(np.concatenate([p.tcp for p in coarse]), axis=0)

    initial, init_label = resolve_init(init, robot_type, W, H)
    fit_focal = config.fit_focal if config.fit_focal is not None else robot_type not in KNOWN_INTRINSICS_ROBOTS
    method = ["silhouette"]
    if initial is None:
        say("no initial camera: global search")
        # The search scores thousands of cameras: a subset of the loss frames is enough to rank them.
        subset = [evenly_spaced(np.arange(len(f)), max(3, config.search_frames // len(data))) for f in loss_frames]
        raw = [d.region_raw[f[i]] for d, f, i in zip(data, loss_frames, subset, strict=True)]
        centres, blobs = [], []
        for d in data:
            posed = _posed_at(twin.coarse, d, np.arange(len(d.frames)), 0.0)
            centres.append(0.5 * (posed.ee + posed.tcp))  # the middle of the black gripper
            blobs.append(dark_blob_track(d.video, d.region_raw))
        track = (np.concatenate(centres), np.concatenate(blobs))
        searched = [p.subset(i) for p, i in zip(coarse, subset, strict=True)]
        initial = global_search(
            searched,
            raw,
            robot_type,
            W,
            H,
            config.search_focal_factors if fit_focal else (1.0,),
            blob_track=track,
            fit_focal=fit_focal,
            static_fraction=config.static_fraction,
        )
        method.insert(0, "global_search")
    initial.extra.setdefault("preset", init_label)
    model = CameraModel(initial)
    fit_aspect = config.fit_aspect if config.fit_aspect is not None else init_label == "search"
    free = ALL.copy() if fit_aspect else POSE_FOCAL.copy()
    if not fit_focal:
        free[6:] = False
    x = np.zeros(NUM_PARAMS)
    regions = refresh(x, 0.0)

    # Gripper tracking + PnP from the initial camera, kept only where it improves the silhouette.
    diagonal = float(np.hypot(W, H))
    all_posed = [_posed_at(twin.fine, d, np.arange(len(d.frames)), 0.0) for d in data]
    tracks = [
        _track(twin, model, x, p, d.region, np.zeros(3), config.tracker) for p, d in zip(all_posed, data, strict=True)
    ]
    ee, rot, uv, valid = _stack_tracks(all_posed, tracks)
    if valid.sum() >= 6:
        point_fit = fit_camera_to_tip(
            model, x, ee, rot, twin.tip_m, uv, valid, free=free & POSE_FOCAL,
            offset_sigma_m=config.tip_offset_sigma_m, inlier_px=0.03 * diagonal,
        )  # fmt: skip
        coarse_loss = _SilhouetteLoss(model, coarse, regions, config.levels[0], static_fraction=config.static_fraction)
        if coarse_loss(point_fit.x) < coarse_loss(x):
            x = point_fit.x
            method.insert(-1, "pnp")
        say(f"gripper tracked in {int(valid.sum())}/{len(valid)} frames; PnP median {point_fit.median_px:.1f} px")

    def level_loss(level: int, shift: float, regions: list[np.ndarray]) -> _SilhouetteLoss:
        long_side = config.levels[level]
        return _SilhouetteLoss(
            model,
            posed_list(twin.coarse if long_side < 200 else twin.fine, shift),
            regions,
            long_side,
            static_fraction=config.static_fraction,
        )

    def offset_scores(level: int, offsets: Sequence[float]) -> dict[float, float]:
        return {float(o): level_loss(level, o, regions)(x) for o in offsets}

    # Coarse silhouette level at offset 0, then the time offset, then the finer levels at that offset.
    shift = 0.0
    for level, evals in enumerate(config.evals):
        regions = refresh(x, shift, refine=level == len(config.evals) - 1)
        loss = level_loss(level, shift, regions)
        x, value = _refine(loss, x, free, _steps(model, centre, free, 1.0 / (1 + level)), evals)
        say(f"level {config.levels[level]}px, offset {shift:+.2f}: IoU {1 - value:.3f}")
        if level == 0 and config.time_offsets:
            scores = offset_scores(min(1, len(config.levels) - 1), config.time_offsets)
            say("time offsets: " + ", ".join(f"{s:+.1f}:{1 - v:.3f}" for s, v in scores.items()))
            # The camera just fitted at offset 0 absorbs part of a real offset (with few loss frames it
            # can score best at 0): the best few offsets each get a short fit of their own to choose by.
            # The finer levels start from the camera fitted at 0, as with a single candidate.
            ranked = sorted(scores, key=lambda s: (round(scores[s], 4), abs(s)))[: config.offset_candidates]
            if len(ranked) > 1:
                fitted = {o: _refine(level_loss(0, o, regions), x, free, _steps(model, centre, free), evals // 2)[1]
                          for o in ranked}  # fmt: skip
                say("refitted offsets: " + ", ".join(f"{s:+.1f}:{1 - v:.3f}" for s, v in fitted.items()))
                scores = fitted
            shift = min(scores, key=lambda s: (round(scores[s], 4), abs(s)))
    if config.time_offsets and config.subframe_step > 0:
        # Sub-frame: the neighbours of the chosen offset at the finest level.
        last = len(config.levels) - 1
        scores = offset_scores(last, [shift - config.subframe_step, shift, shift + config.subframe_step])
        best = min(scores, key=lambda s: (round(scores[s], 4), abs(s - shift)))
        if best != shift:
            shift = best
            regions = refresh(x, shift, refine=True)
            x, value = _refine(
                level_loss(last, shift, regions), x, free, _steps(model, centre, free, 0.3), config.evals[-1] // 2
            )
            say(f"sub-frame offset {shift:+.2f}: IoU {1 - value:.3f}")

    return _quality(data, camera, twin, model, x, shift, initial, init_label, method, config, say)


def _refines(config: RegistrationConfig, robot_type: str) -> bool:
    return config.refine_region if config.refine_region is not None else robot_type in REFINE_ROBOTS


def _update_region(d: _EpisodeData, twin_masks: np.ndarray, robot_type: str, config: RegistrationConfig) -> None:
    """Recompute ``d.region_raw`` with the background model leaving out the dilated twin, and ``d.region``."""
    H, W = twin_masks.shape[1:]
    diagonal = float(np.hypot(H, W))
    radius = max(1, round(config.exclude_fraction * diagonal))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    exclude = np.stack([cv2.dilate(m.astype(np.uint8), kernel) > 0 for m in twin_masks])
    d.region_raw = segment_robot_region(d.video, robot_type, config.region, exclude=exclude)
    distance = config.near_fraction * diagonal
    d.region = np.stack([keep_components_near(r, m, distance) for r, m in zip(d.region_raw, twin_masks, strict=True)])


def _stack_tracks(
    posed: list[PosedRobot], tracks: list[GripperTrack]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    ee = np.concatenate([p.ee for p in posed])
    rot = np.concatenate([p.ee_rotation for p in posed])
    uv = np.concatenate([t.uv for t in tracks])
    valid = np.concatenate([t.valid for t in tracks])
    return ee, rot, uv, valid


def _quality(
    data: list[_EpisodeData],
    camera: str,
    twin: _Twin,
    model: CameraModel,
    x: np.ndarray,
    shift: float,
    initial: CameraCalibration,
    init_label: str,
    method: list[str],
    config: RegistrationConfig,
    say: Callable[[str], None],
) -> Registration:
    """Exact quality figures of the final camera, and of the initial one against the same evidence.

    The real region is the gated foreground's components near the *final* twin; the initial camera is
    scored against that same region and the same tracked gripper (tip offset and time offset 0).
    """
    calibration = model.calibration(x)
    H, W = data[0].video.shape[1:3]
    diagonal = float(np.hypot(W, H))
    robot_type = twin.robot_type
    twin_masks, initial_masks, posed_all, posed_initial = [], [], [], []
    observable: list[np.ndarray] = []
    for d in data:
        frames = np.arange(len(d.frames))
        posed = _posed_at(twin.fine, d, frames, shift)
        posed_all.append(posed)
        posed_initial.append(_posed_at(twin.fine, d, frames, 0.0))
        qpos = interpolate_rows(d.qpos, d.frames + shift)
        gripper = interpolate_rows(d.gripper[:, None], d.frames + shift)[:, 0]
        masks = render_robot_masks(robot_type, calibration, qpos, gripper, twin.fine)
        twin_masks.append(masks)
        initial_masks.append(render_robot_masks(robot_type, initial, d.qpos[d.frames], d.gripper[d.frames], twin.fine))
        _update_region(d, masks, robot_type, config)
        if _refines(config, robot_type):
            d.region = refine_robot_region(d.video, d.region, masks, robot_type, config.refine_band_fraction)
        observable.append(~unobservable_mask(d.video, masks, robot_type) & twin_moves(masks, config.static_fraction))

    # Track the gripper with the final camera, fit the tip point's correction (ee_offset_m) with the
    # camera fixed, track again with the corrected point as prior, and measure.
    offset = np.zeros(3)
    tracks = [_track(twin, model, x, p, d.region, offset, config.tracker) for p, d in zip(posed_all, data, strict=True)]
    ee, rot, uv, valid = _stack_tracks(posed_all, tracks)
    if valid.sum() >= 3:
        fit = fit_camera_to_tip(
            model, x, ee, rot, twin.tip_m, uv, valid, free=np.zeros(NUM_PARAMS, dtype=bool), ransac=False,
            offset_sigma_m=config.tip_offset_sigma_m, inlier_px=0.03 * diagonal,
        )  # fmt: skip
        offset = fit.offset_m
        tracks = [
            _track(twin, model, x, p, d.region, offset, config.tracker) for p, d in zip(posed_all, data, strict=True)
        ]
        ee, rot, uv, valid = _stack_tracks(posed_all, tracks)
    residuals = reprojection_residuals(model, x, tip_points(ee, rot, twin.tip_m + offset), uv, valid)
    ee0, rot0, _, _ = _stack_tracks(posed_initial, tracks)
    residuals0 = reprojection_residuals(
        CameraModel(initial), np.zeros(NUM_PARAMS), tip_points(ee0, rot0, twin.tip_m), uv, valid
    )

    per_episode, projected = [], []
    totals, totals0 = np.zeros(4, dtype=np.int64), np.zeros(4, dtype=np.int64)
    start = 0
    for d, masks, masks0, track, posed, seen in zip(
        data, twin_masks, initial_masks, tracks, posed_all, observable, strict=True
    ):
        counts, counts0 = _overlap_counts(masks, d.region, seen), _overlap_counts(masks0, d.region, seen)
        totals, totals0 = totals + counts, totals0 + counts0
        r, r0 = residuals[start : start + len(d.frames)], residuals0[start : start + len(d.frames)]
        start += len(d.frames)
        per_episode.append(
            {
                "episode": d.episode_id,
                "silhouette_iou": _iou(counts),
                "silhouette_iou_observable": _iou(counts[2:]),
                "initial_iou": _iou(counts0),
                "initial_iou_observable": _iou(counts0[2:]),
                "reprojection_px_median": _nanmedian(r),
                "initial_reprojection_px_median": _nanmedian(r0),
                "tracked_frames": int(track.valid.sum()),
                "frames": len(d.frames),
            }
        )
        projected.append(calibration.project(tip_points(posed.ee, posed.ee_rotation, twin.tip_m + offset)))
    iou, iou0 = _iou(totals), _iou(totals0)
    iou_seen, iou0_seen = _iou(totals[2:]), _iou(totals0[2:])
    reprojection, reprojection0 = _nanmedian(residuals), _nanmedian(residuals0)
    tracked = float(valid.mean()) if len(valid) else 0.0
    reasons = []
    if not iou >= config.min_iou:
        reasons.append(f"silhouette IoU {iou:.3f} < {config.min_iou}")
    max_px = config.max_reprojection_fraction * diagonal
    if not reprojection <= max_px:
        reasons.append(f"gripper reprojection {reprojection:.1f} px > {max_px:.1f} px")
    if tracked < config.min_tracked_fraction:
        reasons.append(f"gripper tracked in {tracked:.0%} of frames < {config.min_tracked_fraction:.0%}")
    confident = not reasons
    calibration.extra.update(
        {
            "ee_offset_m": [round(float(v), 5) for v in offset],
            "ee_offset_frame": "end-effector frame; correction of the twin's fingertip-centre point tip_point_m",
            "tip_point_m": [round(float(v), 5) for v in twin.tip_m],
            "time_offset_frames": float(shift),
            "silhouette_iou": round(iou, 4),
            "silhouette_iou_observable": round(iou_seen, 4),
            "reprojection_px_median": _rounded(reprojection),
            "tracked_fraction": round(tracked, 3),
            "confident": confident,
            "reasons": reasons,
            "method": "+".join(method),
            "init": init_label,
            "initial_silhouette_iou": round(iou0, 4),
            "initial_silhouette_iou_observable": round(iou0_seen, 4),
            "initial_reprojection_px_median": _rounded(reprojection0),
            "robot_region": ROBOT_REGION_DESCRIPTION,
            "episodes": [d.episode_id for d in data],
            "camera": camera,
        }
    )
    say(
        f"final: IoU {iou:.3f} (initial {iou0:.3f}), gripper reprojection {reprojection:.1f} px "
        f"(initial {reprojection0:.1f}), confident {confident}"
    )
    return Registration(
        calibration=calibration,
        initial=initial,
        silhouette_iou=iou,
        reprojection_px_median=reprojection,
        initial_iou=iou0,
        initial_reprojection_px_median=reprojection0,
        confident=confident,
        reasons=reasons,
        seconds=0.0,
        episodes=[d.episode_id for d in data],
        per_episode=per_episode,
        frames=[d.frames for d in data],
        twin_masks=twin_masks,
        region_masks=[d.region for d in data],
        tracks=tracks,
        projected_tip=projected,
    )


def _overlap_counts(twin: np.ndarray, region: np.ndarray, observable: np.ndarray) -> np.ndarray:
    """``[intersection, union, observable intersection, observable union]`` pixel counts of two mask stacks."""
    both, either = twin & region, twin | region
    return np.array([both.sum(), either.sum(), (both & observable).sum(), (either & observable).sum()])


def _iou(counts: np.ndarray) -> float:
    """IoU from ``[intersection, union, ...]`` counts (0 for an empty union)."""
    return float(counts[0]) / max(int(counts[1]), 1)


def _nanmedian(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.median(finite)) if len(finite) else float("nan")


def _rounded(value: float, digits: int = 2) -> float | None:
    return round(value, digits) if np.isfinite(value) else None


def twin_masks_for(
    episode: Episode, calibration: CameraCalibration, max_frames: int = 160
) -> tuple[np.ndarray, np.ndarray]:
    """The twin's robot masks for a (saved) calibration, e.g. to draw an overlay from a cached fit.

    Args:
        episode: The episode.
        calibration: A registered camera; its ``time_offset_frames`` (extra) is applied.
        max_frames: Frames rendered at most (evenly spaced).

    Returns:
        ``(frames, masks)``: frame indices ``(F,)`` and ``(F, H, W)`` bool masks.
    """
    n = episode.length
    frames = np.arange(n) if n <= max_frames else np.unique(np.linspace(0, n - 1, max_frames).round().astype(int))
    shift = float(calibration.extra.get("time_offset_frames", 0.0) or 0.0)
    twin = _Twin(episode.robot_type)
    try:
        qpos = track_states(twin.scene, episode).qpos
        times = frames + shift
        arm = interpolate_rows(qpos, times)
        gripper = interpolate_rows(episode.gripper[:, None].astype(np.float64), times)[:, 0]
        masks = render_robot_masks(episode.robot_type, calibration, arm, gripper, twin.fine)
    finally:
        twin.close()
    return frames, masks


# --------------------------------------------------------------------------------------------------
# Cache
# --------------------------------------------------------------------------------------------------


def _safe(part: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", part).strip(".") or "_"


class RegistrationCache:
    """Registrations on disk: ``ROOT/<episode>/<camera>/<hash>.json`` (a ``camera.json`` plus figures).

    The hash covers the episodes' video identity (path, size, mtime, state digest), the camera, the
    initial camera and every parameter, so any change recomputes.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def key(self, fingerprints: list[str], camera: str, init: object, config: RegistrationConfig) -> Path:
        blob = json.dumps(
            {
                "version": CACHE_VERSION,
                "videos": fingerprints,
                "camera": camera,
                "init": init,
                "config": config.params(),
            },
            sort_keys=True,
            default=str,
        )
        digest = hashlib.sha256(blob.encode()).hexdigest()[:16]
        episode = fingerprints[0].split("|")[0] + (f"+{len(fingerprints) - 1}" if len(fingerprints) > 1 else "")
        return self.root / Path(*[_safe(p) for p in episode.split("/") if p]) / _safe(camera) / f"{digest}.json"

    def read(self, path: Path) -> Registration | None:
        if not path.is_file():
            return None
        try:
            payload = json.loads(path.read_text())
            calibration = CameraCalibration.from_json(payload["camera"])
            initial = CameraCalibration.from_json(payload["initial"])
        except (OSError, json.JSONDecodeError, KeyError, CameraError):
            return None  # a damaged entry is recomputed
        summary = payload["summary"]
        return Registration(
            calibration=calibration,
            initial=initial,
            silhouette_iou=float(summary["silhouette_iou"]),
            reprojection_px_median=float(summary["reprojection_px_median"]),
            initial_iou=float(summary["initial_iou"]),
            initial_reprojection_px_median=float(summary["initial_reprojection_px_median"]),
            confident=bool(summary["confident"]),
            reasons=list(summary["reasons"]),
            seconds=float(summary["seconds"]),
            episodes=list(summary["episodes"]),
            per_episode=list(payload.get("per_episode", [])),
            cached=True,
        )

    def write(self, path: Path, result: Registration) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "camera": result.calibration.to_json(),
            "initial": result.initial.to_json(),
            "summary": result.summary(),
            "per_episode": result.per_episode,
        }
        # Atomic: a crash mid-write never leaves a truncated entry behind.
        handle, temporary = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(handle, "w") as stream:
            json.dump(payload, stream, indent=2, default=float)
        os.replace(temporary, path)
