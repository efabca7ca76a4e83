"""Tests of rebot_lerobot.config: which options define a run's output."""

from __future__ import annotations

import dataclasses

from rebot_lerobot.config import OUTPUT_FIELDS, SynthConfig

NOT_OUTPUT_FIELDS = {
    "out", "repo_id", "push", "private", "workers", "executor", "ray_address", "max_retries", "staging_root",
    "mode", "report", "background_cache",
}  # fmt: skip
"""Fields that change where a run writes, how fast or where it uploads, not the episodes it writes."""


def test_every_option_says_whether_it_changes_the_output() -> None:
    fields = {f.name for f in dataclasses.fields(SynthConfig)}
    # A new option must be put in one list: in OUTPUT_FIELDS a resume with another value is refused.
    assert set(OUTPUT_FIELDS) | NOT_OUTPUT_FIELDS == fields
    assert not set(OUTPUT_FIELDS) & NOT_OUTPUT_FIELDS


def test_run_info_holds_the_output_fields() -> None:
    config = SynthConfig(source="a", objects=["green_cube"], out="o", table="gripper", crf=28, workers=2)
    info = config.run_info()
    assert list(info) == list(OUTPUT_FIELDS)
    assert info["table"] == "gripper" and info["crf"] == 28 and "workers" not in info
