"""Table height from the real object: its lowest point at rest and carried, triangulated with the twin's motion.

Without depth, :func:`rebot_lerobot.replay.table.table_height_from_gripper` puts the table just below the
fingertips at the grasp; how far above the table a gripper closes is the operator's choice (the lab
WidowX's scripted grasps close 8 mm above it, the Panda's 20 mm), and the new object floats or rides high
in the gripper by the difference. The video says more wherever the real object is seen:

* resting before the grasp, the lowest point of its silhouette is a point of its base, on the table;
* carried, it moves rigidly with the tcp, whose pose at every video frame the registered twin gives.

So per camera one point fixed in the tcp frame (at rest: in the tcp's grasp pose) is fitted to the lowest
silhouette point of every such frame, the cameras' points at one height (each camera sees the point of the
base nearest to it lowest: 1 + 2 per camera unknowns, Gauss-Newton with Huber weights; a camera's rest
frames count as one observation). The camera is still and the object moves: its motion is the baseline that
fixes the point's depth, and the table is the points' height at the grasp. For a round or boxy base seen
from above, the lowest image point slides along the base's rim as the view turns, at the rim's height: the
slide costs residual, not height.

The silhouette is what differs from the clean background (the background stage's) near the tcp, away
from the twin robot and not shadow-like (every channel scaled by one ratio); at rest it is told from the
table the carry frames show where the object rested (:func:`rest_reference`), not from the inpainted
guess. A frame counts only where the robot does not touch the silhouette's lowest pixel from below (a
base hidden behind a finger says nothing). The estimate is used only when the fit explains its points,
its height is certain to a few millimetres, the cameras agree and it lies below the fingertips, and only
cameras precise enough to triangulate with are used (:func:`precise_enough`); otherwise
:attr:`TableEstimate.table_height_m` is None with the reason, and the fingertip rule stays.

Measured (README, "Replay in the digital twin"): lab WidowX episodes 0.4-1.2 mm from the true table (the
fingertip rule: 5.3 mm); the shared Bridge episodes keep the rule (soft objects, a registration good to
3.5-6 px). Used only for the robots of :data:`VIDEO_TABLE_ROBOTS`. Where two or more cameras see the table,
:func:`episode_table` first measures the table itself (:mod:`rebot_lerobot.calibrate.table_stereo`).
"""

from __future__ import annotations

import dataclasses
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np

from rebot_lerobot.calibrate.evidence import interpolate_rows
from rebot_lerobot.calibrate.silhouette import render_robot_masks
from rebot_lerobot.calibrate.table_stereo import StereoTableConfig, stereo_table_height
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode
from rebot_lerobot.paths import content_key, episode_folder, pixels_key, read_cached, write_json_atomic
from rebot_lerobot.replay.env import ReplayPlan
from rebot_lerobot.replay.table import fingertip_bottom_z
from rebot_lerobot.timing import stage
from rebot_lerobot.twin.scene import Scene, SceneConfig

logger = logging.getLogger(__name__)

CACHE_VERSION = 2
"""Bumped when results change in ways the inputs and options do not capture."""

VIDEO_TABLE_ROBOTS = ("widowx_250s",)
"""Robots whose table is measured from the object; the others keep the fingertip rule where the plane sweep of
two cameras (:mod:`~rebot_lerobot.calibrate.table_stereo`) finds no table. The lab Panda's object estimate
(TRUE cameras and backgrounds, scenes 0-1, episodes 0-1, both cameras) lay 25-28 mm below the table and passed
every gate while one point was shared by both cameras, which see different corners of the cube; with a point
per camera it is 2.5-12.9 mm below at 320x192 (standard error 3.7-5.2 mm: refused) and 7.5-12.3 mm below at
640x384 (2.2-2.5 mm: refused, just), where the rule is 17.6 mm high. The lowest pixels found lie within 1 px
(one camera) and 2.7 px (the other) in height of the exact projection of the cube's lowest corner (scene 0
episode 1); what biases the height downwards at both sizes is not known, so the rule's known bias stays."""


