"""A task's twin: the robot, table, camera and objects of a :class:`TaskSpec`, and their placement per seed.

Objects are built once (``rebot_lerobot.twin.scene.Scene``); ``place`` moves them for a new episode
by writing their free joints, so a reset never recompiles the model. Roles: the source object is
the scene's ``object`` body (the one grasped), the target object or the fixture (the sink) its
``container`` body.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from lerobot_env_rebot.look import Look
from lerobot_env_rebot.success import Target, surface_height
from lerobot_env_rebot.tasks import ObjectChoice, TaskSpec
from rebot_lerobot.twin.objects import ObjectError, SceneObject, resolve_object
from rebot_lerobot.twin.scene import CONTAINER_BODY, OBJECT_BODY, PlacedObject, Scene, SceneConfig

TABLE_HEIGHT_M = 0.0
"""SimplerEnv's Bridge scenes: the WidowX stands on the table top."""
DROP_CLEARANCE_M = 0.002


def resolve_choice(choice: ObjectChoice) -> tuple[SceneObject, bool]:
    """The task object and whether it is the SimplerEnv asset (``False``: its primitive fallback)."""
    try:
        return resolve_object(choice.name), True
    except ObjectError:
        return resolve_object(choice.fallback), False


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


@dataclass
class TaskScene:
    """The compiled twin of a task and what it needs per episode.

    Attributes:
        spec: The task.
        scene: The twin.
        source: The source object.
        container: The target object or the fixture.
        composite_container: Whether the container's pixels come from the sim layer (``False`` for
            the sink, which the real background shows).
        target: Where the source must go (set by :meth:`after_settle`).
    """

    spec: TaskSpec
    scene: Scene
    source: SceneObject
    container: SceneObject | None
    composite_container: bool
    target: Target | None = None

    @property
    def source_half_height_m(self) -> float:
        return float(self.source.size_m[2]) / 2

    def _set_free(self, role: str, xyz: np.ndarray, yaw: float) -> None:
        model, data = self.scene.model, self.scene.data
        adr = int(model.jnt_qposadr[model.body_jntadr[self.scene.object_body_ids[role]]])
        data.qpos[adr : adr + 3] = xyz
        data.qpos[adr + 3 : adr + 7] = _yaw_quat(yaw)
        data.qvel[int(model.jnt_dofadr[model.body_jntadr[self.scene.object_body_ids[role]]]) :][:6] = 0.0

    def sample_placement(self, rng: np.random.Generator) -> tuple[np.ndarray, float, np.ndarray | None]:
        """Source (x, y), source yaw and target (x, y) (``None`` for a region task) for one episode."""
        spec = self.spec
        if spec.source_grid_m:
            source_xy = np.array(spec.source_grid_m[int(rng.integers(len(spec.source_grid_m)))])
            target_xy = None
        else:
            corners = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]], dtype=np.float64) * spec.placement_half_m
            corners += np.array(spec.placement_center_m)
            pairs = [(i, j) for i in range(4) for j in range(4) if i != j]
            i, j = pairs[int(rng.integers(len(pairs)))]
            source_xy, target_xy = corners[i], corners[j] + rng.uniform(-spec.jitter_m, spec.jitter_m, 2)
        source_xy = source_xy + rng.uniform(-spec.jitter_m, spec.jitter_m, 2)
        yaw = float(spec.yaw_choices_rad[int(rng.integers(len(spec.yaw_choices_rad)))])
        yaw += float(rng.uniform(-spec.yaw_jitter_rad, spec.yaw_jitter_rad))
        return source_xy, yaw, target_xy

    def _rest_height(self, xy: np.ndarray, yaw: float) -> float:
        """Highest surface under the source's footprint at (x, y, yaw): a hole (the sink's drain) under its
        centre must not put it inside what it rests on."""
        half = self.source.size_m[:2] / 2
        c, s = np.cos(yaw), np.sin(yaw)
        offsets = [(i * half[0], j * half[1]) for i in (-1, 0, 1) for j in (-1, 0, 1)]
        points = [xy + np.array([c * dx - s * dy, s * dx + c * dy]) for dx, dy in offsets]
        exclude = self.scene.object_body_ids[OBJECT_BODY]
        return max(surface_height(self.scene, point, exclude_body=exclude) for point in points)

    def place(self, rng: np.random.Generator) -> None:
        """Put the objects where this episode's seed says, resting just above what is below them."""
        scene = self.scene
        source_xy, yaw, target_xy = self.sample_placement(rng)
        if target_xy is not None and self.container is not None:
            self._set_free(CONTAINER_BODY, np.array([*target_xy, scene.config.table_height_m]), 0.0)
        self._set_free(OBJECT_BODY, np.array([*source_xy, 5.0]), yaw)  # out of the way of the ray
        mujoco.mj_forward(scene.model, scene.data)
        z = self._rest_height(source_xy, yaw) + DROP_CLEARANCE_M
        self._set_free(OBJECT_BODY, np.array([*source_xy, z]), yaw)
        mujoco.mj_forward(scene.model, scene.data)

    def after_settle(self) -> None:
        """Measure the target once the objects rest."""
        scene, spec = self.scene, self.spec
        source = scene.object_body_ids[OBJECT_BODY]
        allowed = frozenset()
        if CONTAINER_BODY in scene.object_body_ids:
            allowed = frozenset({int(scene.model.body_rootid[scene.object_body_ids[CONTAINER_BODY]])})
        if spec.target_region is not None:
            x, y, hx, hy = spec.target_region
            center = np.array([x, y])
            top = surface_height(scene, center, exclude_body=source)
            self.target = Target(center, np.array([hx, hy]), top, top - 0.05, allowed)
            return
        assert self.container is not None
        body = scene.object_body_ids[CONTAINER_BODY]
        rotation = scene.data.xmat[body].reshape(3, 3)
        half_xy = np.abs(rotation[:2, :2]) @ (self.container.size_m[:2] / 2)
        center = scene.data.xpos[body][:2].copy()
        top = surface_height(scene, center, exclude_body=source)
        self.target = Target(center, half_xy, top, float(scene.data.xpos[body][2]), allowed)


def build_task_scene(spec: TaskSpec, look: Look) -> TaskScene:
    """Resolve the task's objects (SimplerEnv assets, else primitives) and compile its twin."""
    source, _ = resolve_choice(spec.source)
    placed = [PlacedObject(source, np.array([*spec.placement_center_m, TABLE_HEIGHT_M]), 0.0, OBJECT_BODY)]
    container, composite_container = None, True
    if spec.target is not None:
        container, _ = resolve_choice(spec.target)
        placed.append(PlacedObject(container, np.array([0.3, 0.1, TABLE_HEIGHT_M]), 0.0, CONTAINER_BODY))
    elif spec.fixture is not None:
        choice, x, y, yaw = spec.fixture
        container, real = resolve_choice(choice)
        if not real and spec.target_region is not None:  # a flat mat where the basket would be
            x, y, yaw = spec.target_region[0], spec.target_region[1], 0.0
        composite_container = not real
        placed.append(PlacedObject(container, np.array([x, y, TABLE_HEIGHT_M]), yaw, CONTAINER_BODY))
    config = SceneConfig(
        spec.robot_type,
        dict(look.cameras),
        table_height_m=TABLE_HEIGHT_M,
        objects=placed,
        table_texture=not look.real,
    )
    return TaskScene(spec, Scene(config), source, container, composite_container)
