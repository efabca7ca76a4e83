"""Lab-looking "real" episodes rendered by MuJoCo, with their ground truth: closed-loop fidelity tests.

On real data nobody knows what a synthetic episode should have looked like. Here the "real" video is
rendered, so the exact answer exists: the same scene and robot motion with the new object in place of
the original (:func:`render_lab_episode` with the new object) and the robot-free, object-free scene
(:attr:`LabRender.background`).

A scene (:func:`lab_layout`) is a wood-textured table in a room with painted walls and a floor,
distractor objects, a shadow-casting key light and a fill light, the robot (WidowX 250 with one
640x480 camera, or Panda + Robotiq 2F-85 with two 320x192 cameras) and its cameras. The cameras are
the truth the pipeline is NOT told: for the WidowX, SimplerEnv's Bridge camera moved by a few cm,
turned by a few degrees and with its focal length a few percent off (the pipeline starts from that
preset, as for Bridge data); for the Panda, DROID-like cameras at ZED 2 intrinsics, and an initial
``camera.json`` per camera a few cm and degrees off (:attr:`LabLayout.initial_cameras`). Episodes
(:func:`lab_episode`) are scripted pick-and-places of an original object whose positions vary with
``(seed, scene, episode)``; :func:`write_lab_dataset` writes them as a LeRobot v3 dataset without any
camera calibration (each episode records its ``scene_id``, as Bridge records its sessions).

The physics of a render is :class:`~rebot_lerobot.replay.env.ReplayEnv` itself (the pipeline's replay,
at the true table height and cameras); each frame's state is copied into the lab model, which holds
the same robot and object plus the decor, and drawn with shadows on.

    python -m rebot_lerobot.labscene --robot widowx --out /tmp/lab_widowx --scenes 2 --episodes 2 --seed 0
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import mujoco
import numpy as np

from rebot_lerobot.camera import CameraCalibration, perturbed_camera, zed2_intrinsics
from rebot_lerobot.episode import Episode, Provenance
from rebot_lerobot.frames import ArrayFrames
from rebot_lerobot.replay.env import ReplayEnv
from rebot_lerobot.replay.scripted import scripted_pick_place
from rebot_lerobot.replay.scripted_panda import PANDA, PANDA_CAMERAS, PANDA_SIZE, scripted_panda_pick_place
from rebot_lerobot.sinks.lerobot import LeRobotSink, VideoSettings
from rebot_lerobot.twin.camera import camera_preset, look_at_camera
from rebot_lerobot.twin.objects import resolve_object
from rebot_lerobot.twin.renderer import make_renderer
from rebot_lerobot.twin.scene import OBJECT_BODY, PlacedObject, Scene, SceneConfig

WIDOWX = "widowx_250s"
ROBOTS = {"widowx": WIDOWX, "panda": PANDA}
"""Command-line names of the two robot types."""
ORIGINAL_OBJECTS = {WIDOWX: "red_cube", PANDA: "cube:0.05:red"}
"""The object each robot's "real" episodes carry."""
HIDDEN_GROUP = 5
"""Geom group the robot and object are moved to for the background render (not drawn by default)."""
LAB_BODY = "lab"


@dataclass(frozen=True)
class Distractor:
    """A static object of the decor: an object spec (library name or primitive), position (m), yaw (rad)."""

    spec: str
    xy_m: tuple[float, float]
    yaw_rad: float


@dataclass
class LabLayout:
    """One lab scene: decor, lights and cameras.

    Attributes:
        robot_type: Robot twin key.
        scene: Scene index (with ``seed``, what the layout is drawn from).
        seed: Base seed.
        cameras: Camera name -> the true calibration (never written to the dataset).
        initial_cameras: Camera name -> what the pipeline may be told: the WidowX's is the robot's preset
            (SimplerEnv's camera, the pipeline's own default), the Panda's a ``camera.json`` a few cm off.
        table_rgb: Base colour of the table's wood, RGB in [0, 1].
        wall_rgb: Paint colour of the walls.
        distractors: Static objects on the table.
        key_light_m: Position of the shadow-casting key light, metres.
        key_light_diffuse: Its diffuse intensity.
        pick_box_m: ``(x0, y0, x1, y1)`` where the original object is picked.
        place_box_m: ``(x0, y0, x1, y1)`` where it is released.
    """

    robot_type: str
    scene: int
    seed: int
    cameras: dict[str, CameraCalibration]
    initial_cameras: dict[str, CameraCalibration]
    table_rgb: tuple[float, float, float]
    wall_rgb: tuple[float, float, float]
    distractors: list[Distractor] = field(default_factory=list)
    key_light_m: tuple[float, float, float] = (0.3, -0.6, 1.5)
    key_light_diffuse: float = 0.6
    pick_box_m: tuple[float, float, float, float] = (0.28, -0.04, 0.34, 0.06)
    place_box_m: tuple[float, float, float, float] = (0.24, -0.14, 0.30, -0.08)

    @property
    def scene_id(self) -> str:
        return f"rebot_lab/{self.robot_type}/seed_{self.seed}/scene_{self.scene}"

    def to_json(self) -> dict[str, object]:
        """The layout with its true and initial cameras (``camera.json`` form)."""
        data = dataclasses.asdict(self)
        data["cameras"] = {n: c.to_json() for n, c in self.cameras.items()}
        data["initial_cameras"] = {n: c.to_json() for n, c in self.initial_cameras.items()}
        data["scene_id"] = self.scene_id
        return data


