"""Where independent jobs run: in this process or in local worker processes.

A run is a list of independent jobs (a source episode, a scene to register). An :class:`Executor`
runs ``task(context, job)`` for each job and yields the results as they finish, in any order. The
context (an opened source and sink, say) is made once per worker by a picklable ``setup`` callable,
because a source or a MuJoCo context cannot be sent to another process. :class:`LocalExecutor` is
the embedded default; a cluster executor (Ray) implements the same one call.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Protocol, TypeVar

from rebot_lerobot.errors import RebotError

Context = TypeVar("Context")
Job = TypeVar("Job")
Result = TypeVar("Result")


class ExecutorError(RebotError, ValueError):
    """An executor was configured wrongly (e.g. fewer than one worker)."""


class Executor(Protocol):
    """Runs independent jobs and yields their results as they finish."""

    def map(
        self,
        task: Callable[[Context, Job], Result],
        jobs: Sequence[Job],
        setup: Callable[[], Context],
        local_context: Context | None = None,
    ) -> Iterator[Result]:
        """Yield ``task(context, job)`` for every job, in any order.

        Args:
            task: A module-level function (picklable), called once per job.
            jobs: The jobs, picklable.
            setup: Picklable callable that builds a worker's context, called once per worker.
            local_context: A context already built in this process, used instead of ``setup`` when the
                jobs run here (so an in-process run reuses the caller's open source and sink).
        """
        ...


_CONTEXT: list[object] = []
"""The context of this worker process, built once by :func:`_init_worker`."""


def _init_worker(setup: Callable[[], object]) -> None:
    _CONTEXT[:] = [setup()]


def _run_in_worker(task: Callable[[object, object], object], job: object) -> object:
    return task(_CONTEXT[0], job)


@dataclass(frozen=True)
class LocalExecutor:
    """Jobs in this process (``workers=1``) or in a pool of ``workers`` spawned local processes.

    Attributes:
        workers: Processes at most; a run with fewer jobs uses fewer. With one worker, or one job, the
            jobs run in this process, one after another, in order.
    """

    workers: int = 1

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ExecutorError(f"workers must be >= 1, got {self.workers}")

    def map(
        self,
        task: Callable[[Context, Job], Result],
        jobs: Sequence[Job],
        setup: Callable[[], Context],
        local_context: Context | None = None,
    ) -> Iterator[Result]:
        """Yield ``task(context, job)`` for every job (see :meth:`Executor.map`)."""
        if self.workers == 1 or len(jobs) < 2:
            context = local_context if local_context is not None else setup()
            for job in jobs:
                yield task(context, job)
            return
        import multiprocessing

        # spawn, not fork: MuJoCo's EGL contexts and torch threads do not survive a fork.
        spawn = multiprocessing.get_context("spawn")
        # One job per task (imap_unordered's chunksize 1), so the pool balances long and short jobs.
        with spawn.Pool(min(self.workers, len(jobs)), initializer=_init_worker, initargs=(setup,)) as pool:
            yield from pool.imap_unordered(partial(_run_in_worker, task), jobs)  # type: ignore[arg-type]
