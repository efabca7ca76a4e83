"""The cameras an episode is composited with: its own calibration, a registration, a file, or a preset.

:func:`resolve_cameras` is the calibrate stage's answer for one episode; :func:`registration_inits`
says which of its cameras ``calibration="auto"`` registers and from where each fit starts.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path

from rebot_lerobot.calibrate.config import RegistrationConfig
from rebot_lerobot.calibrate.fit import evaluate, register
from rebot_lerobot.calibrate.track import CalibrationError
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.episode import Episode
from rebot_lerobot.replay.env import default_cameras
from rebot_lerobot.twin.camera import is_guess

logger = logging.getLogger(__name__)


def registration_inits(episode: Episode) -> dict[str, str | CameraCalibration]:
    """Cameras that ``calibration="auto"`` registers, each with the camera its fit starts from.

    Every camera with a preset or an own calibration, except those the dataset calibrates itself
    (trusted as they are) and wrist cameras (no preset: they move with the gripper). A calibration the
    dataset marks ``refine`` (DROID's extrinsics) is the start of a local fit, with no search.
    """
    out: dict[str, str | CameraCalibration] = {}
    for camera in default_cameras(episode):
        given = episode.calibration.get(camera)
        if camera not in episode.cameras or (given is not None and not given.extra.get("refine")):
            continue
        out[camera] = given if given is not None else "preset"
    return out


def resolve_cameras(
    episode: Episode,
    calibration: str | None,
    cache_dir: Path | None = None,
    registration: RegistrationConfig | None = None,
    scene_cameras: Mapping[str, CameraCalibration] | None = None,
) -> dict[str, CameraCalibration]:
    """Calibrations per camera, scaled to the episode's frame size.

    Args:
        episode: The source episode.
        calibration: ``None`` or ``"preset"`` (the episode's own calibration, else robot presets),
            ``"auto"`` (register every camera the episode does not calibrate itself, now, with
            :mod:`rebot_lerobot.calibrate`, cached in ``cache_dir``; a calibration the dataset marks
            ``refine`` (DROID's extrinsics) is the fit's starting point), or a folder of ``camera.json``
            files from ``python -m rebot_lerobot.calibrate``, laid out as
            ``<dir>/<episode id with / as _>/<camera>/camera.json`` or ``<dir>/<camera>.json``.
        cache_dir: Registration cache for ``"auto"``.
        registration: Registration parameters for ``"auto"`` (default: :class:`RegistrationConfig`'s).
        scene_cameras: For ``"auto"``: cameras fitted jointly to episodes of this episode's scene
            (:func:`rebot_lerobot.calibrate.scenes.plan_scenes`). Each is checked on this episode
            (:func:`rebot_lerobot.calibrate.evaluate`) and used when confident here; otherwise the episode
            is registered on its own.

    A registration that is not confident is never used: the preset, or the dataset's own camera, stays,
    with a warning. Cameras without any calibration (a wrist camera) are left out.
    """
    cameras = default_cameras(episode)
    found: dict[str, CameraCalibration] = {}
    if calibration == "auto":
        for camera, init in registration_inits(episode).items():
            fallback = "dataset's" if not isinstance(init, str) else "preset"
            try:
                shared = (scene_cameras or {}).get(camera)
                if shared is not None:
                    frames = episode.cameras[camera]
                    shared = fit_to_frames(shared, frames.height, frames.width)
                    checked = evaluate(episode, shared, camera, config=registration, cache_dir=cache_dir)
                    if checked.confident:
                        checked.calibration.extra["scene"] = shared.extra.get("scene")
                        found[camera] = checked.calibration
                        continue
                    logger.warning("%s/%s: the scene's camera is not confident here (%s); registering the "
                                   "episode alone", episode.episode_id, camera, "; ".join(checked.reasons))  # fmt: skip
                result = register(episode, camera, init, config=registration, cache_dir=cache_dir)
            except CalibrationError as exc:
                # One camera that cannot be registered (the robot never moves in its view) must not end the
                # run: the episode keeps the fallback camera, which the guess-camera rule may then reject.
                logger.warning("%s/%s: registration failed (%s); using the %s camera",
                               episode.episode_id, camera, exc, fallback)  # fmt: skip
                continue
            if result.confident:
                found[camera] = result.calibration
            else:
                logger.warning("%s/%s: registration not confident (%s); using the %s camera",
                               episode.episode_id, camera, "; ".join(result.reasons), fallback)  # fmt: skip
    elif calibration not in (None, "preset"):
        root = Path(str(calibration))
        safe_id = episode.episode_id.replace("/", "_")
        for camera in episode.cameras:
            for candidate in (root / safe_id / camera / "camera.json", root / f"{camera}.json"):
                if candidate.is_file():
                    loaded = CameraCalibration.load(candidate)
                    if loaded.extra.get("confident", True) is False:
                        logger.warning("%s: registration marked not confident; not used", candidate)
                    else:
                        found[camera] = loaded
                    break
    cameras.update(found)
    for name, camera in cameras.items():
        if name in episode.cameras and is_guess(camera):
            logger.warning(
                "%s/%s: camera is the generic guess %r, not a calibration: the composited robot will not sit "
                "on the real one. Register it (--calibration auto, or python -m rebot_lerobot.calibrate) or "
                "give the dataset's extrinsics",
                episode.episode_id, name, camera.extra["preset"],
            )  # fmt: skip
    return {
        name: fit_to_frames(c, episode.cameras[name].height, episode.cameras[name].width)
        for name, c in cameras.items()
        if name in episode.cameras
    }


def fit_to_frames(calibration: CameraCalibration, height: int, width: int) -> CameraCalibration:
    """``calibration`` scaled to frames of ``width`` x ``height`` pixels (itself when it already fits)."""
    return (
        calibration if (calibration.width, calibration.height) == (width, height) else calibration.scaled(width, height)
    )