def lab_layout(robot_type: str, scene: int, seed: int = 0) -> LabLayout:
    """The lab scene ``scene`` of ``robot_type``, drawn from ``(seed, scene)``.

    WidowX: SimplerEnv's Bridge camera (640x480) moved 2-3 cm, turned 1.5-2.5 degrees, focal 1-3 % off,
    pick and place where the sample episodes have them. Panda: two DROID-like cameras (ZED 2 intrinsics at
    320x192, about 0.6 m either side of the workspace, positions jittered by up to 5 cm), each with an
    initial camera 2-3 cm and 1.5-2.5 degrees off; pick and place 0.45-0.6 m ahead of the base.
    """
    robot_type = ROBOTS.get(robot_type, robot_type)
    rng = np.random.default_rng([seed, scene, 7])
    woods = [(0.62, 0.47, 0.33), (0.72, 0.58, 0.42), (0.50, 0.36, 0.25), (0.66, 0.60, 0.52)]
    walls = [(0.82, 0.80, 0.74), (0.70, 0.76, 0.80), (0.78, 0.74, 0.70), (0.86, 0.86, 0.86)]
    table = woods[int(rng.integers(len(woods)))]
    wall = walls[int(rng.integers(len(walls)))]
    if robot_type == WIDOWX:
        preset = camera_preset("simplerenv_bridge")
        sign = rng.choice([-1.0, 1.0])
        truth = perturbed_camera(preset, rng.uniform(0.02, 0.03), rng.uniform(1.5, 2.5), rng,
                                 focal_factor=1.0 + sign * rng.uniform(0.01, 0.03))  # fmt: skip
        cameras, initial = {"image_0": truth}, {"image_0": preset}
        pick, place = (0.28, -0.04, 0.34, 0.06), (0.24, -0.14, 0.30, -0.08)
        spots = [(0.46, -0.22), (0.50, 0.10), (0.42, 0.22), (0.56, -0.06), (0.36, -0.30), (0.30, 0.20)]
        specs = ["box:0.06x0.10x0.03:blue", "cylinder:0.03x0.09:yellow", "sphere:0.03:orange",
                 "box:0.05x0.05x0.07:white", "cylinder:0.04x0.02:green", "box:0.12x0.04x0.02:purple"]  # fmt: skip
        light = (float(rng.uniform(0.0, 0.4)), float(rng.uniform(-0.8, -0.4)), float(rng.uniform(1.2, 1.6)))
    else:
        cameras, initial = {}, {}
        K = zed2_intrinsics(*PANDA_SIZE)
        for name, side in zip(PANDA_CAMERAS, (1.0, -1.0), strict=True):
            eye = np.array([0.35, 0.58 * side, 0.55]) + rng.uniform(-0.05, 0.05, size=3)
            target = np.array([0.52, 0.0, 0.12]) + rng.uniform(-0.03, 0.03, size=3)
            look = look_at_camera(eye, target, *PANDA_SIZE, 50.0)
            truth = CameraCalibration(*PANDA_SIZE, K, look.T_world_from_camera)
            cameras[name] = truth
            start = perturbed_camera(truth, rng.uniform(0.02, 0.03), rng.uniform(1.5, 2.5), rng)
            initial[name] = start
        pick, place = (0.48, 0.04, 0.58, 0.12), (0.48, -0.12, 0.58, -0.04)
        spots = [(0.82, 0.20), (0.80, -0.22), (0.70, 0.34), (0.66, -0.36), (0.92, 0.0), (0.40, 0.36)]
        specs = ["box:0.10x0.16x0.05:blue", "cylinder:0.04x0.14:yellow", "sphere:0.04:orange",
                 "box:0.08x0.08x0.10:white", "cylinder:0.06x0.03:green", "box:0.20x0.06x0.03:purple"]  # fmt: skip
        light = (float(rng.uniform(0.2, 0.6)), float(rng.uniform(-0.4, 0.4)), float(rng.uniform(1.4, 1.8)))
    chosen = rng.choice(len(spots), size=4, replace=False)
    distractors = [
        Distractor(specs[int(i)], (spots[int(i)][0] + float(rng.uniform(-0.02, 0.02)),
                                   spots[int(i)][1] + float(rng.uniform(-0.02, 0.02))), float(rng.uniform(0, np.pi)))
        for i in chosen
    ]  # fmt: skip
    return LabLayout(robot_type, scene, seed, cameras, initial, table, wall, distractors, light,
                     float(rng.uniform(0.45, 0.65)), pick, place)  # fmt: skip


