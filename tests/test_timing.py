"""Seconds per stage: accumulated where the work is marked, read as differences of snapshots."""

from __future__ import annotations

import time

import pytest

from rebot_lerobot.timing import stage, stage_seconds_since, stage_totals


def test_stage_seconds_since_a_snapshot() -> None:
    before = stage_totals()
    with stage("test sleep"):
        time.sleep(0.02)
    with pytest.raises(ValueError), stage("test sleep"):
        time.sleep(0.01)
        raise ValueError("a failing stage still counts its time")
    middle = stage_totals()
    with stage("test other"):
        time.sleep(0.01)
    spent = stage_seconds_since(before)
    assert spent["test sleep"] == pytest.approx(0.03, abs=0.02)
    # From a later snapshot, only what came after it: the earlier stage is left out, not counted as zero.
    assert set(stage_seconds_since(middle)) == {"test other"}
    assert stage_seconds_since(stage_totals()) == {}
