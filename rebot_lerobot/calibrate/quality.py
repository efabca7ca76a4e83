"""Quality figures of a registration: IoU of the rendered twin and the real region, tip reprojection, ``confident``.

:func:`measure_quality` renders the twin by MuJoCo at the source resolution for the final camera and the
initial one, fits the tip point's correction with the camera fixed and applies the thresholds;
:func:`twin_masks_for` renders the twin for a saved calibration (overlays from a cached fit).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rebot_lerobot.calibrate.config import ROBOT_REGION_DESCRIPTION, Registration, RegistrationConfig, refines
from rebot_lerobot.calibrate.evidence import (
    EpisodeData,
    Twin,
    interpolate_rows,
    posed_at,
    stack_tracks,
    track_twin_gripper,
    update_region,
)
from rebot_lerobot.calibrate.loss import twin_moves
from rebot_lerobot.calibrate.pnp import NUM_PARAMS, CameraModel, fit_camera_to_tip, reprojection_residuals, tip_points
from rebot_lerobot.calibrate.silhouette import render_robot_masks
from rebot_lerobot.calibrate.track import refine_robot_region, unobservable_mask
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode
from rebot_lerobot.replay.controller import track_states
from rebot_lerobot.twin.scene import Scene, SceneConfig


def measure_quality(
    data: list[EpisodeData],
    camera: str,
    twin: Twin,
    model: CameraModel,
    x: np.ndarray,
    shift: float,
    initial: CameraCalibration,
    init_label: str,
    method: list[str],
    config: RegistrationConfig,
    say: Callable[[str], None],
    given_start: bool,
) -> Registration:
    """Exact quality figures of the final camera, and of the initial one against the same evidence.

    The real region is the gated foreground's components near the *final* twin (refined by colour where
    :func:`~rebot_lerobot.calibrate.config.refines` says, ``given_start`` as there); the initial camera is
    scored against that same region and the same tracked gripper (tip offset and time offset 0).
    """
    calibration = model.calibration(x)
    H, W = data[0].video.shape[1:3]
    diagonal = float(np.hypot(W, H))
    robot_type = twin.robot_type
    twin_masks, initial_masks, posed_all, posed_initial = [], [], [], []
    observable: list[np.ndarray] = []
    # One scene and one renderer for both cameras (a renderer costs a GL context).
    scene = Scene(SceneConfig(robot_type, {"final": calibration, "initial": initial}, table_height_m=-10.0))
    try:
        for d in data:
            frames = np.arange(len(d.frames))
            posed_all.append(posed_at(twin.fine, d, frames, shift))
            posed_initial.append(posed_at(twin.fine, d, frames, 0.0))
            qpos = interpolate_rows(d.qpos, d.frames + shift)
            gripper = interpolate_rows(d.gripper[:, None], d.frames + shift)[:, 0]
            twin_masks.append(render_robot_masks(scene, calibration, qpos, gripper, twin.fine, "final"))
            initial_masks.append(
                render_robot_masks(scene, initial, d.qpos[d.frames], d.gripper[d.frames], twin.fine, "initial")
            )
    finally:
        scene.close()
    for d, masks in zip(data, twin_masks, strict=True):
        update_region(d, masks, robot_type, config)
        if refines(config, robot_type, given_start):
            d.region = refine_robot_region(
                d.video, d.region, masks, robot_type, config.refine_band_fraction, config.refine_iterations
            )
        observable.append(~unobservable_mask(d.video, masks, robot_type) & twin_moves(masks, config.static_fraction))

    # Track the gripper with the final camera, fit the tip point's correction (ee_offset_m) with the
    # camera fixed, track again with the corrected point as prior, and measure.
    offset = np.zeros(3)
    tracks = [
        track_twin_gripper(twin, model, x, p, d.region, offset, config.tracker)
        for p, d in zip(posed_all, data, strict=True)
    ]
    ee, rot, uv, valid = stack_tracks(posed_all, tracks)
    if valid.sum() >= 3:
        fit = fit_camera_to_tip(
            model, x, ee, rot, twin.tip_m, uv, valid, free=np.zeros(NUM_PARAMS, dtype=bool), ransac=False,
            offset_sigma_m=config.tip_offset_sigma_m, inlier_px=0.03 * diagonal,
        )  # fmt: skip
        offset = fit.offset_m
        tracks = [
            track_twin_gripper(twin, model, x, p, d.region, offset, config.tracker)
            for p, d in zip(posed_all, data, strict=True)
        ]
        ee, rot, uv, valid = stack_tracks(posed_all, tracks)
    residuals = reprojection_residuals(model, x, tip_points(ee, rot, twin.tip_m + offset), uv, valid)
    ee0, rot0, _, _ = stack_tracks(posed_initial, tracks)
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
    twin = Twin(episode.robot_type)
    try:
        qpos = track_states(twin.scene, episode).qpos
        times = frames + shift
        arm = interpolate_rows(qpos, times)
        gripper = interpolate_rows(episode.gripper[:, None].astype(np.float64), times)[:, 0]
        masks = render_robot_masks(episode.robot_type, calibration, arm, gripper, twin.fine)
    finally:
        twin.close()
    return frames, masks
