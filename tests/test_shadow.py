"""The twin's cast shadow: it falls where MuJoCo's own shadow of the same light falls."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rebot_lerobot.twin.camera import camera_preset
from rebot_lerobot.twin.primitives import parse_primitive
from rebot_lerobot.twin.scene import PlacedObject, Scene, SceneConfig
from rebot_lerobot.twin.shadow import LightView, ShadowCaster, light_position, plane_homography

pytestmark = pytest.mark.robot_models


@pytest.fixture
def scene() -> Scene:
    camera = camera_preset("simplerenv_bridge").scaled(320, 240)
    cube = PlacedObject(parse_primitive("cube:0.05"), np.array([0.3, 0.05, 0.0]))
    scene = Scene(SceneConfig("widowx_250s", {"image_0": camera}, table_height_m=0.0, objects=[cube]))
    yield scene
    scene.close()


def mujoco_shadow(scene: Scene, light_m: np.ndarray, target_m: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: table pixels MuJoCo's own shadow map darkens, for a spot light at ``light_m``."""
    spec = scene.spec.copy()
    direction = (target_m - light_m) / np.linalg.norm(target_m - light_m)
    spec.worldbody.add_light(name="test_key", pos=list(light_m), dir=list(direction), diffuse=[0.8] * 3,
                             castshadow=True, cutoff=80)  # fmt: skip
    spec.visual.quality.shadowsize = 4096
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:] = scene.data.qpos
    mujoco.mj_forward(model, data)
    camera = scene.config.cameras["image_0"]
    with mujoco.Renderer(model, camera.height, camera.width) as renderer:
        images = []
        for shadows in (True, False):
            renderer.update_scene(data, camera="cam/image_0")
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
            images.append(renderer.render().astype(np.float64).mean(axis=-1))
    return images[0] / np.maximum(images[1], 1.0) < 0.85


@pytest.mark.parametrize("azimuth_deg, elevation_deg", [(-100.0, 60.0), (20.0, 45.0)])
def test_cast_shadow_falls_where_mujoco_draws_it(scene: Scene, azimuth_deg: float, elevation_deg: float) -> None:
    target = np.array([0.3, 0.0, 0.0])
    light = light_position(target, azimuth_deg, elevation_deg, 1.6)
    caster = ShadowCaster(scene, table_z_m=0.0, size_px=160, reach_m=0.8)
    coverage = caster.cast(caster.view(light, target), "image_0")
    layers = scene.render("image_0")
    table = ~(layers["robot_mask"] | layers["object_mask"])
    truth, found = mujoco_shadow(scene, light, target) & table, (coverage > 0.5) & table
    assert truth.sum() > 300
    assert (truth & found).sum() / (truth | found).sum() > 0.75
    # the shadow moved with the light: the other light's shadow is elsewhere
    other = light_position(target, azimuth_deg + 120.0, elevation_deg, 1.6)
    elsewhere = (caster.cast(caster.view(other, target), "image_0") > 0.5) & table
    assert (truth & elsewhere).sum() / (truth | elsewhere).sum() < 0.4


def test_cast_box_is_the_cast_image_cropped(scene: Scene) -> None:
    target = np.array([0.3, 0.0, 0.0])
    caster = ShadowCaster(scene, table_z_m=0.0, size_px=160, reach_m=0.8)
    view = caster.view(light_position(target, 200.0, 55.0, 1.5), target)
    whole = caster.cast(view, "image_0")
    box, (x0, y0) = caster.cast_box(view, "image_0")
    h, w = box.shape
    assert 0 < h * w < whole.size
    np.testing.assert_allclose(box, whole[y0 : y0 + h, x0 : x0 + w], atol=1e-5)
    outside = whole.copy()
    outside[y0 : y0 + h, x0 : x0 + w] = 0
    assert outside.max() < 1e-6


def test_plane_homography_projects_like_the_camera() -> None:
    camera = camera_preset("simplerenv_bridge")
    points = np.array([[0.2, -0.1, 0.03], [0.4, 0.15, 0.03], [0.3, 0.0, 0.03]])
    mapped = np.c_[points[:, :2], np.ones(3)] @ plane_homography(camera, 0.03).T
    np.testing.assert_allclose(mapped[:, :2] / mapped[:, 2:], camera.project(points), atol=1e-9)


def test_light_view_sees_the_workspace_and_refuses_a_light_inside_it() -> None:
    target = np.array([0.3, 0.0, 0.0])
    view = LightView.at(light_position(target, 90.0, 89.5, 2.0), target, 128, 0.8)  # straight down works too
    uv = view.camera.project(target + np.array([[0.0, 0, 0], [0.75, 0, 0], [0, -0.75, 0]]))
    assert np.all((uv >= 0) & (uv <= 127))
    with pytest.raises(ValueError, match="inside the workspace"):
        LightView.at(light_position(target, 0.0, 45.0, 0.5), target, 128, 0.8)
