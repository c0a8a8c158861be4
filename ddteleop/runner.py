"""The one runner of ``ddteleop study`` and ``ddteleop sweep``: in-memory trials on a Dask cluster.

Without a scheduler address the cluster is a ``distributed.LocalCluster`` of one single-threaded
worker process per core this process may run on (its CPU affinity), every listener on 127.0.0.1;
with ``--scheduler tcp://HOST:PORT`` it is a cluster started elsewhere with Dask's own ``dask
scheduler`` and ``dask worker`` commands (docs/sweep.md). A worker receives each trial's whole
``Config`` and its ``Task`` as data, never a path on the client's machine, and runs it with
``run_memory_trial``.

A trial is identified by ``trial_key``: a hash of its whole configuration, its task and the code
version, so a finished trial can be recognised and skipped. A job that raises (or whose worker
dies more often than Dask tolerates) is retried once; its error is kept and the others go on.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import sys
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterator

from services.common import signals

LOOPBACK = "127.0.0.1"
# what decides a trial's numbers: this source (the services, and the modules that configure, run
# and measure a trial; not the report's) and the numerical libraries' versions
CODE_SOURCES = ("services", "ddteleop/config.py", "ddteleop/trial.py", "ddteleop/study.py", "ddteleop/runner.py")
CODE_LIBRARIES = ("numpy", "scipy", "pybullet", "msgpack")


def local_cores() -> int:
    """The cores this process may run on (its CPU affinity), not the machine's count."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@lru_cache(maxsize=None)
def code_version() -> str:
    """A hash of ``CODE_SOURCES`` (every ``.py`` and data file, as this process imports them), the
    Python version and the versions of ``CODE_LIBRARIES``."""
    from importlib.metadata import version

    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256(sys.version.encode())
    for lib in CODE_LIBRARIES:
        digest.update(f"{lib}=={version(lib)}".encode())
    for source in CODE_SOURCES:
        top = root / source
        for path in sorted(top.rglob("*")) if top.is_dir() else [top]:
            if path.suffix in (".py", ".json") and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(root)).encode())
                digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _digest(tree) -> str:
    return hashlib.sha256(json.dumps(tree, sort_keys=True).encode()).hexdigest()[:24]


def task_data(task) -> dict:
    """The task as plain data for a worker (``Task.to_dict`` and its ``digest``)."""
    data = task.to_dict()
    return {**data, "digest": _digest(data)}


_TASKS: dict = {}


def task_from_data(data: dict):
    """On a worker: the ``Task`` of ``task_data``, built once per process and digest."""
    task = _TASKS.get(data["digest"])
    if task is None:
        from services.common.task import Task

        task = _TASKS[data["digest"]] = Task(data["points_m"], data["obstacles"], data["name"])
    return task


def trial_key(config, task: dict) -> str:
    """The trial's identity: its whole configuration, its task (``task_data``) and the code version.

    The task enters by its content, not by the path it was read from.
    """
    tree = config.as_dict()
    tree["trial"] = {**tree["trial"], "task_file": ""}
    return _digest({"config": tree, "task": task["digest"], "code": code_version()})


@dataclass
class Job:
    """One call to run on a worker: ``fn(*args)``; ``name`` is what a message calls it."""

    name: str
    fn: Callable
    args: tuple
    priority: int = 0  # higher runs first
    meta: Any = None  # the caller's, handed back in the Outcome


@dataclass
class Outcome:
    job: Job
    value: Any = None
    error: str = ""  # the last attempt's error ("" when it succeeded)
    errors: list = field(default_factory=list)  # every failed attempt's error, in order
    attempts: int = 0

    @property
    def ok(self) -> bool:
        return not self.error


# What a trial's worker pays for Dask's own bookkeeping, cut down: its statistical profiler samples
# the running trial's stack every 10 ms from the event loop, taking the GIL each time, for the
# dashboard's profile page only; every server measures its event loop's tick every 20 ms and the
# nanny polls its worker's memory every 100 ms. Idle, a LocalCluster of one worker otherwise
# takes ~7 % of a core (the client process 4 %, the worker 2.6 %), taken from the trials.
WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
}


# How long closing the client may take before the command goes on without it: the journal holds
# every finished trial by then, and Dask's own bound (twice the connect timeout, 60 s) would raise
# in place of the KeyboardInterrupt being handled.
CLOSE_TIMEOUT_S = 10


@contextmanager
def sigint_interrupts() -> Iterator[None]:
    """SIGINT raises ``KeyboardInterrupt`` inside, however the process was started.

    Python installs that handler only if SIGINT was not ignored when it started, and a shell without
    job control starts every background command (``cmd &`` in a script, or in any subshell) with
    SIGINT ignored, as are all their children: there, a runner's client would wait for its trials
    whatever SIGINT it was sent. Only the main thread can set a handler; elsewhere nothing changes.
    """
    with signals.handled(signal.default_int_handler, (signal.SIGINT,)):
        yield


