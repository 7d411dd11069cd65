"""Dask plumbing shared by ``sweep``, ``fleet``, ``reproduce --scheduler`` and ``stabilize``.

:func:`run_tasks` maps a picklable task function over items on ``"none"`` (serially, here),
``"local"`` (a :class:`distributed.LocalCluster` on 127.0.0.1, one single-threaded worker
process per core, forked warm: docs/scaling.md#how-local-starts-its-workers), an address
``"tcp://HOST:PORT"`` (``tls://``, ``ws://``...) of an existing scheduler, or a
:class:`distributed.Client` you hold. Results come back as they finish (``on_result`` in
the caller's thread), so a crash loses only the runs in flight; a task whose worker dies is
re-run by the scheduler, and one that still cannot run comes back as a :class:`TaskFailed`.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import re
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

from steadyaim.analysis._progress import Progress, check_progress

__all__ = ["SCHEDULERS", "check_scheduler", "run_tasks", "TaskFailed", "default_workers",
           "describe_error", "scheduler_session"]

#: The scheduler choices besides an address.
SCHEDULERS = ("none", "local")

_ADDRESS = re.compile(r"^(tcp|tls|ws|wss|inproc|ucx)://[^\s/]+$")


@dataclass(frozen=True)
class TaskFailed:
    """A task that did not produce a result (worker lost too often, or a Dask error)."""

    error: str


def describe_error(exc: BaseException) -> str:
    """One line: ``TypeName: message`` (the last line of the message if it has several)."""
    msg = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {msg[-1] if msg else ''}".rstrip(": ")


def default_workers() -> int:
    """Worker processes of the local cluster: one per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def check_scheduler(scheduler, *, name: str = "--scheduler") -> None:
    """ValueError naming ``name`` unless ``scheduler`` is none, local, an address or a Client."""
    if isinstance(scheduler, str):
        if scheduler in SCHEDULERS:
            return
        if _ADDRESS.match(scheduler):
            scheme, rest = scheduler.split("://", 1)
            if scheme in ("inproc", "ucx"):
                return
            host_port = rest.split("]")[-1]  # past an IPv6 [address]
            if ":" not in host_port:
                return  # no port: Dask's default
            port = host_port.rpartition(":")[2]
            if port.isdigit() and 1 <= int(port) <= 65535:  # int() of "p" failed later
                return
            raise ValueError(f"{name} {scheduler}: needs a port number 1..65535 "
                             f"({scheme}://HOST:PORT)")
    elif type(scheduler).__name__ == "Client":
        return
    raise ValueError(f"{name} must be 'none', 'local' or tcp://HOST:PORT; got {scheduler!r}")


_BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _warm_fork_server(warm: str = "all") -> None:
    """Start worker processes from a fork server that has imported steadyaim and loaded its
    kernels (:mod:`steadyaim.analysis._warm`; ``warm``: ``"all"`` or one sweep pipeline's
    kernels only): a worker then starts in well under a second instead of importing
    everything itself (spawn, Dask's default). Only when Dask's
    ``distributed.worker.multiprocessing-method`` is still its default. The first call in
    a process decides what its fork server holds."""
    import multiprocessing
    import multiprocessing.forkserver

    import dask
    from distributed.utils import get_mp_context

    if dask.config.get("distributed.worker.multiprocessing-method") not in ("spawn",
                                                                            "forkserver"):
        return
    if sys.platform == "win32":  # pragma: no cover - no fork server
        return
    dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"})
    ctx = get_mp_context()  # Dask's own preload list first
    preload = list(getattr(multiprocessing.forkserver._forkserver, "_preload_modules", []))
    if "steadyaim.analysis._warm" not in preload:
        ctx.set_forkserver_preload([*preload, "steadyaim.analysis._warm"])
    env = (*_BLAS_ENV, "STEADYAIM_WARM_FORKSERVER")
    old = {k: os.environ.get(k) for k in env}
    try:  # one BLAS / OpenMP thread per worker process, as Dask sets for spawned workers
        for k in _BLAS_ENV:
            os.environ[k] = "1"
        os.environ["STEADYAIM_WARM_FORKSERVER"] = warm
        multiprocessing.forkserver.ensure_running()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


#: Dask settings of the local cluster (its workers get them too): the statistical
#: profiler samples every worker's task thread each 10 ms and the system and memory
#: monitors poll psutil several times a second. On a 2-core machine those threads
#: take CPU from the runs themselves; a local cluster here has no dashboard to show
#: them, so they are off (profiler, GIL monitor) or slowed (monitors).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


def _local_cluster(workers: int, warm: str = "all"):
    import dask
    from distributed import LocalCluster  # distributed's config defaults before set() below

    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        _warm_fork_server(warm)
        return LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            scheduler_port=0,
            # the scheduler's small HTTP server (health, metrics) on a free loopback port, not
            # on 8787 of every interface
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
            silence_logs=logging.ERROR,
        )


@contextlib.contextmanager
def scheduler_session(scheduler="local", workers: int | None = None, *,
                      warm: str = "all") -> Iterator:
    """One cluster for several :func:`run_tasks` calls (a command's simulation, then its
    figures): yields ``"none"`` for ``"none"``, else a :class:`distributed.Client` (a
    LocalCluster started here for ``"local"``, a connection for an address), closed on exit.
    A Client passed in is yielded as it is and left open. ``warm``: what the local
    cluster's fork server loads (:func:`_warm_fork_server`)."""
    check_scheduler(scheduler)
    if not isinstance(scheduler, str) or scheduler == "none":
        yield scheduler
        return
    client, cluster = _connect(scheduler, workers, warm)
    try:
        yield client
    finally:
        _close(client, cluster)


