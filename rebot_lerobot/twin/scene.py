"""Assemble robot + table + lights + cameras + objects into one MuJoCo model, and render it.

The scene owns its renderers: one per image size, created on first use and reused for every frame,
with shadows, reflections and the skybox off (they cost 8x and must not leak into layers that are
composited over a real background). :meth:`Scene.render` returns RGB, per-pixel robot / object /
container masks from MuJoCo's segmentation pass and, optionally, metric depth; :meth:`Scene.render_layer`
returns the layer composited over real video (RGB without the table, and where it shows) from one pass.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.twin.renderer import make_current, make_renderer
from rebot_lerobot.twin.robots import RobotSpec, robot_spec

OPENCV_TO_MUJOCO_CAMERA = np.diag([1.0, -1.0, -1.0])
"""A MuJoCo camera looks down its -z with y up; OpenCV's looks down +z with y down."""

ROBOT_PREFIX = "robot/"
OBJECT_BODY = "object"
CONTAINER_BODY = "container"


@dataclass
class PlacedObject:
    """An object of the library placed in the scene.

    Attributes:
        obj: The object (a ``rebot_lerobot.twin.objects.SceneObject``).
        position: Bottom-centre position, metres, world frame.
        yaw_rad: Rotation about the world z axis.
        role: ``"object"`` (the one grasped) or ``"container"`` (where it is released).
    """

    obj: object
    position: np.ndarray
    yaw_rad: float = 0.0
    role: str = OBJECT_BODY


@dataclass
class SceneConfig:
    """Everything that defines a twin scene.

    Attributes:
        robot_type: Key of :data:`rebot_lerobot.twin.robots.ROBOTS`.
        cameras: Camera name to calibration (world = robot base frame).
        table_height_m: Height of the table top in the robot base frame, metres.
        table_size_m: Table top extent (x, y), metres.
        table_center_xy_m: Table top centre (x, y), metres.
        objects: Objects to place.
        timestep_s: Physics time step, seconds.
        table_rgba: Table colour (only seen in twin renders, never composited).
        table_texture: Give the table a procedural wood-like texture (the self-generated sample
            episodes use it as their "real" scene).
        max_visual_faces: Where given, the robot's visual-only meshes are simplified to at most this many
            faces each (:mod:`rebot_lerobot.twin.render_meshes`; physics unchanged): for layers rendered
            on a CPU. ``None`` keeps the meshes as they are.
    """

    robot_type: str
    cameras: dict[str, CameraCalibration] = field(default_factory=dict)
    table_height_m: float = 0.0
    table_size_m: tuple[float, float] = (1.6, 1.6)
    table_center_xy_m: tuple[float, float] = (0.4, 0.0)
    objects: list[PlacedObject] = field(default_factory=list)
    timestep_s: float = 0.002
    table_rgba: tuple[float, float, float, float] = (0.55, 0.5, 0.45, 1.0)
    table_texture: bool = False
    max_visual_faces: int | None = None


