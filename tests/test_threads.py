"""Two threads in one process: the split the compiled kernels run on, and the per-frame map."""

from __future__ import annotations

import os
import threading

import pytest

from rebot_lerobot.threads import parallel_frames, split_in_two


@pytest.mark.parametrize("count", [0, 1, 2, 7, 100])
def test_the_split_covers_every_index_once(count: int) -> None:
    seen: list[int] = []
    threads: set[str] = set()
    lock = threading.Lock()

    def work(start: int, stop: int) -> None:
        with lock:
            seen.extend(range(start, stop))
            threads.add(threading.current_thread().name)

    split_in_two(work, count)
    assert sorted(seen) == list(range(count))
    if count >= 2 and (os.cpu_count() or 1) >= 2:
        assert len(threads) == 2


@pytest.mark.parametrize("failing", ["first", "second"])
def test_an_error_in_either_half_reaches_the_caller(failing: str) -> None:
    def work(start: int, stop: int) -> None:
        if (start == 0) == (failing == "first"):
            raise ValueError(f"{failing} half")

    with pytest.raises(ValueError, match=f"{failing} half"):
        split_in_two(work, 10)
    seen: list[int] = []
    split_in_two(lambda start, stop: seen.extend(range(start, stop)), 10)  # the helper thread still works
    assert sorted(seen) == list(range(10))


def test_a_split_inside_a_split_does_not_wait_for_itself() -> None:
    seen: list[int] = []
    lock = threading.Lock()

    def inner(start: int, stop: int) -> None:
        with lock:
            seen.extend(range(start, stop))

    def outer(start: int, stop: int) -> None:
        split_in_two(lambda a, b: inner(100 * start + a, 100 * start + b), 4)

    runner = threading.Thread(target=split_in_two, args=(outer, 2), daemon=True)
    runner.start()
    runner.join(timeout=20)
    assert not runner.is_alive(), "deadlocked"
    assert sorted(seen) == [0, 1, 2, 3, 100, 101, 102, 103]


def test_the_frame_map_keeps_the_order() -> None:
    assert parallel_frames(lambda t: t * t, 9) == [t * t for t in range(9)]
    assert parallel_frames(lambda t: t, 0) == []
