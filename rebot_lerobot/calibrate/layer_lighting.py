"""The intensities the sim layer is lit with, fitted to how the real robot looks in the video.

The twin is drawn by four lights whose contributions add: the headlight's ambient term, the headlight's
diffuse term (a light at the camera), a key light (the fitted scene light when there is one, else the
twin's default) and an overhead light (directional, straight down: what a room's ceiling and walls give
besides the one lamp that casts the shadow). A render is linear in their intensities, so with the robot
rendered once per light at unit intensity (``B_ambient``, ``B_headlight``, ``B_key``, ``B_overhead``), the
intensities that make it look like the real robot solve a non-negative least-squares problem over the
robot's pixels and channels: ``min || a B_ambient + h B_headlight + k B_key + o B_overhead - real ||^2`` with
``a, h, k, o >= 0``, one grey intensity per light (white lights: the real camera's white balance is the real
camera's). Pixels are the twin robot's, eroded (its rim may show the real background where registration is a
pixel off), in a few frames.

A fitted key casts shadows in the layer (``key_shadow``): the links it cannot reach are lit by the others only,
as the real arm's are. Without them the lab Panda's robot + object region scored 19.3-23.2 dB against the truth
with the true camera and motion; with the key's shadows alone 18.2-18.8 dB (the shaded links went black: the key
was the only light that fit left to reach them); with the shadows and the overhead light 24.6-26.3 dB (ad hoc
``/tmp/s23/light_model2.py``, episodes 0 and 1, both cameras). The twin's default key is not a light the video
showed, so it casts none.

The default lighting (ambient 0.4, headlight 0.5, key 0.5, overhead 0) lit the lab's white Panda too bright (robot +
object region 11-14 dB against the truth); the fitted intensities are kept only when they fit the robot's
pixels better than the default.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from itertools import combinations

import cv2
import mujoco
import numpy as np

from rebot_lerobot.twin.scene import TWIN_LIGHTING, Scene


@dataclass(frozen=True)
class LayerLighting:
    """RGB intensities of the twin's lights for composited layers.

    Attributes:
        ambient: Headlight ambient, ``(r, g, b)``.
        headlight: Headlight diffuse.
        key: Key light diffuse.
        key_position_m: Where the key light is (world, metres); None: the twin's default place.
        key_target_m: What it is aimed at.
        rms_default: RMS error (0..255) of the default lighting over the fitted pixels.
        rms_fitted: RMS error of these intensities there.
        pixels: Robot pixels fitted (all cameras and frames).
        overhead: Overhead light diffuse.
        key_shadow: Whether the key casts shadows in the layer (it does where it is the fitted scene light).
    """

    ambient: tuple[float, float, float]
    headlight: tuple[float, float, float]
    key: tuple[float, float, float]
    key_position_m: tuple[float, float, float] | None
    key_target_m: tuple[float, float, float] | None
    rms_default: float
    rms_fitted: float
    pixels: int
    overhead: tuple[float, float, float] = (0.0, 0.0, 0.0)
    key_shadow: bool = False

    def apply(self, scene: Scene) -> None:
        """Light ``scene`` with these intensities (and move its key light, when fitted with one)."""
        scene.set_lighting(np.array(self.ambient), np.array(self.headlight), np.array(self.key),
                           None if self.key_position_m is None else np.array(self.key_position_m),
                           None if self.key_target_m is None else np.array(self.key_target_m),
                           np.array(self.overhead), self.key_shadow)  # fmt: skip

    def to_json(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> LayerLighting:
        def triple(value: object) -> tuple[float, float, float] | None:
            return None if value is None else tuple(float(x) for x in value)  # type: ignore[union-attr,return-value]

        return cls(triple(data["ambient"]), triple(data["headlight"]), triple(data["key"]),  # type: ignore[arg-type]
                   triple(data.get("key_position_m")), triple(data.get("key_target_m")),
                   float(data["rms_default"]), float(data["rms_fitted"]), int(data["pixels"]),
                   triple(data.get("overhead")) or (0.0, 0.0, 0.0), bool(data.get("key_shadow", False)))  # fmt: skip


def nonnegative_least_squares(basis: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``x >= 0`` minimising ``|| basis @ x - target ||`` for a few unknowns (every active set tried).

    Args:
        basis: ``(n, k)`` columns, ``k`` small (here 4).
        target: ``(n,)``.
    """
    k = basis.shape[1]
    best, best_cost = np.zeros(k), float(target @ target)
    for size in range(1, k + 1):
        for columns in combinations(range(k), size):
            solution, *_ = np.linalg.lstsq(basis[:, columns], target, rcond=None)
            if (solution < 0).any():
                continue
            x = np.zeros(k)
            x[list(columns)] = solution
            residual = basis @ x - target
            cost = float(residual @ residual)
            if cost < best_cost:
                best, best_cost = x, cost
    return best


