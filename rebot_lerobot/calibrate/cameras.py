"""The cameras an episode is composited with: its own calibration, a registration, a file, or a preset.

:func:`resolve_cameras` is the calibrate stage's answer for one episode; :func:`registration_inits`
says which of its cameras ``calibration="auto"`` registers and from where each fit starts.

Every camera it returns is marked in ``calibration.extra``: ``verified`` (bool), ``camera_source``
(``"dataset"``, ``"file"``, ``"registration"``, ``"scene"`` or ``"preset"``) and ``verification`` (how it
was verified, or why not). A camera is verified when it is the dataset's own calibration, a user's
``camera.json``, a confident registration (of this episode, or of its scene and checked on it), or a
preset that passes the same quality check on this episode (:func:`rebot_lerobot.calibrate.evaluate`);
a generic guess (DROID's exterior presets, :func:`~rebot_lerobot.twin.camera.is_guess`) never is. The
pipeline composites only with verified cameras (:func:`unverified_cameras`, :func:`uncalibrated_reason`)
unless the user allows guesses.
"""

from __future__ import annotations

import dataclasses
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

GUESS = "only a generic guess"
"""The ``verification`` of a generic guess (shared by every such camera, so a reason lists them together)."""

UNVERIFIED_ADVICE = (
    "give a camera.json with --calibration DIR, add episodes of the same scene, "
    "or composite anyway with --allow-guess-cameras"
)


CAMERA_FILE_PATTERNS = ("*/*/camera.json", "*.json")
"""Where :func:`camera_file` looks in a camera folder, as glob patterns (for checking a whole folder)."""


def camera_file(root: str | Path, episode_id: str, camera: str) -> Path | None:
    """The ``camera.json`` of an episode's camera in a folder laid out as ``python -m rebot_lerobot.calibrate``
    writes it, ``<root>/<episode id with / as _>/<camera>/camera.json``, else ``<root>/<camera>.json``
    (one camera for every episode), else None."""
    root = Path(root)
    for candidate in (root / episode_id.replace("/", "_") / camera / "camera.json", root / f"{camera}.json"):
        if candidate.is_file():
            return candidate
    return None


def registration_inits(episode: Episode, init_dir: str | Path | None = None) -> dict[str, str | CameraCalibration]:
    """Cameras that ``calibration="auto"`` registers, each with the camera its fit starts from.

    Every camera with a preset or an own calibration, except those the dataset calibrates itself
    (trusted as they are) and wrist cameras (no preset: they move with the gripper). A calibration the
    dataset marks ``refine`` (DROID's extrinsics) is the start of a local fit, with no search. A
    ``camera.json`` in ``init_dir`` for the camera (:func:`camera_file`: a user's rough camera of the rig)
    is the start instead of the preset or search.
    """
    out: dict[str, str | CameraCalibration] = {}
    for camera in default_cameras(episode):
        given = episode.calibration.get(camera)
        if camera not in episode.cameras or (given is not None and not given.extra.get("refine")):
            continue
        path = camera_file(init_dir, episode.episode_id, camera) if init_dir is not None else None
        if path is not None:
            start = CameraCalibration.load(path)
            start.extra["preset"] = str(path)
            out[camera] = start
        else:
            out[camera] = given if given is not None else "preset"
    return out


