"""The object library: primitives, the SimplerEnv kitchen set, mesh files, and their physics in MuJoCo."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from rebot_lerobot.errors import RebotError
from rebot_lerobot.twin.objects import library_names, resolve_object
from rebot_lerobot.twin.primitives import COLOURS, PRIMITIVE_DENSITY_KG_M3, PRIMITIVE_NAMES
from rebot_lerobot.twin.scene_object import (
    COLLISION_CONDIM,
    COLLISION_FRICTION,
    COLLISION_GROUP,
    VISUAL_GROUP,
    ObjectError,
    SceneObject,
)
from rebot_lerobot.twin.simpler import SIMPLER_FOLDERS, SIMPLER_NAMES
from tests.conftest import SHARED, shared_path

SIMPLER_PHRASES = {
    "carrot": "carrot",
    "spoon": "spoon",
    "plate": "plate",
    "towel": "towel",
    "green_cube_3cm": "green cube",
    "yellow_cube_3cm": "yellow cube",
    "eggplant": "eggplant",
    "sink": "sink",
    "coke_can": "coke can",
    "pepsi_can": "pepsi can",
    "fanta_can": "fanta can",
    "sprite_can": "sprite can",
    "7up_can": "7up can",
    "apple": "apple",
    "orange": "orange",
    "sponge": "sponge",
}


@pytest.fixture(autouse=True, scope="module")
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Convert meshes into a fresh cache once per run: exercises conversion and keeps ~/.cache untouched."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("REBOT_CACHE", str(tmp_path_factory.mktemp("rebot_cache")))
        patch.setenv("REBOT_OBJECTS_ROOT", str(SHARED / "objects" / "simplerenv"))
        yield


def _simpler(name: str) -> SceneObject:
    """A SimplerEnv object, skipping the test when its files are not in ../shared."""
    shared_path("objects", "simplerenv", SIMPLER_FOLDERS[name])
    return resolve_object(name)


def _scene(obj: SceneObject, height_m: float = 0.0, **kwargs: object) -> tuple[mujoco.MjModel, mujoco.MjData]:
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2.0, 2.0, 0.1])
    obj.add_to(spec, "obj", np.array([0.1, -0.2, height_m]), **kwargs)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _lowest_point_z(model: mujoco.MjModel, data: mujoco.MjData, body_id: int) -> float:
    """Lowest world z of the body's collision geoms, in metres."""
    lowest = math.inf
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != body_id or model.geom_contype[g] == 0:
            continue
        pos, rot, size = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3), model.geom_size[g]
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_MESH:
            start, count = model.mesh_vertadr[model.geom_dataid[g]], model.mesh_vertnum[model.geom_dataid[g]]
            local = model.mesh_vert[start : start + count]
        elif kind == mujoco.mjtGeom.mjGEOM_BOX:
            local = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            angles = np.linspace(0, 2 * np.pi, 64, endpoint=False)
            ring = np.stack([np.cos(angles) * size[0], np.sin(angles) * size[0], np.zeros(64)], axis=1)
            axis = np.array([0.0, 0.0, size[1]])
            local = np.concatenate([ring - axis, ring + axis])
        else:  # sphere
            lowest = min(lowest, pos[2] - size[0])
            continue
        lowest = min(lowest, float((pos + local @ rot.T)[:, 2].min()))
    return lowest


# ------------------------------------------------------------------------------------------------ primitives


@pytest.mark.parametrize(
    ("spec", "kind", "size", "phrase", "colour"),
    [
        ("cube:0.03", "box", (0.03, 0.03, 0.03), "cube", None),
        ("cube:0.03:green", "box", (0.03, 0.03, 0.03), "green cube", "green"),
        ("box:0.25x0.25x0.1", "box", (0.25, 0.25, 0.1), "box", None),
        ("box:0.1x0.05x0.02:purple", "box", (0.1, 0.05, 0.02), "purple box", "purple"),
        ("cylinder:0.033x0.12", "cylinder", (0.066, 0.066, 0.12), "can", None),
        ("cylinder:0.02x0.1:red", "cylinder", (0.04, 0.04, 0.1), "red can", "red"),
        ("sphere:0.02", "sphere", (0.04, 0.04, 0.04), "ball", None),
        (" Sphere:0.02:Gray ", "sphere", (0.04, 0.04, 0.04), "grey ball", "grey"),
    ],
)
def test_primitive_specs_parse(spec: str, kind: str, size: tuple[float, ...], phrase: str, colour: str | None) -> None:
    obj = resolve_object(spec)
    assert obj.kind == kind and obj.phrase == phrase
    np.testing.assert_allclose(obj.size_m, size)
    if colour is not None:
        assert obj.rgba == COLOURS[colour]
    assert obj.resting_height_m() == 0.0


