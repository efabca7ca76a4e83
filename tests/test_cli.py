"""Process-wide settings the command-line entry points make before any work."""

from __future__ import annotations

import os

import pytest

from rebot_lerobot.cli import MALLOC_ARENAS, limit_malloc_arenas


def test_the_arena_cap_is_passed_to_workers_and_a_users_own_wins(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MALLOC_ARENA_MAX", raising=False)
    limit_malloc_arenas()
    assert os.environ["MALLOC_ARENA_MAX"] == str(MALLOC_ARENAS)  # spawned workers inherit it; glibc reads it
    monkeypatch.setenv("MALLOC_ARENA_MAX", "4")
    limit_malloc_arenas()
    assert os.environ["MALLOC_ARENA_MAX"] == "4"