def camera_pose_mujoco(calibration: CameraCalibration) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo camera position (3,) and quaternion (w, x, y, z) for an OpenCV-axes calibration."""
    rotation = calibration.T_world_from_camera[:3, :3] @ OPENCV_TO_MUJOCO_CAMERA
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rotation.ravel())
    return calibration.T_world_from_camera[:3, 3].copy(), quat


def _principal_offset_px(calibration: CameraCalibration) -> list[float]:
    """MuJoCo's principal point: an offset from the image centre, both axes flipped from OpenCV's.

    Checked by rendering spheres at known points against :meth:`CameraCalibration.project`
    (tests/test_scene.py): with this offset they land on the same pixel.
    """
    return [
        (calibration.width - 1) / 2 - calibration.K[0, 2],
        (calibration.height - 1) / 2 - calibration.K[1, 2],
    ]


TABLE_COLLISION_BIT = 2
"""The table collides with objects and the gripper but not with the arm: its box is a guess of the
real table's extent and would otherwise cut through arm links near the base (DROID's Panda stands
beside tables whose top is above its base)."""

TWIN_LIGHTING = ((0.4, 0.4, 0.4), (0.5, 0.5, 0.5), (0.5, 0.5, 0.5))
"""The twin's own light intensities (RGB): headlight ambient, headlight diffuse, the ``key`` light's diffuse
(its specular 0.6 of that, see :meth:`Scene.set_lighting`)."""

TABLE_GEOM_GROUP = 1
"""Geom group of the table: visible in twin renders, hidden in layers composited over real video."""


def build_spec(config: SceneConfig) -> tuple[mujoco.MjSpec, RobotSpec, str]:
    """The ``MjSpec`` of a scene, the spec of its robot and the name of the robot's root body."""
    robot = robot_spec(config.robot_type)
    spec = mujoco.MjSpec()
    spec.modelname = f"rebot_{config.robot_type}"
    spec.option.timestep = config.timestep_s
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0  # stiffer friction relative to normal force: grasps do not slip
    spec.option.noslip_iterations = 3
    ambient, headlight, key = TWIN_LIGHTING
    spec.visual.headlight.ambient = list(ambient)
    spec.visual.headlight.diffuse = list(headlight)
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.visual.global_.offwidth = max([640, *(c.width for c in config.cameras.values())])
    spec.visual.global_.offheight = max([480, *(c.height for c in config.cameras.values())])

    # A 2048 map resolves 1.5 mm on the table from a light 1.5 m away, enough for the arm's self-shadows in a
    # layer, at half the cost of MuJoCo's 4096 (640x480 layer: 10 -> 20 ms instead of 15 -> 34 ms, a CPU
    # renderer), and every renderer's context is made in 20 ms instead of 68 (the map is allocated with it).
    spec.visual.quality.shadowsize = 2048

    world = spec.worldbody
    world.add_light(name="key", pos=[0.3, -0.3, 1.5], dir=[0, 0.2, -1], diffuse=list(key),
                    specular=[0.6 * k for k in key], castshadow=False)  # fmt: skip
    # Light from the ceiling that no single lamp casts (rooms, windows, the walls' bounce): off in the twin as
    # built; :mod:`rebot_lerobot.calibrate.layer_lighting` gives it an intensity where the real robot needs it.
    world.add_light(name="overhead", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=[0, 0, 2], dir=[0, 0, -1],
                    diffuse=[0.0] * 3, specular=[0.0] * 3, castshadow=False)  # fmt: skip
    half_x, half_y = (s / 2 for s in config.table_size_m)
    material = ""
    if config.table_texture:
        spec.add_texture(
            name="table_tex", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            rgb1=[0.62, 0.5, 0.38], rgb2=[0.55, 0.43, 0.32], mark=mujoco.mjtMark.mjMARK_RANDOM,
            random=0.05, markrgb=[0.45, 0.35, 0.25], width=512, height=512,
        )  # fmt: skip
        spec.add_material(name="table_mat", textures=["", "table_tex"], texrepeat=[6, 6], texuniform=True)
        material = "table_mat"
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half_x, half_y, 0.02],
        pos=[*config.table_center_xy_m, config.table_height_m - 0.02],
        rgba=list(config.table_rgba),
        friction=[1.0, 0.005, 0.0001],
        group=TABLE_GEOM_GROUP,
        contype=TABLE_COLLISION_BIT,
        conaffinity=TABLE_COLLISION_BIT,
        material=material,
    )

    robot_model = robot.build(config.max_visual_faces)
    # attach() keeps the parent's options and warns when they differ: make them agree.
    robot_model.option.cone = spec.option.cone
    robot_model.option.integrator = spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    frame = world.add_frame(name="robot_base")
    root_name = robot_model.worldbody.first_body().name
    frame.attach_body(robot_model.worldbody.first_body(), ROBOT_PREFIX, "")
    for camera_name, calibration in config.cameras.items():
        position, quat = camera_pose_mujoco(calibration)
        camera = world.add_camera(name=f"cam/{camera_name}", pos=position, quat=quat)
        camera.sensor_size = [calibration.width * 1e-5, calibration.height * 1e-5]  # any size: pixels rule
        camera.resolution = [calibration.width, calibration.height]
        camera.focal_pixel = [calibration.K[0, 0], calibration.K[1, 1]]
        camera.principal_pixel = _principal_offset_px(calibration)
    for body_name in robot.finger_bodies + robot.gripper_bodies:
        for geom in spec.body(ROBOT_PREFIX + body_name).geoms:
            if geom.contype or geom.conaffinity:
                geom.contype, geom.conaffinity = 1 | TABLE_COLLISION_BIT, 1 | TABLE_COLLISION_BIT
    for placed in config.objects:
        body = placed.obj.add_to(spec, placed.role, np.asarray(placed.position, dtype=float), placed.yaw_rad)  # type: ignore[attr-defined]
        for geom in body.find_all(mujoco.mjtObj.mjOBJ_GEOM):
            if geom.contype or geom.conaffinity:
                geom.contype, geom.conaffinity = 1 | TABLE_COLLISION_BIT, 1 | TABLE_COLLISION_BIT
    return spec, robot, root_name


