"""The SimplerEnv kitchen set: its objects by friendly name, where its files are, and loading them.

The set lives in ``../shared/objects/simplerenv`` (or ``$REBOT_OBJECTS_ROOT``): one folder per object with a
visual mesh (``textured.dae``) and a convex decomposition (``collision.obj``), and ``info_*.json`` files with
each object's scale and density. :func:`load_simpler` converts an object into the mesh cache
(:func:`~rebot_lerobot.twin.mesh_convert.convert_mesh`). Units are metres, kilograms.
"""

from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rebot_lerobot.twin.mesh_convert import convert_mesh, object_from_meta
from rebot_lerobot.twin.mesh_import import MESH_DENSITY_KG_M3
from rebot_lerobot.twin.primitives import COLOURS
from rebot_lerobot.twin.scene_object import ObjectError, SceneObject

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


SIMPLER_LIBRARY: dict[str, _SimplerEntry] = {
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
"""Friendly name -> entry of the SimplerEnv kitchen set."""

SIMPLER_NAMES = tuple(SIMPLER_LIBRARY)
"""Friendly names of the SimplerEnv kitchen set (available when its files are present)."""

SIMPLER_FOLDERS = {name: entry.folder for name, entry in SIMPLER_LIBRARY.items()}
"""Friendly name -> folder of the SimplerEnv kitchen set (the folder name is also its key in the info files)."""

_INFO_FILES = ("info_bridge_custom_v0.json", "info_pick_custom_v0.json")


def objects_root() -> Path:
    """The SimplerEnv object folder: ``$REBOT_OBJECTS_ROOT`` or ``../shared/objects/simplerenv`` from the repo."""
    env = os.environ.get("REBOT_OBJECTS_ROOT")
    if env:
        return Path(env).expanduser()
    return Path(__file__).resolve().parents[2].parent / "shared" / "objects" / "simplerenv"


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


def simpler_available(entry: _SimplerEntry, root: Path) -> bool:
    """Whether the entry's visual and collision files are present under ``root``."""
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
    entry = SIMPLER_LIBRARY.get(key) or next((e for e in SIMPLER_LIBRARY.values() if e.folder == key), None)
    if entry is None:
        raise ObjectError(f"unknown SimplerEnv object {name!r}; known: {sorted(SIMPLER_LIBRARY)}")
    friendly = next(k for k, e in SIMPLER_LIBRARY.items() if e is entry)
    root = objects_root()
    if not simpler_available(entry, root):
        raise ObjectError(
            f"object {friendly!r}: files not found in {root / entry.folder} (set REBOT_OBJECTS_ROOT to the "
            "SimplerEnv objects folder)"
        )
    info = _simpler_info(root).get(entry.folder, {})
    scale = float((info.get("scales") or [1.0])[0])
    density = float(info.get("density", MESH_DENSITY_KG_M3))
    folder = root / entry.folder
    texture = folder / entry.texture if entry.texture else None
    cache, meta = convert_mesh(
        (folder / entry.visual).resolve(),
        (folder / "collision.obj").resolve(),
        texture.resolve() if texture else None,
        scale,
        None,
        entry.rest_quat,
    )
    return object_from_meta(friendly, entry.phrase, cache, meta, density, None)