def resolve_cameras(
    episode: Episode,
    calibration: str | None,
    cache_dir: Path | None = None,
    registration: RegistrationConfig | None = None,
    scene_cameras: Mapping[str, CameraCalibration] | None = None,
    init_dir: str | Path | None = None,
) -> dict[str, CameraCalibration]:
    """Calibrations per camera, scaled to the episode's frame size, each marked verified or not.

    Args:
        episode: The source episode.
        calibration: ``None`` or ``"preset"`` (no registration: the episode's own calibration, else the
            robot's preset, checked on the episode), ``"auto"`` (register every camera the episode does
            not calibrate itself, now, with :mod:`rebot_lerobot.calibrate`, cached in ``cache_dir``; a
            calibration the dataset marks ``refine`` (DROID's extrinsics) is the fit's starting point), or
            a folder of ``camera.json`` files from ``python -m rebot_lerobot.calibrate``, laid out as
            ``<dir>/<episode id with / as _>/<camera>/camera.json`` or ``<dir>/<camera>.json``.
        cache_dir: Registration cache (registrations, and the checks of presets).
        registration: Registration parameters, also the check's (default: :class:`RegistrationConfig`'s).
        scene_cameras: For ``"auto"``: cameras fitted jointly to episodes of this episode's scene
            (:func:`rebot_lerobot.calibrate.scenes.plan_scenes`). Each is checked on this episode
            (:func:`rebot_lerobot.calibrate.evaluate`) and used when confident here; otherwise the episode
            is registered on its own.
        init_dir: For ``"auto"``: a folder of rough ``camera.json`` files registration starts from
            (:func:`registration_inits`).

    A registration that is not confident is never used. Where no verified camera was found, the dataset's
    own camera stays (verified: the dataset's calibration), else the preset, which is verified only if
    :func:`rebot_lerobot.calibrate.evaluate` finds it confident on this episode (a few seconds per
    camera, cached); a generic guess is not checked and never verified. Every camera not verified is
    warned about. Cameras without any calibration (a wrist camera) are left out.
    """
    fallbacks = default_cameras(episode)
    found: dict[str, CameraCalibration] = {}
    tried: dict[str, str] = {}  # per camera: why the registration or file did not give a camera
    if calibration == "auto":
        for camera, init in registration_inits(episode, init_dir).items():
            try:
                shared = (scene_cameras or {}).get(camera)
                if shared is not None:
                    frames = episode.cameras[camera]
                    shared = fit_to_frames(shared, frames.height, frames.width)
                    checked = evaluate(episode, shared, camera, config=registration, cache_dir=cache_dir)
                    if checked.confident:
                        scene = shared.extra.get("scene")
                        checked.calibration.extra["scene"] = scene
                        found[camera] = _marked(checked.calibration, True, "scene",
                                                f"registration of scene {scene}, checked here")  # fmt: skip
                        continue
                    logger.warning("%s/%s: the scene's camera is not confident here (%s); registering the "
                                   "episode alone", episode.episode_id, camera, "; ".join(checked.reasons))  # fmt: skip
                result = register(episode, camera, init, config=registration, cache_dir=cache_dir)
            except CalibrationError as exc:
                # One camera that cannot be registered (the robot never moves in its view) must not end the
                # run: the episode keeps its fallback camera, which must then pass its own check.
                tried[camera] = f"registration failed: {exc}"
                logger.warning("%s/%s: registration failed (%s); falling back to the %s camera",
                               episode.episode_id, camera, exc, _fallback_name(episode, camera))  # fmt: skip
                continue
            if result.confident:
                found[camera] = _marked(result.calibration, True, "registration", "confident registration")
            else:
                tried[camera] = f"registration not confident: {', '.join(result.reasons)}"
                logger.warning("%s/%s: registration not confident (%s); falling back to the %s camera",
                               episode.episode_id, camera, "; ".join(result.reasons),
                               _fallback_name(episode, camera))  # fmt: skip
    elif calibration not in (None, "preset"):
        for camera in episode.cameras:
            candidate = camera_file(str(calibration), episode.episode_id, camera)
            if candidate is None:
                continue
            loaded = CameraCalibration.load(candidate)
            if loaded.extra.get("confident", True) is False:
                tried[camera] = f"{candidate} is marked not confident"
                logger.warning("%s: registration marked not confident; not used", candidate)
            else:
                found[camera] = _marked(loaded, True, "file", f"calibration file {candidate}")
    out: dict[str, CameraCalibration] = {}
    for name, camera in fallbacks.items():
        if name not in episode.cameras:
            continue
        frames = episode.cameras[name]
        if name in found:
            out[name] = fit_to_frames(found[name], frames.height, frames.width)
        elif name in episode.calibration:
            own = fit_to_frames(camera, frames.height, frames.width)
            out[name] = _marked(own, True, "dataset", "the dataset's calibration")
        else:
            preset = fit_to_frames(camera, frames.height, frames.width)
            out[name] = _checked_preset(episode, name, preset, tried.get(name), cache_dir, registration)
    return out


