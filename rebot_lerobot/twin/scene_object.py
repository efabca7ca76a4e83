"""What an object is: :class:`SceneObject`, its contact parameters, and how it becomes MuJoCo geoms.

A :class:`SceneObject` carries an object's phrase, size, mass and geometry (a primitive shape, or visual and
collision mesh files) and adds itself to a model spec with :meth:`SceneObject.add_to`. The conventions it
follows (bottom-centre origin, convex collision geoms in group 3, visual geoms in group 2, names prefixed with
the body name) are listed in :mod:`rebot_lerobot.twin.objects`, which resolves object specs into objects.
Units are metres, kilograms, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from rebot_lerobot.errors import RebotError


class ObjectError(RebotError, ValueError):
    """An object spec is malformed, names an unknown object, or its mesh cannot be used."""


PRIMITIVE_KINDS = ("box", "cylinder", "sphere")
"""Primitive geometry kinds; ``"mesh"`` is the fourth kind."""

KINDS = (*PRIMITIVE_KINDS, "mesh")

DEFAULT_RGBA = (0.60, 0.60, 0.60, 1.0)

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

    The body origin is the bottom centre of the bounding box (see :mod:`rebot_lerobot.twin.objects`).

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
            self.collision_volume_m3 = primitive_volume(self.kind, self.size_m)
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


def primitive_volume(kind: str, size_m: np.ndarray) -> float:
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
