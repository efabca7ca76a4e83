"""Convex hulls of point sets, their mass properties, and the tilt a set of hulls settles into on a plane.

Hulls are computed by MuJoCo's own qhull, so they are the hulls MuJoCo collides with. Mass properties are at
unit density (volume in m^3, inertia in kg m^2 per kg/m^3); :func:`settle_rotation` drops the hulls on a plane
in a short simulation and returns the tilt they come to rest in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from rebot_lerobot.twin.scene_object import (
    COLLISION_CONDIM,
    COLLISION_FRICTION,
    COLLISION_SOLIMP,
    COLLISION_SOLREF,
    MAX_HULL_VERTICES,
)


@dataclass
class Hull:
    """A convex hull computed by MuJoCo (qhull), with unit-density mass properties.

    Attributes:
        vertices: ``(n, 3)`` hull vertices in the input frame.
        faces: ``(m, 3)`` triangles indexing ``vertices``.
        volume: Volume in m^3.
        com: ``(3,)`` centroid.
        inertia: ``(3, 3)`` inertia about the centroid at density 1 kg/m^3.
    """

    vertices: np.ndarray
    faces: np.ndarray
    volume: float
    com: np.ndarray
    inertia: np.ndarray


def quat_to_matrix(quat_wxyz: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (w, x, y, z), by MuJoCo's ``mju_quat2Mat``."""
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat_wxyz, dtype=np.float64))
    return out.reshape(3, 3)


def convex_hull(points: np.ndarray) -> Hull | None:
    """Convex hull and mass properties of a point set, or None when the points are flat or too few.

    MuJoCo's own qhull does the work: it is the hull MuJoCo will collide with, and it keeps scipy out of the
    dependencies.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) < 4 or np.any(np.ptp(points, axis=0) < 1e-6):
        return None
    spec = mujoco.MjSpec()
    spec.add_mesh(
        name="hull",
        uservert=points.ravel().tolist(),
        maxhullvert=MAX_HULL_VERTICES,
        inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX,
    )
    spec.worldbody.add_body(name="hull").add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="hull", density=1.0)
    try:
        model = spec.compile()
    except ValueError:
        return None
    # Compiled vertices live in the mesh's inertial frame; mesh_pos/mesh_quat map them back to the input frame.
    start, count = model.mesh_vertadr[0], model.mesh_vertnum[0]
    rot = quat_to_matrix(model.mesh_quat[0])
    verts = model.mesh_pos[0] + model.mesh_vert[start : start + count] @ rot.T
    adr = model.mesh_graphadr[0]
    nvert, nface = int(model.mesh_graph[adr]), int(model.mesh_graph[adr + 1])
    global_ids = model.mesh_graph[adr + 2 + nvert : adr + 2 + 2 * nvert]
    faces = model.mesh_graph[adr + 2 + 3 * nvert + 3 * nface : adr + 2 + 3 * nvert + 6 * nface].reshape(-1, 3)
    remap = np.full(count, -1, dtype=np.int64)
    remap[global_ids] = np.arange(nvert)
    body_rot = quat_to_matrix(model.body_iquat[1])
    return Hull(
        vertices=verts[global_ids],
        faces=remap[faces],
        volume=float(model.body_mass[1]),
        com=model.body_ipos[1].copy(),
        inertia=body_rot @ np.diag(model.body_inertia[1]) @ body_rot.T,
    )


def combine_hulls(hulls: list[Hull]) -> tuple[float, np.ndarray, np.ndarray]:
    """Total volume, centroid and unit-density inertia (about the centroid) of several hulls."""
    volume = sum(h.volume for h in hulls)
    com = sum(h.volume * h.com for h in hulls) / volume
    inertia = np.zeros((3, 3))
    for h in hulls:
        d = h.com - com
        inertia += h.inertia + h.volume * (d @ d * np.eye(3) - np.outer(d, d))
    return volume, com, inertia


def settle_rotation(hulls: list[Hull]) -> np.ndarray:
    """Tilt (3, 3) that turns the hulls into the orientation they come to rest in when dropped on a plane.

    A bounding box's bottom is not always a stable pose: an orange or an eggplant rolls over and a spoon rocks
    onto its bowl. Baking the settled tilt into the mesh makes the resting orientation the one MuJoCo keeps, so
    an object placed at its bottom centre stays put. The yaw it picks up while rolling is removed.
    """
    lowest = min(float(h.vertices[:, 2].min()) for h in hulls)
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[10.0, 10.0, 0.1])
    body = spec.worldbody.add_body(name="probe", pos=[0.0, 0.0, 0.001 - lowest])
    body.add_freejoint()
    for i, h in enumerate(hulls):
        spec.add_mesh(name=f"hull{i}", uservert=h.vertices.ravel().tolist(), maxhullvert=MAX_HULL_VERTICES)
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=f"hull{i}",
            density=1000.0,
            friction=list(COLLISION_FRICTION),
            condim=COLLISION_CONDIM,
            solref=list(COLLISION_SOLREF),
            solimp=list(COLLISION_SOLIMP),
        )
    model = spec.compile()
    data = mujoco.MjData(model)
    for _ in range(1500):  # 3 s: long enough for a fruit to roll into its dip
        mujoco.mj_step(model, data)
    rot = data.xmat[1].reshape(3, 3).copy()
    yaw = math.atan2(rot[1, 0], rot[0, 0])
    c, s = math.cos(-yaw), math.sin(-yaw)
    tilt = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ rot
    # Below a degree the pose was already at rest; keep the modelled orientation exactly.
    if np.degrees(math.acos(min(1.0, float(tilt[2, 2])))) < 1.0:
        return np.eye(3)
    return tilt


def rotate_hull(h: Hull, rot: np.ndarray) -> Hull:
    """The hull rotated by ``rot`` (3, 3) about the input frame's origin, with its mass properties."""
    return Hull(h.vertices @ rot.T, h.faces, h.volume, rot @ h.com, rot @ h.inertia @ rot.T)
