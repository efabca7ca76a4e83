"""Mesh conversion into the cache: mesh files (and collision meshes) become MuJoCo-ready OBJ and PNG files.

:func:`convert_mesh` reads a visual mesh with trimesh (parts, UVs, materials, textures), scales and rotates it,
tilts it into the pose its convex hulls settle in, shifts the bottom centre to the origin, and writes the
collision hulls, visual parts, textures and a ``meta.json`` (size, volume, centre of mass, unit-density inertia)
into ``cache_root() / <sha1>``, keyed by the source files' bytes and the parameters. :func:`object_from_meta`
turns a cache folder into a :class:`~rebot_lerobot.twin.scene_object.SceneObject`. Units are metres.

The OBJ reader and writer here are small on purpose, not trimesh's: trimesh's OBJ loader returns the parts of a
convex decomposition in reverse order and duplicates vertices that carry several normals or texture
coordinates, which changes the hull vertex order and so the last digits of masses and inertias; trimesh's OBJ
exporter writes texture coordinates with the vertices' precision, not 6 digits, and adds material references.
Either would change what MuJoCo reads from the cache.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rebot_lerobot.twin.hulls import combine_hulls, convex_hull, quat_to_matrix, rotate_hull, settle_rotation
from rebot_lerobot.twin.scene_object import DEFAULT_RGBA, ObjectError, SceneObject, VisualMesh

MAX_TEXTURE_PX = 1024
"""Textures larger than this (on the longest side) are downscaled in the cache; 4096 px textures cost memory and
load time and add nothing at the 640 x 480 the twin renders at."""

_CACHE_VERSION = 2


def cache_root() -> Path:
    """The mesh cache folder: ``$REBOT_CACHE/meshes`` or ``~/.cache/rebot_lerobot/meshes``."""
    base = os.environ.get("REBOT_CACHE")
    root = Path(base).expanduser() if base else Path.home() / ".cache" / "rebot_lerobot"
    return root / "meshes"


def _read_obj_parts(path: Path) -> list[np.ndarray]:
    """Vertex sets of each object (``o``/``g`` section) of an OBJ file.

    SimplerEnv's collision files hold a convex decomposition as separate objects; MuJoCo would merge them
    into one mesh (one hull), so they are split here.
    """
    verts: list[list[float]] = []
    parts: list[set[int]] = []
    current: set[int] = set()
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            if line.startswith("v "):
                verts.append([float(t) for t in line.split()[1:4]])
            elif line.startswith("f "):
                for token in line.split()[1:]:
                    index = int(token.split("/")[0])
                    current.add(index - 1 if index > 0 else len(verts) + index)
            elif line.startswith(("o ", "g ")) and current:
                parts.append(current)
                current = set()
    if current:
        parts.append(current)
    points = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    if not parts:
        return [points]
    return [points[sorted(p)] for p in parts]


@dataclass
class _VisualPart:
    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    image: Any
    rgba: tuple[float, float, float, float]


def _material_colour(material: Any) -> tuple[Any, tuple[float, float, float, float]]:
    """(texture image or None, RGBA in [0, 1]) of a trimesh PBR or simple material."""
    image = getattr(material, "baseColorTexture", None)
    if image is None:
        image = getattr(material, "image", None)
    factor = getattr(material, "baseColorFactor", None)
    if factor is None:
        factor = getattr(material, "diffuse", None)
    if factor is None:
        return image, (1.0, 1.0, 1.0, 1.0)
    arr = np.asarray(factor, dtype=np.float64).reshape(-1)
    if np.issubdtype(np.asarray(factor).dtype, np.integer) or arr.max() > 1.0:
        arr = arr / 255.0
    if arr.size == 3:
        arr = np.append(arr, 1.0)
    return image, tuple(float(c) for c in np.clip(arr[:4], 0.0, 1.0))


def _load_visual_parts(path: Path, texture: Path | None) -> list[_VisualPart]:
    """Triangle meshes of a visual file with scene transforms applied, their UVs, images and colours."""
    import trimesh  # heavy import, only needed when converting
    from PIL import Image
    from trimesh.visual.color import ColorVisuals
    from trimesh.visual.texture import TextureVisuals

    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise ObjectError(f"cannot read mesh {path}: {exc}") from exc
    items: list[tuple[np.ndarray, Any]] = []
    if isinstance(loaded, trimesh.Scene):
        for node in loaded.graph.nodes_geometry:
            transform, geom_name = loaded.graph[node]
            geom = loaded.geometry[geom_name]
            if isinstance(geom, trimesh.Trimesh) and len(geom.faces):
                items.append((np.asarray(transform), geom))
    elif isinstance(loaded, trimesh.Trimesh) and len(loaded.faces):
        items.append((np.eye(4), loaded))
    if not items:
        raise ObjectError(f"mesh {path} has no triangles")
    override = Image.open(texture) if texture is not None else None
    parts = []
    for transform, geom in items:
        vertices = np.asarray(geom.vertices, dtype=np.float64) @ transform[:3, :3].T + transform[:3, 3]
        uv, image, rgba = None, None, DEFAULT_RGBA
        visual = geom.visual
        if isinstance(visual, TextureVisuals):
            uv = None if visual.uv is None else np.asarray(visual.uv, dtype=np.float64)
            image, rgba = _material_colour(visual.material)
        elif isinstance(visual, ColorVisuals):
            rgba = tuple(float(c) / 255.0 for c in visual.main_color)
        if override is not None:
            image, rgba = override, (1.0, 1.0, 1.0, 1.0)
        if uv is None or len(uv) != len(vertices):
            uv, image = None, None
        parts.append(_VisualPart(vertices, np.asarray(geom.faces, dtype=np.int64), uv, image, rgba))
    return parts


def _group_parts(parts: list[_VisualPart]) -> list[_VisualPart]:
    """Merge parts that share a material, so e.g. the sink's 82 pieces become a few visual geoms."""
    groups: dict[tuple, list[_VisualPart]] = {}
    for part in parts:
        key = (id(part.image) if part.image is not None else None, tuple(np.round(part.rgba, 3)), part.uv is None)
        groups.setdefault(key, []).append(part)
    merged = []
    for members in groups.values():
        offsets = np.cumsum([0] + [len(p.vertices) for p in members[:-1]])
        merged.append(
            _VisualPart(
                vertices=np.concatenate([p.vertices for p in members]),
                faces=np.concatenate([p.faces + o for p, o in zip(members, offsets, strict=True)]),
                uv=None if members[0].uv is None else np.concatenate([p.uv for p in members]),
                image=members[0].image,
                rgba=members[0].rgba,
            )
        )
    return merged