@dataclass(frozen=True)
class TableFitConfig:
    """Options of :func:`fit_table_height`.

    Attributes:
        difference_levels: A pixel differs from the background by more than this (max over RGB, 0-255).
        shadow_ratio_spread: A pixel whose channel ratios to the background lie within this (relative) of
            each other is shadow (in the frame or in the reference), not object.
        robot_margin_fraction: The twin robot mask is dilated by this fraction of the image diagonal
            (registration error) before it is left out.
        search_radius_m: The object is looked for within this distance of the tcp (metres, projected at
            the tcp's depth).
        min_component_px: Smallest silhouette counted, pixels.
        skip_after_grasp: Frames after the grasp left out (the fingers settle, the object may not move
            with the tcp yet).
        min_rest_frames: Rest frames (object on the table) needed.
        min_carry_frames: Carry frames needed.
        huber_fraction: Residuals above this fraction of the diagonal are down-weighted.
        max_residual_fraction: The fit's median residual must be below this fraction of the diagonal...
            (over the observations, a camera's rest frames as one: the carry's rigidity. While every rest
            frame counted, their near-zero residuals made the median about the second-smallest carry
            residual and 0.2 % passed; the lab WidowX's carries at 640x480 leave 0.9-1.7 px, 0.1-0.2 %.)
        min_residual_px: ...or below this many pixels (the lowest row is a whole pixel: small frames).
        max_sigma_m: The height's standard error must be below this (metres).
        max_above_fingertips_m: The table may lie at most this far above the lowest fingertip point at
            the grasp (the point is then not the object's base).
        max_below_fingertips_m: Nor further below it than this.
    """

    difference_levels: int = 30
    shadow_ratio_spread: float = 0.12
    robot_margin_fraction: float = 0.005
    search_radius_m: float = 0.10
    min_component_px: int = 12
    skip_after_grasp: int = 1
    min_rest_frames: int = 2
    min_carry_frames: int = 4
    huber_fraction: float = 0.002
    max_residual_fraction: float = 0.003
    min_residual_px: float = 0.6
    max_sigma_m: float = 0.002
    max_above_fingertips_m: float = 0.002
    max_below_fingertips_m: float = 0.15

    def __post_init__(self) -> None:
        if not 0 < self.difference_levels < 255:
            raise ValueError(f"difference_levels must be in (0, 255), got {self.difference_levels}")
        if self.search_radius_m <= 0 or self.max_sigma_m <= 0 or self.huber_fraction <= 0:
            raise ValueError("search_radius_m, max_sigma_m and huber_fraction must be > 0")
        if self.min_rest_frames < 1 or self.min_carry_frames < 1:
            raise ValueError("min_rest_frames and min_carry_frames must be >= 1")


@dataclass(frozen=True)
class ObjectView:
    """One camera's evidence of the object, at its video frames.

    Attributes:
        calibration: The registered camera.
        frames: ``(F, H, W, 3)`` uint8 real frames.
        backgrounds: ``(F, H, W, 3)`` uint8 clean backgrounds of those frames.
        robot_masks: ``(F, H, W)`` bool twin robot at those frames (read only at rest and carry frames).
        tcp_poses: ``(F, 4, 4)`` the pose (world) the object is rigid with in each frame: the tcp's grasp
            pose at rest, the tcp's pose while carried.
        rest: ``(F,)`` bool frames where the object rests on the table.
        carry: ``(F,)`` bool frames where it is carried.
    """

    calibration: CameraCalibration
    frames: np.ndarray
    backgrounds: np.ndarray
    robot_masks: np.ndarray
    tcp_poses: np.ndarray
    rest: np.ndarray
    carry: np.ndarray

    def __post_init__(self) -> None:
        n, h, w = len(self.frames), self.calibration.height, self.calibration.width
        if self.frames.shape[1:] != (h, w, 3) or self.backgrounds.shape != self.frames.shape:
            raise ValueError(f"frames {self.frames.shape} and backgrounds {self.backgrounds.shape} must be "
                             f"(F, {h}, {w}, 3) alike")  # fmt: skip
        if self.robot_masks.shape != (n, h, w) or self.tcp_poses.shape != (n, 4, 4):
            raise ValueError(f"robot_masks {self.robot_masks.shape} / tcp_poses {self.tcp_poses.shape} do not "
                             f"match {n} frames of {w}x{h}")  # fmt: skip
        if self.rest.shape != (n,) or self.carry.shape != (n,) or (self.rest & self.carry).any():
            raise ValueError("rest and carry must be (F,) bool and disjoint")