def fit_layer_lighting(
    scene: Scene,
    states: Sequence[mujoco.MjData],
    frames: dict[str, np.ndarray],
    key_position_m: np.ndarray | None = None,
    key_target_m: np.ndarray | None = None,
    erode_px: int = 2,
) -> LayerLighting | None:
    """Intensities that make the twin robot look like the real one in ``frames``.

    Args:
        scene: The twin, robot only, with the cameras of ``frames`` registered to the video.
        states: The twin's states (``copy.copy(scene.data)``) at the frames.
        frames: Camera -> ``(n, H, W, 3)`` uint8 real frames at those states.
        key_position_m: The scene's fitted light (world, metres), or None for the twin's default key. A fitted
            light casts shadows in the layer; the default key does not.
        key_target_m: What it is aimed at.
        erode_px: Erosion of the twin robot's mask, pixels.

    Returns:
        The lighting, or None when there are too few robot pixels or it fits no better than the default.
    """
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * erode_px + 1, 2 * erode_px + 1))
    model, key_id = scene.model, scene.model.light("key").id
    own = (model.vis.headlight.ambient.copy(), model.vis.headlight.diffuse.copy(), model.light_diffuse[key_id].copy())
    own_position, own_direction = model.light_pos[key_id].copy(), model.light_dir[key_id].copy()
    own_overhead = model.light_diffuse[model.light("overhead").id].copy()
    own_shadow = bool(model.light_castshadow[key_id])
    key_shadow = key_position_m is not None
    off, on = np.zeros(3), np.ones(3)
    # The unit lights with the key where the fit puts it; "default" is what the twin draws unfitted (its own
    # intensities, its key where it was built, no overhead light, no shadows), the figure a fit must beat.
    bases = {"ambient": ((on, off, off, off), key_position_m), "headlight": ((off, on, off, off), key_position_m),
             "key": ((off, off, on, off), key_position_m), "overhead": ((off, off, off, on), key_position_m),
             "default": ((*TWIN_LIGHTING, off), None)}  # fmt: skip
    columns: dict[str, list[np.ndarray]] = {name: [] for name in bases}
    real_pixels: list[np.ndarray] = []
    try:
        for name, ((ambient, headlight, key, overhead), position) in bases.items():
            lights = (np.asarray(ambient), np.asarray(headlight), np.asarray(key))
            if position is None:
                scene.set_lighting(*lights, own_position, own_position + own_direction, np.asarray(overhead))
            else:  # the key's shadows change only the key's own term (the other renders are the same, pixel for pixel)
                scene.set_lighting(*lights, position, key_target_m, np.asarray(overhead), key_shadow and name == "key")
            for state in states:  # a saved state holds the key light where it was when saved
                state.light_xpos[key_id] = model.light_pos[key_id]
                state.light_xdir[key_id] = model.light_dir[key_id]
            for camera, shown in frames.items():
                for state, real in zip(states, shown, strict=True):
                    rgb, mask = scene.render_layer(camera, data=state)
                    keep = cv2.erode(mask.astype(np.uint8), kernel).astype(bool) & (real.max(axis=-1) < 250)
                    columns[name].append(rgb[keep].astype(np.float64))
                    if name == "ambient":
                        real_pixels.append(real[keep].astype(np.float64))
    finally:
        scene.set_lighting(*own, own_position, own_position + own_direction, own_overhead, own_shadow)
    target = np.concatenate(real_pixels) if real_pixels else np.zeros((0, 3))
    if len(target) < 200:
        return None
    stacked = {name: np.concatenate(parts) for name, parts in columns.items()}
    # One grey intensity per light, over the three channels together: a per-channel fit on a dark robot turns
    # its material's tint into a colour cast on everything else (lab WidowX: ambient (0.28, 0.15, 0.15)).
    basis = np.stack([stacked[n].ravel() for n in ("ambient", "headlight", "key", "overhead")], axis=1)
    weights = nonnegative_least_squares(basis, target.ravel())
    fitted = (basis @ weights).reshape(target.shape)
    rms_default = float(np.sqrt(np.mean((stacked["default"] - target) ** 2)))
    rms_fitted = float(np.sqrt(np.mean((np.clip(fitted, 0, 255) - target) ** 2)))
    if rms_fitted >= rms_default:
        return None

    def triple(values: np.ndarray | None) -> tuple[float, float, float] | None:
        return None if values is None else tuple(round(float(v), 4) for v in values)  # type: ignore[return-value]

    ambient, headlight, key, overhead = (triple(np.full(3, w)) for w in weights)
    return LayerLighting(
        ambient=ambient, headlight=headlight, key=key,  # type: ignore[arg-type]
        key_position_m=triple(key_position_m), key_target_m=triple(key_target_m),
        rms_default=round(rms_default, 3), rms_fitted=round(rms_fitted, 3), pixels=len(target),
        overhead=overhead, key_shadow=bool(key_shadow and weights[2] > 0),  # type: ignore[arg-type]
    )  # fmt: skip