def scaled_layout(layout: LabLayout, scale: float) -> LabLayout:
    """``layout`` with every camera (true and initial) at ``scale`` times its resolution."""
    if scale == 1.0:
        return layout

    def size(c: CameraCalibration) -> CameraCalibration:
        return c.scaled(max(8, round(c.width * scale)), max(8, round(c.height * scale)))

    return dataclasses.replace(layout, cameras={n: size(c) for n, c in layout.cameras.items()},
                               initial_cameras={n: size(c) for n, c in layout.initial_cameras.items()})  # fmt: skip


# -- decor ----------------------------------------------------------------------------------------


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """``(size, size)`` float32 noise in about [-1, 1], smooth over ``size / cells`` pixels."""
    coarse = rng.normal(size=(cells, cells)).astype(np.float32)
    return cv2.resize(coarse, (size, size), interpolation=cv2.INTER_CUBIC)


def wood_texture(rgb: Sequence[float], rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """``(size, size, 3)`` uint8 wood-like texture: wavy grain along x, planks, fine noise."""
    y = np.mgrid[0:size, 0:size][0].astype(np.float32) / size
    warp = 0.02 * _smooth_noise(rng, size, 5)
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * (40 * (y + warp)) + 1.5 * _smooth_noise(rng, size, 8))
    planks = (np.floor(y * 4) % 2) * 0.06 + 0.04 * np.sin(np.floor(y * 4) * 2.3)
    shade = 0.82 + 0.14 * grain + planks + 0.03 * rng.normal(size=(size, size)).astype(np.float32)
    shade[(y * 4 % 1) < 0.006] *= 0.6  # the seams between planks
    image = np.clip(shade[..., None] * np.asarray(rgb, dtype=np.float32)[None, None], 0, 1)
    return (image * 255).astype(np.uint8)