@dataclass(frozen=True)
class TableEstimate:
    """A table height from the video, or why there is none.

    Attributes:
        table_height_m: Table top height (world, metres), or None.
        sigma_m: Its standard error (metres; NaN without a fit).
        residual_px: Median residual of the fit, pixels (NaN without a fit).
        rest_points: Rest frames used, over all cameras.
        carry_points: Carry frames used.
        fingertip_z_m: Lowest fingertip point at the grasp (metres).
        reason: Why there is no height (None when there is).
        method: What measured the height: ``"stereo"`` (the plane sweep of
            :mod:`~rebot_lerobot.calibrate.table_stereo`: residual and points are NaN and 0) or ``"object"``
            (this module's fit); None without a height.
        votes: Table blocks that voted in the plane sweep (0 where it did not run).
    """

    table_height_m: float | None
    sigma_m: float
    residual_px: float
    rest_points: int
    carry_points: int
    fingertip_z_m: float
    reason: str | None
    method: str | None = None
    votes: int = 0

    def to_json(self) -> dict[str, object]:
        def rounded(value: float | None, digits: int) -> float | None:
            return None if value is None or not np.isfinite(value) else round(float(value), digits)

        return {"table_height_m": self.table_height_m,  # full precision: a cached run places objects alike
                "sigma_m": rounded(self.sigma_m, 5),
                "residual_px": rounded(self.residual_px, 3), "rest_points": self.rest_points,
                "carry_points": self.carry_points, "fingertip_z_m": rounded(self.fingertip_z_m, 5),
                "reason": self.reason, "method": self.method, "votes": self.votes}  # fmt: skip

    @classmethod
    def from_json(cls, data: dict) -> TableEstimate:
        def number(value: object) -> float:
            return float("nan") if value is None else float(value)  # type: ignore[arg-type]

        height = data.get("table_height_m")
        return cls(None if height is None else float(height), number(data.get("sigma_m")),
                   number(data.get("residual_px")), int(data["rest_points"]), int(data["carry_points"]),
                   number(data.get("fingertip_z_m")), data.get("reason"), data.get("method"),
                   int(data.get("votes", 0)))  # fmt: skip


def search_disk(
    calibration: CameraCalibration, point_m: np.ndarray, radius_m: float
) -> tuple[np.ndarray, float] | None:
    """The disk ``(centre uv, radius px)`` a ball of ``radius_m`` about ``point_m`` (world) covers in the image, at the
    point's depth; None for a point behind or within 5 cm of the camera."""
    depth = float((np.linalg.inv(calibration.T_world_from_camera) @ np.append(point_m, 1.0))[2])
    if depth <= 0.05:
        return None
    return calibration.project(np.asarray(point_m)[None])[0], float(calibration.K[0, 0] * radius_m / depth)


def lowest_object_point(
    frame: np.ndarray,
    background: np.ndarray,
    robot_mask: np.ndarray,
    anchor_uv: np.ndarray,
    radius_px: float,
    config: TableFitConfig,
) -> tuple[float, float] | None:
    """The lowest point ``(u, v)`` (pixels) of the object's silhouette near ``anchor_uv``, or None.

    Args:
        frame: ``(H, W, 3)`` uint8 real frame.
        background: ``(H, W, 3)`` uint8 its clean background.
        robot_mask: ``(H, W)`` bool twin robot.
        anchor_uv: Where the object is (the tcp's projection), pixels.
        radius_px: How far from it the object may reach, pixels.
        config: Thresholds.

    Returns:
        The centre of the silhouette's lowest row (``v`` at the pixel's lower edge), or None where there
        is no silhouette near the anchor or the robot hides its lowest pixel.
    """
    H, W = robot_mask.shape
    margin = max(1, round(config.robot_margin_fraction * np.hypot(W, H)))
    # Work in the disk's box, padded so the dilated robot and the check below the base are as on the frame.
    pad = 3 * margin + 2
    x0, x1 = max(0, int(anchor_uv[0] - radius_px) - pad), min(W, int(np.ceil(anchor_uv[0] + radius_px)) + pad + 1)
    y0, y1 = max(0, int(anchor_uv[1] - radius_px) - pad), min(H, int(np.ceil(anchor_uv[1] + radius_px)) + pad + 1)
    if x0 >= x1 or y0 >= y1:
        return None  # the anchor is off the frame
    real, clean = frame[y0:y1, x0:x1].astype(np.int16), background[y0:y1, x0:x1].astype(np.int16)
    differs = np.abs(real - clean).max(axis=-1) > config.difference_levels
    ratio = (real + 1.0) / (clean + 1.0)
    # darker or brighter by one ratio in every channel: a shadow in the frame, or in the reference
    shadow = np.ptp(np.log(ratio), axis=-1) < np.log1p(config.shadow_ratio_spread)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1))
    robot = cv2.dilate(robot_mask[y0:y1, x0:x1].astype(np.uint8), kernel) > 0
    rows, cols = np.ogrid[y0:y1, x0:x1]
    near = (cols - anchor_uv[0]) ** 2 + (rows - anchor_uv[1]) ** 2 < radius_px**2
    candidate = (differs & ~shadow & ~robot & near).astype(np.uint8)
    candidate = cv2.morphologyEx(candidate, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))  # speckle out
    count, labels, stats, _ = cv2.connectedComponentsWithStats(candidate, connectivity=8)
    best, best_distance = None, np.inf
    for label in range(1, count):
        if stats[label, cv2.CC_STAT_AREA] < config.min_component_px:
            continue
        ys, xs = np.nonzero(labels == label)
        distance = float(np.min(np.hypot(xs + x0 - anchor_uv[0], ys + y0 - anchor_uv[1])))
        if distance < best_distance:
            best, best_distance = (xs, ys), distance
    if best is None:
        return None
    xs, ys = best
    v_low = int(ys.max())
    if v_low + y0 >= H - 2:  # cut by the frame's edge: the base may lie below it
        return None
    u = float(xs[ys >= v_low - 1].mean())
    column = int(np.floor(u + 0.5))  # not round(): half-pixel ties would depend on where the box starts
    below = robot[v_low + 1 : v_low + 1 + 2 * margin, max(0, column - margin) : column + margin + 1]
    if below.any():  # the robot (a finger) lies just below: the base may be behind it
        return None
    return u + x0, v_low + y0 + 0.5


