"""Twin-to-video registration: camera pose and focal, end-effector and time offsets, from video + states.

``register(episode, camera)`` fits the camera of one episode (or of several episodes of one scene),
``evaluate(episode, calibration)`` gives the same quality figures for a camera without fitting it,
``python -m rebot_lerobot.calibrate`` does it from the command line and writes ``camera.json`` plus an
overlay for a person to judge. See :mod:`rebot_lerobot.calibrate.fit` for the pipeline and
:mod:`rebot_lerobot.calibrate.track` for how the real robot region is segmented.
"""

from rebot_lerobot.calibrate.fit import (
    DEFAULT_PRESETS,
    Registration,
    RegistrationCache,
    RegistrationConfig,
    evaluate,
    global_search,
    register,
    resolve_init,
)
from rebot_lerobot.calibrate.pnp import CameraModel, PointFit, fit_camera_to_tip, nelder_mead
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
    "fit_camera_to_tip",
    "global_search",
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
