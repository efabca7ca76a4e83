"""Scene assembly and rendering: the MuJoCo camera matches the pinhole model, masks are right."""

from __future__ import annotations

import cv2
import mujoco
import numpy as np
import pytest

from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.synth.composite import composite_frame
from rebot_lerobot.twin.camera import camera_preset, look_at_camera
from rebot_lerobot.twin.primitives import parse_primitive
from rebot_lerobot.twin.scene import PlacedObject, Scene, SceneConfig
from tests.helpers import psnr

pytestmark = pytest.mark.robot_models


def test_rendered_object_lands_where_the_pinhole_model_projects_it() -> None:
    # off-centre principal point and fx != fy, the cases a naive fovy camera gets wrong
    camera = look_at_camera(np.array([0.3, -0.5, 0.5]), np.array([0.3, 0.0, 0.0]), 320, 240, 50.0)
    camera = CameraCalibration(
        320,
        240,
        camera.K @ np.diag([1.05, 1.0, 1.0]) + np.array([[0, 0, 12.0], [0, 0, -9.0], [0, 0, 0]]),
        camera.T_world_from_camera,
    )
    cube = parse_primitive("cube:0.02")
    positions = [np.array([0.25, -0.05, 0.0]), np.array([0.35, 0.08, 0.0])]
    for position in positions:
        scene = Scene(
            SceneConfig("widowx_250s", {"cam": camera}, table_height_m=0.0, objects=[PlacedObject(cube, position)])
        )
        layer = scene.render("cam")
        ys, xs = np.nonzero(layer["object_mask"])
        centre = position + np.array([0, 0, 0.01])
        expected = camera.project(centre[None])[0]
        assert np.hypot(xs.mean() - expected[0], ys.mean() - expected[1]) < 1.0
        scene.close()


def test_a_smaller_render_sees_what_the_camera_sees_shrunk() -> None:
    # The fits that read masks at a working size draw them there: the view must be the camera's, scaled, even
    # with an off-centre principal point and fx != fy (MuJoCo's intrinsics are in sensor units, not pixels).
    camera = look_at_camera(np.array([0.3, -0.5, 0.5]), np.array([0.3, 0.0, 0.0]), 320, 240, 50.0)
    camera = CameraCalibration(
        320, 240, camera.K @ np.diag([1.05, 1.0, 1.0]) + np.array([[0, 0, 24.0], [0, 0, -18.0], [0, 0, 0]]),
        camera.T_world_from_camera,
    )  # fmt: skip
    cube = PlacedObject(parse_primitive("cube:0.03"), np.array([0.22, -0.06, 0.0]))
    scene = Scene(SceneConfig("widowx_250s", {"cam": camera}, table_height_m=0.0, objects=[cube]))
    full = scene.render("cam", rgb=False)
    small = scene.render("cam", rgb=False, size=(60, 80))
    assert small["robot_mask"].shape == (60, 80)
    for name in ("robot_mask", "object_mask"):
        shrunk = cv2.resize(full[name].astype(np.float32), (80, 60), interpolation=cv2.INTER_AREA) > 0.5
        assert shrunk.sum() > 8
        assert (shrunk & small[name]).sum() / (shrunk | small[name]).sum() > 0.85
        centre = [np.argwhere(m).mean(axis=0) for m in (shrunk, small[name])]
        assert np.hypot(*(centre[0] - centre[1])) < 0.3  # pixels at 80x60: a principal point ignored moves it 6
    assert len(scene._renderers) == 2  # one per size
    scene.close()


def test_masks_and_hidden_table_and_depth() -> None:
    camera = camera_preset("simplerenv_bridge").scaled(160, 120)
    scene = Scene(
        SceneConfig(
            "widowx_250s",
            {"image_0": camera},
            table_height_m=0.0,
            objects=[PlacedObject(parse_primitive("cube:0.04"), np.array([0.3, 0.0, 0.0]))],
        )
    )
    full = scene.render("image_0", depth=True)
    bare = scene.render("image_0", hide_table=True)
    assert full["robot_mask"].sum() > 50 and full["object_mask"].sum() > 10
    assert not (full["robot_mask"] & full["object_mask"]).any()
    background = ~(full["robot_mask"] | full["object_mask"])
    assert np.abs(full["rgb"][background].astype(int) - bare["rgb"][background].astype(int)).mean() > 5
    assert np.isfinite(full["depth"]).all() and 0.1 < np.median(full["depth"]) < 2.0
    colour_only = scene.render("image_0", masks=False)
    assert set(colour_only) == {"rgb"} and np.array_equal(colour_only["rgb"], full["rgb"])
    # Masks alone come from a renderer without multisampling: the same masks as the multisampled one's
    masks_only = scene.render("image_0", rgb=False)
    assert set(masks_only) == {"robot_mask", "object_mask", "container_mask"}
    for key in masks_only:
        assert np.array_equal(masks_only[key], full[key]), key
    assert set(scene._renderers) == {(120, 160), (120, 160, 0)}
    scene.close()