def fit_table_height(
    views: dict[str, ObjectView], grasp_pose: np.ndarray, fingertip_z_m: float, config: TableFitConfig | None = None
) -> TableEstimate:
    """The table's height from the object's lowest point in every camera (see the module docstring).

    Args:
        views: Camera -> its evidence.
        grasp_pose: ``(4, 4)`` the tcp's pose (world) at the grasp.
        fingertip_z_m: Lowest fingertip point at the grasp, metres.
        config: Thresholds.
    """
    config = config or TableFitConfig()
    points: list[_Point] = []
    for camera, view in views.items():
        calibration = view.calibration
        for f in np.flatnonzero(view.rest | view.carry):
            pose = view.tcp_poses[f]
            disk = search_disk(calibration, pose[:3, 3], config.search_radius_m)
            if disk is None:
                continue  # the tcp is behind or at the camera
            found = lowest_object_point(view.frames[f], view.backgrounds[f], view.robot_masks[f], *disk, config)
            if found is not None:
                points.append(_Point(camera, calibration, pose, np.array(found), bool(view.rest[f])))
    rest = sum(p.rest for p in points)
    carry = len(points) - rest

    def estimate(height: float | None, sigma: float, residual: float, reason: str | None) -> TableEstimate:
        return TableEstimate(height, sigma, residual, rest, carry, fingertip_z_m, reason)

    if rest < config.min_rest_frames or carry < config.min_carry_frames:
        return estimate(None, float("nan"), float("nan"),
                        f"object seen at rest in {rest} and carried in {carry} frames "
                        f"(needs {config.min_rest_frames} and {config.min_carry_frames})")  # fmt: skip
    height, sigma, residual_px = _fit_point(points, grasp_pose, fingertip_z_m, config)
    diagonal = float(np.median([np.hypot(p.calibration.width, p.calibration.height) for p in points]))
    limit_px = max(config.max_residual_fraction * diagonal, config.min_residual_px)
    if residual_px > limit_px:
        return estimate(None, sigma, residual_px, f"the object's lowest point fits to {residual_px:.1f} px "
                        f"(> {limit_px:.1f} px): not one point carried rigidly")  # fmt: skip
    if sigma > config.max_sigma_m:
        reason = f"height uncertain to {sigma * 1000:.1f} mm (> {config.max_sigma_m * 1000:.1f} mm)"
        return estimate(None, sigma, residual_px, reason)
    # Where several cameras see enough, each must find the same height: a camera registered a few cm off
    # moves the triangulated point with it, with a small residual.
    own = {}
    for camera in views:
        mine = [p for p in points if p.camera == camera]
        seen_rest = sum(p.rest for p in mine)
        if seen_rest >= config.min_rest_frames and len(mine) - seen_rest >= config.min_carry_frames:
            own[camera] = _fit_point(mine, grasp_pose, fingertip_z_m, config)
    if len(own) > 1:
        heights = {camera: fit[0] for camera, fit in own.items()}
        spread = max(heights.values()) - min(heights.values())
        allowed = max(3.0 * float(np.hypot(*sorted(fit[1] for fit in own.values())[-2:])), config.max_sigma_m)
        if spread > allowed:
            found = ", ".join(f"{camera} {h * 1000:.1f} mm" for camera, h in heights.items())
            reason = f"the cameras disagree ({found}; > {allowed * 1000:.1f} mm apart)"
            return estimate(None, sigma, residual_px, reason)
    if height > fingertip_z_m + config.max_above_fingertips_m:
        return estimate(None, sigma, residual_px, f"{height:.3f} m is above the fingertips at the grasp "
                        f"({fingertip_z_m:.3f} m): the point seen is not the object's base")  # fmt: skip
    if height < fingertip_z_m - config.max_below_fingertips_m:
        return estimate(None, sigma, residual_px, f"{height:.3f} m is more than "
                        f"{config.max_below_fingertips_m:.2f} m below the fingertips at the grasp")  # fmt: skip
    return dataclasses.replace(estimate(height, sigma, residual_px, None), method="object")