def close_client(client, timeout_s: float = CLOSE_TIMEOUT_S) -> None:
    """``client.close`` within ``timeout_s``; past it, a warning and the client is left to the
    process's exit (Dask's own exit hook gives it 3 s more)."""
    try:
        client.close(timeout=timeout_s)
    except TimeoutError:
        print(f"runner: the Dask client did not close within {timeout_s:g} s; leaving it", file=sys.stderr)


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, dashboard: bool = False):
    """A ``distributed.Client`` on the cluster at ``scheduler``, or on a new loopback LocalCluster.

    The LocalCluster has ``workers`` (default: ``local_cores()``) single-threaded worker processes;
    its scheduler, workers and nannies listen on 127.0.0.1 only, on free ports, and so does the
    dashboard when ``dashboard`` is asked for (and bokeh is installed). Inside, SIGINT raises
    ``KeyboardInterrupt`` (``sigint_interrupts``), and the client's close is bounded
    (``close_client``), so an interrupted command exits whatever its workers are doing.
    """
    import logging

    import dask
    from distributed import Client, LocalCluster

    logging.getLogger("distributed").setLevel(logging.WARNING)  # its INFO lines would drown the bar
    with sigint_interrupts():
        if scheduler:
            client = Client(scheduler, timeout="30s")
            try:
                yield client
            finally:
                close_client(client)
            return
        # set while the cluster runs: the scheduler and nannies live in this process, and the nannies
        # hand the config on to the worker processes they start
        with dask.config.set(WORKER_CONFIG):
            cluster = LocalCluster(n_workers=workers or local_cores(), threads_per_worker=1, processes=True,
                                   host=LOOPBACK, scheduler_port=0, dashboard_address=None,
                                   worker_dashboard_address=None,
                                   # the scheduler's HTTP server (health, metrics; the dashboard if on)
                                   # would take the fixed port 8787 otherwise
                                   scheduler_kwargs={"dashboard": dashboard and _has_bokeh(),
                                                     "dashboard_address": f"{LOOPBACK}:0"})
            try:
                client = Client(cluster)
                try:
                    yield client
                finally:
                    close_client(client)
            finally:
                cluster.close()


def _has_bokeh() -> bool:
    from importlib.util import find_spec

    return find_spec("bokeh") is not None


def worker_count(client) -> int:
    return sum(w["nthreads"] for w in client.scheduler_info(n_workers=-1)["workers"].values())


def run_jobs(client, jobs: list[Job], *, retries: int = 1, progress: bool = True,
             desc: str = "trials") -> Iterator[Outcome]:
    """Submit every job and yield each one's ``Outcome`` as it completes.

    A job that fails is submitted again up to ``retries`` times; its outcome carries every error.
    Interrupting the iteration (Ctrl-C) cancels what has not finished.
    """
    from distributed import as_completed
    from tqdm import tqdm

    attempts: dict[int, int] = {}
    errors: dict[int, list] = {}
    by_future = {}

    def submit(i):
        job = jobs[i]
        attempts[i] = attempts.get(i, 0) + 1
        fut = client.submit(job.fn, *job.args, pure=False, priority=job.priority)
        by_future[fut.key] = i
        return fut

    futures = as_completed([submit(i) for i in range(len(jobs))])
    bar = tqdm(total=len(jobs), desc=desc, unit="trial", file=sys.stderr, disable=not progress or None)
    try:
        for fut in futures:
            i = by_future.pop(fut.key)
            job = jobs[i]
            if fut.status == "finished":
                value, error = fut.result(), ""
            else:
                value, error = None, _error_text(fut)
            fut.release()
            if error:
                errors.setdefault(i, []).append(error)
                if attempts[i] <= retries:
                    print(f"{desc}: {job.name} failed (attempt {attempts[i]}), retrying: "
                          f"{error.strip().splitlines()[-1]}", file=sys.stderr)
                    futures.add(submit(i))
                    continue
            bar.update()
            yield Outcome(job, value, error, errors.get(i, []), attempts[i])
    except BaseException:
        client.cancel(list(futures.futures))
        raise
    finally:
        bar.close()


def _error_text(fut) -> str:
    try:
        exc = fut.exception()
        tb = fut.traceback()
    except Exception as why:  # noqa: BLE001 - a cancelled or lost future: say so
        return f"{type(why).__name__}: {why}"
    lines = traceback.format_exception(type(exc), exc, tb) if tb is not None else [f"{type(exc).__name__}: {exc}\n"]
    return "".join(lines)[-4000:]


def require_code_version(expected: str | None) -> None:
    """On a worker: refuse to run a trial with other code than the client's (its key would lie)."""
    if expected is not None and expected != code_version():
        raise RuntimeError(f"this worker's code version {code_version()} differs from the client's {expected}: "
                           "install the same ddteleop on every host")