@dataclass(frozen=True)
class SavedPose:
    """One frame of a replay as drawn: joint positions and mocap poses, from which the scene's kinematics
    give every body, geom, camera and light (:meth:`Scene.save_pose`, drawn by passing it as ``data``).

    A replay saved a ``copy.copy`` of its ``MjData`` per frame before: the whole 5.8 MB buffer of a Bridge
    WidowX twin, 1.7 ms a copy (ad hoc), for the few hundred bytes a frame's pose needs. Drawn from a saved
    pose, a frame shows the state at the end of its physics step; a copied ``MjData`` held the kinematics
    computed at the start of its last 2 ms substep.

    Attributes:
        qpos: ``(nq,)`` joint positions (radians, metres; free joints' quaternions).
        mocap_pos: ``(nmocap, 3)`` mocap body positions, metres.
        mocap_quat: ``(nmocap, 4)`` mocap body orientations (w, x, y, z).
    """

    qpos: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray


class Scene:
    """A compiled twin scene with its physics state and renderers.

    Args:
        config: What to build.

    Attributes:
        model: The compiled ``MjModel``.
        data: Its ``MjData``.
        robot: The robot's spec (joint names, sites, gripper mapping).
    """

    def __init__(self, config: SceneConfig) -> None:
        self.config = config
        self.spec, self.robot, root_name = build_spec(config)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        model = self.model
        self.arm_qpos_adr = np.array(
            [model.jnt_qposadr[model.joint(ROBOT_PREFIX + j).id] for j in self.robot.arm_joints]
        )
        self.arm_dof_adr = np.array([model.jnt_dofadr[model.joint(ROBOT_PREFIX + j).id] for j in self.robot.arm_joints])
        self.arm_joint_range = np.array(
            [model.jnt_range[model.joint(ROBOT_PREFIX + j).id] for j in self.robot.arm_joints]
        )
        self.arm_actuator_ids = np.array([model.actuator(ROBOT_PREFIX + a).id for a in self.robot.arm_actuators])
        self.gripper_actuator_id = model.actuator(ROBOT_PREFIX + self.robot.gripper_actuator).id
        self.ee_site_id = model.site(ROBOT_PREFIX + self.robot.ee_site).id
        self.tcp_site_id = model.site(ROBOT_PREFIX + self.robot.tcp_site).id
        robot_root = model.body(ROBOT_PREFIX + root_name).id
        self.robot_body_ids = {b for b in range(model.nbody) if _has_ancestor(model, b, robot_root)}
        self.finger_body_ids = {model.body(ROBOT_PREFIX + name).id for name in self.robot.finger_bodies}
        self._finger_body_array = np.array(sorted(self.finger_body_ids))
        self.object_body_ids = {
            role: model.body(role).id for role in (OBJECT_BODY, CONTAINER_BODY) if _has_body(model, role)
        }
        self.geom_labels = self._geom_labels()
        """Per geom: 0 none (table, decor), 1 robot, 2 object, 3 container."""
        self._pixel_label = np.r_[np.uint8(0), self.geom_labels]  # index: geom id + 1, 0 = none
        self._robot_limited_joints = [
            j
            for j in range(model.njnt)
            if model.jnt_limited[j]
            and int(model.jnt_bodyid[j]) in self.robot_body_ids
            and int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        ]
        self._renderers: dict[tuple[int, ...], mujoco.Renderer] = {}
        self._posed: mujoco.MjData | None = None  # where a SavedPose is drawn from (made on first use)
        self._rays: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        table = model.geom("table")
        self._table_box = (table.pos - table.size, table.pos + table.size)  # axis-aligned, world frame, metres
        self.reset()

    def _geom_labels(self) -> np.ndarray:
        """Per-geom label: 0 none, 1 robot, 2 object, 3 container."""
        labels = np.zeros(self.model.ngeom, dtype=np.uint8)
        roots = {1: self.robot_body_ids}
        for label, role in ((2, OBJECT_BODY), (3, CONTAINER_BODY)):
            if role in self.object_body_ids:
                root = self.object_body_ids[role]
                roots[label] = {b for b in range(self.model.nbody) if _has_ancestor(self.model, b, root)}
        for geom in range(self.model.ngeom):
            body = int(self.model.geom_bodyid[geom])
            for label, bodies in roots.items():
                if body in bodies:
                    labels[geom] = label
        return labels

    # -- state ----------------------------------------------------------------------------------

    def reset(self, arm_qpos: np.ndarray | None = None, gripper_closure: float = 0.0) -> None:
        """Reset physics; pose the arm at ``arm_qpos`` (rad; default the robot's home) and hold it."""
        mujoco.mj_resetData(self.model, self.data)
        # Some models' default joint values lie outside their limits (the WidowX fingers' 0 puts
        # them through each other): start every limited robot joint inside its range.
        for joint in self._robot_limited_joints:
            adr = self.model.jnt_qposadr[joint]
            self.data.qpos[adr] = np.clip(self.data.qpos[adr], *self.model.jnt_range[joint])
        qpos = np.asarray(self.robot.home_qpos if arm_qpos is None else arm_qpos, dtype=float)
        self.data.qpos[self.arm_qpos_adr] = qpos
        self.set_arm_target(qpos)
        self.set_gripper(gripper_closure)
        mujoco.mj_forward(self.model, self.data)

    def set_arm_target(self, arm_qpos: np.ndarray) -> None:
        """Command the arm's position actuators (rad)."""
        self.data.ctrl[self.arm_actuator_ids] = np.clip(arm_qpos, *self.arm_joint_range.T)

    def set_gripper(self, closure: float) -> None:
        """Command the gripper: 0 = open .. 1 = closed."""
        self.data.ctrl[self.gripper_actuator_id] = self.robot.gripper_ctrl(closure)

    def step(self, duration_s: float) -> None:
        """Advance physics by ``duration_s`` seconds with the current commands."""
        steps = max(1, round(duration_s / self.model.opt.timestep))
        mujoco.mj_step(self.model, self.data, nstep=steps)

    def arm_qpos(self) -> np.ndarray:
        return self.data.qpos[self.arm_qpos_adr].copy()

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """End-effector (dataset frame) position (3,) metres and rotation matrix (3, 3)."""
        return self.data.site_xpos[self.ee_site_id].copy(), self.data.site_xmat[self.ee_site_id].reshape(3, 3).copy()

    def tcp_position(self) -> np.ndarray:
        """Grasp centre between the fingertips, metres."""
        return self.data.site_xpos[self.tcp_site_id].copy()

    def object_position(self, role: str = OBJECT_BODY) -> np.ndarray:
        """World position of the object's body origin (its bottom centre), metres."""
        return self.data.xpos[self.object_body_ids[role]].copy()

    def object_in_gripper_contact(self, role: str = OBJECT_BODY) -> bool:
        """Whether both sides of the gripper touch the object (a real pinch, not a nudge)."""
        if role not in self.object_body_ids:
            return False
        # Array lookups over the contact list: a Python loop over contacts cost ~1 ms a frame, once per frame.
        bodies = self.model.geom_bodyid[self.data.contact.geom[: self.data.ncon]]  # (n, 2): the two sides
        across = self.model.body_rootid[bodies[:, ::-1]]  # the tree on the other side of each contact
        touching = bodies[np.isin(bodies, self._finger_body_array) & (across == self.object_body_ids[role])]
        return np.unique(touching).size >= 2

    # -- rendering ------------------------------------------------------------------------------

    def set_lighting(
        self, ambient: np.ndarray, headlight: np.ndarray, key: np.ndarray,
        key_position_m: np.ndarray | None = None, key_target_m: np.ndarray | None = None,
        overhead: np.ndarray | None = None, key_shadow: bool = False,
    ) -> None:  # fmt: skip
        """Set the intensities (RGB, each ``(3,)``) the scene is drawn with: the headlight's ambient and
        diffuse terms, the ``key`` light's diffuse (its specular follows, at the build's 0.6 of it) and the
        ``overhead`` light's (directional, straight down; None: off), and optionally move the key light (to
        ``key_position_m``, aimed at ``key_target_m``; world, metres).

        MuJoCo's lighting is a sum over these terms, so a render is linear in them below saturation
        (:mod:`rebot_lerobot.calibrate.layer_lighting` fits them to the real robot's look); with
        ``key_shadow`` the key also shades what it cannot reach in :meth:`render_layer` (the arm's links on
        each other and on the object: still linear, the key's term is zero there). A moved key reaches
        ``data`` at the next ``mj_forward`` / step, or now for ``self.data``.
        """
        model = self.model
        model.vis.headlight.ambient[:] = np.asarray(ambient, dtype=np.float32)
        model.vis.headlight.diffuse[:] = np.asarray(headlight, dtype=np.float32)
        light = model.light("key").id
        model.light_diffuse[light] = np.asarray(key, dtype=np.float32)
        model.light_specular[light] = 0.6 * np.asarray(key, dtype=np.float32)
        model.light_castshadow[light] = bool(key_shadow)
        model.light_diffuse[model.light("overhead").id] = 0.0 if overhead is None else np.asarray(overhead, np.float32)
        if key_position_m is not None:
            target = np.asarray(key_position_m) if key_target_m is None else np.asarray(key_target_m)
            direction = target - np.asarray(key_position_m, dtype=np.float64)
            norm = np.linalg.norm(direction)
            model.light_pos[light] = key_position_m
            model.light_dir[light] = direction / norm if norm > 0 else np.array([0.0, 0.0, -1.0])
            mujoco.mj_kinematics(model, self.data)

    def save_pose(self) -> SavedPose:
        """The current frame's pose, to draw later (``render(..., data=pose)``) whatever the physics does next."""
        data = self.data
        return SavedPose(data.qpos.copy(), data.mocap_pos.copy(), data.mocap_quat.copy())

    def drawn_state(self, data: mujoco.MjData | SavedPose | None = None) -> mujoco.MjData:
        """The ``MjData`` to draw: ``self.data`` for None, ``data`` itself when it is one, and for a
        :class:`SavedPose` the scene's own drawing state set to it (valid until the next saved pose is
        drawn): positions, centres of mass, cameras and lights (the model's, as now), tendons."""
        if data is None:
            return self.data
        if isinstance(data, mujoco.MjData):
            return data
        if self._posed is None:
            self._posed = mujoco.MjData(self.model)
        posed, model = self._posed, self.model
        posed.qpos[:] = data.qpos
        posed.mocap_pos[:] = data.mocap_pos
        posed.mocap_quat[:] = data.mocap_quat
        mujoco.mj_kinematics(model, posed)
        mujoco.mj_comPos(model, posed)  # subtree centres: cameras and lights that track them
        mujoco.mj_camlight(model, posed)
        if model.ntendon:
            mujoco.mj_tendon(model, posed)
        return posed

    def _renderer(self, camera: str) -> mujoco.Renderer:
        """The renderer of the camera's image size (:meth:`renderer`)."""
        calibration = self.config.cameras[camera]
        return self.renderer(calibration.height, calibration.width)

    def renderer(self, height: int, width: int, multisample: bool = True) -> mujoco.Renderer:
        """The renderer of an image size: one per size (each costs an ``MjrContext``, 53-254 ms on a CPU: see
        :mod:`rebot_lerobot.twin.renderer`, whose thread-shared GL context it draws in), shared by cameras of
        that size; colour, segmentation and depth passes switch its mode.

        ``multisample=False`` gives one without the model's multisampling (``vis.quality.offsamples``): for
        masks only, a third faster on a CPU renderer at 320x320.
        """
        size = (int(height), int(width))
        key = size if multisample else (*size, 0)
        if key not in self._renderers:
            samples = self.model.vis.quality.offsamples
            if not multisample:
                self.model.vis.quality.offsamples = 0  # read when the context is made
            try:
                renderer = make_renderer(self.model, *size)
            finally:
                self.model.vis.quality.offsamples = samples
            flags = renderer.scene.flags
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
            self._renderers[key] = renderer
        return self._renderers[key]

    def render(
        self,
        camera: str,
        depth: bool = False,
        hide_table: bool = False,
        data: mujoco.MjData | SavedPose | None = None,
        rgb: bool = True,
        masks: bool = True,
        size: tuple[int, int] | None = None,
    ) -> dict[str, np.ndarray]:
        """Render one camera.

        Args:
            camera: A name of ``config.cameras``.
            depth: Also return metric depth.
            hide_table: Leave the table out of the RGB image (for layers composited on a real background).
            data: A saved state of this scene's model to render (:meth:`save_pose`, or an ``MjData`` such as
                ``copy.copy(scene.data)``, taken earlier); default the current one. Lets a replay run its
                physics first and render only if it is kept.
            rgb: Render the colour image; ``False`` gives the masks only (one pass instead of two).
            masks: Render the masks; ``False`` gives the colour image (and depth when asked) only.
            size: ``(height, width)`` pixels to draw at, default the camera's own. The view stays the camera's
                (its intrinsics scale with the image; another aspect stretches it): a mask drawn at a quarter
                of Bridge's 640x480 matched the full one shrunk by area averaging at IoU 0.989.

        Returns:
            ``rgb`` (H, W, 3) uint8, ``robot_mask``, ``object_mask``, ``container_mask`` (H, W) bool (each when
            asked), and ``depth`` (H, W) float32 metres when asked.
        """
        option = mujoco.MjvOption()
        if hide_table:
            option.geomgroup[TABLE_GEOM_GROUP] = 0
        cam = f"cam/{camera}"
        data = self.drawn_state(data)
        out = {}
        calibration = self.config.cameras[camera]
        height, width = (calibration.height, calibration.width) if size is None else size
        # Masks alone are drawn without multisampling: the segmentation pass gives the same masks either way
        # (Bridge episode 3's 49 registered states at 640x480: every pixel equal) and 22 -> 16 ms a frame.
        renderer = self.renderer(height, width, multisample=rgb or depth)
        if rgb:
            renderer.update_scene(data, camera=cam, scene_option=option)
            out["rgb"] = renderer.render().copy()
        if masks:
            renderer.enable_segmentation_rendering()
            try:
                renderer.update_scene(data, camera=cam)
                seg = renderer.render()
            finally:
                renderer.disable_segmentation_rendering()
            # Label lookup with 0 for "no geom" in front (a third of the time of masking ids then labels).
            labels = self._pixel_label[np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0] + 1, 0)]
            out["robot_mask"] = labels == 1
            out["object_mask"] = labels == 2
            out["container_mask"] = labels == 3
        if depth:
            renderer.enable_depth_rendering()
            try:
                renderer.update_scene(data, camera=cam)
                out["depth"] = renderer.render().astype(np.float32)
            finally:
                renderer.disable_depth_rendering()
        return out

    def render_layer(self, camera: str, data: mujoco.MjData | SavedPose | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The robot and objects without the table, and where they show, from one render pass.

        :meth:`render` with ``hide_table=True`` takes two passes (colour without the table, then
        segmentation with it, so that the table hides what lies in or under it). Here the colour and depth
        buffers of the one colour pass are read together; a pixel is kept where something was drawn and the
        table's box does not lie between it and the camera. The mask equals the segmentation pass's
        robot | object | container except on the rims of shapes (the colour pass is multisampled, the
        segmentation pass is not): about 1% of the mask's pixels on replayed Bridge episodes.

        Args:
            camera: A name of ``config.cameras``.
            data: A saved state of this scene's model (default the current one).

        Returns:
            ``rgb`` (H, W, 3) uint8 and ``mask`` (H, W) bool.
        """
        option = mujoco.MjvOption()
        option.geomgroup[TABLE_GEOM_GROUP] = 0
        renderer = self._renderer(camera)
        renderer.update_scene(self.drawn_state(data), camera=f"cam/{camera}", scene_option=option)
        make_current(renderer)  # what Renderer.render does before drawing
        height, width = renderer.height, renderer.width
        rgb = np.empty((height, width, 3), dtype=np.uint8)
        depth_buffer = np.empty((height, width), dtype=np.float32)
        # Shadows only where a light casts them (a fitted key, see set_lighting); the renderer is shared with
        # the twin's other passes, which stay without.
        flags = renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(self.model.light_castshadow.any())
        try:
            mujoco.mjr_render(renderer._rect, renderer._scene, renderer._mjr_context)
        finally:
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        mujoco.mjr_readPixels(rgb, depth_buffer, renderer._rect, renderer._mjr_context)
        rgb, depth_buffer = rgb[::-1], depth_buffer[::-1]  # OpenGL's rows run bottom-up
        drawn = depth_buffer > 0  # reversed z: the cleared far plane is 0
        rows, cols = np.nonzero(drawn)
        depth_m = self._metric_depth(depth_buffer[rows, cols])
        origin, rays = self._world_rays(camera)
        lower, upper = self._table_box
        if origin[2] > upper[2]:  # seen from above, only points below the top can be behind the box
            low = origin[2] + depth_m * rays[rows, cols, 2] < upper[2]
            rows, cols, depth_m = rows[low], cols[low], depth_m[low]
        points = origin + depth_m[:, None] * rays[rows, cols]
        hidden = _segment_hits_box(origin, points, lower, upper)
        mask = drawn
        mask[rows[hidden], cols[hidden]] = False
        return np.ascontiguousarray(rgb), mask

    def _metric_depth(self, depth_buffer: np.ndarray) -> np.ndarray:
        """Distance along the optical axis (metres) of MuJoCo's reversed-z depth values (as ``Renderer``)."""
        extent = self.model.stat.extent
        z_far, z_near = np.float32(self.model.vis.map.zfar * extent), np.float32(self.model.vis.map.znear * extent)
        c_coef = -(z_far + z_near) / (z_far - z_near)
        d_coef = -(np.float32(2) * z_far * z_near) / (z_far - z_near)
        c_coef, d_coef = np.float32(-0.5) * c_coef - np.float32(0.5), np.float32(-0.5) * d_coef
        return d_coef / (depth_buffer.astype(np.float64) + c_coef)

    def _world_rays(self, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """The camera's centre (3,) and, per pixel, the world offset (H, W, 3) of a point at 1 m optical depth."""
        if camera not in self._rays:
            calibration = self.config.cameras[camera]
            K, pose = calibration.K, calibration.T_world_from_camera
            rows, cols = np.mgrid[: calibration.height, : calibration.width].astype(np.float64)
            x, y = (cols - K[0, 2]) / K[0, 0], (rows - K[1, 2]) / K[1, 1]
            camera_rays = np.stack([x, y, np.ones_like(x)], axis=-1)
            self._rays[camera] = (pose[:3, 3].copy(), camera_rays @ pose[:3, :3].T)
        return self._rays[camera]

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    def __enter__(self) -> Scene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _segment_hits_box(
    start: np.ndarray, ends: np.ndarray, lower: np.ndarray, upper: np.ndarray, margin_m: float = 1e-4
) -> np.ndarray:
    """Whether the segment from ``start`` (3,) to each of ``ends`` (N, 3) enters the box more than
    ``margin_m`` before its end (slab test; a point on the box's face is not hidden by it)."""
    direction = ends - start
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lower, t_upper = (lower - start) / direction, (upper - start) / direction
    t_enter = np.nanmax(np.minimum(t_lower, t_upper), axis=1, initial=-np.inf)
    t_exit = np.nanmin(np.maximum(t_lower, t_upper), axis=1, initial=np.inf)
    length = np.linalg.norm(direction, axis=1)
    return (t_enter <= t_exit) & (t_exit > 0) & (t_enter * length < length - margin_m)


def _has_ancestor(model: mujoco.MjModel, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = int(model.body_parentid[body])
    return ancestor == 0


def _has_body(model: mujoco.MjModel, name: str) -> bool:
    try:
        model.body(name)
    except KeyError:
        return False
    return True