@dataclass(frozen=True)
class _Point:
    """One frame's lowest object point and the pose it is rigid with."""

    camera: str
    calibration: CameraCalibration
    pose: np.ndarray
    uv: np.ndarray
    rest: bool


def _fit_point(
    points: list[_Point], grasp_pose: np.ndarray, fingertip_z_m: float, config: TableFitConfig
) -> tuple[float, float, float]:
    """``(height m, its standard error m, median residual px)`` of the base points that project to ``points``.

    One point per camera, fixed in the tcp frame, all at one height at the grasp: each camera's lowest image
    point is the point of the base's rim nearest to it, a different one per camera (the lab Panda's two
    cameras see corners of the cube 5 cm apart; one shared point, triangulated between them, lay 25-28 mm
    below the table at a standard error of 0.5-0.7 mm). A camera's rest frames count as one observation, at their
    median: the object does not move, so each repeats one measurement, and its quantisation error (a
    pixel is about 8 mm on the lab Panda's table at 320x192) would otherwise pass as a few-millimetre
    certainty (the same episodes, one camera at a time: 1.5-4.4 mm claimed, 3.9-7.7 mm with them as one).
    """
    cameras = sorted({p.camera for p in points})
    # Per camera: its observations (the rest frames merged first), its calibration and the poses its points
    # are rigid with, stacked (one projection a camera).
    merged: list[_Point] = []
    groups = []
    for camera in cameras:
        rest = [p for p in points if p.camera == camera and p.rest]
        mine = [p for p in points if p.camera == camera and not p.rest]
        if rest:
            mine.insert(0, dataclasses.replace(rest[0], uv=np.median([p.uv for p in rest], axis=0)))
        merged += mine
        groups.append((mine[0].calibration, np.stack([p.pose[:3, :3] for p in mine]),
                       np.stack([p.pose[:3, 3] for p in mine])))  # fmt: skip
    points = merged  # grouped by camera, in the order of ``cameras``
    observed = np.concatenate([p.uv for p in points])
    huber = config.huber_fraction * np.repeat([np.hypot(p.calibration.width, p.calibration.height) for p in points], 2)
    to_tcp_rotation, grasp_position = grasp_pose[:3, :3].T, grasp_pose[:3, 3]

    def residuals(theta: np.ndarray) -> np.ndarray:
        # theta: the height, then each camera's base point's x, y (world, at the grasp)
        world_at_grasp = np.column_stack([theta[1::2], theta[2::2], np.full(len(cameras), theta[0])])
        point_tcp = (world_at_grasp - grasp_position) @ to_tcp_rotation.T
        projected = [calibration.project(np.einsum("nij,j->ni", rotations, point_tcp[c]) + translations)
                     for c, (calibration, rotations, translations) in enumerate(groups)]  # fmt: skip
        return np.concatenate(projected).ravel() - observed

    # Start below the tcp, between the fingers; a few Gauss-Newton steps converge.
    theta = np.concatenate([[fingertip_z_m - 0.005], np.tile(grasp_position[:2], len(cameras))])
    jacobian = np.zeros((len(observed), len(theta)))
    for _ in range(50):
        r = residuals(theta)
        for k in range(len(theta)):
            step = np.zeros(len(theta))
            step[k] = 1e-5
            jacobian[:, k] = (residuals(theta + step) - r) / 1e-5
        weights = np.sqrt(np.minimum(1.0, huber / np.maximum(np.abs(r), 1e-12)))
        delta = np.linalg.lstsq(jacobian * weights[:, None], -r * weights, rcond=None)[0]
        theta = theta + delta
        if np.abs(delta).max() < 1e-7:
            break
    r = residuals(theta)
    residual_px = float(np.median(np.hypot(r[0::2], r[1::2])))  # over the observations (rest: one)
    # Standard error of the height from the robust residual scale (at least a quarter pixel).
    sigma_px = max(1.4826 * float(np.median(np.abs(r))), 0.25)
    covariance = np.linalg.pinv(jacobian.T @ jacobian) * sigma_px**2
    return float(theta[0]), float(np.sqrt(max(covariance[0, 0], 0.0))), residual_px


