"""Simplified visual meshes: fewer faces drawn, the same physics, nearly the same image."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from rebot_lerobot.twin.camera import look_at_camera
from rebot_lerobot.twin.render_meshes import cache_dir, simplified_mesh
from rebot_lerobot.twin.scene import Scene, SceneConfig
from tests.helpers import psnr

pytestmark = pytest.mark.robot_models

PANDA = "franka_panda_robotiq_2f85"


def drawn_faces(model: mujoco.MjModel) -> int:
    return sum(
        int(model.mesh_facenum[model.geom_dataid[g]])
        for g in range(model.ngeom)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and model.geom_group[g] < 3
    )


def colliding_faces(model: mujoco.MjModel) -> list[int]:
    return [
        int(model.mesh_facenum[model.geom_dataid[g]])
        for g in range(model.ngeom)
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]


def test_simplified_panda_draws_fewer_faces_with_the_same_physics_and_image() -> None:
    camera = look_at_camera(np.array([1.0, -0.6, 0.8]), np.array([0.3, 0.0, 0.3]), 320, 240, 50.0)
    full = Scene(SceneConfig(PANDA, {"c": camera}, table_height_m=-0.5))
    simple = Scene(SceneConfig(PANDA, {"c": camera}, table_height_m=-0.5, max_visual_faces=2000))
    assert drawn_faces(simple.model) < 0.4 * drawn_faces(full.model)
    assert colliding_faces(simple.model) == colliding_faces(full.model)
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        np.testing.assert_array_equal(getattr(simple.model, field), getattr(full.model, field), err_msg=field)
    target = np.array([0.3, -0.2, 0.1, -2.0, 0.1, 2.0, 0.5])
    for scene in (full, simple):
        scene.set_arm_target(target)
        scene.set_gripper(1.0)
        scene.step(0.4)
    np.testing.assert_array_equal(simple.data.qpos, full.data.qpos)

    rgb_full, mask_full = full.render_layer("c")
    rgb_simple, mask_simple = simple.render_layer("c")
    assert mask_full.sum() > 2000
    assert (mask_full & mask_simple).sum() / (mask_full | mask_simple).sum() > 0.98
    ys, xs = np.nonzero(mask_full | mask_simple)
    box = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))
    assert psnr(rgb_full[box], rgb_simple[box]) > 28.0
    full.close()
    simple.close()


def test_simplified_meshes_are_cached_on_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import mujoco_menagerie

    spec = mujoco_menagerie.get("franka_emika_panda").spec("panda_nohand")
    root = Path(spec.modelfiledir) / spec.meshdir
    monkeypatch.setenv("REBOT_CACHE", str(tmp_path))
    simplified_mesh.cache_clear()
    vertices, faces = simplified_mesh(str(root / "link2.obj"), 500)
    assert len(faces) <= 500 and faces.max() < len(vertices)
    (stored,) = cache_dir().glob("*.npz")
    simplified_mesh.cache_clear()
    again = simplified_mesh(str(root / "link2.obj"), 500)
    assert again is not None and np.array_equal(again[1], faces)
    assert simplified_mesh(str(root / "link2.obj"), 10**6) is None  # already under the budget
    assert len(list(cache_dir().glob("*.npz"))) == 2 and stored.is_file()
    simplified_mesh.cache_clear()
