"""Table height: from where the gripper reaches down, and from depth points (IQR) when depth exists.

ReBot (III-A) segments the table in a metric depth image and averages the heights of its points
after removing outliers with the interquartile range; :func:`table_height_from_depth` does that for
any depth image with a calibrated camera. Datasets without depth (the shared Bridge and DROID
samples) use :func:`table_height_from_gripper`: the fingers close and open on an object resting
on the table, and never pass through it, so the table top lies just below the lowest point the
fingertips reach.
"""

from __future__ import annotations

import mujoco
import numpy as np

from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.twin.scene import Scene

FINGER_CLEARANCE_M = 0.003
"""Gap left between the lowest fingertip point and the table top, metres."""


def fingertip_bottom_z(scene: Scene, arm_qpos: np.ndarray) -> float:
    """Lowest point (m) of the finger collision geoms with the arm at ``arm_qpos``, gripper as is."""
    model = scene.model
    data = mujoco.MjData(model)
    data.qpos[:] = scene.data.qpos
    data.qpos[scene.arm_qpos_adr] = arm_qpos
    mujoco.mj_kinematics(model, data)
    lowest = np.inf
    for geom in range(model.ngeom):
        if int(model.geom_bodyid[geom]) not in scene.finger_body_ids or model.geom_contype[geom] == 0:
            continue
        center, half = model.geom_aabb[geom, :3], model.geom_aabb[geom, 3:]
        corners = center + half * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        world = corners @ data.geom_xmat[geom].reshape(3, 3).T + data.geom_xpos[geom]
        lowest = min(lowest, float(world[:, 2].min()))
    return lowest


def table_height_from_gripper(scene: Scene, arm_qpos_trajectory: np.ndarray, frames: list[int] | None = None) -> float:
    """Table top height (m) just below the lowest fingertip point over ``frames`` (default: all)."""
    frames = list(range(len(arm_qpos_trajectory))) if frames is None else frames
    return min(fingertip_bottom_z(scene, arm_qpos_trajectory[t]) for t in frames) - FINGER_CLEARANCE_M


def depth_to_points(depth_m: np.ndarray, camera: CameraCalibration, mask: np.ndarray | None = None) -> np.ndarray:
    """Back-project a metric depth image ``(H, W)`` to world points ``(N, 3)``; zero/NaN depth is skipped."""
    height, width = depth_m.shape
    v, u = np.mgrid[0:height, 0:width]
    valid = np.isfinite(depth_m) & (depth_m > 0)
    if mask is not None:
        valid &= mask
    z = depth_m[valid]
    x = (u[valid] - camera.K[0, 2]) / camera.K[0, 0] * z
    y = (v[valid] - camera.K[1, 2]) / camera.K[1, 1] * z
    points_camera = np.stack([x, y, z], axis=1)
    T = camera.T_world_from_camera
    return points_camera @ T[:3, :3].T + T[:3, 3]


def table_height_from_depth(points_world: np.ndarray, iqr_factor: float = 1.5) -> float:
    """Mean height (m) of table points after removing outliers outside ``[Q1 - k IQR, Q3 + k IQR]``.

    Args:
        points_world: ``(N, 3)`` points of the table region (world frame, metres).
        iqr_factor: ``k``; 1.5 is Tukey's fence.
    """
    heights = np.asarray(points_world, dtype=np.float64)[:, 2]
    heights = heights[np.isfinite(heights)]
    if heights.size == 0:
        raise ValueError("no valid depth points for the table")
    q1, q3 = np.percentile(heights, [25, 75])
    spread = q3 - q1
    inliers = heights[(heights >= q1 - iqr_factor * spread) & (heights <= q3 + iqr_factor * spread)]
    return float(inliers.mean())
