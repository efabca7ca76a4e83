"""Registration cache keys: one dataset, however its path is spelt, is one entry."""

from __future__ import annotations

import os
from pathlib import Path

from rebot_lerobot.calibrate.cache import fingerprint
from rebot_lerobot.sources.lerobot import LeRobotSource


def test_fingerprint_does_not_depend_on_how_the_source_path_is_written(sample: Path) -> None:
    absolute = LeRobotSource(str(sample.resolve())).load(0)
    relative = LeRobotSource(os.path.relpath(sample, Path.cwd())).load(0)
    assert str(relative.provenance.source) != str(absolute.provenance.source)
    assert fingerprint(absolute, "image_0") == fingerprint(relative, "image_0")
    other = LeRobotSource(str(sample)).load(1)
    assert fingerprint(other, "image_0") != fingerprint(absolute, "image_0")
