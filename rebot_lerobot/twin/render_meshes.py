"""Simplified visual meshes for the layers composited over real video: the robot in fewer triangles.

DROID's Panda with its Robotiq 2F-85 draws 198k triangles of visual meshes. On a CPU renderer (EGL over
Mesa's llvmpipe) their vertex work, not the pixels, sets the cost: 40-52 ms per 320x192 colour pass,
where the 11k-triangle WidowX takes 7-11 ms at 640x480. Quadric decimation (``fast-simplification``, through
trimesh) toward ``max_faces`` per mesh (198k -> 77k triangles drawn at 2000, 20-23 ms per pass) leaves the
silhouette and the shading nearly as they were at these sizes (``tests/test_render_meshes.py`` bounds the
difference). Only geoms that do not collide are drawn with a simplified mesh, and a body whose inertia came
from its geoms keeps the one the file's meshes gave, so physics is unchanged.

Results are cached in memory and on disk (``$REBOT_CACHE/render_meshes`` or
``~/.cache/rebot_lerobot/render_meshes``), keyed by the file's bytes and ``max_faces``.
"""

from __future__ import annotations

import functools
import hashlib
import os
import uuid
from pathlib import Path

import mujoco
import numpy as np

CACHE_VERSION = 2
"""Bumped when the simplification changes, so old cache entries are not read."""

MAX_AREA_CHANGE = 0.01
"""Largest relative change of a mesh's surface area that a simplification may make (Panda links: 0.7% at most)."""


def cache_dir() -> Path:
    """``$REBOT_CACHE/render_meshes`` or ``~/.cache/rebot_lerobot/render_meshes``."""
    base = os.environ.get("REBOT_CACHE")
    return (Path(base).expanduser() if base else Path.home() / ".cache" / "rebot_lerobot") / "render_meshes"


@functools.lru_cache(maxsize=512)
def simplified_mesh(path: str, max_faces: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Vertices ``(N, 3)`` float64 (the file's units) and faces ``(M, 3)`` int32 of the mesh file at ``path``
    decimated to ``max_faces`` faces, or to twice, four times ... as many where fewer would change its area by
    more than :data:`MAX_AREA_CHANGE`; ``None`` when it has no more than ``max_faces`` already or no such
    simplification has fewer faces than it."""
    data = Path(path).read_bytes()
    key = hashlib.sha1(data + f"|{max_faces}|{CACHE_VERSION}".encode()).hexdigest()
    cached = cache_dir() / f"{key}.npz"
    if cached.is_file():
        with np.load(cached) as stored:
            return (stored["vertices"], stored["faces"]) if len(stored["faces"]) else None
    import trimesh

    mesh = trimesh.load(path, force="mesh", process=True)
    # Menagerie's OBJ files repeat a corner for each normal and texture coordinate it has: merged by position,
    # the triangles form the connected surface decimation needs (a soup of triangles would fall apart).
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    vertices, faces = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int32)
    result = None
    budget = max_faces
    # Some meshes lose their shape at the budget (the 2F-85's base: -18.7% of its area at 2000 faces, -0.6% at
    # 4000): the budget is doubled until the area stays within MAX_AREA_CHANGE, else the mesh is kept.
    while budget < len(mesh.faces):
        simple = mesh.simplify_quadric_decimation(face_count=budget)
        if abs(simple.area / mesh.area - 1.0) <= MAX_AREA_CHANGE:
            vertices, faces = np.asarray(simple.vertices, dtype=np.float64), np.asarray(simple.faces, dtype=np.int32)
            result = vertices, faces
            break
        budget *= 2
    cached.parent.mkdir(parents=True, exist_ok=True)
    partial = cached.with_name(f".{cached.stem}.{uuid.uuid4().hex[:8]}.npz")  # other processes may write it too
    np.savez(partial, vertices=vertices, faces=faces)
    os.replace(partial, cached)
    return result


def simplify_visual_meshes(spec: mujoco.MjSpec, max_faces: int) -> int:
    """In ``spec`` (as loaded from its file, before it is attached elsewhere), draw every file mesh of more
    than ``max_faces`` faces with its simplification in the geoms that do not collide.

    A mesh only such geoms use is replaced; one that colliding geoms use too is kept for them, and the
    others are given a simplified copy (``<name>_render``). A body without its own ``<inertial>`` (its mass
    and inertia come from its geoms) is given the one its geoms give with the file's meshes.

    Returns:
        How many meshes were simplified.
    """
    drawn: dict[str, list[mujoco.MjsGeom]] = {}
    colliding: set[str] = set()
    for geom in spec.geoms:
        if geom.type != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        if geom.contype or geom.conaffinity:
            colliding.add(geom.meshname)
        else:
            drawn.setdefault(geom.meshname, []).append(geom)
    _freeze_geom_inertias(spec, [g for geoms in drawn.values() for g in geoms])
    root = Path(spec.modelfiledir) / spec.meshdir
    simplified = 0
    for mesh in list(spec.meshes):
        if not mesh.file or mesh.name not in drawn:
            continue
        simple = simplified_mesh(str((root / mesh.file).resolve()), max_faces)
        if simple is None:
            continue
        vertices, faces = simple
        target = mesh
        if mesh.name in colliding:
            target = spec.add_mesh(name=f"{mesh.name}_render", scale=mesh.scale, refpos=mesh.refpos,
                                   refquat=mesh.refquat, inertia=mesh.inertia)  # fmt: skip
            for geom in drawn[mesh.name]:
                geom.meshname = target.name
        target.file = ""
        target.uservert = vertices.ravel()
        target.userface = faces.ravel()
        simplified += 1
    return simplified


def _freeze_geom_inertias(spec: mujoco.MjSpec, geoms: list[mujoco.MjsGeom]) -> None:
    """Give each body of ``geoms`` that has no ``<inertial>`` the inertial its geoms give now."""
    bodies = {geom.parent.name: geom.parent for geom in geoms if not geom.parent.explicitinertial}
    if not bodies:
        return
    model = spec.copy().compile()
    for name, body in bodies.items():
        index = model.body(name).id
        body.explicitinertial = True
        body.mass = float(model.body_mass[index])
        body.ipos = model.body_ipos[index].copy()
        body.iquat = model.body_iquat[index].copy()
        body.inertia = model.body_inertia[index].copy()
