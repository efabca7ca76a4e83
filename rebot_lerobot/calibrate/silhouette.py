"""Fast robot silhouettes for any candidate camera, without recompiling the MuJoCo model.

Registration evaluates thousands of candidate cameras; building a :class:`~rebot_lerobot.twin.scene.Scene`
per candidate would cost a model compile each. Instead the robot's visual meshes are taken from the
compiled model once, split into connected pieces, and each piece is reduced to the points that can be
extreme in some direction (an approximation of its 3D convex hull's vertices). Posing the robot is
forward kinematics on a private ``MjData``; a silhouette is then, per piece, the 2D convex hull of its
projected points, filled (:mod:`rebot_lerobot.calibrate.raster`, compiled): a few microseconds per piece,
within a few percent IoU of MuJoCo's own segmentation render (tests/test_calibrate.py measures it).

The final quality figures are not computed with this approximation but with the scene's renderer
(:func:`render_robot_masks`).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from rebot_lerobot.calibrate.raster import fill_pieces, project_pieces
from rebot_lerobot.camera import CameraCalibration
from rebot_lerobot.twin.scene import ROBOT_PREFIX, Scene, SceneConfig

VISIBLE_GROUPS = (0, 1, 2)
"""Geom groups MuJoCo renders by default (the scene's segmentation pass uses the default option)."""

MIN_DEPTH_M = 0.05
"""Pieces with a point closer to the camera plane than this are not drawn (their projection blows up)."""

GRIPPER_LEVELS = 11
"""Closure levels (0..1) at which the finger joints are solved by simulation, interpolated in between."""


def _fibonacci_sphere(count: int) -> np.ndarray:
    """``(count, 3)`` unit vectors spread evenly over the sphere."""
    i = np.arange(count) + 0.5
    phi = np.arccos(1 - 2 * i / count)
    theta = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)


def _connected_pieces(faces: np.ndarray, num_vertices: int) -> list[np.ndarray]:
    """Vertex index arrays of the face-connected components of a triangle mesh."""
    parent = np.arange(num_vertices)

    def find(i: np.ndarray) -> np.ndarray:
        while True:
            up = parent[i]
            if np.array_equal(up, i):
                return i
            parent[i] = parent[up]  # path halving
            i = parent[i]

    # Vectorised union-find: repeat hooking of the larger root onto the smaller until stable.
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    for _ in range(64):
        a, b = find(edges[:, 0]), find(edges[:, 1])
        differ = a != b
        if not differ.any():
            break
        low, high = np.minimum(a[differ], b[differ]), np.maximum(a[differ], b[differ])
        parent[high] = low
    roots = find(np.arange(num_vertices))
    used = np.unique(faces)
    roots_used = roots[used]
    return [used[roots_used == r] for r in np.unique(roots_used)]


