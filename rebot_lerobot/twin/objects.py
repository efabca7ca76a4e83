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

Where the code is: :mod:`~rebot_lerobot.twin.scene_object` (:class:`SceneObject`, its geoms and contact
parameters), :mod:`~rebot_lerobot.twin.primitives` (primitive specs), :mod:`~rebot_lerobot.twin.simpler` (the
SimplerEnv set), :mod:`~rebot_lerobot.twin.mesh_import` (mesh paths), :mod:`~rebot_lerobot.twin.mesh_convert`
(conversion into the cache) and :mod:`~rebot_lerobot.twin.hulls` (convex hulls, settling). This module resolves
specs and re-exports those modules' public names.
"""

from __future__ import annotations

from pathlib import Path

from rebot_lerobot.twin.mesh_convert import MAX_TEXTURE_PX, cache_root
from rebot_lerobot.twin.mesh_import import MESH_DENSITY_KG_M3, MESH_SUFFIXES, load_mesh
from rebot_lerobot.twin.primitives import (
    COLOURS,
    PRIMITIVE_DENSITY_KG_M3,
    PRIMITIVE_LIBRARY,
    PRIMITIVE_NAMES,
    PRIMITIVE_RE,
    parse_primitive,
)
from rebot_lerobot.twin.scene_object import (
    COLLISION_CONDIM,
    COLLISION_FRICTION,
    COLLISION_GROUP,
    COLLISION_SOLIMP,
    COLLISION_SOLREF,
    DEFAULT_RGBA,
    KINDS,
    MAX_HULL_VERTICES,
    PRIMITIVE_KINDS,
    VISUAL_GROUP,
    ObjectError,
    SceneObject,
    VisualMesh,
)
from rebot_lerobot.twin.simpler import (
    SIMPLER_FOLDERS,
    SIMPLER_LIBRARY,
    SIMPLER_NAMES,
    load_simpler,
    objects_root,
    simpler_available,
)

__all__ = [
    "COLLISION_CONDIM",
    "COLLISION_FRICTION",
    "COLLISION_GROUP",
    "COLLISION_SOLIMP",
    "COLLISION_SOLREF",
    "COLOURS",
    "DEFAULT_RGBA",
    "KINDS",
    "MAX_HULL_VERTICES",
    "MAX_TEXTURE_PX",
    "MESH_DENSITY_KG_M3",
    "MESH_SUFFIXES",
    "PRIMITIVE_DENSITY_KG_M3",
    "PRIMITIVE_KINDS",
    "PRIMITIVE_NAMES",
    "SIMPLER_FOLDERS",
    "SIMPLER_NAMES",
    "VISUAL_GROUP",
    "ObjectError",
    "SceneObject",
    "VisualMesh",
    "cache_root",
    "library_names",
    "load_mesh",
    "load_simpler",
    "objects_root",
    "parse_primitive",
    "resolve_object",
]


def library_names() -> list[str]:
    """Names :func:`resolve_object` accepts: the primitives, then the SimplerEnv objects whose files are present."""
    root = objects_root()
    present = [k for k, e in SIMPLER_LIBRARY.items() if simpler_available(e, root)]
    return [*PRIMITIVE_LIBRARY, *present]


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
    if key in PRIMITIVE_LIBRARY:
        primitive, phrase = PRIMITIVE_LIBRARY[key]
        return parse_primitive(primitive, name=key, phrase=phrase)
    if key in SIMPLER_LIBRARY or any(e.folder == key for e in SIMPLER_LIBRARY.values()):
        return load_simpler(key)
    if PRIMITIVE_RE.match(key) or key.split(":", 1)[0] in ("cube", "box", "cylinder", "sphere"):
        return parse_primitive(text)
    path_text, size = _split_size(text)
    if Path(path_text).suffix.lower() in MESH_SUFFIXES:
        return load_mesh(path_text, size)
    raise ObjectError(
        f"unknown object {spec_text!r}; known names: {', '.join(library_names())}; or a primitive spec "
        f"(cube:0.03:green, box:XxYxZ, cylinder:RxH, sphere:R) or a mesh path ({' '.join(MESH_SUFFIXES)}) with "
        "an optional @longest_side_m"
    )