def object_views(
    episode: Episode,
    real: dict[str, np.ndarray],
    backgrounds: dict[str, np.ndarray],
    cameras: dict[str, CameraCalibration],
    plan: ReplayPlan,
    skip_after_grasp: int = 1,
    search_radius_m: float = 0.10,
) -> tuple[dict[str, ObjectView], np.ndarray, float]:
    """Each camera's :class:`ObjectView` of an episode with a grasp, the tcp's grasp pose and the fingertip bound.

    Video frame ``f`` of a camera shows state time ``f + time_offset_frames`` (registration): the twin is
    posed there (joints interpolated, kinematics only) for the tcp pose and the robot mask.
    """
    t_grasp, t_release = plan.events.t_grasp, plan.events.t_release
    if t_grasp is None:
        raise ValueError(f"{episode.episode_id}: no grasp, so no object to see")
    qpos = plan.tracked.qpos
    t_release = len(qpos) - 1 if t_release is None else min(t_release, len(qpos) - 1)
    scene = Scene(SceneConfig(episode.robot_type, table_height_m=-10.0))
    data = mujoco.MjData(scene.model)

    def tcp_pose(arm_qpos: np.ndarray) -> np.ndarray:
        return _tcp_pose(scene, data, arm_qpos)

    try:
        grasp_pose = tcp_pose(qpos[t_grasp])
        fingertip_z = fingertip_bottom_z(scene, qpos[t_grasp])
        views = {}
        gripper = np.asarray(episode.gripper, dtype=np.float64)[:, None]
        for name, calibration in cameras.items():
            offset = float(calibration.extra.get("time_offset_frames", 0.0) or 0.0)
            times = np.arange(len(real[name])) + offset
            arm = interpolate_rows(qpos, times)
            closure = interpolate_rows(gripper, times)[:, 0]
            rest = times <= t_grasp
            carry = (times > t_grasp + skip_after_grasp) & (times < t_release)
            poses = np.stack([grasp_pose if r else tcp_pose(q) for q, r in zip(arm, rest, strict=True)])
            used = rest | carry  # the frames after the release are not read: not rendered
            masks = np.zeros((len(times), calibration.height, calibration.width), dtype=bool)
            if used.any():
                masks[used] = render_robot_masks(episode.robot_type, calibration, arm[used], closure[used])
            clean = backgrounds[name].copy()
            disk = search_disk(calibration, grasp_pose[:3, 3], search_radius_m)  # where the resting object is sought
            if rest.any() and disk is not None:
                (u, v), r = disk
                H, W = masks.shape[1:]
                box = (max(0, int(v - r)), min(H, int(v + r) + 2), max(0, int(u - r)), min(W, int(u + r) + 2))
                first_rest = backgrounds[name][np.flatnonzero(rest)[0]]
                clean[rest] = rest_reference(real[name], masks, poses, calibration, carry, first_rest, box)
            views[name] = ObjectView(calibration, real[name], clean, masks, poses, rest, carry)
    finally:
        scene.close()
    return views, grasp_pose, fingertip_z