def _write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray | None = None) -> None:
    """Write a triangle mesh as OBJ (``v``, optional ``vt`` sharing the vertex indices, ``f``)."""
    # One %-format over the whole array: several times faster than np.savetxt's row loop on 70k-vertex meshes.
    one_based = np.asarray(faces, dtype=np.int64) + 1
    # The header keeps the module name files were first written by, so converted files stay byte-identical.
    chunks = ["# written by rebot_lerobot.twin.objects\n"]
    chunks.append(("v %.7f %.7f %.7f\n" * len(vertices)) % tuple(np.asarray(vertices, dtype=np.float64).ravel()))
    if uv is not None:
        chunks.append(("vt %.6f %.6f\n" * len(uv)) % tuple(np.asarray(uv, dtype=np.float64)[:, :2].ravel()))
        chunks.append(("f %d/%d %d/%d %d/%d\n" * len(faces)) % tuple(np.repeat(one_based, 2, axis=1).ravel()))
    else:
        chunks.append(("f %d %d %d\n" * len(faces)) % tuple(one_based.ravel()))
    path.write_text("".join(chunks), encoding="ascii")


def save_texture(image: Any, path: Path) -> tuple[float, float, float]:
    """Save an image as an RGB PNG no larger than :data:`MAX_TEXTURE_PX`; returns its mean colour in [0, 1]."""
    from PIL import Image

    rgb = image.convert("RGB")
    if max(rgb.size) > MAX_TEXTURE_PX:
        factor = MAX_TEXTURE_PX / max(rgb.size)
        rgb = rgb.resize((max(1, round(rgb.width * factor)), max(1, round(rgb.height * factor))), Image.BILINEAR)
    rgb.save(path, compress_level=1)  # fast to write; the cache trades disk for conversion time
    mean = np.asarray(rgb.resize((16, 16)), dtype=np.float64).reshape(-1, 3).mean(axis=0) / 255.0
    return tuple(float(c) for c in mean)


def cache_key(paths: list[Path], params: dict[str, Any]) -> str:
    """Cache folder name: SHA-1 of the files' names and bytes, the parameters and the cache version."""
    digest = hashlib.sha1()
    for path in paths:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    digest.update(json.dumps({**params, "version": _CACHE_VERSION}, sort_keys=True).encode())
    return digest.hexdigest()


