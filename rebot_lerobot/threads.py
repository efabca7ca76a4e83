"""Work on the machine's cores inside one process: the compiled and OpenCV kernels release the GIL.

Registration, segmentation and inpainting run one episode per worker process; within it, the hot loops
(numba ``nogil`` kernels, OpenCV calls) split their work over two threads. Two, not ``os.cpu_count()``:
the machine this project is sized for has two cores, and a worker process beside others should not
take more.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor


def parallel_frames[R](work: Callable[[int], R], count: int) -> list[R]:
    """``[work(t) for t in range(count)]`` on up to two threads (OpenCV releases the GIL; order kept)."""
    workers = min(2, os.cpu_count() or 1, count)
    if workers <= 1:
        return [work(t) for t in range(count)]
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(work, range(count)))


_HELPER: tuple[int, ThreadPoolExecutor] | None = None  # (process id, pool): a forked worker makes its own
_HELPER_NAME = "rebot-split"


def _helper_thread() -> ThreadPoolExecutor:
    global _HELPER
    if _HELPER is None or _HELPER[0] != os.getpid():
        _HELPER = (os.getpid(), ThreadPoolExecutor(1, thread_name_prefix=_HELPER_NAME))
    return _HELPER[1]


def split_in_two(work: Callable[[int, int], None], count: int) -> None:
    """``work(start, stop)`` over ``range(count)`` in two halves at once, the second on a helper thread
    kept for the process (the loss calls this thousands of times: a pool per call would cost more than
    the work). ``work`` must release the GIL (numba ``nogil``, OpenCV) for this to gain. One call when
    the machine has one core or ``count < 2``, and on the helper thread itself (a split inside a split
    would wait for the thread it runs on)."""
    if count < 2 or (os.cpu_count() or 1) < 2 or threading.current_thread().name.startswith(_HELPER_NAME):
        work(0, count)
        return
    half = count // 2
    second = _helper_thread().submit(work, half, count)
    try:
        work(0, half)
    finally:
        second.result()