def rest_reference(
    frames: np.ndarray,
    robot_masks: np.ndarray,
    tcp_poses: np.ndarray,
    calibration: CameraCalibration,
    carried: np.ndarray,
    fallback: np.ndarray,
    box: tuple[int, int, int, int] | None = None,
    away_m: float = 0.10,
) -> np.ndarray:
    """``(H, W, 3)`` uint8: what lies where the object rested, from the frames it is carried in.

    The inpainted background guesses the table under the resting object, and a guess that differs from the
    real table around the object reads as object (a lowest point below the real one). While the object is
    carried, the video shows that table: per pixel, the median of the ``carried`` frames where neither the
    twin robot nor the object (within ``away_m`` of the tcp) covers it; ``fallback`` where none does. (Not
    after the release: the object may be put down near where it was.) Only within ``box`` ``(y0, y1, x0,
    x1)`` when given (where the resting object is looked for); ``fallback`` elsewhere.
    """
    H, W = robot_masks.shape[1:]
    y0, y1, x0, x1 = box if box is not None else (0, H, 0, W)
    rows, cols = np.ogrid[y0:y1, x0:x1]
    stack, seen = [], []
    for f in np.flatnonzero(carried):
        disk = search_disk(calibration, tcp_poses[f][:3, 3], away_m)
        if disk is None:
            continue
        (u, v), radius = disk
        hidden = robot_masks[f, y0:y1, x0:x1] | ((cols - u) ** 2 + (rows - v) ** 2 < radius**2)
        stack.append(frames[f, y0:y1, x0:x1])
        seen.append(~hidden)
    reference = fallback.copy()
    if not stack or y0 >= y1 or x0 >= x1:
        return reference
    values = np.where(np.stack(seen)[..., None], np.stack(stack).astype(np.float32), np.nan)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels: the fallback below
        median = np.nanmedian(values, axis=0)
    window = reference[y0:y1, x0:x1]
    reference[y0:y1, x0:x1] = np.where(np.isfinite(median), median, window).round().astype(np.uint8)
    return reference


def precise_enough(camera: CameraCalibration) -> bool:
    """Whether a camera may be triangulated with: not marked unverified (``calibrate.cameras``) nor accepted by
    hand (a registration judged by its overlay, not confident); a dataset's or user's calibration is."""
    return camera.extra.get("verified") is not False and not camera.extra.get("accepted_by_hand")


def grasp_geometry(episode: Episode, plan: ReplayPlan) -> tuple[np.ndarray, float]:
    """The tcp's pose (world, ``(4, 4)``) at the grasp and the lowest fingertip point's height then (metres)."""
    if plan.events.t_grasp is None:
        raise ValueError(f"{episode.episode_id}: no grasp, so no table under it")
    scene = Scene(SceneConfig(episode.robot_type, table_height_m=-10.0))
    try:
        qpos = plan.tracked.qpos[plan.events.t_grasp]
        return _tcp_pose(scene, mujoco.MjData(scene.model), qpos), fingertip_bottom_z(scene, qpos)
    finally:
        scene.close()


def _tcp_pose(scene: Scene, data: mujoco.MjData, arm_qpos: np.ndarray) -> np.ndarray:
    """``(4, 4)`` the tcp's pose (world) with the arm at ``arm_qpos`` (kinematics only, in ``data``)."""
    data.qpos[:] = scene.data.qpos
    data.qpos[scene.arm_qpos_adr] = arm_qpos
    mujoco.mj_kinematics(scene.model, data)
    pose = np.eye(4)
    pose[:3, :3] = data.site_xmat[scene.tcp_site_id].reshape(3, 3)
    pose[:3, 3] = data.site_xpos[scene.tcp_site_id]
    return pose