@pytest.mark.parametrize(
    "spec",
    [
        "cube:",
        "cube:abc",
        "cube:-0.03",
        "cube:0",
        "cube:nan",
        "cube:inf",
        "cube:0.03x0.03",
        "box:0.1x0.1",
        "cylinder:0.03",
        "sphere:0.02x0.02",
        "sphere:0.02:pink",
        "cube:0.03:green:big",
        "cube:100",
    ],
)
def test_bad_primitive_specs_raise(spec: str) -> None:
    with pytest.raises(ObjectError):
        resolve_object(spec)


def test_object_error_is_a_value_error_and_rebot_error() -> None:
    assert issubclass(ObjectError, ValueError) and issubclass(ObjectError, RebotError)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"size_m": [0.03, 0.03, 0.0]},
        {"size_m": [0.03, 0.03]},
        {"size_m": [0.03, -0.03, 0.03]},
        {"mass_kg": 0.0},
        {"mass_kg": float("nan")},
        {"kind": "torus"},
        {"phrase": " "},
        {"rgba": (1.0, 0.0, 0.0)},
        {"kind": "cylinder", "size_m": [0.03, 0.04, 0.1]},
        {"kind": "mesh"},
    ],
)
def test_scene_object_validation(kwargs: dict[str, object]) -> None:
    fields: dict[str, object] = {"name": "x", "phrase": "thing", "size_m": [0.03] * 3, "mass_kg": 0.1, **kwargs}
    with pytest.raises(ObjectError):
        SceneObject(**fields)


@pytest.mark.parametrize(
    ("name", "phrase"),
    [
        ("green_cube", "green cube"),
        ("yellow_cube", "yellow cube"),
        ("red_cube", "red cube"),
        ("blue_cube", "blue cube"),
        ("can", "red can"),
        ("ball", "blue ball"),
    ],
)
def test_builtin_primitives(name: str, phrase: str) -> None:
    obj = resolve_object(name)
    assert obj.name == name and obj.phrase == phrase
    assert name in library_names()


def test_primitive_mass_and_inertia_are_analytic() -> None:
    cube = resolve_object("green_cube")
    np.testing.assert_allclose(cube.size_m, [0.03] * 3)
    assert cube.mass_kg == pytest.approx(PRIMITIVE_DENSITY_KG_M3 * 0.03**3)
    can = resolve_object("cylinder:0.033x0.12")
    assert can.mass_kg == pytest.approx(PRIMITIVE_DENSITY_KG_M3 * math.pi * 0.033**2 * 0.12)
    ball = resolve_object("sphere:0.02")
    assert ball.mass_kg == pytest.approx(PRIMITIVE_DENSITY_KG_M3 * 4 / 3 * math.pi * 0.02**3)
    model, _ = _scene(cube)
    body = model.body("obj").id
    assert model.body_mass[body] == pytest.approx(cube.mass_kg)
    np.testing.assert_allclose(model.body_inertia[body], [cube.mass_kg * 2 * 0.03**2 / 12] * 3, rtol=1e-6)
    np.testing.assert_allclose(model.body_ipos[body], [0, 0, 0.015], atol=1e-9)


# ------------------------------------------------------------------------------------------ building geoms