def _close(client, cluster) -> None:
    client.close()
    if cluster is not None:
        cluster.close()


def _connect(scheduler: str, workers: int | None, warm: str = "all"):
    """``(client, cluster or None)`` for ``"local"`` or an address."""
    from distributed import Client

    if scheduler == "local":
        n = workers or default_workers()
        if n < 1:
            raise ValueError(f"--workers must be >= 1; got {n}")
        cluster = _local_cluster(n, warm)
        return Client(cluster), cluster
    try:
        return Client(scheduler, timeout="10s"), None
    except OSError as e:
        raise ValueError(f"--scheduler {scheduler}: cannot connect: {e}") from None


def run_tasks(fn: Callable, items: Sequence, *, scheduler="local", workers: int | None = None,
              on_result: Callable[[int, object], None] | None = None,
              progress: Progress | None = None, key_prefix: str = "steadyaim",
              batch: int = 1, warm: str = "all", head_start: bool = False) -> list:
    """``[fn(item) for item in items]``, on the given scheduler, results in item order.

    Parameters
    ----------
    fn : callable
        Module-level (picklable) function of one item. It should catch its own
        errors if they are results (sweep runs record them); an exception it lets
        out becomes a :class:`TaskFailed` for that item, and the others go on.
    items : sequence
    scheduler : "none", "local", an address ("tcp://HOST:PORT") or a distributed.Client
    workers : int, optional
        Worker processes of ``"local"`` (default :func:`default_workers`).
    on_result : callable(index, result), optional
        Called in this thread as each result arrives (completion order).
    progress : callable(done, total), optional
        Called in this thread after each result (:data:`steadyaim.analysis.Progress`;
        the command line draws it).
    batch : int
        Items per Dask task (the client's own cost per task stays small against short
        runs), the last ``2 * batch`` items one per task; a failed task is a
        :class:`TaskFailed` for each of its items.
    warm : str
        What the fork server of ``"local"`` loads: ``"all"``, or one sweep pipeline's
        kernels (:mod:`steadyaim.analysis._warm`).
    head_start : bool
        ``"local"`` only: start the cluster in a thread and meanwhile run items here, in
        order, until it is up (the fork server's imports and warm-up take one core for
        seconds while the other has nothing to do); the rest go to the cluster.

    A task whose worker dies is re-run by the scheduler (Dask's
    ``distributed.scheduler.allowed-failures``, 3) before it comes back as a
    :class:`TaskFailed`.
    """
    check_scheduler(scheduler)
    items = list(items)
    out: list = [None] * len(items)
    progress = check_progress(progress)
    n_done = 0

    def done(i, r):
        nonlocal n_done
        out[i] = r
        if on_result is not None:
            on_result(i, r)
        n_done += 1
        if progress is not None:
            progress(n_done, len(items))

    if not items:
        return out
    if scheduler == "none":
        for i, it in enumerate(items):
            done(i, _call(fn, it))
        return out
    if head_start and scheduler == "local":
        (client, cluster), first = _start_local_running_here(fn, items, workers, warm, done)
    else:
        client = cluster = None
        first = 0
    k = max(1, batch)
    # the last 2k items one per task: the final tasks end close together on every worker
    # (a last batch of k left the other workers idle for up to k items' time)
    tail = max(first, len(items) - 2 * k) if k > 1 else len(items)
    chunks = [range(j, min(j + k, tail)) for j in range(first, tail, k)]
    chunks += [range(j, j + 1) for j in range(tail, len(items))]

    def chunk_done(c, res):
        for i, r in zip(chunks[c], [res] * len(chunks[c]) if isinstance(res, TaskFailed)
                        else res):
            done(i, r)

    ctx = (scheduler_session(scheduler, workers, warm=warm) if client is None
           else contextlib.closing(_Closer(client, cluster)))
    with ctx as session:
        _run_dask(functools.partial(_each, fn), [[items[i] for i in c] for c in chunks],
                  client if client is not None else session, chunk_done, key_prefix)
    return out


def _call(fn, it):
    """``fn(it)``, or a :class:`TaskFailed` naming what it raised."""
    try:
        return fn(it)
    except Exception as e:  # noqa: BLE001 - one bad task must not stop the rest
        return TaskFailed(describe_error(e))


@dataclass
class _Closer:
    client: object
    cluster: object

    def close(self) -> None:
        _close(self.client, self.cluster)


def _start_local_running_here(fn, items, workers, warm, done):
    """``((client, cluster), n)``: a local cluster started in a thread while this thread ran
    ``items[:n]`` (``done`` called for each)."""
    import concurrent.futures

    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="steadyaim-cluster")
    fut = pool.submit(_connect, "local", workers, warm)
    pool.shutdown(wait=False)
    n = 0
    try:
        while n < len(items) and not fut.done():
            done(n, _call(fn, items[n]))
            n += 1
    except BaseException:  # an interrupt or a callback's error: still close what started
        with contextlib.suppress(Exception):
            _close(*fut.result())
        raise
    return fut.result(), n


def _each(fn, items) -> list:
    """``fn`` of each item: one Dask task of several items."""
    return [fn(it) for it in items]


def _run_dask(fn, items, client, done, key_prefix) -> None:
    import uuid

    from distributed import as_completed

    tag = uuid.uuid4().hex[:8]
    futures = {}
    for i, it in enumerate(items):
        f = client.submit(fn, it, key=f"{key_prefix}-{tag}-{i}", pure=False)
        futures[f] = i
    for f in as_completed(list(futures)):
        i = futures.pop(f)
        try:
            r = f.result()
        except Exception as e:  # noqa: BLE001 - KilledWorker, a task's own error, ...
            r = TaskFailed(describe_error(e))
        done(i, r)
        f.release()
