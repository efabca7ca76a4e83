"""The initial camera: a preset, a given calibration, or a global search when there is none.

:func:`resolve_init` picks the preset or given camera; :func:`global_search` scores look-at cameras
on a grid around the workspace plus RANSAC PnP of the dark (gripper) blob's track
(:func:`dark_blob_track`), ranks them by silhouette IoU and refines the best few.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from rebot_lerobot.calibrate.config import DEFAULT_PRESETS
from rebot_lerobot.calibrate.loss import SilhouetteLoss, refine_camera, simplex_steps
from rebot_lerobot.calibrate.pnp import NUM_PARAMS, POSE, POSE_FOCAL, CameraModel
from rebot_lerobot.calibrate.silhouette import PosedRobot, project_points
from rebot_lerobot.calibrate.track import CalibrationError
from rebot_lerobot.camera import CameraCalibration, CameraError, zed2_intrinsics
from rebot_lerobot.twin.camera import camera_preset, look_at_camera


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
    probe = SilhouetteLoss(
        CameraModel(candidates[int(order[0])]), posed, regions, 64, supersample=1, static_fraction=static_fraction
    )
    scores = np.array([probe.rebased(CameraModel(candidates[int(i)]))(np.zeros(NUM_PARAMS)) for i in order])
    best, best_value = candidates[int(order[0])], float("inf")
    for index in order[np.argsort(scores)[:keep]]:
        model = CameraModel(candidates[int(index)])
        loss = SilhouetteLoss(model, posed, regions, 80, static_fraction=static_fraction)
        free = POSE_FOCAL if fit_focal else POSE
        x, value = refine_camera(loss, np.zeros(NUM_PARAMS), free, simplex_steps(model, centre, free, 2.0), evals)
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