def test_geoms_are_named_grouped_and_configured() -> None:
    spec = mujoco.MjSpec()
    resolve_object("green_cube").add_to(spec, "cube_a", np.array([0.0, 0.0, 0.0]))
    resolve_object("can").add_to(spec, "cube_b", np.array([0.2, 0.0, 0.0]), yaw_rad=math.pi / 2, free=False)
    model = spec.compile()
    for body_name in ("cube_a", "cube_b"):
        body = model.body(body_name).id
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
        assert geoms and all(model.geom(g).name.startswith(f"{body_name}/") for g in geoms)
        visual = [g for g in geoms if model.geom_contype[g] == 0]
        collision = [g for g in geoms if model.geom_contype[g] != 0]
        assert visual and collision
        assert all(model.geom_conaffinity[g] == 0 and model.geom_group[g] == VISUAL_GROUP for g in visual)
        for g in collision:
            assert model.geom_group[g] == COLLISION_GROUP and model.geom_condim[g] == COLLISION_CONDIM
            np.testing.assert_allclose(model.geom_friction[g], COLLISION_FRICTION)
    assert model.body("cube_a").jntnum[0] == 1 and model.body("cube_b").jntnum[0] == 0
    assert model.joint("cube_a/free").type[0] == mujoco.mjtJoint.mjJNT_FREE
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.xmat[model.body("cube_b").id].reshape(3, 3)[:, 0], [0, 1, 0], atol=1e-9)


def test_add_to_rejects_duplicate_names_and_bad_positions() -> None:
    spec = mujoco.MjSpec()
    cube = resolve_object("red_cube")
    cube.add_to(spec, "cube", np.zeros(3))
    with pytest.raises(ObjectError, match="already"):
        cube.add_to(spec, "cube", np.zeros(3))
    with pytest.raises(ObjectError, match="position"):
        cube.add_to(spec, "cube2", np.array([0.0, np.nan, 0.0]))


# ------------------------------------------------------------------------------------------------ library


def test_unknown_name_lists_known_names() -> None:
    with pytest.raises(ObjectError) as info:
        resolve_object("flux_capacitor")
    assert "green_cube" in str(info.value) and "known" in str(info.value)


def test_library_names_are_primitives_plus_present_assets() -> None:
    names = library_names()
    assert names[: len(PRIMITIVE_NAMES)] == list(PRIMITIVE_NAMES)
    assert set(names) <= set(PRIMITIVE_NAMES) | set(SIMPLER_NAMES)
    if (SHARED / "objects" / "simplerenv" / "bridge_carrot_generated_modified").is_dir():
        assert "carrot" in names