def _fallback_name(episode: Episode, camera: str) -> str:
    return "dataset's" if camera in episode.calibration else "preset"


def _checked_preset(
    episode: Episode,
    name: str,
    preset: CameraCalibration,
    tried: str | None,
    cache_dir: Path | None,
    registration: RegistrationConfig | None,
) -> CameraCalibration:
    """The preset camera ``name``, verified when :func:`evaluate` finds it confident on ``episode``.

    ``tried`` says why no registration or file gave a camera (kept in the reason when the preset fails).
    """
    label = str(preset.extra.get("preset", "preset"))
    where = f"{episode.episode_id}/{name}"
    if is_guess(preset):
        logger.warning(
            "%s: camera is the generic guess %r, not a calibration: the composited robot will not sit on the "
            "real one. Register it (--calibration auto, or python -m rebot_lerobot.calibrate) or give the "
            "dataset's extrinsics", where, label,
        )  # fmt: skip
        return _marked(preset, False, "preset", GUESS)
    try:
        checked = evaluate(episode, preset, name, config=registration, cache_dir=cache_dir)
    except CalibrationError as exc:
        problems = [f"cannot be checked: {exc}"]
        verdict = "could not be checked"
    else:
        if checked.confident:
            figures = (f"silhouette IoU {checked.silhouette_iou:.3f}, "
                       f"gripper reprojection {checked.reprojection_px_median:.1f} px")  # fmt: skip
            logger.info("%s: the %s camera passes its check (%s)", where, label, figures)
            camera = checked.calibration
            camera.extra["preset"] = label
            return _marked(camera, True, "preset", f"preset {label} passed its check ({figures})")
        problems = list(checked.reasons)
        verdict = "failed its check"
    details = "; ".join([f"preset {label}: {', '.join(problems)}", *([tried] if tried else [])])
    verification = f"{verdict} ({details})"
    logger.warning("%s: camera not verified: it %s; its episode is rejected ('uncalibrated camera') unless "
                   "--allow-guess-cameras", where, verification)  # fmt: skip
    return _marked(preset, False, "preset", verification)


def _marked(camera: CameraCalibration, verified: bool, source: str, verification: str) -> CameraCalibration:
    """A copy of ``camera`` whose ``extra`` says whether and how it was verified."""
    extra = {**camera.extra, "verified": verified, "camera_source": source, "verification": verification}
    return dataclasses.replace(camera, extra=extra)


def is_verified(camera: CameraCalibration) -> bool:
    """Whether :func:`resolve_cameras` verified ``camera`` (unmarked cameras are not verified)."""
    return camera.extra.get("verified") is True


def unverified_cameras(cameras: Mapping[str, CameraCalibration]) -> dict[str, str]:
    """Camera -> why it is not verified (its ``verification``), for the cameras that are not."""
    return {
        name: str(camera.extra.get("verification") or (GUESS if is_guess(camera) else "not verified"))
        for name, camera in cameras.items()
        if not is_verified(camera)
    }


def uncalibrated_reason(unverified: Mapping[str, str]) -> str:
    """The rejection reason of an episode with unverified cameras (``camera -> why``).

    ``"uncalibrated camera: image_0 failed its check (preset simplerenv_bridge: silhouette IoU 0.150 < 0.75;
    registration not confident: ...) - give a camera.json ..."``; cameras with the same ``why`` are listed
    together. The run's summary groups reasons by the text before the first ``" ("``.
    """
    groups: dict[str, list[str]] = {}
    for name, why in unverified.items():
        groups.setdefault(why, []).append(name)
    listed = "; ".join(f"{', '.join(names)} {why}" for why, names in groups.items())
    if set(groups) == {GUESS}:
        return f"uncalibrated camera: {listed} (register it: --calibration auto or DIR; or --allow-guess-cameras)"
    return f"uncalibrated camera: {listed} - {UNVERIFIED_ADVICE}"


def fit_to_frames(calibration: CameraCalibration, height: int, width: int) -> CameraCalibration:
    """``calibration`` scaled to frames of ``width`` x ``height`` pixels (itself when it already fits)."""
    return (
        calibration if (calibration.width, calibration.height) == (width, height) else calibration.scaled(width, height)
    )