def paint_texture(rgb: Sequence[float], rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """``(size, size, 3)`` uint8 painted-wall texture: soft blotches and fine noise."""
    shade = 1.0 + 0.05 * _smooth_noise(rng, size, 5) + 0.015 * rng.normal(size=(size, size)).astype(np.float32)
    image = np.clip(shade[..., None] * np.asarray(rgb, dtype=np.float32)[None, None], 0, 1)
    return (image * 255).astype(np.uint8)


@dataclass
class LabDecor:
    """Everything of a lab scene but robot and object, as an object of the twin's scene.

    :class:`~rebot_lerobot.twin.scene.SceneConfig` places objects by calling their ``add_to``; the decor
    adds, under one fixed body, visual-only geoms (table top, walls, floor, distractors) and its lights,
    and dims the headlight. Nothing in it collides.
    """

    layout: LabLayout

    def add_to(self, spec: mujoco.MjSpec, body_name: str, position: np.ndarray, yaw_rad: float = 0.0,
               free: bool = False) -> mujoco.MjsBody:  # fmt: skip
        """Add the decor to ``spec`` (``position``, ``yaw_rad`` and ``free`` are unused: it is a room)."""
        layout = self.layout
        rng = np.random.default_rng([layout.seed, layout.scene, 11])
        spec.visual.headlight.ambient = [0.22, 0.22, 0.22]
        spec.visual.headlight.diffuse = [0.18, 0.18, 0.18]
        spec.visual.quality.shadowsize = 4096
        key = layout.key_light_m
        world = spec.worldbody
        target = np.array([0.35 if layout.robot_type == WIDOWX else 0.55, 0.0, 0.0])
        direction = target - np.array(key)
        world.add_light(name=f"{body_name}/key", pos=list(key), dir=list(direction / np.linalg.norm(direction)),
                        diffuse=[layout.key_light_diffuse] * 3, specular=[0.2] * 3, castshadow=True,
                        cutoff=60, exponent=2, bulbradius=0.08)  # fmt: skip
        world.add_light(name=f"{body_name}/fill", pos=[-0.4, 0.5, 1.2], dir=[0.4, -0.4, -1], diffuse=[0.2] * 3,
                        castshadow=False)  # fmt: skip
        images = {"wood": wood_texture(layout.table_rgb, rng), "paint": paint_texture(layout.wall_rgb, rng),
                  "floor": paint_texture((0.35, 0.34, 0.33), rng)}  # fmt: skip
        for name, image in images.items():
            texture = spec.add_texture(name=f"{body_name}/{name}", type=mujoco.mjtTexture.mjTEXTURE_2D,
                                       width=image.shape[1], height=image.shape[0], nchannel=3)  # fmt: skip
            texture.data = image.tobytes()
            repeat = [2, 2] if name == "wood" else [3, 3]
            spec.add_material(name=f"{body_name}/{name}", textures=["", f"{body_name}/{name}"], texrepeat=repeat,
                              texuniform=True, specular=0.15 if name == "wood" else 0.05, shininess=0.2)  # fmt: skip
        body = world.add_body(name=body_name)

        def box(name: str, center: Sequence[float], half: Sequence[float], material: str) -> None:
            body.add_geom(name=f"{body_name}/{name}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(center),
                          size=list(half), material=f"{body_name}/{material}", contype=0, conaffinity=0,
                          group=0, density=0)  # fmt: skip

        # Table top at z = 0 (the twin's table height), large enough to fill every view of it.
        box("table", [0.35, 0.0, -0.015], [0.75, 0.85, 0.015], "wood")
        box("floor", [0.35, 0.0, -0.76], [3.0, 3.0, 0.01], "floor")
        box("wall_front", [1.6, 0.0, 0.3], [0.01, 3.0, 1.2], "paint")
        box("wall_back", [-1.2, 0.0, 0.3], [0.01, 3.0, 1.2], "paint")
        box("wall_left", [0.35, 1.5, 0.3], [3.0, 0.01, 1.2], "paint")
        box("wall_right", [0.35, -1.5, 0.3], [3.0, 0.01, 1.2], "paint")
        for i, distractor in enumerate(layout.distractors):
            obj = resolve_object(distractor.spec)
            added = obj.add_to(spec, f"{body_name}/distractor_{i}", np.array([*distractor.xy_m, 0.0]),
                               distractor.yaw_rad, free=False)  # fmt: skip
            for geom in added.find_all(mujoco.mjtObj.mjOBJ_GEOM):
                geom.contype, geom.conaffinity = 0, 0
        return body


# -- episodes -------------------------------------------------------------------------------------


def _uniform_in(rng: np.random.Generator, box: Sequence[float]) -> tuple[float, float]:
    return float(rng.uniform(box[0], box[2])), float(rng.uniform(box[1], box[3]))


def lab_episode(layout: LabLayout, index: int) -> Episode:
    """The scripted motion of episode ``index`` of ``layout``'s scene (no frames yet; grey placeholders)."""
    rng = np.random.default_rng([layout.seed, layout.scene, index, 3])
    pick, place = _uniform_in(rng, layout.pick_box_m), _uniform_in(rng, layout.place_box_m)
    if layout.robot_type == WIDOWX:
        episode = scripted_pick_place(pick_xy_m=pick, place_xy_m=place)
    else:
        episode = scripted_panda_pick_place(pick, place)
    return dataclasses.replace(episode, calibration={})


# -- rendering ------------------------------------------------------------------------------------


@dataclass
class LabRender:
    """One rendered lab episode.

    Attributes:
        frames: Camera -> ``(T, H, W, 3)`` uint8 RGB with shadows.
        robot_masks: Camera -> ``(T, H, W)`` bool.
        object_masks: Camera -> ``(T, H, W)`` bool.
        background: Camera -> ``(H, W, 3)`` uint8: the same scene without robot and object.
        object_in_tcp: ``(T, 4, 4)`` the object's body frame in the grasp-centre (``tcp``) frame.
        t_grasp: Grasp frame (None without one).
        t_release: Release frame.
        accepted: Whether the replay's validation kept the carry.
    """

    frames: dict[str, np.ndarray]
    robot_masks: dict[str, np.ndarray]
    object_masks: dict[str, np.ndarray]
    background: dict[str, np.ndarray]
    object_in_tcp: np.ndarray
    t_grasp: int | None
    t_release: int | None
    accepted: bool


def object_in_tcp(scene: Scene) -> np.ndarray:
    """``(4, 4)`` pose of the object's body frame in the ``tcp`` site's frame (metres)."""
    tcp_R = scene.data.site_xmat[scene.tcp_site_id].reshape(3, 3)
    body = scene.object_body_ids[OBJECT_BODY]
    out = np.eye(4)
    out[:3, :3] = tcp_R.T @ scene.data.xmat[body].reshape(3, 3)
    out[:3, 3] = tcp_R.T @ (scene.data.xpos[body] - scene.tcp_position())
    return out


class _LabRenderer:
    """RGB with shadows (and masks) of the lab model at states copied from a replay."""

    def __init__(self, layout: LabLayout, obj: object) -> None:
        placed = [PlacedObject(obj, np.zeros(3), 0.0, OBJECT_BODY), PlacedObject(LabDecor(layout), np.zeros(3), 0.0,
                                                                                  LAB_BODY)]  # fmt: skip
        self.scene = Scene(SceneConfig(layout.robot_type, layout.cameras, objects=placed, table_height_m=0.0))
        self.option = mujoco.MjvOption()
        self.option.geomgroup[1] = 0  # the twin's physical table: the decor draws its own
        self.renderers = {}
        for name, camera in layout.cameras.items():
            renderer = make_renderer(self.scene.model, camera.height, camera.width)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = True
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
            self.renderers[name] = renderer

    def draw(self, qpos: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Camera -> (rgb, robot mask, object mask) at the replay state ``qpos``."""
        self.scene.data.qpos[:] = qpos
        mujoco.mj_forward(self.scene.model, self.scene.data)
        out = {}
        for name, renderer in self.renderers.items():
            renderer.update_scene(self.scene.data, camera=f"cam/{name}", scene_option=self.option)
            layers = self.scene.render(name, rgb=False)
            out[name] = (renderer.render().copy(), layers["robot_mask"], layers["object_mask"])
        return out

    def background(self) -> dict[str, np.ndarray]:
        """Camera -> the scene with the robot and object not drawn (nor their shadows)."""
        model = self.scene.model
        hidden_bodies = set(self.scene.robot_body_ids) | {self.scene.object_body_ids[OBJECT_BODY]}
        hide = np.array([int(b) in hidden_bodies for b in model.geom_bodyid])
        groups = model.geom_group.copy()
        model.geom_group[hide] = HIDDEN_GROUP
        out = {}
        for name, renderer in self.renderers.items():
            renderer.update_scene(self.scene.data, camera=f"cam/{name}", scene_option=self.option)
            out[name] = renderer.render().copy()
        model.geom_group[:] = groups
        return out

    def close(self) -> None:
        for renderer in self.renderers.values():
            renderer.close()
        self.scene.close()


def render_lab_episode(layout: LabLayout, episode: Episode, obj: object, jitter_seed: int | None = None) -> LabRender:
    """Replay ``episode`` carrying ``obj`` in the lab scene and render every camera with shadows.

    Args:
        layout: The scene.
        episode: The motion (:func:`lab_episode`, or the same episode read back from the dataset).
        obj: The carried object (library name, primitive spec or ``SceneObject``).
        jitter_seed: ``None``: the object sits where the replay plan puts it (the original). A seed: it is
            jittered as :class:`~rebot_lerobot.replay.env.ReplayEnv` jitters a pipeline variant reset with
            that seed (+-5 mm, +-15 degrees), so a ground truth matches the variant's placement.
    """
    env = ReplayEnv(episode, object=obj, cameras=layout.cameras, tracking="state", obs_mode="state",
                    table_height_m=0.0, randomize_object=jitter_seed is not None)  # fmt: skip
    renderer = _LabRenderer(layout, env.object)
    if renderer.scene.model.nq != env.scene.model.nq:
        raise RuntimeError("lab model and replay model differ in their joints")
    frames: dict[str, list] = {name: [] for name in layout.cameras}
    robot: dict[str, list] = {name: [] for name in layout.cameras}
    objects: dict[str, list] = {name: [] for name in layout.cameras}
    poses: list[np.ndarray] = []

    def keep(t: int, observation: dict) -> None:
        for name, (rgb, robot_mask, object_mask) in renderer.draw(env.scene.data.qpos).items():
            frames[name].append(rgb)
            robot[name].append(robot_mask)
            objects[name].append(object_mask)
        poses.append(object_in_tcp(env.scene))

    result = env.replay(seed=0 if jitter_seed is None else jitter_seed, frame_callback=keep)
    background = renderer.background()
    renderer.close()
    env.close()
    events = result.plan.events
    return LabRender(
        {n: np.stack(f) for n, f in frames.items()},
        {n: np.stack(m) for n, m in robot.items()},
        {n: np.stack(m) for n, m in objects.items()},
        background,
        np.stack(poses),
        events.t_grasp,
        events.t_release,
        bool(result.validation is not None and result.validation.accepted),
    )


def render_lab_background(layout: LabLayout) -> dict[str, np.ndarray]:
    """Camera -> ``(H, W, 3)`` uint8: the scene without robot and object (nor their shadows), no episode needed."""
    renderer = _LabRenderer(layout, resolve_object(ORIGINAL_OBJECTS[layout.robot_type]))
    try:
        return renderer.background()
    finally:
        renderer.close()


# -- dataset --------------------------------------------------------------------------------------


def write_lab_dataset(
    out: str | Path, robot: str = "widowx", scenes: int = 2, episodes_per_scene: int = 2, seed: int = 0,
    overwrite: bool = False, truth_dir: str | Path | None = None, image_scale: float = 1.0,
) -> tuple[Path, list[LabLayout]]:  # fmt: skip
    """Render ``scenes x episodes_per_scene`` "real" lab episodes into a LeRobot dataset at ``out``.

    The dataset carries no camera calibration; each episode's ``scene_id`` is its scene's. The truth
    (layouts with true and initial cameras, and each episode's scene and index) goes to ``truth_dir``
    (default ``<out>.truth``): ``layouts.json`` and, per initial camera,
    ``initial/<scene>/<camera>.json``.

    ``image_scale`` renders at that fraction of the cameras' resolution (tests).

    Returns:
        The dataset folder and the layouts.
    """
    robot_type = ROBOTS.get(robot, robot)
    sink = LeRobotSink(out, mode="overwrite" if overwrite else "new", video=VideoSettings(vcodec="h264", crf=18))
    layouts = [scaled_layout(lab_layout(robot_type, scene, seed), image_scale) for scene in range(scenes)]
    episodes = []
    for layout in layouts:
        for index in range(episodes_per_scene):
            motion = lab_episode(layout, index)
            render = render_lab_episode(layout, motion, ORIGINAL_OBJECTS[robot_type])
            order = len(episodes)
            episode = dataclasses.replace(
                motion,
                episode_id=f"rebot_lab/episode_{order}",
                cameras={name: ArrayFrames(frames) for name, frames in render.frames.items()},
                instruction="put the red cube on the table",
                provenance=Provenance(
                    "rebot_lerobot.labscene", order, "synthetic", {"scene": layout.scene, "seed": seed, "index": index}
                ),
                calibration={},
                scene_id=layout.scene_id,
                warnings=[],
            )
            sink.write(episode, order)
            episodes.append({"episode_index": order, "scene": layout.scene, "index": index})
    path = sink.finalize()
    truth = Path(truth_dir) if truth_dir is not None else Path(str(out) + ".truth")
    truth.mkdir(parents=True, exist_ok=True)
    for layout in layouts:
        folder = truth / "initial" / f"scene_{layout.scene}"
        folder.mkdir(parents=True, exist_ok=True)
        for name, camera in layout.initial_cameras.items():
            camera.save(folder / f"{name}.json")
    data = {"robot_type": robot_type, "seed": seed, "episodes": episodes, "layouts": [x.to_json() for x in layouts]}
    (truth / "layouts.json").write_text(json.dumps(data, indent=2, default=float))
    return path, layouts


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rebot_lerobot.labscene", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="dataset folder (truth in <out>.truth)")
    parser.add_argument("--robot", choices=tuple(ROBOTS), default="widowx")
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=2, help="episodes per scene")
    parser.add_argument("--seed", type=int, default=0, help="changes the scenes and motions")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    from rebot_lerobot.cli import quiet_libraries

    quiet_libraries()
    path, _ = write_lab_dataset(args.out, args.robot, args.scenes, args.episodes, args.seed, args.overwrite)
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
