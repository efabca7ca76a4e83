"""Grasp and success, as SimplerEnv defines them, on the twin's physics state.

* **grasp**: both fingers touch the source object (``Scene.object_in_gripper_contact``); the env
  reports it per step (``grasped``) and latched (``grasped_ever``: held by both fingers at some step).
* **on target** (SimplerEnv's ``src_on_target``): the source's centre is within the target's
  half-diagonal + 3 mm of the target's centre in x-y, the source's bottom is at most 2 cm above the
  target's top (and not below its bottom), and the source touches nothing but the target, the
  robot or the target's fixture (not the table).
* **success**: on target, released (no finger touches it and the gripper is commanded open) and
  at rest (slower than 5 cm/s).

For a target region (the eggplant's basket) the region's half extents stand for the target's and
its top is the surface found straight below its centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from rebot_lerobot.twin.scene import Scene

XY_TOLERANCE_M = 0.003
Z_TOLERANCE_M = 0.02
REST_SPEED_M_S = 0.05


@dataclass(frozen=True)
class Target:
    """Where the source must go.

    Attributes:
        center_xy_m: Target centre (x, y) in metres.
        half_xy_m: Half extents (x, y) of its footprint, metres.
        top_z_m: Height of its top surface, metres.
        bottom_z_m: Height of its bottom, metres.
        allowed_bodies: Root body ids the source may touch besides the robot.
    """

    center_xy_m: np.ndarray
    half_xy_m: np.ndarray
    top_z_m: float
    bottom_z_m: float
    allowed_bodies: frozenset[int]


@dataclass(frozen=True)
class Evaluation:
    """One step's figures (see the module docstring)."""

    grasped: bool
    on_target: bool
    released: bool
    at_rest: bool
    xy_distance_m: float
    height_above_target_m: float
    touches_other: bool

    @property
    def success(self) -> bool:
        return self.on_target and self.released and self.at_rest


def source_bottom_center(scene: Scene, half_height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Bottom point and centre (3,) of the source object in its current pose (body origin = bottom centre)."""
    body = scene.object_body_ids["object"]
    origin = scene.data.xpos[body]
    up = scene.data.xmat[body].reshape(3, 3)[:, 2]
    center = origin + up * half_height_m
    return center - np.array([0.0, 0.0, half_height_m]), center


def surface_height(scene: Scene, xy: np.ndarray, exclude_body: int = -1) -> float:
    """Height of the first table or object surface straight below (x, y) from 1 m up, looking past the robot.

    Falls back to the table height when nothing is hit.
    """
    geomgroup = np.zeros(6, dtype=np.uint8)
    geomgroup[1] = geomgroup[3] = 1  # the table and object collision geoms
    geom = np.zeros(1, dtype=np.int32)
    z = 1.0
    down = np.array([0.0, 0.0, -1.0])
    for _ in range(16):
        start = np.array([xy[0], xy[1], z])
        distance = mujoco.mj_ray(scene.model, scene.data, start, down, geomgroup, 1, exclude_body, geom)
        if distance < 0:
            break
        z -= distance
        if int(scene.model.geom_bodyid[geom[0]]) not in scene.robot_body_ids:
            return float(z)
        z -= 1e-4  # a robot link: look on below it
    return float(scene.config.table_height_m)


def _source_contacts(scene: Scene) -> tuple[set[int], set[int]]:
    """Root bodies and finger bodies in contact with the source object."""
    model, data = scene.model, scene.data
    source = scene.object_body_ids["object"]
    roots, fingers = set(), set()
    for contact in data.contact[: data.ncon]:
        b1, b2 = int(model.geom_bodyid[contact.geom1]), int(model.geom_bodyid[contact.geom2])
        for mine, other in ((b1, b2), (b2, b1)):
            if int(model.body_rootid[mine]) == source and int(model.body_rootid[other]) != source:
                roots.add(int(model.body_rootid[other]))
                if other in scene.finger_body_ids:
                    fingers.add(other)
    return roots, fingers


def evaluate(scene: Scene, target: Target, source_half_height_m: float, gripper_open: bool) -> Evaluation:
    """Grasp, placement and release of the source object now."""
    bottom, center = source_bottom_center(scene, source_half_height_m)
    xy_distance = float(np.linalg.norm(center[:2] - target.center_xy_m))
    height = float(bottom[2] - target.top_z_m)
    roots, fingers = _source_contacts(scene)
    robot_roots = {int(scene.model.body_rootid[b]) for b in scene.robot_body_ids}
    touches_other = bool(roots - robot_roots - target.allowed_bodies)
    xy_ok = xy_distance <= float(np.linalg.norm(target.half_xy_m)) + XY_TOLERANCE_M
    z_ok = bottom[2] >= target.bottom_z_m - 1e-3 and height <= Z_TOLERANCE_M
    body = scene.object_body_ids["object"]
    velocity = np.zeros(6)
    mujoco.mj_objectVelocity(scene.model, scene.data, mujoco.mjtObj.mjOBJ_BODY, body, velocity, 0)
    return Evaluation(
        grasped=scene.object_in_gripper_contact(),
        on_target=bool(xy_ok and z_ok and not touches_other),
        released=not fingers and gripper_open,
        at_rest=float(np.linalg.norm(velocity[3:])) < REST_SPEED_M_S,
        xy_distance_m=xy_distance,
        height_above_target_m=height,
        touches_other=touches_other,
    )