def episode_table(
    episode: Episode,
    real: dict[str, np.ndarray],
    backgrounds: dict[str, np.ndarray],
    cameras: dict[str, CameraCalibration],
    plan: ReplayPlan,
    cache_dir: Path | None = None,
    config: TableFitConfig | None = None,
    pixels: str | None = None,
    stereo_config: StereoTableConfig | None = None,
) -> TableEstimate:
    """The table height of an episode from its video, from the cache or measured.

    With two or more cameras precise enough to triangulate with (:func:`precise_enough`), the table itself
    is measured first (:func:`~rebot_lerobot.calibrate.table_stereo.stereo_table_height`: thousands of
    pixels, precise at small frames); where that finds none, the object seen resting and carried
    (:func:`fit_table_height`), for the robots of :data:`VIDEO_TABLE_ROBOTS`.

    Args:
        episode: The source episode (with a grasp).
        real: Camera -> ``(T, H, W, 3)`` uint8 real frames.
        backgrounds: Camera -> ``(T, H, W, 3)`` uint8 clean backgrounds.
        cameras: Camera -> registered calibration at the frames' size.
        plan: The episode's replay plan (tracked joints, grasp and release).
        cache_dir: Cache folder (``ROOT/<episode>/<hash>.json``), or None.
        config: Thresholds of the object's fit.
        pixels: :func:`~rebot_lerobot.paths.pixels_key` of ``real`` and ``backgrounds`` in ``cameras``, when the
            caller has it.
        stereo_config: Options of the plane sweep.
    """
    config = config or TableFitConfig()
    stereo_config = stereo_config or StereoTableConfig()
    # Triangulation needs each camera to a fraction of a centimetre: a camera 2 cm off moves the point with
    # it, and a fit through two such cameras can still agree with itself (lab Panda: 18-20 mm low).
    precise = {name: c for name, c in cameras.items() if precise_enough(c)}
    by_object = episode.robot_type in VIDEO_TABLE_ROBOTS
    if len(precise) < 2 and not by_object:
        reason = (f"the table is not measured from the object for {episode.robot_type} (VIDEO_TABLE_ROBOTS), "
                  f"nor by a plane sweep ({len(precise)} camera(s) precise enough; needs 2)")  # fmt: skip
        logger.info("%s: table height from the fingertips (%s)", episode.episode_id, reason)
        return TableEstimate(None, float("nan"), float("nan"), 0, 0, float("nan"), reason)
    path = None
    if cache_dir is not None:
        key = pixels or pixels_key(real, backgrounds, cameras)
        path = _cache_path(cache_dir, episode, key, cameras, plan, config, stereo_config)
        cached = read_cached(path, TableEstimate.from_json)
        if cached is not None:
            return cached
    with stage("table fit"):
        table = _measure(episode, real, backgrounds, precise, plan, config, stereo_config, by_object)
    if table.table_height_m is None:
        logger.info("%s: table height from the fingertips (%s)", episode.episode_id, table.reason)
    if path is not None:
        write_json_atomic(path, table.to_json())
    return table


def _measure(
    episode: Episode,
    real: dict[str, np.ndarray],
    backgrounds: dict[str, np.ndarray],
    precise: dict[str, CameraCalibration],
    plan: ReplayPlan,
    config: TableFitConfig,
    stereo_config: StereoTableConfig,
    by_object: bool,
) -> TableEstimate:
    """The plane sweep where two cameras are precise, then the object's fit where the robot allows it."""
    refusals, votes, fingertip_z = [], 0, float("nan")
    if len(precise) >= 2:
        grasp_pose, fingertip_z = grasp_geometry(episode, plan)
        swept = stereo_table_height({n: backgrounds[n] for n in precise}, precise, grasp_pose[:3, 3], fingertip_z,
                                    stereo_config)  # fmt: skip
        if swept.table_height_m is not None:
            return TableEstimate(swept.table_height_m, swept.sigma_m, float("nan"), 0, 0, fingertip_z, None,
                                 "stereo", swept.votes)  # fmt: skip
        refusals.append(f"plane sweep: {swept.reason}")
        votes = swept.votes
    if not by_object:
        refusals.append(f"the object is not used for {episode.robot_type} (VIDEO_TABLE_ROBOTS)")
        return TableEstimate(None, float("nan"), float("nan"), 0, 0, fingertip_z, "; ".join(refusals), None, votes)
    if not precise:
        reason = "no camera registered precisely enough to triangulate (not verified, or accepted by hand)"
        return TableEstimate(None, float("nan"), float("nan"), 0, 0, float("nan"), reason)
    views, grasp_pose, fingertip_z = object_views(episode, real, backgrounds, precise, plan, config.skip_after_grasp,
                                                  config.search_radius_m)  # fmt: skip
    table = fit_table_height(views, grasp_pose, fingertip_z, config)
    if refusals:
        reason = None if table.reason is None else "; ".join([*refusals, f"object: {table.reason}"])
        table = dataclasses.replace(table, reason=reason, votes=votes)
    return table


def _cache_path(
    root: Path, episode: Episode, pixels: str, cameras: dict[str, CameraCalibration], plan: ReplayPlan,
    config: TableFitConfig, stereo_config: StereoTableConfig,
) -> Path:  # fmt: skip
    meta = {
        "version": CACHE_VERSION,
        "cameras": {n: c.to_json() for n, c in sorted(cameras.items())},
        "events": [plan.events.t_grasp, plan.events.t_release],
        "config": dataclasses.asdict(config),
        "stereo": dataclasses.asdict(stereo_config),
        "pixels": pixels,  # the frames and backgrounds the fit reads
    }
    key = content_key(meta, [plan.tracked.qpos, episode.gripper])
    return Path(root) / episode_folder(episode.episode_id) / f"{key}.json"
