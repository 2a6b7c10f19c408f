"""The sweep engine: independent tasks on Dask (``dask.distributed``), each result kept on disk.

A sweep is a list of :class:`Task` objects, each a function of its own arguments only (every
random draw seeded from the sweep's seed and the task's point), so its result does not depend on
where, when or next to what it ran. :class:`Sweep` runs them:

* with one worker and no scheduler, in this process, one after the other;
* with ``workers`` > 1, on a Dask ``LocalCluster`` of that many worker processes (one thread
  each) that it starts and stops itself;
* with a scheduler address (``tcp://HOST:PORT``, or ``DASK_SCHEDULER_ADDRESS``), on a cluster
  started with ``dask scheduler`` and ``dask worker``.

With a :class:`ResultStore`, every finished task is written to its own file as it arrives
(whole or not at all), and a resumed sweep loads the tasks found there instead of running them.
A worker that dies loses nothing: the scheduler runs its tasks again elsewhere, and a task that
raised is retried (``retries``) before the sweep fails.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import socket
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from typing import Any

from oisac.errors import InputError, OisacError
from oisac.experiments.sweep_store import ResultStore
from oisac.experiments.sweep_workers import (
    call_task,
    code_digest,
    has_bokeh,
    quiet_dask,
    silence_dask,
    trimmed_malloc,
    workers_ignore_ctrl_c,
)

__all__ = [
    "SCHEDULER_ENV",
    "STORE_DIR",
    "ResultStore",
    "Sweep",
    "Task",
    "check_scheduler_address",
    "engine_for",
    "task_key",
]

#: The environment variable naming a scheduler when ``--scheduler`` is not given (Dask's own).
SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
#: The folder of the result store inside a command's output folder.
STORE_DIR = "sweep-store"
#: Seconds to reach a scheduler, and again to see its first worker, before giving up.
CONNECT_TIMEOUT_S = 5.0
#: Times a task that raised is run again before the sweep fails.
RETRIES = 2

#: The Dask setting of the environment variable that the local workers are started without.
TRIM_ENVIRON = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"

_ADDRESS = re.compile(r"tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]{0,252})):(\d{1,5})")


@dataclass(frozen=True)
class Task:
    """One independent piece of a sweep.

    Attributes:
        key: What the result depends on, as text (:func:`task_key`): the store's record name
            and the test of a resumed record. Tasks with equal keys run once.
        fn: A module-level function (workers import it by name).
        args: Positional arguments (picklable).
        kwargs: Keyword arguments (picklable).
        cost: Relative expected run time: costlier tasks are started first, so that the sweep
            does not end waiting for one long task.
    """

    key: str
    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    cost: float = 1.0

    def __call__(self) -> Any:
        """Run the task here."""
        return self.fn(*self.args, **self.kwargs)


def task_key(fn: Callable[..., Any], *parts: Any) -> str:
    """A task's key: the function's qualified name and the ``repr`` of what its result depends on.

    Raises:
        TypeError: A part's ``repr`` holds a memory address (it would differ on every run).
    """
    text = f"{fn.__module__}.{fn.__qualname__}{parts!r}"
    if " at 0x" in text:
        raise TypeError(f"a task key must not hold an object's address: {text[:200]}")
    return text


def check_scheduler_address(address: str) -> tuple[str, int]:
    """The host and port of a scheduler address ``tcp://HOST:PORT``.

    Raises:
        InputError: Not of that form, or a port outside 1..65535.
    """
    match = _ADDRESS.fullmatch(address.strip())
    if match is None:
        raise InputError(
            f"--scheduler: expected tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786), got {address!r}"
        )
    host, port = match.group(1).strip("[]"), int(match.group(2))
    if not 1 <= port <= 65535:
        raise InputError(f"--scheduler {address}: the port must lie in 1..65535, got {port}")
    return host, port


class Sweep:
    """Runs the tasks of sweeps: in this process, on a local Dask cluster, or on a running one.

    Use it as a context manager (the cluster starts on entry and stops on exit); one engine
    can run many sweeps.

    Args:
        workers: Worker processes of the local cluster (1: in this process, no Dask);
            ignored with a scheduler (its cluster has the workers it has).
        scheduler: ``tcp://HOST:PORT`` of a running scheduler, or None for a local run.
        retries: Times a task that raised is run again.
        connect_timeout: Seconds to reach the scheduler, and to see a worker.
        dashboard: Serve the local cluster's dashboard on a free port (if bokeh is installed).

    Raises:
        InputError: ``workers`` out of 1..1024, or a malformed scheduler address.
    """

    def __init__(
        self,
        workers: int = 1,
        scheduler: str | None = None,
        *,
        retries: int = RETRIES,
        connect_timeout: float = CONNECT_TIMEOUT_S,
        dashboard: bool = True,
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 1024:
            raise InputError(f"--workers must be an integer in 1..1024, got {workers!r}")
        self.workers = workers
        self.scheduler = scheduler.strip() if scheduler else None
        if self.scheduler:
            check_scheduler_address(self.scheduler)
        self.retries = retries
        self.connect_timeout = connect_timeout
        self.dashboard = dashboard
        self._client: Any = None
        self._cluster: Any = None
        self._quiet: Any = None
        self._interrupted = False  # a run was interrupted: Dask's loggers stay silenced
        self.computed = 0  # tasks this engine ran (not loaded from a store)
        self.note = ""  # what describe() adds about the cluster

    @classmethod
    def from_args(cls, workers: int, scheduler: str | None = None, **kwargs: Any) -> Sweep:
        """An engine from ``--workers`` and ``--scheduler`` (default: ``$DASK_SCHEDULER_ADDRESS``)."""
        return cls(workers, scheduler or os.environ.get(SCHEDULER_ENV) or None, **kwargs)

    @property
    def kind(self) -> str:
        """``in-process``, ``local`` (a LocalCluster of this engine's) or ``cluster``."""
        if self.scheduler:
            return "cluster"
        return "local" if self.workers > 1 else "in-process"

    @property
    def dashboard_link(self) -> str | None:
        """The Dask dashboard's address, if one is served (its scheduler has bokeh)."""
        if self._client is None or not self.dashboard:
            return None
        try:
            served = "dashboard" in self._client.scheduler_info().get("services", {})
            pages = served and self._client.run_on_scheduler(has_bokeh)
        except (OSError, RuntimeError):
            return None
        return str(self._client.dashboard_link) if pages else None

    def describe(self) -> str:
        """One line: where the tasks run, and the dashboard's address when there is one."""
        if self._client is None:
            return "sweep: in this process (1 worker)"
        n = len(self._client.scheduler_info().get("workers", {}))
        where = f"Dask cluster at {self.scheduler}" if self.scheduler else "local Dask cluster"
        link = self.dashboard_link
        text = f"sweep: {where}, {n} worker{'s' * (n != 1)}" + (f"; dashboard {link}" if link else "")
        return text + (f"; {self.note}" if self.note else "")

    def __enter__(self) -> Sweep:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        """Start the local cluster, or connect to the scheduler and check its workers.

        Raises:
            InputError: The scheduler cannot be reached, has no worker within the timeout, or
                its workers run other code (they would not give the same results).
        """
        if self._client is not None or self.kind == "in-process":
            return
        self._quiet = quiet_dask()
        self._quiet.__enter__()
        try:
            if self.kind == "cluster":
                self._connect()
            else:
                self._start_local()
        except BaseException:
            self.close()
            raise

    def _start_local(self) -> None:
        import dask
        from distributed import Client, LocalCluster

        config = {
            # one task a worker at a time: the costliest tasks start first and none waits behind another
            "distributed.scheduler.worker-saturation": 1.0,
            # Dask's default MALLOC_TRIM_THRESHOLD_ fixes glibc's mmap threshold at 128 KiB: every
            # image-sized array is then mapped and unmapped anew, 1.5x the CPU time of a run here
            TRIM_ENVIRON: None,
        }
        with dask.config.set(config), workers_ignore_ctrl_c():
            self._cluster = LocalCluster(  # type: ignore[no-untyped-call]
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:0",  # a free port (its HTTP server runs in any case)
                # a worker whose heartbeat meets the scheduler shutting down (Ctrl-C) logs an
                # ERROR with a traceback; a task's own failure reaches the client as its exception
                silence_logs=logging.CRITICAL,
            )
        self._client = Client(self._cluster, set_as_default=False)  # type: ignore[no-untyped-call]

    def _connect(self) -> None:
        from distributed import Client

        host, port = check_scheduler_address(self.scheduler or "")
        try:
            with socket.create_connection((host, port), timeout=self.connect_timeout):
                pass
        except OSError as err:
            why = err.strerror or type(err).__name__
            raise InputError(
                f"--scheduler {self.scheduler}: cannot connect ({why}) within {self.connect_timeout:g} s"
            ) from None
        try:
            self._client = Client(  # type: ignore[no-untyped-call]
                self.scheduler, timeout=self.connect_timeout, set_as_default=False
            )
        except (OSError, TimeoutError) as err:
            raise InputError(f"--scheduler {self.scheduler}: not a Dask scheduler ({err})") from None
        try:
            self._client.wait_for_workers(1, timeout=self.connect_timeout)
        except TimeoutError:
            raise InputError(
                f"--scheduler {self.scheduler}: no worker within {self.connect_timeout:g} s "
                f"(start some with `dask worker {self.scheduler}`)"
            ) from None
        mine = code_digest()
        theirs = self._client.run(code_digest, on_error="return")
        trimmed = self._client.run(trimmed_malloc, on_error="return")
        if any(v is True for v in trimmed.values()):
            self.note = (
                "its workers run with MALLOC_TRIM_THRESHOLD_ set, which costs about 1.5x the CPU time "
                "here (see docs/sweeps.md)"
            )
        for worker, got in theirs.items():
            if got != mine:
                what = f"cannot run oisac ({got})" if isinstance(got, BaseException) else "runs other code"
                raise InputError(
                    f"--scheduler {self.scheduler}: worker {worker} {what}: install the same oisac, "
                    "numpy and OpenCV on every worker"
                )

    def close(self) -> None:
        """Stop the local cluster, or disconnect from the scheduler."""
        client, cluster, self._client, self._cluster = self._client, self._cluster, None, None
        try:
            if client is not None:
                client.close(timeout=10)
            if cluster is not None:
                cluster.close(timeout=10)
        except (OSError, RuntimeError, TimeoutError):
            pass  # already going down (an interrupt)
        finally:
            if self._quiet is not None and not self._interrupted:
                self._quiet.__exit__(None, None, None)
            self._quiet = None
            if self._interrupted:
                silence_dask()  # again: a local cluster's close gives Dask back its own levels

    def run(
        self,
        tasks: Sequence[Task],
        store: ResultStore | None = None,
        on_result: Callable[[int, Any], object] | None = None,
    ) -> list[Any]:
        """Run ``tasks`` (those found in ``store`` are loaded instead); results in task order.

        Args:
            tasks: The sweep's tasks.
            store: Where each result is written as it arrives, and looked for first.
            on_result: Called with ``(index, result)`` as each task is done, in the order they
                finish (loaded ones first).

        Returns:
            The results, ``tasks[i]``'s at ``i``.
        """
        results: list[Any] = [None] * len(tasks)
        by_key: dict[str, list[int]] = {}
        for i, task in enumerate(tasks):
            by_key.setdefault(task.key, []).append(i)

        def finish(key: str, value: Any, fresh: bool) -> None:
            if fresh and store is not None:
                store.save(key, value)
            for i in by_key[key]:
                results[i] = value
                if on_result is not None:
                    on_result(i, value)

        todo: list[Task] = []
        for key, idx in by_key.items():
            found, value = store.load(key) if store is not None else (False, None)
            if found:
                finish(key, value, fresh=False)
            else:
                todo.append(tasks[idx[0]])
        if self._client is None:
            for task in todo:
                finish(task.key, task(), fresh=True)
                self.computed += 1
        else:
            self._run_dask(todo, finish)
        return results

    def _run_dask(self, todo: Sequence[Task], finish: Callable[[str, Any, bool], None]) -> None:
        from distributed import KilledWorker, as_completed

        order = sorted(range(len(todo)), key=lambda i: -todo[i].cost)  # stable: ties keep their order
        token = uuid.uuid4().hex[:8]
        futures: dict[Any, Task] = {}
        try:
            for rank, i in enumerate(order):
                task = todo[i]
                digest = hashlib.sha256(task.key.encode()).hexdigest()[:12]
                fut = self._client.submit(
                    call_task,
                    task.fn,
                    task.args,
                    dict(task.kwargs),
                    key=f"{task.fn.__name__}-{digest}-{token}",
                    pure=False,
                    retries=self.retries,
                    priority=len(order) - rank,
                )
                futures[fut] = task
            done = as_completed(  # type: ignore[no-untyped-call]
                list(futures), with_results=True, loop=self._client.loop
            )
            for fut, value in done:
                task = futures.pop(fut)
                finish(task.key, value, True)
                self.computed += 1
                fut.release()
        except KilledWorker as err:
            raise OisacError(f"a task killed every worker that ran it (out of memory?): {err}") from None
        except KeyboardInterrupt:
            self._interrupted = True
            silence_dask()  # and close() keeps it so: Dask logs its teardown as it goes down
            raise
        finally:
            if futures:  # interrupted, or a task failed: nothing more runs for this sweep
                with suppress(OSError, RuntimeError, TimeoutError):
                    self._client.cancel(list(futures))


@contextmanager
def engine_for(engine: Sweep | int) -> Iterator[Sweep]:
    """``engine`` itself (started, left running), or for a worker count a local engine of its own."""
    if isinstance(engine, Sweep):
        engine.start()
        yield engine
        return
    with Sweep(engine) as own:
        yield own