@pytest.mark.parametrize("name", list(PRIMITIVE_NAMES) + list(SIMPLER_NAMES))
def test_library_object_rests_stably_on_the_floor(name: str) -> None:
    obj = _simpler(name) if name in SIMPLER_NAMES else resolve_object(name)
    assert obj.phrase == (SIMPLER_PHRASES[name] if name in SIMPLER_NAMES else obj.phrase) and obj.phrase
    assert obj.mass_kg > 0 and np.all(obj.size_m > 0)
    model, data = _scene(obj, height_m=0.01, yaw_rad=0.4)
    body = model.body("obj").id
    assert model.body_mass[body] == pytest.approx(obj.mass_kg)
    lowest = math.inf
    for step in range(int(2.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        if data.time > 0.3 and step % 10 == 0:  # after the landing; sampled, the sink has 82 hulls
            lowest = min(lowest, _lowest_point_z(model, data, body))
    assert abs(data.xpos[body][2] - obj.resting_height_m()) < 0.005, f"{name} rests at z={data.xpos[body][2]:.4f}"
    assert np.linalg.norm(data.qvel[:3]) < 0.01, f"{name} still moving at {np.linalg.norm(data.qvel[:3]):.4f} m/s"
    assert lowest > -0.003, f"{name} sank {-lowest * 1000:.1f} mm into the floor"
    np.testing.assert_allclose(data.xpos[body][:2], [0.1, -0.2], atol=0.01)


def _squeeze_and_lift(obj: SceneObject, force_n: float = 20.0) -> tuple[float, float, float]:
    """Pinch ``obj`` between two box pads and lift 10 cm; returns (lift, deepest penetration, top speed) in m, m/s.

    The pads hang from a hand on a vertical slide joint (a dynamic body: friction cannot drag an object with a
    teleported mocap body). The scene uses elliptic friction cones with impratio 10, as the twin's scenes do.
    """
    spec = mujoco.MjSpec()
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1.0, 1.0, 0.1])
    obj.add_to(spec, "obj", np.zeros(3))
    z = max(float(obj.size_m[2]) / 2, 0.011)
    hand = spec.worldbody.add_body(name="hand", pos=[0.0, 0.0, z])
    hand.add_joint(name="lift", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], range=[-0.01, 0.3], damping=50)
    hand.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.005], mass=0.5, contype=0, conaffinity=0)
    spec.add_actuator(name="lift", target="lift", trntype=mujoco.mjtTrn.mjTRN_JOINT).set_to_position(kp=3000)
    half_width = float(obj.size_m[1]) / 2
    for side, sign in (("l", 1), ("r", -1)):
        finger = hand.add_body(name=f"finger_{side}", pos=[0.0, sign * (half_width + 0.01), 0.0])
        finger.add_joint(
            name=f"slide_{side}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, -sign, 0], range=[-0.01, 0.1], damping=20
        )
        finger.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 0.005, 0.01], mass=0.05, condim=4)
        actuator = spec.add_actuator(name=f"slide_{side}", target=f"slide_{side}", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_position(kp=2000)
        actuator.forcelimited = True
        actuator.forcerange = [-force_n, force_n]
    model = spec.compile()
    data = mujoco.MjData(model)
    body = model.body("obj").id
    for _ in range(250):
        mujoco.mj_step(model, data)
    data.ctrl[1:] = 0.1  # close past the object: the force limit sets the squeeze
    for _ in range(500):
        mujoco.mj_step(model, data)
    start_z, deepest, fastest = data.xpos[body][2], 0.0, 0.0
    for i in range(1250):
        data.ctrl[0] = 0.1 * min(1.0, i / 500)
        mujoco.mj_step(model, data)
        deepest = min([deepest] + [c.dist for c in data.contact[: data.ncon]])
        fastest = max(fastest, float(np.linalg.norm(data.qvel[:3])))
    return float(data.xpos[body][2] - start_z), -deepest, fastest


@pytest.mark.parametrize("name", ["green_cube", "can", "carrot", "coke_can", "spoon", "sponge"])
def test_squeezed_object_lifts_without_sinking_or_exploding(name: str) -> None:
    obj = _simpler(name) if name in SIMPLER_NAMES else resolve_object(name)
    lift, penetration, speed = _squeeze_and_lift(obj)
    assert lift > 0.09, f"{name} slipped: lifted {lift:.3f} m of 0.1 m"
    assert penetration < 0.003, f"{name}: pads sank {penetration * 1000:.1f} mm"
    assert speed < 0.3, f"{name} moved at {speed:.2f} m/s (lift speed is 0.2 m/s at most)"


@pytest.mark.parametrize("name", list(SIMPLER_NAMES))
def test_simpler_object_phrase_and_density(name: str) -> None:
    obj = _simpler(name)
    assert obj.phrase == SIMPLER_PHRASES[name] and obj.kind == "mesh"
    info: dict[str, dict] = {}
    for file in ("info_pick_custom_v0.json", "info_bridge_custom_v0.json"):
        info.update(json.loads((SHARED / "objects" / "simplerenv" / file).read_text()))
    folder = SIMPLER_FOLDERS[name]
    if folder in info:
        assert obj.density_kg_m3 == pytest.approx(info[folder]["density"])
    assert all(v.file.is_file() for v in obj.visual_meshes) and all(c.is_file() for c in obj.collision_meshes)


def test_carrot_matches_info_json_bbox() -> None:
    carrot = _simpler("carrot")
    info = json.loads((SHARED / "objects" / "simplerenv" / "info_bridge_custom_v0.json").read_text())
    bbox = info["bridge_carrot_generated_modified"]["bbox"]
    expected = (np.array(bbox["max"]) - np.array(bbox["min"])) * info["bridge_carrot_generated_modified"]["scales"][0]
    assert abs(carrot.size_m[0] - expected[0]) < 0.2 * expected[0]
    # Graspable by a WidowX 250 across its narrow side (finger gap about 3..7 cm).
    assert 0.025 <= min(carrot.size_m[:2]) <= 0.07


def test_cans_stand_upright_and_are_textured() -> None:
    can = _simpler("coke_can")
    assert can.size_m[2] > 0.11 and max(can.size_m[:2]) < 0.075  # 6.6 cm x 12.2 cm, axis vertical
    assert any(v.texture is not None and v.texture.suffix == ".png" for v in can.visual_meshes)
    model, _ = _scene(can)
    assert model.ntex >= 1 and model.mesh_texcoordnum.sum() > 0


def test_coke_can_renders_red_with_its_texture() -> None:
    can = _simpler("coke_can")
    spec = mujoco.MjSpec()
    can.add_to(spec, "can", np.zeros(3))
    spec.worldbody.add_light(pos=[0, -0.5, 0.5], dir=[0, 1, -1])
    spec.worldbody.add_camera(name="cam", pos=[0, -0.25, 0.06], xyaxes=[1, 0, 0, 0, 0, 1])
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    try:
        renderer = mujoco.Renderer(model, 64, 64)
    except Exception as exc:  # no EGL/OSMesa context on this machine
        pytest.skip(f"offscreen rendering unavailable: {exc}")
    try:
        renderer.update_scene(data, camera="cam")
        image = renderer.render().astype(np.float64)
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, camera="cam")
        segmentation = renderer.render()
    finally:
        renderer.close()
    geom_ids = segmentation[..., 0]
    visual = {g for g in range(model.ngeom) if model.geom(g).name.startswith("can/visual")}
    mask = np.isin(geom_ids, list(visual))
    assert mask.mean() > 0.1  # the can fills a good part of the view
    mean = image[mask].mean(axis=0)
    assert mean[0] > 1.5 * mean[2] and mean[0] > 1.3 * mean[1], f"coke can is not red: mean RGB {mean}"


