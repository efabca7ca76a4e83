"""Where independent jobs run: in this process or in local worker processes.

A run is a list of independent jobs (a source episode, a scene to register). An :class:`Executor`
runs ``task(context, job)`` for each job and yields the results as they finish, in any order. The
context (an opened source and sink, say) is made once per worker by a picklable ``setup`` callable,
because a source or a MuJoCo context cannot be sent to another process. :class:`LocalExecutor` is
the embedded default; :class:`rebot_lerobot.ray_executor.RayExecutor` implements the same one call on a
Ray cluster (:func:`make_executor` picks one by name, importing Ray only when asked for).

A job that raises stops a local run at once (the exception propagates). An executor that retries
jobs elsewhere (Ray) yields every result it gets, then raises :class:`JobsFailedError` naming the jobs that
failed after their retries, so one bad episode does not cost the others.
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


EXECUTORS = ("local", "ray")


class ExecutorError(RebotError, ValueError):
    """An executor was configured wrongly (e.g. fewer than one worker, or Ray is not installed)."""


@dataclass(frozen=True)
class JobFailure:
    """A job that failed after every attempt.

    Attributes:
        job: The job, as given to :meth:`Executor.map`.
        reason: Why its last attempt failed (the exception's type and message, or the worker's death).
    """

    job: object
    reason: str


class JobsFailedError(RebotError, RuntimeError):
    """Some jobs of a :meth:`Executor.map` failed after their retries; the others' results were yielded.

    Attributes:
        failures: One entry per failed job.
    """

    def __init__(self, failures: Sequence[JobFailure]) -> None:
        self.failures = list(failures)
        listed = "; ".join(f"job {f.job!r}: {f.reason}" for f in self.failures)
        super().__init__(f"{len(self.failures)} job(s) failed after their retries: {listed}")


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

        Raises:
            JobsFailedError: (executors that retry) after every other result was yielded.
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


def make_executor(kind: str = "local", workers: int = 1, address: str | None = None, max_retries: int = 2) -> Executor:
    """The executor named ``kind``: ``"local"`` (``workers`` processes) or ``"ray"`` (imported only then).

    Args:
        kind: One of :data:`EXECUTORS`.
        workers: Local worker processes (``"local"`` only; a Ray cluster runs as many jobs as it has CPUs).
        address: Ray cluster address (``"ray"`` only; see :class:`~rebot_lerobot.ray_executor.RayExecutor`).
        max_retries: Attempts after the first for a Ray job that raises or whose worker dies.

    Raises:
        ExecutorError: Unknown ``kind``, or Ray asked for but not installed.
    """
    if kind == "local":
        return LocalExecutor(workers)
    if kind == "ray":
        from rebot_lerobot.ray_executor import RayExecutor

        return RayExecutor(address=address, max_retries=max_retries)
    raise ExecutorError(f"unknown executor {kind!r}; known: {', '.join(EXECUTORS)}")