def _welded_mesh(model: mujoco.MjModel, mesh: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 3) in the mesh's geom frame and faces (F, 3) of a mesh, coincident vertices welded.

    Some meshes are triangle soups (three private vertices per face): without welding, every
    triangle would be a connected piece of its own.
    """
    v0, nv = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
    f0, nf = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
    vertices = model.mesh_vert[v0 : v0 + nv].astype(np.float64)
    _, weld = np.unique(np.round(vertices / 1e-5).astype(np.int64), axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    welded = np.zeros((int(weld.max()) + 1, 3))
    welded[weld] = vertices
    return welded, weld[model.mesh_face[f0 : f0 + nf].astype(np.int64)]


def _chunks(vertices: np.ndarray, faces: np.ndarray, cell_m: float) -> list[np.ndarray]:
    """Vertex index arrays of pieces: faces grouped by grid cell (of their centroid), then by connectivity.

    The union of the pieces' convex hulls contains the mesh and departs from it only within a cell,
    which keeps long non-convex links (an L-shaped arm seen from close by) from filling their hull.
    """
    cells = np.floor(vertices[faces].mean(axis=1) / cell_m).astype(np.int64)
    _, cell_of_face = np.unique(cells, axis=0, return_inverse=True)
    cell_of_face = cell_of_face.reshape(-1)
    pieces: list[np.ndarray] = []
    for cell in range(int(cell_of_face.max()) + 1):
        pieces.extend(_connected_pieces(faces[cell_of_face == cell], len(vertices)))
    return pieces


def _extreme_points(points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """The subset of ``points`` (N, 3) that is the farthest along at least one of ``directions``."""
    if len(points) <= 8:
        return points
    centred = points - points.mean(axis=0)
    index = np.unique(np.argmax(centred @ directions.T, axis=0))
    return points[index]


def _primitive_points(geom_type: int, size: np.ndarray) -> np.ndarray | None:
    """Surface points (geom frame) of a primitive visual geom, enough for its convex hull."""
    ring = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    if geom_type == mujoco.mjtGeom.mjGEOM_BOX:
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        return corners * size[:3]
    if geom_type == mujoco.mjtGeom.mjGEOM_SPHERE:
        return _fibonacci_sphere(64) * size[0]
    if geom_type in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
        circle = np.stack([np.cos(ring) * size[0], np.sin(ring) * size[0]], axis=1)
        caps = [np.column_stack([circle, np.full(len(ring), z)]) for z in (-size[1], size[1])]
        if geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE:
            ball = _fibonacci_sphere(48) * size[0]
            lift = np.array([0.0, 0.0, size[1]])
            caps += [ball + lift, ball - lift]
        return np.concatenate(caps)
    if geom_type == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return _fibonacci_sphere(64) * size[:3]
    return None


@dataclass
class PosedRobot:
    """World-space hull points of every robot piece in each frame.

    Attributes:
        points: ``(T, P, 3)`` world points (metres) of all pieces, concatenated.
        piece_slices: ``(K, 2)`` start/stop indices of each piece's points along ``P``.
        tcp: ``(T, 3)`` grasp-centre positions (metres).
        ee: ``(T, 3)`` end-effector site positions (metres).
        ee_rotation: ``(T, 3, 3)`` end-effector site rotations.
    """

    points: np.ndarray
    piece_slices: np.ndarray
    tcp: np.ndarray
    ee: np.ndarray
    ee_rotation: np.ndarray

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, frames: np.ndarray) -> PosedRobot:
        """The same robot at the given frame indices only."""
        frames = np.asarray(frames)
        return PosedRobot(
            self.points[frames], self.piece_slices, self.tcp[frames], self.ee[frames], self.ee_rotation[frames]
        )


class RobotSilhouette:
    """Convex-piece model of a twin robot's visual geometry, for rasterising its silhouette.

    Args:
        scene: A twin scene (only its model is read; its ``data`` is left alone).
        chunk_m: Size of the grid cells (in each body's frame) the meshes are cut into, metres: the hull
            of a piece overshoots the true silhouette only in concavities smaller than this.
        connected: Split each cell further into face-connected parts of one mesh (exact, many pieces);
            False merges everything of a body in a cell into one piece (coarse, few pieces: fast).
        directions: Directions used to reduce each piece to its extreme points.
        min_piece_extent_m: Pieces smaller than this (screws, LEDs) are dropped.
    """

    def __init__(
        self,
        scene: Scene,
        chunk_m: float = 0.025,
        connected: bool = True,
        directions: int = 96,
        min_piece_extent_m: float = 0.004,
    ) -> None:
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(scene.model)
        model = self.model
        dirs = _fibonacci_sphere(directions)
        bodies: list[int] = []
        local_points: list[np.ndarray] = []
        merged: dict[tuple[int, tuple[int, ...]], list[np.ndarray]] = {}
        for geom in range(model.ngeom):
            body = int(model.geom_bodyid[geom])
            if body not in scene.robot_body_ids:
                continue
            if int(model.geom_group[geom]) not in VISIBLE_GROUPS or model.geom_rgba[geom, 3] == 0:
                continue
            rotation = np.zeros(9)
            mujoco.mju_quat2Mat(rotation, model.geom_quat[geom])
            to_body = rotation.reshape(3, 3), model.geom_pos[geom].copy()
            if int(model.geom_type[geom]) == mujoco.mjtGeom.mjGEOM_MESH:
                vertices, faces = _welded_mesh(model, int(model.geom_dataid[geom]))
                vertices = vertices @ to_body[0].T + to_body[1]
            else:
                points = _primitive_points(int(model.geom_type[geom]), model.geom_size[geom])
                if points is None:
                    continue
                vertices, faces = points @ to_body[0].T + to_body[1], None
            if not connected or faces is None:
                cells = np.floor(vertices / chunk_m).astype(np.int64)
                for cell in np.unique(cells, axis=0):
                    merged.setdefault((body, tuple(cell)), []).append(vertices[(cells == cell).all(axis=1)])
                continue
            for piece in _chunks(vertices, faces, chunk_m):
                points = vertices[piece]
                if np.ptp(points, axis=0).max() >= min_piece_extent_m:
                    bodies.append(body)
                    local_points.append(_extreme_points(points, dirs))
        for (body, _), parts in merged.items():
            points = np.concatenate(parts)
            if np.ptp(points, axis=0).max() >= min_piece_extent_m:
                bodies.append(body)
                local_points.append(_extreme_points(points, dirs))
        self.piece_bodies = np.array(bodies)
        counts = np.array([len(p) for p in local_points])
        stops = np.cumsum(counts)
        self.piece_slices = np.stack([stops - counts, stops], axis=1)
        self._point_body = np.repeat(self.piece_bodies, counts)
        self._local = np.concatenate(local_points)
        self._finger_table = _finger_table(scene)
        hand = {model.body(ROBOT_PREFIX + name).id for name in scene.robot.gripper_bodies + scene.robot.finger_bodies}
        self.gripper_pieces = np.isin(self.piece_bodies, list(hand))
        """``(K,)`` bool: pieces of the gripper (its palm and fingers)."""
        self.finger_pieces = np.isin(self.piece_bodies, list(scene.finger_body_ids))
        """``(K,)`` bool: pieces of the fingers."""

    @property
    def num_points(self) -> int:
        return len(self._local)

    def pose(self, arm_qpos: np.ndarray, gripper: np.ndarray) -> PosedRobot:
        """Pose the robot frame by frame.

        Args:
            arm_qpos: ``(T, J)`` arm joint positions (rad).
            gripper: ``(T,)`` closure, 0 = open .. 1 = closed.
        """
        arm_qpos = np.atleast_2d(arm_qpos)
        gripper = np.broadcast_to(np.asarray(gripper, dtype=np.float64), (len(arm_qpos),))
        T = len(arm_qpos)
        points = np.empty((T, self.num_points, 3))
        tcp, ee = np.empty((T, 3)), np.empty((T, 3))
        ee_rotation = np.empty((T, 3, 3))
        finger_adr, finger_values = self._finger_table
        for t in range(T):
            self.data.qpos[:] = self.model.qpos0
            if len(finger_adr):
                self.data.qpos[finger_adr] = finger_qpos(finger_values, gripper[t])
            self.data.qpos[self.scene.arm_qpos_adr] = arm_qpos[t]
            mujoco.mj_kinematics(self.model, self.data)
            xpos = self.data.xpos[self._point_body]
            xmat = self.data.xmat[self._point_body].reshape(-1, 3, 3)
            points[t] = xpos + np.einsum("nij,nj->ni", xmat, self._local)
            tcp[t] = self.data.site_xpos[self.scene.tcp_site_id]
            ee[t] = self.data.site_xpos[self.scene.ee_site_id]
            ee_rotation[t] = self.data.site_xmat[self.scene.ee_site_id].reshape(3, 3)
        return PosedRobot(points, self.piece_slices, tcp, ee, ee_rotation)


def finger_qpos(finger_values: np.ndarray, closure: float) -> np.ndarray:
    """Finger joint values at ``closure`` (0 open .. 1 closed), interpolated in :func:`_finger_table`'s levels."""
    level = float(np.clip(closure, 0.0, 1.0)) * (GRIPPER_LEVELS - 1)
    low = min(int(level), GRIPPER_LEVELS - 2)
    weight = level - low
    return (1 - weight) * finger_values[low] + weight * finger_values[low + 1]


def _finger_table(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Non-arm robot joint qpos at :data:`GRIPPER_LEVELS` closures, found by simulating the gripper.

    Kinematics alone cannot place linkage grippers (the 2F-85's followers are held by equality
    constraints): the gripper is closed to each level with the arm held, and its joints read back.
    """
    model = scene.model
    arm = set(int(a) for a in scene.arm_qpos_adr)
    adr = []
    for joint in range(model.njnt):
        if int(model.jnt_bodyid[joint]) not in scene.robot_body_ids:
            continue
        if int(model.jnt_type[joint]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            continue
        if int(model.jnt_qposadr[joint]) not in arm:
            adr.append(int(model.jnt_qposadr[joint]))
    adr_array = np.array(adr, dtype=int)
    if not adr:
        return adr_array, np.zeros((GRIPPER_LEVELS, 0))
    key = (scene.robot.robot_type, tuple(adr))
    if key in _FINGER_CACHE:
        return adr_array, _FINGER_CACHE[key]
    # A private scene without table or cameras: the gripper closes on nothing.
    private = Scene(SceneConfig(scene.robot.robot_type, table_height_m=-10.0))
    values = np.empty((GRIPPER_LEVELS, len(adr)))
    for level, closure in enumerate(np.linspace(0.0, 1.0, GRIPPER_LEVELS)):
        private.reset(None, float(closure))
        private.step(0.6)
        values[level] = private.data.qpos[adr_array]
    private.close()
    _FINGER_CACHE[key] = values
    return adr_array, values


_FINGER_CACHE: dict[tuple[str, tuple[int, ...]], np.ndarray] = {}


def project_points(points: np.ndarray, K: np.ndarray, T_camera_from_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(..., 2)`` and camera depths ``(...)`` (metres) of world points ``(..., 3)``."""
    u, v, z = _project(points, K, T_camera_from_world)
    return np.stack([u, v], axis=-1), z


def _project(points: np.ndarray, K: np.ndarray, T_camera_from_world: np.ndarray) -> tuple[np.ndarray, ...]:
    """Pixel columns, rows and camera depths ``(...)`` of world points ``(..., 3)``, views of one array."""
    # A contiguous rotation and in-place arithmetic: several times faster on large point sets.
    camera = points @ np.ascontiguousarray(T_camera_from_world[:3, :3].T)
    camera += T_camera_from_world[:3, 3]
    u, v, z = camera[..., 0], camera[..., 1], camera[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u *= K[0, 0]
        u /= z
        u += K[0, 2]
        v *= K[1, 1]
        v /= z
        v += K[1, 2]
    return u, v, z


def rasterize(
    posed: PosedRobot,
    K: np.ndarray,
    T_camera_from_world: np.ndarray,
    width: int,
    height: int,
    frames: np.ndarray | None = None,
    pieces: np.ndarray | None = None,
) -> np.ndarray:
    """Robot silhouettes ``(F, height, width)`` bool for a camera with intrinsics ``K`` at that size.

    The full-image form of :func:`rasterize_window` (same arguments). Pieces with any point closer to the
    camera plane than :data:`MIN_DEPTH_M` are left out.
    """
    window, (x0, y0, x1, y1) = rasterize_window(posed, K, T_camera_from_world, width, height, frames, pieces)
    masks = np.zeros((len(window), height, width), dtype=bool)
    masks[:, y0:y1, x0:x1] = window.view(bool)
    return masks


def rasterize_window(
    posed: PosedRobot,
    K: np.ndarray,
    T_camera_from_world: np.ndarray,
    width: int,
    height: int,
    frames: np.ndarray | None = None,
    pieces: np.ndarray | None = None,
) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """:func:`rasterize`'s silhouettes inside a window of the image that holds all of them (the drawn
    pieces' projected bounds, clipped to the image).

    The image outside the window is empty; inside it the pixels are exactly :func:`rasterize`'s.
    Pieces behind the camera or outside the image cost nothing; each drawn piece is the convex hull of
    its projected points, filled (:mod:`rebot_lerobot.calibrate.raster`).

    Args:
        posed: The posed robot.
        K: Intrinsics for an image of ``width`` x ``height``.
        T_camera_from_world: Camera pose (4, 4).
        width: Image width, pixels.
        height: Image height, pixels.
        frames: Frames of ``posed`` to draw (default all).
        pieces: ``(K,)`` bool, which pieces to draw (default all).

    Returns:
        ``(F, y1 - y0, x1 - x0)`` uint8 masks (0 / 1) and the window ``(x0, y0, x1, y1)``, pixels.
    """
    points = posed.points if frames is None else posed.points[np.asarray(frames)]
    wanted = np.ones(len(posed.piece_slices), dtype=bool) if pieces is None else np.asarray(pieces, dtype=bool)
    u, v, draw, bounds = project_pieces(
        np.ascontiguousarray(points, dtype=np.float64), posed.piece_slices, K, T_camera_from_world, width, height,
        wanted, MIN_DEPTH_M,
    )  # fmt: skip
    x0, y0, x1, y1 = 0, 0, 0, 0
    if draw.any():
        x0, y0 = max(0, int(np.floor(bounds[0]))), max(0, int(np.floor(bounds[1])))
        x1, y1 = min(width, int(np.ceil(bounds[2])) + 1), min(height, int(np.ceil(bounds[3])) + 1)
    masks = np.zeros((len(points), y1 - y0, x1 - x0), dtype=np.uint8)
    fill_pieces(u, v, draw, posed.piece_slices, masks, x0, y0, 1)
    return masks, (x0, y0, x1, y1)


def render_robot(
    scene_or_type: Scene | str,
    camera: CameraCalibration,
    arm_qpos: np.ndarray,
    gripper: np.ndarray,
    silhouette: RobotSilhouette | None = None,
    rgb: bool = False,
    camera_name: str = "calib",
) -> tuple[np.ndarray, np.ndarray | None]:
    """Exact robot masks ``(T, H, W)`` bool from MuJoCo's segmentation pass (and RGB) for one calibration.

    Args:
        scene_or_type: A robot type (a scene with this camera is built and closed) or a scene whose
            config holds ``camera`` as ``camera_name``.
        camera: The calibration to render.
        arm_qpos: ``(T, J)`` arm joints (rad).
        gripper: ``(T,)`` closures; finger joints are set as :class:`RobotSilhouette` poses them.
        silhouette: Reused for its finger table when given.
        rgb: Also return the ``(T, H, W, 3)`` uint8 renders (table hidden).
        camera_name: The camera's name in the scene (in a given one; a built one names it so).

    Returns:
        Masks, and the renders or None.
    """
    own = isinstance(scene_or_type, str)
    scene = Scene(SceneConfig(scene_or_type, {camera_name: camera}, table_height_m=-10.0)) if own else scene_or_type
    try:
        finger_adr, finger_values = silhouette._finger_table if silhouette is not None else _finger_table(scene)
        masks = np.zeros((len(arm_qpos), camera.height, camera.width), dtype=bool)
        images = np.zeros((len(arm_qpos), camera.height, camera.width, 3), dtype=np.uint8) if rgb else None
        for t in range(len(arm_qpos)):
            scene.data.qpos[:] = scene.model.qpos0
            if len(finger_adr):
                scene.data.qpos[finger_adr] = finger_qpos(finger_values, gripper[t])
            scene.data.qpos[scene.arm_qpos_adr] = arm_qpos[t]
            mujoco.mj_forward(scene.model, scene.data)
            layer = scene.render(camera_name, hide_table=True, rgb=images is not None)  # masks only: one pass
            masks[t] = layer["robot_mask"]
            if images is not None:
                images[t] = layer["rgb"]
    finally:
        if own:
            scene.close()
    return masks, images


def render_robot_masks(
    scene_or_type: Scene | str,
    camera: CameraCalibration,
    arm_qpos: np.ndarray,
    gripper: np.ndarray,
    silhouette: RobotSilhouette | None = None,
    camera_name: str = "calib",
) -> np.ndarray:
    """Exact robot masks ``(T, H, W)`` bool of :func:`render_robot`."""
    return render_robot(scene_or_type, camera, arm_qpos, gripper, silhouette, camera_name=camera_name)[0]