def test_renderers_are_reused() -> None:
    camera = camera_preset("simplerenv_bridge").scaled(160, 120)
    scene = Scene(SceneConfig("widowx_250s", {"image_0": camera}))
    scene.render("image_0")
    first = dict(scene._renderers)
    for _ in range(3):
        scene.render("image_0")
    assert scene._renderers == first
    scene.close()


def test_one_pass_layer_matches_the_segmentation_pass() -> None:
    # The table top 8 cm above the robot's base: the table hides the base and the cube's bottom, which
    # sits 5 mm into it, so the mask must apply the table's occlusion without rendering the table.
    camera = camera_preset("simplerenv_bridge").scaled(320, 240)
    cube = PlacedObject(parse_primitive("cube:0.04"), np.array([0.3, 0.05, 0.075]))
    scene = Scene(SceneConfig("widowx_250s", {"image_0": camera}, table_height_m=0.08, objects=[cube]))
    scene.data.qpos[scene.arm_qpos_adr] = [0.3, 0.4, 0.2, 0.0, 0.6, 0.0][: len(scene.arm_qpos_adr)]
    mujoco.mj_forward(scene.model, scene.data)
    two_pass = scene.render("image_0", hide_table=True)
    rgb, mask = scene.render_layer("image_0")
    segmented = two_pass["robot_mask"] | two_pass["object_mask"] | two_pass["container_mask"]
    np.testing.assert_array_equal(rgb, two_pass["rgb"])
    assert segmented.sum() > 500
    kernel = np.ones((3, 3), np.uint8)
    near = cv2.dilate(segmented.astype(np.uint8), kernel).astype(bool)
    assert not (mask & ~near).any(), "kept pixels more than a rim away from the segmentation pass's"
    near_mask = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)
    assert not (segmented & ~near_mask).any()
    assert (mask != segmented).sum() < 0.05 * segmented.sum()
    drawn_not_kept = (rgb.any(axis=2) & ~mask & ~near).sum()
    assert drawn_not_kept > 100, "the table should hide part of the base here"

    background = np.random.default_rng(0).integers(0, 256, rgb.shape, dtype=np.uint8)
    assert psnr(composite_frame(background, rgb, mask), composite_frame(background, rgb, segmented)) > 35.0
    scene.close()


def test_a_saved_pose_draws_its_frame_after_the_physics_has_moved_on() -> None:
    camera = camera_preset("simplerenv_bridge").scaled(320, 240)
    cube = PlacedObject(parse_primitive("cube:0.04"), np.array([0.3, 0.05, 0.02]))
    scene = Scene(SceneConfig("widowx_250s", {"image_0": camera}, objects=[cube]))
    scene.data.qpos[scene.arm_qpos_adr] = [0.3, 0.4, 0.2, 0.0, 0.6, 0.0][: len(scene.arm_qpos_adr)]
    mujoco.mj_forward(scene.model, scene.data)
    pose = scene.save_pose()
    then = scene.render("image_0", hide_table=True)
    layer_then = scene.render_layer("image_0")
    scene.set_arm_target(np.zeros(len(scene.arm_qpos_adr)))
    scene.step(1.0)  # the arm swings back and the cube settles: the saved pose must not follow
    now = scene.render("image_0", hide_table=True)
    assert (now["robot_mask"] != then["robot_mask"]).sum() > 500
    drawn = scene.render("image_0", hide_table=True, data=pose)
    for key in ("rgb", "robot_mask", "object_mask"):
        np.testing.assert_array_equal(drawn[key], then[key], err_msg=key)
    for a, b in zip(scene.render_layer("image_0", data=pose), layer_then, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(scene.render("image_0", hide_table=True)["robot_mask"], now["robot_mask"])
    scene.close()


def _pinched_by_both_fingers(scene: Scene) -> bool:
    """The definition, contact by contact: a finger body on each side touches a body of the object's tree."""
    target, touching = scene.object_body_ids["object"], set()
    for contact in scene.data.contact[: scene.data.ncon]:
        bodies = (int(scene.model.geom_bodyid[contact.geom1]), int(scene.model.geom_bodyid[contact.geom2]))
        for body, other in ((bodies[0], bodies[1]), (bodies[1], bodies[0])):
            if body in scene.finger_body_ids and int(scene.model.body_rootid[other]) == target:
                touching.add(body)
    return len(touching) >= 2


def test_the_grasp_test_is_the_contact_by_contact_definition() -> None:
    from rebot_lerobot.replay.env import ReplayEnv

    env = ReplayEnv(object="green_cube", obs_mode="state")  # the scripted pick-and-place
    seen: list[tuple[bool, bool]] = []
    env.replay(seed=0, frame_callback=lambda t, o: seen.append(
        (env.scene.object_in_gripper_contact(), _pinched_by_both_fingers(env.scene))))  # fmt: skip
    events = env.plan.events
    env.close()
    assert all(fast == slow for fast, slow in seen)
    grasped = [fast for fast, _ in seen]
    # Held over the carry (the gripper closes over the frame before its signal's grasp), free before and after.
    assert all(grasped[events.t_grasp + 1 : (events.t_grasp + events.t_release) // 2 + 1])
    assert not any(grasped[: events.t_grasp - 2]) and not any(grasped[events.t_release :])
