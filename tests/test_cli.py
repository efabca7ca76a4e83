"""Process-wide settings the command-line entry points make before any work."""

from __future__ import annotations

import os

import pytest

from rebot_lerobot.cli import MALLOC_ARENAS, MALLOC_MMAP_THRESHOLD_BYTES, tune_malloc


def test_malloc_settings_are_passed_to_workers_and_a_users_own_win(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MALLOC_ARENA_MAX", raising=False)
    monkeypatch.delenv("MALLOC_MMAP_THRESHOLD_", raising=False)
    tune_malloc()
    # spawned workers inherit them; glibc reads them at start
    assert os.environ["MALLOC_ARENA_MAX"] == str(MALLOC_ARENAS)
    assert os.environ["MALLOC_MMAP_THRESHOLD_"] == str(MALLOC_MMAP_THRESHOLD_BYTES)
    monkeypatch.setenv("MALLOC_ARENA_MAX", "4")
    monkeypatch.setenv("MALLOC_MMAP_THRESHOLD_", "65536")
    tune_malloc()
    assert os.environ["MALLOC_ARENA_MAX"] == "4" and os.environ["MALLOC_MMAP_THRESHOLD_"] == "65536"
