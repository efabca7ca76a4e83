"""Primitive objects: boxes, cylinders and spheres from spec strings, and the built-in named primitives.

Specs are ``cube:EDGE``, ``box:XxYxZ``, ``cylinder:RADIUSxHEIGHT``, ``sphere:RADIUS`` in metres, each optionally
followed by ``:colour`` (one of :data:`COLOURS`); :data:`PRIMITIVE_LIBRARY` names a few (``green_cube``,
``can``, ...). Masses are :data:`PRIMITIVE_DENSITY_KG_M3` times the analytic volume.
"""

from __future__ import annotations

import math
import re

import numpy as np

from rebot_lerobot.twin.scene_object import DEFAULT_RGBA, ObjectError, SceneObject, primitive_volume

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

PRIMITIVE_DENSITY_KG_M3 = 600.0
"""Density of every primitive (box, cylinder, sphere): about that of wood or a hollow plastic toy, so a 3 cm cube
weighs 16 g and a 6.6 cm x 12 cm can 0.25 kg; light enough for either gripper to lift."""

PRIMITIVE_RE = re.compile(r"^(cube|box|cylinder|sphere):([^:]+)(?::([a-z]+))?$")
"""A primitive spec (lower case): groups are the shape, its sizes and the optional colour."""

PRIMITIVE_LIBRARY: dict[str, tuple[str, str]] = {
    "green_cube": ("cube:0.03:green", "green cube"),
    "yellow_cube": ("cube:0.03:yellow", "yellow cube"),
    "red_cube": ("cube:0.03:red", "red cube"),
    "blue_cube": ("cube:0.03:blue", "blue cube"),
    "can": ("cylinder:0.033x0.12:red", "red can"),
    "ball": ("sphere:0.025:blue", "blue ball"),
}
"""Friendly name -> (primitive spec, phrase) of the built-in primitives."""

PRIMITIVE_NAMES = tuple(PRIMITIVE_LIBRARY)
"""Names of the built-in primitives (always available)."""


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
    match = PRIMITIVE_RE.match(text)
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
        mass_kg=PRIMITIVE_DENSITY_KG_M3 * primitive_volume(kind, size_m),
        rgba=COLOURS[colour] if colour else DEFAULT_RGBA,
        kind=kind,
        source=text,
    )
