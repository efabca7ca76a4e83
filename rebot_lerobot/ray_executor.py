"""Jobs on a Ray cluster: the :class:`~rebot_lerobot.executor.Executor` interface over Ray tasks.

Each job is one Ray task (one CPU by default), so Ray balances long and short jobs over every node of
the cluster. A worker process builds the run's context (an opened source and sink) once, with the
run's ``setup``, and reuses it for every job of that run it is given. A task that raises, or whose
worker process dies (killed, out of memory, its node lost), is retried by Ray up to ``max_retries``
times; a job that still fails is reported in :class:`~rebot_lerobot.executor.JobsFailedError` once every
other job's result has been yielded. Jobs therefore must be idempotent: the pipeline's are (an
episode's shard is named by its position and written under a temporary name, so a retry, or a
duplicate attempt, never leaves a second copy, see :mod:`rebot_lerobot.sinks.lerobot`).

Ray is an optional dependency (``pip install 'rebot-lerobot[ray]'``), imported only when a
:class:`RayExecutor` runs its first job. Jobs and their results travel through Ray's object store, so
they must be picklable; the files a job reads and writes must be on storage every node mounts.
"""

from __future__ import annotations

import logging
import os
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from rebot_lerobot.executor import ExecutorError, JobFailure, JobsFailedError

Context = TypeVar("Context")
Job = TypeVar("Job")
Result = TypeVar("Result")

RAY_MISSING = (
    "--executor ray needs Ray, which is not installed: pip install 'rebot-lerobot[ray]' "
    "(or pip install 'ray[default]>=2.40,<3')"
)

FORWARDED_ENV = (
    "HF_HUB_OFFLINE",
    "HF_HOME",
    "HF_LEROBOT_HOME",
    "MUJOCO_GL",
    "MENAGERIE_ROOT",
    "SVT_LOG",
    "HF_DATASETS_DISABLE_PROGRESS_BARS",
    "PYTHONWARNINGS",
)
"""Environment variables of the driver that the workers get too (on a remote node they are not inherited)."""

MAX_REASON_CHARS = 500
"""A failure's reason is cut to this many characters (a remote traceback can be long)."""


def import_ray() -> Any:
    """The ``ray`` module.

    Raises:
        ExecutorError: Ray is not installed (the message says how to install it).
    """
    try:
        import ray
    except ImportError as exc:
        raise ExecutorError(RAY_MISSING) from exc
    return ray


@dataclass(frozen=True)
class RayExecutor:
    """Jobs as Ray tasks on a cluster (or on a Ray instance started on this machine for the run).

    Attributes:
        address: Cluster to connect to: ``"auto"`` (the cluster this machine is part of, started with
            ``ray start --head``), ``"ray://host:10001"`` (Ray Client) or a GCS address
            ``"host:6379"``; ``None`` connects to ``RAY_ADDRESS`` when it is set, else starts a local Ray
            instance with every CPU of this machine; ``"local"`` always starts one. When Ray is already
            initialised in this process (``ray.init`` by the caller), that connection is used as it is.
        max_retries: Attempts after the first, for a task that raises or whose worker dies.
        cpus_per_job: CPUs Ray reserves per job (how many jobs a node runs at once).
    """

    address: str | None = None
    max_retries: int = 2
    cpus_per_job: float = 1.0

    def __post_init__(self) -> None:
        if self.max_retries < 0:
            raise ExecutorError(f"max_retries must be >= 0, got {self.max_retries}")
        if self.cpus_per_job <= 0:
            raise ExecutorError(f"cpus_per_job must be > 0, got {self.cpus_per_job}")

    def connect(self) -> Any:
        """Connect to (or start) the cluster once per process; returns the ``ray`` module."""
        ray = import_ray()
        if ray.is_initialized():
            return ray
        env = {name: os.environ[name] for name in FORWARDED_ENV if name in os.environ}
        kwargs: dict[str, Any] = {"runtime_env": {"env_vars": env}, "logging_level": logging.WARNING}
        starts_local = self.address == "local" or (self.address is None and not os.environ.get("RAY_ADDRESS"))
        if starts_local:
            kwargs["include_dashboard"] = False  # a web UI nobody asked for, and a port on a shared machine
        try:
            ray.init(address=self.address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ExecutorError(f"cannot connect to the Ray cluster at {self.address or 'RAY_ADDRESS'}: {exc}") from exc
        return ray

    def map(
        self,
        task: Callable[[Context, Job], Result],
        jobs: Sequence[Job],
        setup: Callable[[], Context],
        local_context: Context | None = None,
    ) -> Iterator[Result]:
        """Yield ``task(context, job)`` for every job as its Ray task finishes (see ``Executor.map``).

        ``local_context`` is not used: the jobs run in Ray's worker processes.

        Raises:
            JobsFailedError: Once every other result was yielded, naming each job that failed
                ``1 + max_retries`` times and why.
        """
        if not jobs:
            return
        ray = self.connect()
        remote = ray.remote(_run_job).options(
            max_retries=self.max_retries, retry_exceptions=True, num_cpus=self.cpus_per_job
        )
        setup_ref = ray.put(setup)  # sent once, not once per job
        token = uuid.uuid4().hex  # which run a worker's cached context belongs to
        pending = {remote.remote(task, setup_ref, token, job): job for job in jobs}
        failures: list[JobFailure] = []
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    job = pending.pop(ref)
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        failures.append(JobFailure(job, failure_reason(exc, 1 + self.max_retries)))
                        continue
                    yield result
        finally:
            # The caller stopped early (an error, Ctrl-C): the cluster should not go on with this run's jobs.
            for ref in pending:
                ray.cancel(ref, force=True)
        if failures:
            raise JobsFailedError(failures)


def failure_reason(exc: BaseException, attempts: int) -> str:
    """One line saying why a Ray task failed for good: the job's own exception, or its worker's death."""
    ray = import_ray()
    if isinstance(exc, ray.exceptions.RayTaskError) and exc.cause is not None:
        cause = exc.cause
        text = f"{type(cause).__name__}: {cause}"
    elif isinstance(exc, ray.exceptions.WorkerCrashedError | ray.exceptions.NodeDiedError):
        text = f"its worker process died ({type(exc).__name__})"
    else:
        text = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"
    text = " ".join(text.split())
    if len(text) > MAX_REASON_CHARS:
        text = text[: MAX_REASON_CHARS - 3] + "..."
    return f"{text} (after {attempts} attempt{'s' if attempts != 1 else ''})"


_CONTEXTS: dict[str, object] = {}
"""This worker process's context, keyed by the run's token: built once per run by its ``setup``."""


def _run_job(task: Callable[[object, object], object], setup: Callable[[], object], token: str, job: object) -> object:
    """The Ray task: build (or reuse) this worker's context for the run, then run one job."""
    if token not in _CONTEXTS:
        _CONTEXTS.clear()  # a worker serves one run at a time; drop an earlier run's open source
        _CONTEXTS[token] = setup()
    return task(_CONTEXTS[token], job)
