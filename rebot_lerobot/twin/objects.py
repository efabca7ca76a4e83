"""The object library: the objects the digital twin puts where the real robot grasped and released.

An object is a :class:`SceneObject`: the noun phrase used in language instructions, its size and mass,
and the geometry to build MuJoCo geoms from. Objects come from four places, all through
:func:`resolve_object`:

* built-in primitives by name: ``green_cube``, ``yellow_cube``, ``red_cube``, ``blue_cube``, ``can``, ``ball``;
* primitive specs: ``cube:0.03``, ``box:0.25x0.25x0.1``, ``cylinder:0.033x0.12`` (radius x height),
  ``sphere:0.02`` (radius), each optionally followed by ``:colour`` (``cube:0.03:green``);
* the SimplerEnv kitchen set (``../shared/objects/simplerenv`` or ``$REBOT_OBJECTS_ROOT``) by friendly name:
  ``carrot``, ``spoon``, ``plate``, ``towel``, ``eggplant``, ``coke_can``, ... (see :func:`library_names`);
* a mesh file: ``path/to/mesh.obj`` or ``.stl`` (loaded by MuJoCo directly), ``.glb``, ``.gltf``, ``.dae``,
  ``.ply`` (converted to OBJ with trimesh), optionally ``path@0.12`` to scale the longest side to 0.12 m.

Conventions:
    * Units are metres, kilograms, radians.
    * The body origin of every object is the **bottom centre** of its axis-aligned bounding box in the
      resting orientation, so ``add_to(spec, name, position)`` with ``position[2] = z`` rests the object on
      a surface at height ``z``; :meth:`SceneObject.resting_height_m` is therefore always 0.
    * Meshes are tilted into the pose their hull settles in when dropped on a plane (an orange rolls onto its
      flat side, a spoon rocks onto its bowl), so an object placed at its bottom centre stays put.
    * Collision geoms are convex (primitives or convex hulls), in geom group 3; visual geoms are in group 2
      with ``contype = conaffinity = 0``. Every geom, mesh, material and texture name starts with
      ``body_name + "/"`` so a segmentation render can find the object's pixels.
    * Grasps hold best with ``option.cone = elliptic`` and ``option.impratio = 10`` in the scene (pyramidal cones
      let cans and the eggplant creep out of a 20 N pinch); those are scene options, not set here.
    * Converted meshes are cached in ``~/.cache/rebot_lerobot/meshes/<sha1>/`` (``$REBOT_CACHE/meshes`` when
      ``REBOT_CACHE`` is set), keyed by the source files' bytes, the scale and the resting rotation.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from rebot_lerobot.errors import RebotError


class ObjectError(RebotError, ValueError):
    """An object spec is malformed, names an unknown object, or its mesh cannot be used."""


PRIMITIVE_KINDS = ("box", "cylinder", "sphere")
"""Primitive geometry kinds; ``"mesh"`` is the fourth kind."""

KINDS = (*PRIMITIVE_KINDS, "mesh")

COLOURS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.80, 0.10, 0.10, 1.0),
    "green": (0.10, 0.65, 0.15, 1.0),
    "blue": (0.10, 0.25, 0.80, 1.0),
    "yellow": (0.95, 0.80, 0.10, 1.0),
    "orange": (0.95, 0.45, 0.05, 1.0),
    "purple": (0.45, 0.15, 0.60, 1.0),
    "white": (0.92, 0.92, 0.92, 1.0),
    "black": (0.05, 0.05, 0.05, 1.0),
    "grey": (0.50, 0.50, 0.50, 1.0),
}
"""Colour names accepted in primitive specs (``gray`` is accepted for ``grey``), as RGBA in [0, 1]."""

DEFAULT_RGBA = (0.60, 0.60, 0.60, 1.0)

PRIMITIVE_DENSITY_KG_M3 = 600.0
"""Density of every primitive (box, cylinder, sphere): about that of wood or a hollow plastic toy, so a 3 cm cube
weighs 16 g and a 6.6 cm x 12 cm can 0.25 kg; light enough for either gripper to lift."""

MESH_DENSITY_KG_M3 = 500.0
"""Density of a mesh given by path, applied to the volume of its convex hull (hulls overestimate volume, so a
lower-than-solid density keeps masses plausible)."""

COLLISION_FRICTION = (1.0, 0.005, 0.0001)
"""Sliding, torsional, rolling friction of collision geoms: high sliding friction so a two-finger grasp holds."""

COLLISION_CONDIM = 4
"""Contact dimensionality: 4 adds torsional friction, which stops a pinched object spinning about the finger axis."""

COLLISION_SOLREF = (0.01, 1.0)
"""Stiffer than MuJoCo's default (0.02, 1) so squeezed objects do not sink into the fingers; the time constant
stays above 2x the usual 2 ms timestep, which MuJoCo needs for stability."""

COLLISION_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
"""High impedance reached within 1 mm of penetration: a firm contact that neither sinks nor explodes."""

VISUAL_GROUP = 2
COLLISION_GROUP = 3

MAX_HULL_VERTICES = 128
"""Vertex cap of each collision hull: plenty for household objects and keeps collision checks cheap."""

MAX_TEXTURE_PX = 1024
"""Textures larger than this (on the longest side) are downscaled in the cache; 4096 px textures cost memory and
load time and add nothing at the 640 x 480 the twin renders at."""

MESH_SUFFIXES = (".obj", ".stl", ".glb", ".gltf", ".dae", ".ply")
_DIRECT_SUFFIXES = (".obj", ".stl")
_CACHE_VERSION = 2

_PRIMITIVE_RE = re.compile(r"^(cube|box|cylinder|sphere):([^:]+)(?::([a-z]+))?$")

# Friendly name -> (primitive spec, phrase).
_PRIMITIVE_LIBRARY: dict[str, tuple[str, str]] = {
    "green_cube": ("cube:0.03:green", "green cube"),
    "yellow_cube": ("cube:0.03:yellow", "yellow cube"),
    "red_cube": ("cube:0.03:red", "red cube"),
    "blue_cube": ("cube:0.03:blue", "blue cube"),
    "can": ("cylinder:0.033x0.12:red", "red can"),
    "ball": ("sphere:0.025:blue", "blue ball"),
}

# Cans are modelled lying down with their axis along +y (the SimplerEnv meshes); a +90 degree turn about x
# stands them upright.
_UPRIGHT_FROM_Y = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)


@dataclass(frozen=True)
class _SimplerEntry:
    """One object of the SimplerEnv kitchen set.

    Attributes:
        folder: Folder name under the objects root; also the key in the ``info_*.json`` files.
        phrase: Instruction noun phrase.
        rgba: Fallback colour (and the object's nominal colour).
        rest_quat: Rotation (w, x, y, z) from the mesh frame to the resting orientation.
        visual: Visual mesh file in the folder.
        texture: Texture image that replaces the visual mesh's own (for meshes without materials).
    """

    folder: str
    phrase: str
    rgba: tuple[float, float, float, float]
    rest_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    visual: str = "textured.dae"
    texture: str | None = None


_SIMPLER_LIBRARY: dict[str, _SimplerEntry] = {
    "carrot": _SimplerEntry("bridge_carrot_generated_modified", "carrot", COLOURS["orange"]),
    "spoon": _SimplerEntry("bridge_spoon_generated_modified", "spoon", COLOURS["grey"]),
    "plate": _SimplerEntry("bridge_plate_objaverse", "plate", COLOURS["white"]),
    "towel": _SimplerEntry("table_cloth_generated_shorter", "towel", COLOURS["blue"]),
    "green_cube_3cm": _SimplerEntry("green_cube_3cm", "green cube", COLOURS["green"]),
    "yellow_cube_3cm": _SimplerEntry("yellow_cube_3cm", "yellow cube", COLOURS["yellow"]),
    # The eggplant ships no textured.dae: its collision mesh has UVs and is used as the visual mesh.
    "eggplant": _SimplerEntry(
        "eggplant", "eggplant", COLOURS["purple"], visual="collision.obj", texture="eggtexturenew.png"
    ),
    "sink": _SimplerEntry("sink", "sink", COLOURS["grey"]),
    "coke_can": _SimplerEntry("coke_can", "coke can", COLOURS["red"], _UPRIGHT_FROM_Y),
    "pepsi_can": _SimplerEntry("pepsi_can", "pepsi can", COLOURS["blue"], _UPRIGHT_FROM_Y),
    "fanta_can": _SimplerEntry("fanta_can", "fanta can", COLOURS["orange"], _UPRIGHT_FROM_Y),
    "sprite_can": _SimplerEntry("sprite_can", "sprite can", COLOURS["green"], _UPRIGHT_FROM_Y),
    "7up_can": _SimplerEntry("7up_can", "7up can", COLOURS["green"], _UPRIGHT_FROM_Y),
    "apple": _SimplerEntry("apple", "apple", COLOURS["red"]),
    "orange": _SimplerEntry("orange", "orange", COLOURS["orange"]),
    "sponge": _SimplerEntry("sponge", "sponge", COLOURS["yellow"]),
}

PRIMITIVE_NAMES = tuple(_PRIMITIVE_LIBRARY)
"""Names of the built-in primitives (always available)."""

SIMPLER_NAMES = tuple(_SIMPLER_LIBRARY)
"""Friendly names of the SimplerEnv kitchen set (available when its files are present)."""

SIMPLER_FOLDERS = {name: entry.folder for name, entry in _SIMPLER_LIBRARY.items()}
"""Friendly name -> folder of the SimplerEnv kitchen set (the folder name is also its key in the info files)."""

_INFO_FILES = ("info_bridge_custom_v0.json", "info_pick_custom_v0.json")


@dataclass(frozen=True)
class VisualMesh:
    """One visual mesh of a mesh object.

    Attributes:
        file: Mesh file MuJoCo reads (OBJ with texture coordinates when ``texture`` is set, or STL).
        texture: PNG texture image, or None for a plain colour.
        rgba: Material colour; multiplies the texture when there is one.
    """

    file: Path
    texture: Path | None = None
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


@dataclass(eq=False)  # numpy fields make field-wise equality ambiguous; objects compare by identity
class SceneObject:
    """An object the twin can place, with what MuJoCo needs to build it.

    The body origin is the bottom centre of the bounding box (see the module docstring).

    Attributes:
        name: Library key or spec, e.g. ``"carrot"`` or ``"cube:0.03:green"``.
        phrase: Noun phrase used in language instructions, e.g. ``"green cube"``.
        size_m: ``(3,)`` bounding box extents (x, y, z) in metres, in the resting orientation.
        mass_kg: Mass in kilograms.
        rgba: Nominal colour (RGBA in [0, 1]): the primitive's colour, a mesh's fallback colour.
        kind: ``"box"``, ``"cylinder"``, ``"sphere"`` or ``"mesh"``. A cylinder's ``size_m`` is
            ``(2r, 2r, h)``, a sphere's ``(2r, 2r, 2r)``.
        visual_meshes: Visual meshes (mesh kind only).
        collision_meshes: Convex collision mesh files (mesh kind only); MuJoCo collides with their hulls.
        mesh_scale: Uniform scale MuJoCo applies to the mesh files.
        mesh_quat: ``(4,)`` rotation (w, x, y, z) applied to the scaled mesh vertices to put the mesh in its resting
            orientation (identity for cached conversions, whose vertices are already rotated).
        mesh_offset_m: ``(3,)`` offset added to the rotated mesh vertices to put the bounding box bottom centre at
            the origin (zero for cached conversions, whose vertices are already there).
        collision_volume_m3: Total volume of the collision geoms in cubic metres (sets their density); computed
            for primitives when None.
        com_m: ``(3,)`` centre of mass in the body frame in metres; computed for primitives when None.
        inertia_kgm2: ``(3, 3)`` inertia tensor about the centre of mass in kg m^2; computed for primitives (and
            as the bounding box's for meshes) when None.
        source: Where the object came from (file or folder), for messages.
    """

    name: str
    phrase: str
    size_m: np.ndarray
    mass_kg: float
    rgba: tuple[float, float, float, float] = DEFAULT_RGBA
    kind: str = "box"
    visual_meshes: list[VisualMesh] = field(default_factory=list)
    collision_meshes: list[Path] = field(default_factory=list)
    mesh_scale: float = 1.0
    mesh_quat: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    mesh_offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    collision_volume_m3: float | None = None
    com_m: np.ndarray | None = None
    inertia_kgm2: np.ndarray | None = None
    source: str = ""

    def __post_init__(self) -> None:
        if not self.name:
            raise ObjectError("object name is empty")
        if not self.phrase or not self.phrase.strip():
            raise ObjectError(f"object {self.name!r}: phrase is empty")
        if self.kind not in KINDS:
            raise ObjectError(f"object {self.name!r}: unknown kind {self.kind!r}, expected one of {KINDS}")
        self.size_m = np.asarray(self.size_m, dtype=np.float64)
        if self.size_m.shape != (3,) or not np.all(np.isfinite(self.size_m)) or np.any(self.size_m <= 0):
            raise ObjectError(f"object {self.name!r}: size_m must be 3 positive numbers (metres), got {self.size_m}")
        if not (math.isfinite(self.mass_kg) and self.mass_kg > 0):
            raise ObjectError(f"object {self.name!r}: mass_kg must be positive, got {self.mass_kg}")
        if len(self.rgba) != 4 or not all(0.0 <= c <= 1.0 for c in self.rgba):
            raise ObjectError(f"object {self.name!r}: rgba must be 4 numbers in [0, 1], got {self.rgba}")
        self.rgba = tuple(float(c) for c in self.rgba)
        self.mesh_offset_m = np.asarray(self.mesh_offset_m, dtype=np.float64).reshape(3)
        self.mesh_quat = np.asarray(self.mesh_quat, dtype=np.float64).reshape(4)
        if not np.isclose(np.linalg.norm(self.mesh_quat), 1.0, atol=1e-6):
            raise ObjectError(f"object {self.name!r}: mesh_quat must be a unit quaternion, got {self.mesh_quat}")
        if not (math.isfinite(self.mesh_scale) and self.mesh_scale > 0):
            raise ObjectError(f"object {self.name!r}: mesh_scale must be positive, got {self.mesh_scale}")
        sx, sy, sz = self.size_m
        if self.kind == "cylinder" and not math.isclose(sx, sy, rel_tol=1e-9):
            raise ObjectError(f"object {self.name!r}: a cylinder's x and y sizes (its diameter) must be equal")
        if self.kind == "sphere" and not (math.isclose(sx, sy, rel_tol=1e-9) and math.isclose(sx, sz, rel_tol=1e-9)):
            raise ObjectError(f"object {self.name!r}: a sphere's three sizes (its diameter) must be equal")
        if self.kind == "mesh":
            if not self.visual_meshes or not self.collision_meshes:
                raise ObjectError(f"object {self.name!r}: a mesh object needs visual and collision meshes")
            for path in [v.file for v in self.visual_meshes] + list(self.collision_meshes):
                if not Path(path).is_file():
                    raise ObjectError(f"object {self.name!r}: mesh file not found: {path}")
        if self.collision_volume_m3 is None:
            self.collision_volume_m3 = _primitive_volume(self.kind, self.size_m)
        if not (math.isfinite(self.collision_volume_m3) and self.collision_volume_m3 > 0):
            raise ObjectError(f"object {self.name!r}: collision volume must be positive")
        if self.com_m is None:
            self.com_m = np.array([0.0, 0.0, self.size_m[2] / 2])
        self.com_m = np.asarray(self.com_m, dtype=np.float64).reshape(3)
        if self.inertia_kgm2 is None:
            self.inertia_kgm2 = _primitive_inertia(self.kind, self.size_m, self.mass_kg)
        self.inertia_kgm2 = np.asarray(self.inertia_kgm2, dtype=np.float64).reshape(3, 3)

    def resting_height_m(self) -> float:
        """Height of the bottom face below the body origin, in metres.

        Always 0: the body origin is the bottom centre of the bounding box, so the object rests on a surface at
        the height of ``position[2]`` given to :meth:`add_to`.
        """
        return 0.0

    @property
    def density_kg_m3(self) -> float:
        """Density of the collision geoms in kg/m^3 (mass over collision volume)."""
        return self.mass_kg / float(self.collision_volume_m3)

    def add_to(
        self,
        spec: mujoco.MjSpec,
        body_name: str,
        position: np.ndarray,
        yaw_rad: float = 0.0,
        free: bool = True,
    ) -> mujoco.MjsBody:
        """Add the object as a body of ``spec.worldbody``.

        Args:
            spec: The model spec to add to; meshes, textures and materials are added to its assets.
            body_name: Body name; every geom, joint, mesh, material and texture name starts with ``body_name/``.
            position: ``(3,)`` world position of the object's bottom centre in metres.
            yaw_rad: Rotation about the world z axis through the bottom centre, in radians.
            free: Whether the body gets a free joint (``body_name/free``); without one it is fixed in place
                (a container that never moves, for example).

        Returns:
            The new body.

        Raises:
            ObjectError: ``body_name`` is empty or already used, or ``position`` is not 3 finite numbers.
        """
        if not body_name:
            raise ObjectError(f"object {self.name!r}: body_name is empty")
        if spec.body(body_name) is not None:
            raise ObjectError(f"object {self.name!r}: spec already has a body named {body_name!r}")
        pos = np.asarray(position, dtype=np.float64).reshape(-1)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ObjectError(f"object {self.name!r}: position must be 3 finite numbers (metres), got {position}")
        half = yaw_rad / 2.0
        body = spec.worldbody.add_body(name=body_name, pos=pos.tolist(), quat=[math.cos(half), 0, 0, math.sin(half)])
        # Explicit inertia so the mass is exactly mass_kg whatever the visual geoms are; the geom densities below
        # agree with it, for models whose compiler forces inertiafromgeom="true".
        body.explicitinertial = True
        body.mass = float(self.mass_kg)
        body.ipos = self.com_m.tolist()
        inertia = self.inertia_kgm2
        body.fullinertia = [
            inertia[0, 0],
            inertia[1, 1],
            inertia[2, 2],
            inertia[0, 1],
            inertia[0, 2],
            inertia[1, 2],
        ]
        if free:
            body.add_freejoint(name=f"{body_name}/free")
        if self.kind == "mesh":
            self._add_mesh_geoms(spec, body, body_name)
        else:
            self._add_primitive_geoms(spec, body, body_name)
        return body

    def _collision_geom(self, body: mujoco.MjsBody, name: str) -> mujoco.MjsGeom:
        """A collision geom with the library's contact parameters."""
        geom = body.add_geom(name=name)
        geom.group = COLLISION_GROUP
        geom.contype = 1
        geom.conaffinity = 1
        geom.condim = COLLISION_CONDIM
        geom.friction = list(COLLISION_FRICTION)
        geom.solref = list(COLLISION_SOLREF)
        geom.solimp = list(COLLISION_SOLIMP)
        geom.density = self.density_kg_m3
        geom.rgba = [0.5, 0.5, 0.5, 0.4]
        return geom

    @staticmethod
    def _visual_geom(body: mujoco.MjsBody, name: str, material: str) -> mujoco.MjsGeom:
        """A visual-only geom: no contacts, no mass."""
        geom = body.add_geom(name=name)
        geom.group = VISUAL_GROUP
        geom.contype = 0
        geom.conaffinity = 0
        geom.density = 0.0
        geom.material = material
        return geom

    def _add_primitive_geoms(self, spec: mujoco.MjSpec, body: mujoco.MjsBody, body_name: str) -> None:
        sx, sy, sz = self.size_m
        if self.kind == "box":
            geom_type, size = mujoco.mjtGeom.mjGEOM_BOX, [sx / 2, sy / 2, sz / 2]
        elif self.kind == "cylinder":
            geom_type, size = mujoco.mjtGeom.mjGEOM_CYLINDER, [sx / 2, sz / 2, 0.0]
        else:
            geom_type, size = mujoco.mjtGeom.mjGEOM_SPHERE, [sx / 2, 0.0, 0.0]
        material = spec.add_material(name=f"{body_name}/material0")
        material.rgba = list(self.rgba)
        material.specular = 0.3
        material.shininess = 0.3
        for geom in (
            self._collision_geom(body, f"{body_name}/collision0"),
            self._visual_geom(body, f"{body_name}/visual0", material.name),
        ):
            geom.type = geom_type
            geom.size = size
            geom.pos = [0.0, 0.0, sz / 2]

    def _add_mesh_geoms(self, spec: mujoco.MjSpec, body: mujoco.MjsBody, body_name: str) -> None:
        scale = [self.mesh_scale] * 3
        offset = self.mesh_offset_m.tolist()
        quat = self.mesh_quat.tolist()
        for i, path in enumerate(self.collision_meshes):
            mesh = spec.add_mesh(name=f"{body_name}/collision_mesh{i}", file=str(path))
            mesh.scale = scale
            # Same cap as the conversion used, so MuJoCo's hull is the one the mass and bbox came from.
            mesh.maxhullvert = MAX_HULL_VERTICES
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX
            geom = self._collision_geom(body, f"{body_name}/collision{i}")
            geom.type = mujoco.mjtGeom.mjGEOM_MESH
            geom.meshname = mesh.name
            geom.pos = offset
            geom.quat = quat
        for i, visual in enumerate(self.visual_meshes):
            mesh = spec.add_mesh(name=f"{body_name}/visual_mesh{i}", file=str(visual.file))
            mesh.scale = scale
            # Visual meshes may be open surfaces (a plate, a cloth) with no volume; shell inertia never fails.
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
            material = spec.add_material(name=f"{body_name}/material{i}")
            material.rgba = list(visual.rgba)
            material.specular = 0.2
            material.shininess = 0.2
            if visual.texture is not None:
                texture = spec.add_texture(
                    name=f"{body_name}/texture{i}", type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(visual.texture)
                )
                roles = [""] * int(mujoco.mjtTextureRole.mjNTEXROLE)
                roles[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = texture.name
                material.textures = roles
            geom = self._visual_geom(body, f"{body_name}/visual{i}", material.name)
            geom.type = mujoco.mjtGeom.mjGEOM_MESH
            geom.meshname = mesh.name
            geom.pos = offset
            geom.quat = quat


# ----------------------------------------------------------------------------------------------- primitives


def _primitive_volume(kind: str, size_m: np.ndarray) -> float:
    """Volume in m^3 of a primitive of bounding box ``size_m`` (a mesh's bbox volume as a fallback)."""
    sx, sy, sz = (float(v) for v in size_m)
    if kind == "cylinder":
        return math.pi * (sx / 2) ** 2 * sz
    if kind == "sphere":
        return 4.0 / 3.0 * math.pi * (sx / 2) ** 3
    return sx * sy * sz


def _primitive_inertia(kind: str, size_m: np.ndarray, mass_kg: float) -> np.ndarray:
    """Inertia tensor (3, 3) in kg m^2 about the centre of a uniform primitive (a box for meshes)."""
    sx, sy, sz = (float(v) for v in size_m)
    if kind == "cylinder":
        r2 = (sx / 2) ** 2
        side = mass_kg * (3 * r2 + sz**2) / 12
        return np.diag([side, side, mass_kg * r2 / 2])
    if kind == "sphere":
        return np.eye(3) * 0.4 * mass_kg * (sx / 2) ** 2
    return np.diag([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2]) * mass_kg / 12


def _parse_lengths(text: str, count: int, spec: str) -> list[float]:
    parts = text.split("x")
    if len(parts) != count:
        raise ObjectError(f"primitive {spec!r}: expected {count} size(s) separated by 'x', got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ObjectError(f"primitive {spec!r}: sizes must be numbers in metres, got {text!r}") from None
    if not all(math.isfinite(v) and 0 < v <= 5.0 for v in values):
        raise ObjectError(f"primitive {spec!r}: sizes must be positive and at most 5 m, got {text!r}")
    return values


def parse_primitive(spec: str, name: str | None = None, phrase: str | None = None) -> SceneObject:
    """Build a primitive object from a spec string.

    Specs: ``cube:EDGE``, ``box:XxYxZ``, ``cylinder:RADIUSxHEIGHT``, ``sphere:RADIUS`` (metres), each optionally
    followed by ``:COLOUR`` (one of :data:`COLOURS`). The phrase is ``"<colour> <noun>"`` with the noun ``cube``,
    ``box``, ``can`` (a cylinder) or ``ball``; the mass is :data:`PRIMITIVE_DENSITY_KG_M3` times the volume.

    Args:
        spec: The spec, e.g. ``"cube:0.03:green"``.
        name: Library key to record instead of the spec.
        phrase: Phrase to use instead of the generated one.

    Returns:
        The object.

    Raises:
        ObjectError: The spec is malformed, a size is not positive, or the colour is unknown.
    """
    text = spec.strip().lower()
    match = _PRIMITIVE_RE.match(text)
    if match is None:
        raise ObjectError(
            f"primitive {spec!r}: expected cube:EDGE, box:XxYxZ, cylinder:RADIUSxHEIGHT or sphere:RADIUS "
            "(metres), optionally followed by :colour"
        )
    shape, sizes, colour = match.groups()
    if colour == "gray":
        colour = "grey"
    if colour is not None and colour not in COLOURS:
        raise ObjectError(f"primitive {spec!r}: unknown colour {colour!r}, expected one of {sorted(COLOURS)}")
    if shape == "cube":
        (edge,) = _parse_lengths(sizes, 1, spec)
        kind, size, noun = "box", [edge, edge, edge], "cube"
    elif shape == "box":
        kind, size, noun = "box", _parse_lengths(sizes, 3, spec), "box"
    elif shape == "cylinder":
        radius, height = _parse_lengths(sizes, 2, spec)
        kind, size, noun = "cylinder", [2 * radius, 2 * radius, height], "can"
    else:
        (radius,) = _parse_lengths(sizes, 1, spec)
        kind, size, noun = "sphere", [2 * radius] * 3, "ball"
    size_m = np.array(size)
    return SceneObject(
        name=name or text,
        phrase=phrase or (f"{colour} {noun}" if colour else noun),
        size_m=size_m,
        mass_kg=PRIMITIVE_DENSITY_KG_M3 * _primitive_volume(kind, size_m),
        rgba=COLOURS[colour] if colour else DEFAULT_RGBA,
        kind=kind,
        source=text,
    )


# --------------------------------------------------------------------------------------------- mesh helpers


def cache_root() -> Path:
    """The mesh cache folder: ``$REBOT_CACHE/meshes`` or ``~/.cache/rebot_lerobot/meshes``."""
    base = os.environ.get("REBOT_CACHE")
    root = Path(base).expanduser() if base else Path.home() / ".cache" / "rebot_lerobot"
    return root / "meshes"


def objects_root() -> Path:
    """The SimplerEnv object folder: ``$REBOT_OBJECTS_ROOT`` or ``../shared/objects/simplerenv`` from the repo."""
    env = os.environ.get("REBOT_OBJECTS_ROOT")
    if env:
        return Path(env).expanduser()
    return Path(__file__).resolve().parents[2].parent / "shared" / "objects" / "simplerenv"


@dataclass
class _Hull:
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


def _quat_to_matrix(quat_wxyz: np.ndarray | tuple[float, ...]) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat_wxyz, dtype=np.float64))
    return out.reshape(3, 3)


def _hull(points: np.ndarray) -> _Hull | None:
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
    rot = _quat_to_matrix(model.mesh_quat[0])
    verts = model.mesh_pos[0] + model.mesh_vert[start : start + count] @ rot.T
    adr = model.mesh_graphadr[0]
    nvert, nface = int(model.mesh_graph[adr]), int(model.mesh_graph[adr + 1])
    global_ids = model.mesh_graph[adr + 2 + nvert : adr + 2 + 2 * nvert]
    faces = model.mesh_graph[adr + 2 + 3 * nvert + 3 * nface : adr + 2 + 3 * nvert + 6 * nface].reshape(-1, 3)
    remap = np.full(count, -1, dtype=np.int64)
    remap[global_ids] = np.arange(nvert)
    body_rot = _quat_to_matrix(model.body_iquat[1])
    return _Hull(
        vertices=verts[global_ids],
        faces=remap[faces],
        volume=float(model.body_mass[1]),
        com=model.body_ipos[1].copy(),
        inertia=body_rot @ np.diag(model.body_inertia[1]) @ body_rot.T,
    )


def _combine(hulls: list[_Hull]) -> tuple[float, np.ndarray, np.ndarray]:
    """Total volume, centroid and unit-density inertia (about the centroid) of several hulls."""
    volume = sum(h.volume for h in hulls)
    com = sum(h.volume * h.com for h in hulls) / volume
    inertia = np.zeros((3, 3))
    for h in hulls:
        d = h.com - com
        inertia += h.inertia + h.volume * (d @ d * np.eye(3) - np.outer(d, d))
    return volume, com, inertia


def _settle_rotation(hulls: list[_Hull]) -> np.ndarray:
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


def _rotate_hull(h: _Hull, rot: np.ndarray) -> _Hull:
    return _Hull(h.vertices @ rot.T, h.faces, h.volume, rot @ h.com, rot @ h.inertia @ rot.T)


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
    chunks = ["# written by rebot_lerobot.twin.objects\n"]
    chunks.append(("v %.7f %.7f %.7f\n" * len(vertices)) % tuple(np.asarray(vertices, dtype=np.float64).ravel()))
    if uv is not None:
        chunks.append(("vt %.6f %.6f\n" * len(uv)) % tuple(np.asarray(uv, dtype=np.float64)[:, :2].ravel()))
        chunks.append(("f %d/%d %d/%d %d/%d\n" * len(faces)) % tuple(np.repeat(one_based, 2, axis=1).ravel()))
    else:
        chunks.append(("f %d %d %d\n" * len(faces)) % tuple(one_based.ravel()))
    path.write_text("".join(chunks), encoding="ascii")


def _save_texture(image: Any, path: Path) -> tuple[float, float, float]:
    """Save an image as an RGB PNG no larger than :data:`MAX_TEXTURE_PX`; returns its mean colour in [0, 1]."""
    from PIL import Image

    rgb = image.convert("RGB")
    if max(rgb.size) > MAX_TEXTURE_PX:
        factor = MAX_TEXTURE_PX / max(rgb.size)
        rgb = rgb.resize((max(1, round(rgb.width * factor)), max(1, round(rgb.height * factor))), Image.BILINEAR)
    rgb.save(path, compress_level=1)  # fast to write; the cache trades disk for conversion time
    mean = np.asarray(rgb.resize((16, 16)), dtype=np.float64).reshape(-1, 3).mean(axis=0) / 255.0
    return tuple(float(c) for c in mean)


def _sha1(paths: list[Path], params: dict[str, Any]) -> str:
    digest = hashlib.sha1()
    for path in paths:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    digest.update(json.dumps({**params, "version": _CACHE_VERSION}, sort_keys=True).encode())
    return digest.hexdigest()


def _convert(
    visual: Path,
    collision: Path | None,
    texture: Path | None,
    scale: float | None,
    longest_side_m: float | None,
    rest_quat: tuple[float, float, float, float],
) -> tuple[Path, dict[str, Any]]:
    """Convert a mesh (and its collision mesh) into MuJoCo-ready files in the cache; returns (folder, meta).

    Vertices are scaled (by ``scale``, or so the visual bounding box's longest side is ``longest_side_m``),
    rotated by ``rest_quat`` and then by the tilt the hull settles into on a plane (:func:`_settle_rotation`),
    and shifted so the collision bounding box's bottom centre is the origin.
    """
    inputs = [p for p in (visual, collision, texture) if p is not None]
    params = {"scale": scale, "longest_side_m": longest_side_m, "rest_quat": list(rest_quat)}
    folder = cache_root() / _sha1(inputs, params)
    meta_path = folder / "meta.json"
    if meta_path.is_file():
        return folder, json.loads(meta_path.read_text())

    rot = _quat_to_matrix(rest_quat)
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

    hulls = [h for h in (_hull(pts) for pts in point_sets) if h is not None]
    if not hulls:
        raise ObjectError(f"mesh {collision or visual} is flat or empty: no convex hull for collision")
    union = _hull(np.concatenate([h.vertices for h in hulls])) if len(hulls) > 1 else hulls[0]
    # A convex decomposition of a nearly convex object (an apple in 14 pieces) collides as well as one hull and
    # costs less; a container (the sink) must keep its pieces or it would become a solid block.
    if union is not None and union.volume <= 1.25 * sum(h.volume for h in hulls):
        hulls = [union]
    settle = _settle_rotation(hulls)
    hulls = [_rotate_hull(h, settle) for h in hulls]
    for part in parts:
        part.vertices = part.vertices @ settle.T

    lower = np.min([h.vertices.min(axis=0) for h in hulls], axis=0)
    upper = np.max([h.vertices.max(axis=0) for h in hulls], axis=0)
    shift = -np.array([(lower[0] + upper[0]) / 2, (lower[1] + upper[1]) / 2, lower[2]])
    volume, com, inertia = _combine(hulls)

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
                mean = _save_texture(part.image, tmp / entry["texture"])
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


def _object_from_meta(
    name: str, phrase: str, folder: Path, meta: dict[str, Any], density: float, rgba: tuple[float, ...] | None
) -> SceneObject:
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
    hull = _hull(points * scale)
    if hull is None:
        raise ObjectError(f"mesh {path} is flat: no convex hull for collision")
    settle = _settle_rotation([hull])
    hull = _rotate_hull(hull, settle)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, settle.ravel())
    lower, upper = hull.vertices.min(axis=0), hull.vertices.max(axis=0)
    shift = -np.array([(lower[0] + upper[0]) / 2, (lower[1] + upper[1]) / 2, lower[2]])
    texture = _obj_texture(path) if path.suffix.lower() == ".obj" else None
    if texture is not None and texture.suffix.lower() != ".png":
        # MuJoCo reads PNG textures only: keep a PNG copy in the cache.
        folder = cache_root() / _sha1([texture], {"texture": True})
        folder.mkdir(parents=True, exist_ok=True)
        from PIL import Image

        png = folder / "texture.png"
        if not png.is_file():
            _save_texture(Image.open(texture), png)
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
    folder, meta = _convert(path.resolve(), None, None, None, longest_side_m, (1.0, 0.0, 0.0, 0.0))
    phrase = path.stem.replace("_", " ").replace("-", " ").strip() or "object"
    return _object_from_meta(path.stem, phrase, folder, meta, MESH_DENSITY_KG_M3, None)


# ---------------------------------------------------------------------------------------- SimplerEnv set


@functools.lru_cache(maxsize=4)
def _simpler_info(root: Path) -> dict[str, dict[str, Any]]:
    """Bounding boxes, scales and densities from the set's info files; the Bridge file wins on conflicts."""
    info: dict[str, dict[str, Any]] = {}
    for name in _INFO_FILES:
        path = root / name
        if path.is_file():
            for key, value in json.loads(path.read_text()).items():
                info.setdefault(key, value)
    return info


def _simpler_available(entry: _SimplerEntry, root: Path) -> bool:
    folder = root / entry.folder
    return (folder / entry.visual).is_file() and (folder / "collision.obj").is_file()


def load_simpler(name: str) -> SceneObject:
    """An object of the SimplerEnv kitchen set, by friendly name (``carrot``) or folder name.

    Scale and density come from ``info_bridge_custom_v0.json`` / ``info_pick_custom_v0.json`` (density
    :data:`MESH_DENSITY_KG_M3` for objects they do not list); the mass is density times the collision hulls'
    volume.

    Raises:
        ObjectError: The name is not in the set, or its files are not present.
    """
    key = name.strip().lower()
    entry = _SIMPLER_LIBRARY.get(key) or next((e for e in _SIMPLER_LIBRARY.values() if e.folder == key), None)
    if entry is None:
        raise ObjectError(f"unknown SimplerEnv object {name!r}; known: {sorted(_SIMPLER_LIBRARY)}")
    friendly = next(k for k, e in _SIMPLER_LIBRARY.items() if e is entry)
    root = objects_root()
    if not _simpler_available(entry, root):
        raise ObjectError(
            f"object {friendly!r}: files not found in {root / entry.folder} (set REBOT_OBJECTS_ROOT to the "
            "SimplerEnv objects folder)"
        )
    info = _simpler_info(root).get(entry.folder, {})
    scale = float((info.get("scales") or [1.0])[0])
    density = float(info.get("density", MESH_DENSITY_KG_M3))
    folder = root / entry.folder
    texture = folder / entry.texture if entry.texture else None
    cache, meta = _convert(
        (folder / entry.visual).resolve(),
        (folder / "collision.obj").resolve(),
        texture.resolve() if texture else None,
        scale,
        None,
        entry.rest_quat,
    )
    return _object_from_meta(friendly, entry.phrase, cache, meta, density, None)


# ------------------------------------------------------------------------------------------------- public


def library_names() -> list[str]:
    """Names :func:`resolve_object` accepts: the primitives, then the SimplerEnv objects whose files are present."""
    root = objects_root()
    present = [k for k, e in _SIMPLER_LIBRARY.items() if _simpler_available(e, root)]
    return [*_PRIMITIVE_LIBRARY, *present]


def _split_size(text: str) -> tuple[str, float | None]:
    """``"mug.glb@0.12"`` -> ``("mug.glb", 0.12)``; text without a numeric ``@`` suffix is returned whole."""
    head, sep, tail = text.rpartition("@")
    if sep:
        try:
            return head, float(tail)
        except ValueError:
            pass
    return text, None


def resolve_object(spec_text: str) -> SceneObject:
    """The object named by a library name, a primitive spec or a mesh path.

    Args:
        spec_text: ``"carrot"``, ``"green_cube"``, ``"cube:0.03:green"``, ``"path/to/mug.glb@0.1"``, ...

    Returns:
        The object.

    Raises:
        ObjectError: The name is unknown (the message lists the known ones), the spec is malformed, or the mesh
            cannot be used.
    """
    text = spec_text.strip()
    key = text.lower()
    if not text:
        raise ObjectError("empty object spec")
    if key in _PRIMITIVE_LIBRARY:
        primitive, phrase = _PRIMITIVE_LIBRARY[key]
        return parse_primitive(primitive, name=key, phrase=phrase)
    if key in _SIMPLER_LIBRARY or any(e.folder == key for e in _SIMPLER_LIBRARY.values()):
        return load_simpler(key)
    if _PRIMITIVE_RE.match(key) or key.split(":", 1)[0] in ("cube", "box", "cylinder", "sphere"):
        return parse_primitive(text)
    path_text, size = _split_size(text)
    if Path(path_text).suffix.lower() in MESH_SUFFIXES:
        return load_mesh(path_text, size)
    raise ObjectError(
        f"unknown object {spec_text!r}; known names: {', '.join(library_names())}; or a primitive spec "
        f"(cube:0.03:green, box:XxYxZ, cylinder:RxH, sphere:R) or a mesh path ({' '.join(MESH_SUFFIXES)}) with "
        "an optional @longest_side_m"
    )
