"""Command-line flags derived from a dataclass config, so each option is written once, on its field.

Every field becomes ``--field-name`` (underscores to dashes) with the help and choices of its
``metadata``; ``bool`` fields become switches, ``int`` / ``float`` fields are converted, lists are
given comma-separated (the config splits them). Fields with ``metadata["cli"] = False`` get no flag.
A flag not given is ``None``, so a config file's value stays unless the command line overrides it.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing


def _base_type(annotation: object) -> object:
    """``int`` for ``int | None``; the annotation itself otherwise."""
    if typing.get_origin(annotation) not in (typing.Union, types.UnionType):
        return annotation
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    return args[0] if len(args) == 1 else annotation


def cli_fields(config_cls: type) -> list[dataclasses.Field]:
    """The fields of ``config_cls`` that have a flag."""
    return [f for f in dataclasses.fields(config_cls) if f.metadata.get("cli", True)]


def add_config_arguments(parser: argparse.ArgumentParser, config_cls: type) -> None:
    """Add one flag per field of the dataclass ``config_cls`` to ``parser``."""
    hints = typing.get_type_hints(config_cls)
    for f in cli_fields(config_cls):
        flag = "--" + f.name.replace("_", "-")
        kind = _base_type(hints[f.name])
        kwargs: dict[str, object] = {"dest": f.name, "default": None, "help": f.metadata.get("help", "")}
        if kind is bool:
            kwargs["action"] = "store_true"
        else:
            if kind in (int, float):
                kwargs["type"] = kind
            if "choices" in f.metadata:
                kwargs["choices"] = f.metadata["choices"]
        parser.add_argument(flag, **kwargs)  # type: ignore[arg-type]


def config_overrides(args: argparse.Namespace, config_cls: type) -> dict[str, object]:
    """The values of the flags of ``config_cls`` in ``args`` (``None`` where not given)."""
    return {f.name: getattr(args, f.name) for f in cli_fields(config_cls)}


def quiet_libraries() -> None:
    """Keep the console to the run's own progress bar and messages (a user's own settings win).

    The SVT-AV1 encoder prints ~30 ``Svt[info]`` lines per video, and ``datasets`` a ``Map:`` bar per
    episode written. Set through the environment, so spawned worker processes, which inherit it, are
    quiet too. lerobot re-enables ``datasets``' bars after its own quiet sections, which only warns
    while the variable is set: that warning is silenced too.
    """
    import os
    import warnings

    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1: errors only
    os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
    ignore = "ignore:Cannot enable progress bars:UserWarning"
    given = os.environ.get("PYTHONWARNINGS")
    os.environ["PYTHONWARNINGS"] = ignore if not given else given if ignore in given else f"{given},{ignore}"
    warnings.filterwarnings("ignore", message="Cannot enable progress bars", category=UserWarning)
    if os.environ["HF_DATASETS_DISABLE_PROGRESS_BARS"] == "1":
        from datasets.utils.logging import disable_progress_bar

        disable_progress_bar()  # datasets may already be imported, having read the variable earlier


MALLOC_ARENAS = 2
"""glibc heap arenas a process may make (``MALLOC_ARENA_MAX``; a user's own setting wins)."""

MALLOC_MMAP_THRESHOLD_BYTES = 1 << 20
"""Blocks from this size up are mapped on their own and given back when freed (``MALLOC_MMAP_THRESHOLD_``;
a user's own setting wins)."""


def tune_malloc() -> None:
    """Keep a long run's memory flat: cap glibc's heap arenas, and fix its mmap threshold.

    glibc gives threads that allocate at once their own arenas (up to 8 per core), and freed frames
    scattered over many arenas are not given back. And by default its mmap threshold rises each time a
    mapped block is freed (up to 32 MB), so after the first frames are freed the next ones come from the
    heap, where they fragment and stay: a push's peak memory grew over its first episodes. With the
    threshold fixed (which also stops it moving) every array of 1 MB or more is mapped and unmapped.
    ``benchmarks/memory.py --workers 1`` (largest process, 1 / 4 / 16 sample episodes): 1334 / 1662 / 1847 MB
    untuned, 1314 / 1599 / 1712 MB with the arena cap alone, 1246 / 1290 / 1307 MB with both. Set in the
    environment (spawned workers read it at start) and, for this already running process, through
    ``mallopt``; a no-op off glibc.
    """
    import ctypes
    import os

    os.environ.setdefault("MALLOC_ARENA_MAX", str(MALLOC_ARENAS))
    os.environ.setdefault("MALLOC_MMAP_THRESHOLD_", str(MALLOC_MMAP_THRESHOLD_BYTES))
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    m_mmap_threshold, m_arena_max = -3, -8  # <malloc.h>
    libc.mallopt(m_arena_max, int(os.environ["MALLOC_ARENA_MAX"]))
    libc.mallopt(m_mmap_threshold, int(os.environ["MALLOC_MMAP_THRESHOLD_"]))
