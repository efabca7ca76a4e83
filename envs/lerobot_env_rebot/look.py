"""What the env looks like: its cameras and the real backgrounds the sim layer is composited on.

SimplerEnv's approach: every pixel that is not robot or task object comes from a real image. The
background is chosen by ``background``:

* ``None`` / ``"auto"``: SimplerEnv's real background and camera for the task when
  ``../shared/data/simplerenv`` is present (``$REBOT_SIMPLERENV_ROOT`` overrides the folder), else a
  textured table rendered by the twin, seen through the same camera (tasks without a SimplerEnv
  background, the DROID-like ones, always get the table);
* ``"simplerenv"``: SimplerEnv's, and an error when it is absent;
* ``"table"``: the textured table (no real pixels);
* a folder: a background of the user's own scene, as this project computes it from a real episode
  (``python -m rebot_lerobot.background`` and ``python -m rebot_lerobot.calibrate``): ``camera.json``
  (OpenCV axes, world = robot base) and ``background.png`` or the first of ``background/*.png``;
  for several cameras one such folder per camera, ``DIR/<camera>/``. Optionally ``reference.png``, a
  real frame with the robot in it, and ``reference_mask.png`` (white = the real robot; else
  ``masks/00000.png`` of the background cache, white = removed): the sim robot's colours are then
  matched to the real robot's as the compositor does it (:func:`rebot_lerobot.synth.composite.appearance_gain`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from lerobot_env_rebot.cameras import setup_cameras
from lerobot_env_rebot.errors import BackgroundError
from lerobot_env_rebot.tasks import TaskSpec
from rebot_lerobot.camera import CameraCalibration, CameraError

BACKGROUND_MODES = ("auto", "simplerenv", "table")


def simplerenv_root() -> Path:
    """``$REBOT_SIMPLERENV_ROOT`` or ``../shared/data/simplerenv`` beside the repository."""
    env = os.environ.get("REBOT_SIMPLERENV_ROOT")
    if env:
        return Path(env).expanduser()
    return Path(__file__).resolve().parents[2].parent / "shared" / "data" / "simplerenv"


@dataclass
class Look:
    """Cameras and backgrounds of an env.

    Attributes:
        cameras: Camera name -> calibration at the observation size.
        backgrounds: Camera name -> ``(H, W, 3)`` uint8 real background at that size; empty for the
            textured table.
        source: Where they came from: ``"simplerenv:<file>"``, ``"table"`` or the folder.
        references: Camera name -> a real frame ``(H, W, 3)`` uint8 and its robot mask ``(H, W)`` bool,
            for appearance matching.
    """

    cameras: dict[str, CameraCalibration]
    backgrounds: dict[str, np.ndarray]
    source: str
    references: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    @property
    def real(self) -> bool:
        """Whether the sim layer is composited over real backgrounds (else the twin's table is seen)."""
        return bool(self.backgrounds)


def _read_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise BackgroundError(f"cannot read background image {path}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _reference(folder: Path, width: int, height: int) -> tuple[np.ndarray, np.ndarray] | None:
    """A real frame with the robot and its robot mask, when the folder has them."""
    frame_file = folder / "reference.png"
    mask_file = next((p for p in (folder / "reference_mask.png", folder / "masks" / "00000.png") if p.is_file()), None)
    if not frame_file.is_file() or mask_file is None:
        return None
    frame = cv2.resize(_read_rgb(frame_file), (width, height), interpolation=cv2.INTER_AREA)
    mask = cv2.imread(str(mask_file), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise BackgroundError(f"cannot read mask image {mask_file}")
    return frame, cv2.resize(mask, (width, height), interpolation=cv2.INTER_NEAREST) > 127


def _user_camera(folder: Path) -> tuple[CameraCalibration, np.ndarray]:
    if not folder.is_dir():
        raise BackgroundError(f"background folder {folder} does not exist (expected camera.json and background.png)")
    camera_file = folder / "camera.json"
    if not camera_file.is_file():
        raise BackgroundError(f"background folder {folder} has no camera.json")
    candidates = [folder / "background.png", *sorted((folder / "background").glob("*.png"))]
    image_file = next((p for p in candidates if p.is_file()), None)
    if image_file is None:
        raise BackgroundError(f"background folder {folder} has no background.png nor background/*.png")
    try:
        camera = CameraCalibration.load(camera_file)
    except CameraError as exc:
        raise BackgroundError(f"background folder {folder}: {exc}") from exc
    image = _read_rgb(image_file)
    if image.shape[:2] != (camera.height, camera.width):
        image = cv2.resize(image, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    return camera, image


def _user_look(folder: Path, names: tuple[str, ...]) -> tuple[dict[str, CameraCalibration], dict[str, np.ndarray]]:
    if len(names) == 1 and not (folder / names[0]).is_dir():
        camera, image = _user_camera(folder)
        return {names[0]: camera}, {names[0]: image}
    cameras, images = {}, {}
    for name in names:
        cameras[name], images[name] = _user_camera(folder / name)
    return cameras, images


def resolve_look(
    task: TaskSpec, cameras: tuple[str, ...], background: str | os.PathLike | None, width: int, height: int
) -> Look:
    """Cameras and backgrounds of ``task`` at ``width`` x ``height`` pixels.

    Args:
        task: The task.
        cameras: Camera names of the robot's interface.
        background: See the module docstring.
        width: Observation width, pixels.
        height: Observation height, pixels.

    Raises:
        BackgroundError: A folder that is missing or lacks its files, or ``"simplerenv"`` without the data.
    """
    mode = "auto" if background is None else str(background)
    root = simplerenv_root()
    params = root / "bridge_camera_params.json"
    params_path = params if params.is_file() else None
    image_path = root / "backgrounds" / task.background if task.background else None
    calibrations: dict[str, CameraCalibration]
    images: dict[str, np.ndarray] = {}
    references: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if mode in ("auto", "simplerenv"):
        if image_path is not None and image_path.is_file():
            calibrations = setup_cameras(task.camera_setup, cameras, params_path)
            images = {cameras[0]: _read_rgb(image_path)}
            source = f"simplerenv:{task.background}"
        elif mode == "simplerenv":
            where = image_path or f"(task {task.name!r} has no SimplerEnv background)"
            raise BackgroundError(f"SimplerEnv background {where} not found (set REBOT_SIMPLERENV_ROOT)")
        else:
            calibrations, source = setup_cameras(task.camera_setup, cameras, None), "table"
    elif mode == "table":
        calibrations, source = setup_cameras(task.camera_setup, cameras, params_path), "table"
    else:
        folder = Path(mode).expanduser()
        calibrations, images = _user_look(folder, cameras)
        source = str(folder)
        for name in cameras:
            reference = _reference(folder if len(cameras) == 1 else folder / name, width, height)
            if reference is not None:
                references[name] = reference
    for name, camera in list(calibrations.items()):
        if (camera.width, camera.height) != (width, height):
            calibrations[name] = camera.scaled(width, height)
            if name in images:
                images[name] = cv2.resize(images[name], (width, height), interpolation=cv2.INTER_AREA)
    return Look(calibrations, images, source, references)