def convert_mesh(
    visual: Path,
    collision: Path | None,
    texture: Path | None,
    scale: float | None,
    longest_side_m: float | None,
    rest_quat: tuple[float, float, float, float],
) -> tuple[Path, dict[str, Any]]:
    """Convert a mesh (and its collision mesh) into MuJoCo-ready files in the cache; returns (folder, meta).

    Vertices are scaled (by ``scale``, or so the visual bounding box's longest side is ``longest_side_m``),
    rotated by ``rest_quat`` and then by the tilt the hull settles into on a plane
    (:func:`~rebot_lerobot.twin.hulls.settle_rotation`), and shifted so the collision bounding box's bottom
    centre is the origin.
    """
    inputs = [p for p in (visual, collision, texture) if p is not None]
    params = {"scale": scale, "longest_side_m": longest_side_m, "rest_quat": list(rest_quat)}
    folder = cache_root() / cache_key(inputs, params)
    meta_path = folder / "meta.json"
    if meta_path.is_file():
        return folder, json.loads(meta_path.read_text())

    rot = quat_to_matrix(rest_quat)
    parts = _group_parts(_load_visual_parts(visual, texture))
    if longest_side_m is not None:
        all_verts = np.concatenate([p.vertices for p in parts])
        scale = longest_side_m / float(np.ptp(all_verts, axis=0).max())
    factor = 1.0 if scale is None else float(scale)
    for part in parts:
        part.vertices = (part.vertices * factor) @ rot.T
    if collision is not None:
        point_sets = [(pts * factor) @ rot.T for pts in _read_obj_parts(collision)]
    else:
        point_sets = [np.concatenate([p.vertices for p in parts])]

    hulls = [h for h in (convex_hull(pts) for pts in point_sets) if h is not None]
    if not hulls:
        raise ObjectError(f"mesh {collision or visual} is flat or empty: no convex hull for collision")
    union = convex_hull(np.concatenate([h.vertices for h in hulls])) if len(hulls) > 1 else hulls[0]
    # A convex decomposition of a nearly convex object (an apple in 14 pieces) collides as well as one hull and
    # costs less; a container (the sink) must keep its pieces or it would become a solid block.
    if union is not None and union.volume <= 1.25 * sum(h.volume for h in hulls):
        hulls = [union]
    settle = settle_rotation(hulls)
    hulls = [rotate_hull(h, settle) for h in hulls]
    for part in parts:
        part.vertices = part.vertices @ settle.T

    lower = np.min([h.vertices.min(axis=0) for h in hulls], axis=0)
    upper = np.max([h.vertices.max(axis=0) for h in hulls], axis=0)
    shift = -np.array([(lower[0] + upper[0]) / 2, (lower[1] + upper[1]) / 2, lower[2]])
    volume, com, inertia = combine_hulls(hulls)

    cache_root().mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=cache_root()))
    try:
        collision_files = []
        for i, h in enumerate(hulls):
            _write_obj(tmp / f"collision{i}.obj", h.vertices + shift, h.faces)
            collision_files.append(f"collision{i}.obj")
        visual_meta = []
        colours = []
        for i, part in enumerate(parts):
            entry: dict[str, Any] = {"file": f"visual{i}.obj", "texture": None, "rgba": list(part.rgba)}
            _write_obj(tmp / entry["file"], part.vertices + shift, part.faces, part.uv)
            colour = part.rgba[:3]
            if part.image is not None:
                entry["texture"] = f"texture{i}.png"
                mean = save_texture(part.image, tmp / entry["texture"])
                colour = tuple(m * c for m, c in zip(mean, part.rgba[:3], strict=True))
            colours.append((len(part.faces), colour))
            visual_meta.append(entry)
        # The nominal colour is that of the part with the most triangles.
        main = max(colours, key=lambda c: c[0])[1]
        meta = {
            "version": _CACHE_VERSION,
            "source": str(visual),
            "scale": factor,
            "size_m": (upper - lower).tolist(),
            "volume_m3": volume,
            "com_m": (com + shift).tolist(),
            "inertia_per_density": inertia.tolist(),
            "rgba": [*main, 1.0],
            "visual": visual_meta,
            "collision": collision_files,
        }
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
        if folder.exists():  # left by an interrupted older run without meta.json
            shutil.rmtree(folder, ignore_errors=True)
        try:
            tmp.rename(folder)
        except OSError:  # another process converted the same mesh meanwhile; use its copy
            shutil.rmtree(tmp, ignore_errors=True)
            meta = json.loads(meta_path.read_text())
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder, meta


def object_from_meta(
    name: str, phrase: str, folder: Path, meta: dict[str, Any], density: float, rgba: tuple[float, ...] | None
) -> SceneObject:
    """The object of a cache folder and its ``meta.json``, with mass and inertia at ``density`` kg/m^3."""
    volume = float(meta["volume_m3"])
    return SceneObject(
        name=name,
        phrase=phrase,
        size_m=np.array(meta["size_m"]),
        mass_kg=density * volume,
        rgba=tuple(rgba) if rgba is not None else tuple(meta["rgba"]),
        kind="mesh",
        visual_meshes=[
            VisualMesh(
                file=folder / v["file"],
                texture=None if v["texture"] is None else folder / v["texture"],
                rgba=tuple(v["rgba"]),
            )
            for v in meta["visual"]
        ],
        collision_meshes=[folder / c for c in meta["collision"]],
        collision_volume_m3=volume,
        com_m=np.array(meta["com_m"]),
        inertia_kgm2=np.array(meta["inertia_per_density"]) * density,
        source=meta["source"],
    )
