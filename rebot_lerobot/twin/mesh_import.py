"""Objects from mesh files given by path: OBJ and binary STL read by MuJoCo, other formats converted.

:func:`load_mesh` measures an OBJ or binary STL with trimesh and lets MuJoCo read the file itself (scaled,
rotated into its settled pose and shifted by the geom transform); GLB, GLTF, DAE, PLY and ASCII STL files go
through :func:`~rebot_lerobot.twin.mesh_convert.convert_mesh` into the cache. Units are metres, kilograms.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import mujoco
import numpy as np

from rebot_lerobot.twin.hulls import convex_hull, rotate_hull, settle_rotation
from rebot_lerobot.twin.mesh_convert import cache_key, cache_root, convert_mesh, object_from_meta, save_texture
from rebot_lerobot.twin.scene_object import DEFAULT_RGBA, ObjectError, SceneObject, VisualMesh

MESH_DENSITY_KG_M3 = 500.0
"""Density of a mesh given by path, applied to the volume of its convex hull (hulls overestimate volume, so a
lower-than-solid density keeps masses plausible)."""

MESH_SUFFIXES = (".obj", ".stl", ".glb", ".gltf", ".dae", ".ply")
_DIRECT_SUFFIXES = (".obj", ".stl")


def _is_binary_stl(path: Path) -> bool:
    """MuJoCo reads binary STL only; a binary STL's size is 84 + 50 bytes per triangle."""
    size = path.stat().st_size
    if size < 84:
        return False
    with open(path, "rb") as f:
        header = f.read(84)
    return size == 84 + 50 * int.from_bytes(header[80:84], "little")


def _obj_texture(path: Path) -> Path | None:
    """The ``map_Kd`` image of an OBJ's first material, if the OBJ has texture coordinates and the image exists."""
    text = path.read_text(encoding="utf-8", errors="replace")
    if not re.search(r"^vt\s", text, flags=re.MULTILINE):
        return None
    mtl = re.search(r"^mtllib\s+(.+?)\s*$", text, flags=re.MULTILINE)
    if mtl is None or not (path.parent / mtl.group(1)).is_file():
        return None
    mtl_text = (path.parent / mtl.group(1)).read_text(encoding="utf-8", errors="replace")
    image = re.search(r"^\s*map_Kd\s+(?:-\S+\s+\S+\s+)*(.+?)\s*$", mtl_text, flags=re.MULTILINE)
    if image is None or not (path.parent / image.group(1)).is_file():
        return None
    return path.parent / image.group(1)


def _direct_mesh(path: Path, longest_side_m: float | None) -> SceneObject:
    """An OBJ or binary STL MuJoCo reads itself; trimesh only measures it."""
    import trimesh

    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise ObjectError(f"cannot read mesh {path}: {exc}") from exc
    points = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if len(points) == 0:
        raise ObjectError(f"mesh {path} has no vertices")
    scale = 1.0 if longest_side_m is None else longest_side_m / float(np.ptp(points, axis=0).max())
    hull = convex_hull(points * scale)
    if hull is None:
        raise ObjectError(f"mesh {path} is flat: no convex hull for collision")
    settle = settle_rotation([hull])
    hull = rotate_hull(hull, settle)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, settle.ravel())
    lower, upper = hull.vertices.min(axis=0), hull.vertices.max(axis=0)
    shift = -np.array([(lower[0] + upper[0]) / 2, (lower[1] + upper[1]) / 2, lower[2]])
    texture = _obj_texture(path) if path.suffix.lower() == ".obj" else None
    if texture is not None and texture.suffix.lower() != ".png":
        # MuJoCo reads PNG textures only: keep a PNG copy in the cache.
        folder = cache_root() / cache_key([texture], {"texture": True})
        folder.mkdir(parents=True, exist_ok=True)
        from PIL import Image

        png = folder / "texture.png"
        if not png.is_file():
            save_texture(Image.open(texture), png)
        texture = png
    return SceneObject(
        name=path.stem,
        phrase=path.stem.replace("_", " ").replace("-", " ").strip() or "object",
        size_m=upper - lower,
        mass_kg=MESH_DENSITY_KG_M3 * hull.volume,
        kind="mesh",
        visual_meshes=[VisualMesh(file=path, texture=texture, rgba=(1, 1, 1, 1) if texture else DEFAULT_RGBA)],
        collision_meshes=[path],
        mesh_scale=scale,
        mesh_quat=quat,
        mesh_offset_m=shift,
        collision_volume_m3=hull.volume,
        com_m=hull.com + shift,
        inertia_kgm2=hull.inertia * MESH_DENSITY_KG_M3,
        source=str(path),
    )


def load_mesh(path: str | Path, longest_side_m: float | None = None) -> SceneObject:
    """An object from a mesh file.

    OBJ and binary STL files are read by MuJoCo directly (an OBJ keeps its ``map_Kd`` texture); GLB, GLTF, DAE,
    PLY and ASCII STL are converted with trimesh into the cache, with their textures. The collision geometry is
    the convex hull; the mass is :data:`MESH_DENSITY_KG_M3` times the hull volume. The mesh is assumed z-up; it is
    tilted into the pose it settles in on a plane.

    Args:
        path: The mesh file.
        longest_side_m: Scale so the bounding box's longest side is this many metres; None keeps the file's units
            (which must then be metres).

    Returns:
        The object, named and phrased after the file name (``red_mug.glb`` -> ``"red mug"``).

    Raises:
        ObjectError: The file is missing, of an unsupported type, unreadable or flat.
    """
    path = Path(path).expanduser()
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ObjectError(f"mesh {path}: unsupported type {suffix!r}, expected one of {MESH_SUFFIXES}")
    if not path.is_file():
        raise ObjectError(f"mesh file not found: {path}")
    if longest_side_m is not None and not (math.isfinite(longest_side_m) and longest_side_m > 0):
        raise ObjectError(f"mesh {path}: size must be positive metres, got {longest_side_m}")
    if suffix == ".obj" or (suffix == ".stl" and _is_binary_stl(path)):
        return _direct_mesh(path, longest_side_m)
    folder, meta = convert_mesh(path.resolve(), None, None, None, longest_side_m, (1.0, 0.0, 0.0, 0.0))
    phrase = path.stem.replace("_", " ").replace("-", " ").strip() or "object"
    return object_from_meta(path.stem, phrase, folder, meta, MESH_DENSITY_KG_M3, None)