# ------------------------------------------------------------------------------------------------ mesh files


def _box_mesh(extents: tuple[float, float, float]) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents)


@pytest.mark.parametrize("suffix", [".glb", ".dae", ".ply"])
def test_converted_mesh_is_scaled_to_its_longest_side(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"toy_block{suffix}"
    _box_mesh((1.0, 0.5, 0.25)).export(path)
    obj = resolve_object(f"{path}@0.05")
    assert obj.kind == "mesh" and obj.phrase == "toy block"
    np.testing.assert_allclose(obj.size_m, [0.05, 0.025, 0.0125], rtol=1e-3)
    assert obj.mass_kg == pytest.approx(500.0 * 0.05 * 0.025 * 0.0125, rel=1e-3)
    assert all(Path(c).suffix == ".obj" for c in obj.collision_meshes)
    assert resolve_object(f"{path}@0.05").collision_meshes == obj.collision_meshes  # served from the cache
    model, data = _scene(obj, height_m=0.01)
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert abs(data.xpos[model.body("obj").id][2]) < 0.002


def test_obj_path_is_loaded_directly(tmp_path: Path) -> None:
    path = tmp_path / "brick.obj"
    mesh = _box_mesh((0.04, 0.02, 0.01))
    mesh.apply_translation([0.3, 0.2, 0.5])  # off-centre on purpose: the origin must still be the bottom centre
    mesh.export(path)
    obj = resolve_object(str(path))
    assert obj.collision_meshes == [path] and obj.visual_meshes[0].file == path
    np.testing.assert_allclose(obj.size_m, [0.04, 0.02, 0.01], atol=1e-6)
    scaled = resolve_object(f"{path}@0.08")
    np.testing.assert_allclose(scaled.size_m, [0.08, 0.04, 0.02], atol=1e-6)
    assert scaled.mesh_scale == pytest.approx(2.0)
    model, data = _scene(scaled, height_m=0.005)
    for _ in range(500):
        mujoco.mj_step(model, data)
    body = model.body("obj").id
    assert abs(data.xpos[body][2]) < 0.002 and _lowest_point_z(model, data, body) > -0.002
    np.testing.assert_allclose(data.xpos[body][:2], [0.1, -0.2], atol=0.005)


def test_missing_or_unsupported_mesh_files_raise(tmp_path: Path) -> None:
    with pytest.raises(ObjectError, match="not found"):
        resolve_object(str(tmp_path / "nothing.glb"))
    junk = tmp_path / "junk.glb"
    junk.write_bytes(b"not a mesh")
    with pytest.raises(ObjectError):
        resolve_object(str(junk))
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    with pytest.raises(ObjectError, match="flat"):
        resolve_object(str(flat))
