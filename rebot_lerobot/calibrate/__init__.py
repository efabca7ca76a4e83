"""Twin-to-video registration: camera pose and focal, end-effector and time offsets, from video + states.

``register(episode, camera)`` fits the camera of one episode (or of several episodes of one scene),
``evaluate(episode, calibration)`` gives the same quality figures for a camera without fitting it,
``python -m rebot_lerobot.calibrate`` does it from the command line and writes ``camera.json`` plus an
overlay for a person to judge.

Modules, the run-level ones first, then in the order a registration uses them:

- :mod:`~rebot_lerobot.calibrate.cameras`: the cameras an episode is composited with (own, registered, file, preset).
- :mod:`~rebot_lerobot.calibrate.scenes`: a run's scenes, each registered once over several of its episodes.
- :mod:`~rebot_lerobot.calibrate.fit`: ``register`` / ``evaluate`` and the driver of the steps.
- :mod:`~rebot_lerobot.calibrate.config`: ``RegistrationConfig``, the ``Registration`` result, per-robot defaults.
- :mod:`~rebot_lerobot.calibrate.evidence`: the twin, each episode's video, states and real region.
- :mod:`~rebot_lerobot.calibrate.track`: the real robot region's segmentation and the gripper tracker.
- :mod:`~rebot_lerobot.calibrate.silhouette`: the twin as convex pieces, rasterised for any camera.
- :mod:`~rebot_lerobot.calibrate.search`: the initial camera (preset, given, or global search).
- :mod:`~rebot_lerobot.calibrate.pnp`: the camera parameters, Nelder-Mead and the tip PnP fit.
- :mod:`~rebot_lerobot.calibrate.loss`: the silhouette loss and its Nelder-Mead refinement.
- :mod:`~rebot_lerobot.calibrate.quality`: the quality figures and ``confident``.
- :mod:`~rebot_lerobot.calibrate.cache`: the on-disk registration cache.
"""

from rebot_lerobot.calibrate.cache import RegistrationCache
from rebot_lerobot.calibrate.config import DEFAULT_PRESETS, Registration, RegistrationConfig
from rebot_lerobot.calibrate.evidence import interpolate_rows
from rebot_lerobot.calibrate.fit import evaluate, register
from rebot_lerobot.calibrate.framewise import evenly_spaced
from rebot_lerobot.calibrate.pnp import CameraModel, PointFit, fit_camera_to_tip, nelder_mead
from rebot_lerobot.calibrate.search import global_search, resolve_init
from rebot_lerobot.calibrate.silhouette import PosedRobot, RobotSilhouette, rasterize, render_robot, render_robot_masks
from rebot_lerobot.calibrate.track import (
    ROBOT_APPEARANCE,
    CalibrationError,
    GripperTrack,
    RegionConfig,
    RobotAppearance,
    TrackerConfig,
    refine_robot_region,
    segment_robot_region,
    track_gripper,
    unobservable_mask,
)

__all__ = [
    "DEFAULT_PRESETS",
    "ROBOT_APPEARANCE",
    "CalibrationError",
    "CameraModel",
    "GripperTrack",
    "PointFit",
    "PosedRobot",
    "RegionConfig",
    "Registration",
    "RegistrationCache",
    "RegistrationConfig",
    "RobotAppearance",
    "RobotSilhouette",
    "TrackerConfig",
    "evaluate",
    "evenly_spaced",
    "fit_camera_to_tip",
    "global_search",
    "interpolate_rows",
    "nelder_mead",
    "rasterize",
    "refine_robot_region",
    "register",
    "render_robot",
    "render_robot_masks",
    "resolve_init",
    "segment_robot_region",
    "track_gripper",
    "unobservable_mask",
]
