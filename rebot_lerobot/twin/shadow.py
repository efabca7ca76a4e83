"""The twin's cast shadow: where the robot and objects shade the table from a point light, per camera.

A point ``p`` above the table throws its shadow where the ray from the light through ``p`` meets the table
plane. A pinhole camera at the light sees ``p`` and its shadow on the same pixel, so MuJoCo's segmentation
pass from the light (table drawn, so that nothing below the top casts) is the shadow on the plane in that
camera's image, and a homography (light image -> table plane -> calibrated camera) carries it into the
camera's image. The rendering is MuJoCo's (every mesh, exact); the cost is one small segmentation pass per
frame, drawn into a corner of a camera's renderer (no extra GL context) or, for the light fit's thousands of
passes, by a renderer of its own without multisampling, and one warp.

A light here is a point (position, metres): a ceiling lamp 1-3 m away; far away it is a directional light.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.twin.camera import look_at_camera
from rebot_lerobot.twin.renderer import make_current
from rebot_lerobot.twin.scene import OPENCV_TO_MUJOCO_CAMERA, SavedPose, Scene


def light_position(target_m: np.ndarray, azimuth_deg: float, elevation_deg: float, distance_m: float) -> np.ndarray:
    """``(3,)`` world position of a light ``distance_m`` from ``target_m``, seen from it at ``azimuth_deg``
    (from +x towards +y, degrees) and ``elevation_deg`` above the horizon."""
    azimuth, elevation = np.radians(azimuth_deg), np.radians(elevation_deg)
    offset = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    return np.asarray(target_m, dtype=np.float64) + distance_m * offset


def plane_homography(calibration: CameraCalibration, plane_z_m: float) -> np.ndarray:
    """``(3, 3)`` map from table-plane coordinates ``(x, y, 1)`` (metres, at height ``plane_z_m``) to pixels."""
    P = calibration.K @ np.linalg.inv(calibration.T_world_from_camera)[:3]
    return np.stack([P[:, 0], P[:, 1], plane_z_m * P[:, 2] + P[:, 3]], axis=1)


@dataclass(frozen=True)
class LightView:
    """A pinhole camera at a light, looking at the workspace (square image).

    Attributes:
        camera: The light's camera (OpenCV axes, pixel-index coordinates like every calibration here).
        position_m: The light, metres (the camera's centre).
    """

    camera: CameraCalibration
    position_m: np.ndarray

    @classmethod
    def at(cls, position_m: np.ndarray, target_m: np.ndarray, size_px: int, reach_m: float) -> LightView:
        """The light at ``position_m`` seeing a sphere of ``reach_m`` around ``target_m`` whole."""
        position_m, target_m = np.asarray(position_m, dtype=np.float64), np.asarray(target_m, dtype=np.float64)
        distance = float(np.linalg.norm(position_m - target_m))
        if distance <= reach_m:
            raise ValueError(f"a light {distance:.2f} m from the target is inside the workspace ({reach_m} m)")
        fovy = 2 * np.degrees(np.arcsin(reach_m / distance))
        forward = (target_m - position_m) / distance
        up = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        return cls(look_at_camera(position_m, target_m, size_px, size_px, fovy, up=up), position_m)


class ShadowCaster:
    """Renders the scene's shadow on its table plane as seen by calibrated cameras.

    Args:
        scene: The twin (robot, objects, table).
        table_z_m: Height of the table plane that receives the shadow, metres.
        size_px: Side of the light's square image, pixels.
        reach_m: Radius around the target the light's image covers, metres.
        renderer_size: ``(height, width)`` of the scene's renderer that draws the light's view, in a corner of
            its frame buffer: a camera's size shares that camera's GL context (what a variant does; one
            context is 0.12-0.24 s on a CPU), None a renderer of the light's own size without multisampling
            (a third faster: the fit's case, thousands of light images per episode).
    """

    def __init__(
        self, scene: Scene, table_z_m: float, size_px: int = 160, reach_m: float = 0.8,
        renderer_size: tuple[int, int] | None = None,
    ) -> None:  # fmt: skip
        self._own_renderer = renderer_size is None
        renderer_size = (size_px, size_px) if renderer_size is None else renderer_size
        if not 16 <= size_px <= min(renderer_size):
            raise ValueError(f"light image side {size_px} px must lie in 16..{min(renderer_size)} (the renderer's)")
        self.scene, self.table_z_m, self.size_px, self.reach_m = scene, float(table_z_m), int(size_px), reach_m
        self.renderer_size = renderer_size
        self._valid: dict[tuple[str, int, int], np.ndarray] = {}
        self._option = mujoco.MjvOption()  # the table drawn: what lies under its top casts nothing on it

    def view(self, position_m: np.ndarray, target_m: np.ndarray) -> LightView:
        return LightView.at(position_m, target_m, self.size_px, self.reach_m)

    def light_mask(self, view: LightView, data: mujoco.MjData | SavedPose | None = None) -> np.ndarray:
        """``(S, S)`` bool: robot, object and container pixels in the light's image (the shadow on the plane)."""
        scene = self.scene
        renderer = scene.renderer(*self.renderer_size, multisample=not self._own_renderer)
        # Any camera will do: the scene's GL cameras are set to the light's below.
        renderer.update_scene(scene.drawn_state(data), camera=-1, scene_option=self._option)
        mj_scene = renderer.scene
        pose = view.camera.T_world_from_camera
        rotation = pose[:3, :3] @ OPENCV_TO_MUJOCO_CAMERA  # MuJoCo's camera: x right, y up, looking down -z
        extent = scene.model.stat.extent
        near, far = scene.model.vis.map.znear * extent, scene.model.vis.map.zfar * extent
        half = 0.5 * self.size_px / view.camera.K[1, 1]  # the image's half side over the focal length
        for gl_camera in mj_scene.camera:  # both eyes of the (mono) scene: mjr_render averages them
            gl_camera.pos[:] = pose[:3, 3]
            gl_camera.forward[:] = -rotation[:, 2]
            gl_camera.up[:] = rotation[:, 1]
            gl_camera.frustum_center = 0.0
            gl_camera.frustum_width = near * half
            gl_camera.frustum_bottom, gl_camera.frustum_top = -near * half, near * half
            gl_camera.frustum_near, gl_camera.frustum_far = near, far
            gl_camera.orthographic = 0
        flags = mj_scene.flags
        saved = (flags[mujoco.mjtRndFlag.mjRND_SEGMENT], flags[mujoco.mjtRndFlag.mjRND_IDCOLOR])
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            make_current(renderer)
            rect = mujoco.MjrRect(0, 0, self.size_px, self.size_px)
            rgb = np.empty((self.size_px, self.size_px, 3), dtype=np.uint8)
            mujoco.mjr_render(rect, mj_scene, renderer._mjr_context)
            mujoco.mjr_readPixels(rgb, None, rect, renderer._mjr_context)
        finally:
            flags[mujoco.mjtRndFlag.mjRND_SEGMENT], flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = saved
        segment = rgb[::-1].astype(np.int32)  # OpenGL's rows run bottom-up
        segment_id = segment[..., 0] + (segment[..., 1] << 8) + (segment[..., 2] << 16)  # scene geom index + 1
        casts = np.zeros(mj_scene.ngeom + 1, dtype=bool)
        labels = scene.geom_labels
        for index in range(mj_scene.ngeom):
            geom = mj_scene.geoms[index]
            if geom.objtype == int(mujoco.mjtObj.mjOBJ_GEOM) and labels[geom.objid] > 0:
                casts[geom.segid + 1] = True
        return casts[np.clip(segment_id, 0, mj_scene.ngeom)]

    def cast(
        self,
        view: LightView,
        camera: str,
        data: mujoco.MjData | None = None,
        mask: np.ndarray | None = None,
        width: int | None = None,
    ) -> np.ndarray:
        """``(H, W)`` float32 shadow coverage in [0, 1] of the table plane in ``camera``'s image.

        Args:
            view: The light.
            camera: A camera of the scene.
            data: A saved state (default the current one).
            mask: The light's mask, when already rendered (:meth:`light_mask`).
            width: Give the coverage at this image width (the camera's image scaled; default its own).
        """
        if mask is None:
            mask = self.light_mask(view, data)
        calibration = self.scene.config.cameras[camera]
        scale = 1.0 if width is None else width / calibration.width
        size = (round(calibration.width * scale), round(calibration.height * scale))
        homography = self._homography(view, camera, scale)
        coverage = cv2.warpPerspective(mask.astype(np.float32), homography, size, flags=cv2.INTER_LINEAR)
        return coverage * self._plane_ahead(camera, size)

    def cast_box(
        self, view: LightView, camera: str, data: mujoco.MjData | None = None, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, tuple[int, int]]:
        """The shadow coverage of :meth:`cast` over the box it lies in only: ``((h, w) float32, (x0, y0))``.

        The light's mask (``mask``, when already rendered by :meth:`light_mask`) is warped into the box its
        corners map to (what the compositor needs per frame; the whole image would cost a full-frame warp).
        An empty shadow gives a ``(0, 0)`` array.
        """
        if mask is None:
            mask = self.light_mask(view, data)
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        if not len(rows):
            return np.zeros((0, 0), dtype=np.float32), (0, 0)
        calibration = self.scene.config.cameras[camera]
        homography = self._homography(view, camera)
        corners = np.array([[cols[0] - 1, rows[0] - 1], [cols[-1] + 1, rows[0] - 1],
                            [cols[-1] + 1, rows[-1] + 1], [cols[0] - 1, rows[-1] + 1]], dtype=np.float64)  # fmt: skip
        mapped = np.c_[corners, np.ones(4)] @ homography.T
        if (mapped[:, 2] <= 0).any():  # the box crosses the camera's horizon: warp the whole image
            return self.cast(view, camera, mask=mask), (0, 0)
        uv = mapped[:, :2] / mapped[:, 2:]
        x0, y0 = (max(0, int(np.floor(v)) - 1) for v in uv.min(axis=0))
        x1 = min(calibration.width, int(np.ceil(uv[:, 0].max())) + 2)
        y1 = min(calibration.height, int(np.ceil(uv[:, 1].max())) + 2)
        if x1 <= x0 or y1 <= y0:
            return np.zeros((0, 0), dtype=np.float32), (0, 0)
        shift = np.array([[1.0, 0, -x0], [0, 1.0, -y0], [0, 0, 1]])
        coverage = cv2.warpPerspective(mask.astype(np.float32), shift @ homography, (x1 - x0, y1 - y0),
                                       flags=cv2.INTER_LINEAR)  # fmt: skip
        return coverage * self._plane_ahead(camera)[y0:y1, x0:x1], (x0, y0)

    def _homography(self, view: LightView, camera: str, scale: float = 1.0) -> np.ndarray:
        """``(3, 3)`` light-image pixels -> ``camera`` pixels (its image scaled by ``scale``) via the table."""
        calibration = self.scene.config.cameras[camera]
        # Pixel-index coordinates: a pixel's centre is an integer, so scaling keeps the corner -0.5 fixed.
        to_size = np.array([[scale, 0, 0.5 * scale - 0.5], [0, scale, 0.5 * scale - 0.5], [0, 0, 1]])
        return (
            to_size
            @ plane_homography(calibration, self.table_z_m)
            @ np.linalg.inv(plane_homography(view.camera, self.table_z_m))
        )

    def _plane_ahead(self, camera: str, size: tuple[int, int] | None = None) -> np.ndarray:
        """``(H, W)`` float32: 1 where the pixel's ray meets the table plane in front of the camera (a pixel
        above the horizon would otherwise take the warp of a plane point behind it); at ``size`` ``(w, h)``
        when given (the fit's working size), once per camera and size."""
        calibration = self.scene.config.cameras[camera]
        size = (calibration.width, calibration.height) if size is None else size
        key = (camera, *size)
        if key not in self._valid:
            if size == (calibration.width, calibration.height):
                origin, rays = self.scene._world_rays(camera)
                with np.errstate(divide="ignore", invalid="ignore"):
                    along = (self.table_z_m - origin[2]) / rays[..., 2]
                self._valid[key] = (along > 0).astype(np.float32).reshape(calibration.height, calibration.width)
            else:
                self._valid[key] = cv2.resize(self._plane_ahead(camera), size, interpolation=cv2.INTER_NEAREST)
        return self._valid[key]
