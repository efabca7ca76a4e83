"""The evidence of one registration: the twin, each episode's video, tracked states and real robot region.

:class:`Twin` holds one robot type's kinematics and its coarse and fine convex silhouettes;
:class:`EpisodeData` one episode's frames, real region and joints. The region is recomputed with the
current twin (:func:`update_region`) and the gripper tracked with the current camera as prior
(:func:`track_twin_gripper`). :func:`interpolate_rows` poses the twin at fractional video times (the
time offset).
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from rebot_lerobot.calibrate.config import RegistrationConfig
from rebot_lerobot.calibrate.framewise import dilate_sparse
from rebot_lerobot.calibrate.pnp import CameraModel, tip_points
from rebot_lerobot.calibrate.silhouette import PosedRobot, RobotSilhouette, rasterize
from rebot_lerobot.calibrate.track import (
    CalibrationError,
    GripperTrack,
    TrackerConfig,
    colour_gates,
    keep_components_near,
    segment_robot_region,
    track_gripper,
    working_lab,
)
from rebot_lerobot.episode import Episode
from rebot_lerobot.replay.controller import track_states
from rebot_lerobot.twin.scene import Scene, SceneConfig


@dataclass
class EpisodeData:
    """Everything registration needs from one episode, at the source resolution."""

    episode_id: str
    frames: np.ndarray  # (T,) indices into the episode
    video: np.ndarray  # (T, H, W, 3) uint8
    region_raw: np.ndarray  # (T, H, W) bool gated moving foreground
    region: np.ndarray  # (T, H, W) bool: the components of region_raw near the twin
    qpos: np.ndarray  # (N, J) tracked arm joints for all N episode frames
    gripper: np.ndarray  # (N,)
    lab: np.ndarray  # (T, h, w, 3) float32 working_lab of the video: every region refresh reuses it
    coloured: np.ndarray | None  # (T, H, W) bool colour_gates of the video (None: not gated by colour)
    # update_region's last few results (bit-packed) by the twin masks they came from: a start's camera is
    # refreshed again after the other start was tried
    refreshed: dict[bytes, np.ndarray] = dataclasses.field(default_factory=dict)


def read_video(episode: Episode, camera: str, max_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame indices ``(T,)`` and frames ``(T, H, W, 3)`` of ``camera``, at most ``max_frames`` evenly spaced."""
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


class Twin:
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


def track_twin_gripper(
    twin: Twin,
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


def posed_at(silhouette: RobotSilhouette, data: EpisodeData, frames: np.ndarray, shift: float) -> PosedRobot:
    """The twin posed at video frames ``frames`` (indices into ``data.frames``) shifted by ``shift`` frames."""
    times = data.frames[frames].astype(np.float64) + shift
    qpos = interpolate_rows(data.qpos, times)
    gripper = interpolate_rows(data.gripper[:, None], times)[:, 0]
    return silhouette.pose(qpos, gripper)


def episode_data(
    episodes: list[Episode], camera: str, config: RegistrationConfig, twin: Twin, say: Callable[[str], None]
) -> list[EpisodeData]:
    """Video, real robot region and tracked joints of every episode."""
    data = []
    for episode in episodes:
        frames, video = read_video(episode, camera, config.max_frames)
        lab = working_lab(video, config.region)
        coloured = colour_gates(video, twin.robot_type, config.region)
        region = segment_robot_region(video, twin.robot_type, config.region, lab=lab, coloured=coloured)
        qpos = track_states(twin.scene, episode).qpos
        gripper = episode.gripper.astype(np.float64)
        data.append(EpisodeData(episode.episode_id, frames, video, region, region, qpos, gripper, lab, coloured))
        say(f"{episode.episode_id}: {len(frames)} frames, robot region {region.mean():.3f} of the image")
    return data


_REFRESHES_KEPT = 4  # per episode, ~1 MB each at 640x480 x 28 frames


def update_region(d: EpisodeData, twin_masks: np.ndarray, robot_type: str, config: RegistrationConfig) -> None:
    """Recompute ``d.region_raw`` with the background model leaving out the dilated twin, and ``d.region``."""
    H, W = twin_masks.shape[1:]
    diagonal = float(np.hypot(H, W))
    # One EpisodeData belongs to one registration (one config, one video size): the masks are the key.
    key = hashlib.blake2b(np.packbits(twin_masks).tobytes()).digest()
    if key in d.refreshed:
        d.region_raw = np.unpackbits(d.refreshed[key], count=twin_masks.size).reshape(twin_masks.shape).astype(bool)
    else:
        radius = max(1, round(config.exclude_fraction * diagonal))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
        exclude = np.stack([dilate_sparse(m, kernel) for m in twin_masks])
        d.region_raw = segment_robot_region(
            d.video, robot_type, config.region, exclude=exclude, lab=d.lab, coloured=d.coloured
        )
        d.refreshed[key] = np.packbits(d.region_raw)
        while len(d.refreshed) > _REFRESHES_KEPT:
            d.refreshed.pop(next(iter(d.refreshed)))
    distance = config.near_fraction * diagonal
    d.region = np.stack([keep_components_near(r, m, distance) for r, m in zip(d.region_raw, twin_masks, strict=True)])


def stack_tracks(
    posed: list[PosedRobot], tracks: list[GripperTrack]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """End-effector positions ``(N, 3)`` and rotations ``(N, 3, 3)``, tracked tips ``(N, 2)`` and their
    validity ``(N,)`` of several episodes, concatenated over frames."""
    ee = np.concatenate([p.ee for p in posed])
    rot = np.concatenate([p.ee_rotation for p in posed])
    uv = np.concatenate([t.uv for t in tracks])
    valid = np.concatenate([t.valid for t in tracks])
    return ee, rot, uv, valid
