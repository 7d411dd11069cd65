"""Dask plumbing shared by ``sweep``, ``fleet``, ``reproduce --scheduler`` and ``stabilize``.

:func:`run_tasks` maps a picklable task function over items on ``"none"`` (serially, here),
``"local"`` (a :class:`distributed.LocalCluster` on 127.0.0.1, one single-threaded worker
process per core, forked warm; or, with ``forked=True`` as ``sweep`` asks, no cluster: this
process and copies of it forked at the start; docs/scaling.md#how-local-starts-its-workers),
an address ``"tcp://HOST:PORT"`` (``tls://``, ``ws://``...) of an existing scheduler, or a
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
import threading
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
              batch: int = 1, warm: str = "all", forked: bool = False) -> list:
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
    forked : bool
        ``"local"`` only, where processes can fork (Linux, macOS) and this process runs no
        other thread (a fork copies only the calling thread, and a lock another one held
        would stay held in the child): no Dask cluster; this process is one of the
        ``workers`` and forks the others (:func:`_run_here_and_forked`); ``batch`` is then
        the largest batch a child gets.

    A task whose worker dies is re-run by the scheduler (Dask's
    ``distributed.scheduler.allowed-failures``, 3; the same number of re-runs on a
    forked child) before it comes back as a :class:`TaskFailed`.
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
    if forked and scheduler == "local" and _CAN_FORK and threading.active_count() == 1:
        _run_here_and_forked(fn, items, workers or default_workers(), done, max(1, batch))
        return out
    k = max(1, batch)
    # the last 2k items one per task: the final tasks end close together on every worker
    # (a last batch of k left the other workers idle for up to k items' time)
    tail = max(0, len(items) - 2 * k) if k > 1 else len(items)
    chunks = [range(j, min(j + k, tail)) for j in range(0, tail, k)]
    chunks += [range(j, j + 1) for j in range(tail, len(items))]

    def chunk_done(c, res):
        for i, r in zip(chunks[c], [res] * len(chunks[c]) if isinstance(res, TaskFailed)
                        else res):
            done(i, r)

    with scheduler_session(scheduler, workers, warm=warm) as session:
        _run_dask(functools.partial(_each, fn), [[items[i] for i in c] for c in chunks],
                  session, chunk_done, key_prefix)
    return out


def _call(fn, it):
    """``fn(it)``, or a :class:`TaskFailed` naming what it raised."""
    try:
        return fn(it)
    except Exception as e:  # noqa: BLE001 - one bad task must not stop the rest
        return TaskFailed(describe_error(e))


#: Where this process can fork warm copies of itself (``forked=True`` of :func:`run_tasks`).
_CAN_FORK = sys.platform != "win32" and hasattr(os, "fork")
#: Re-runs of a batch whose child died (a batch that killed more children is a TaskFailed),
#: as Dask's ``distributed.scheduler.allowed-failures``.
ALLOWED_FAILURES = 3


def _child(conn, fn) -> None:
    """A forked child's loop: receive a batch of items, send back ``_call(fn, item)`` of each,
    until the pipe closes (or a None). Ctrl-C is the parent's to handle. It ends with
    ``os._exit``: nothing the parent had buffered (its output, its exit handlers) runs twice."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        while True:
            try:
                batch = conn.recv()
            except (EOFError, OSError):
                return
            if batch is None:
                return
            conn.send([_call(fn, it) for it in batch])
    finally:
        os._exit(0)


@dataclass
class _Kid:
    proc: object
    conn: object
    batches: list  # the index lists sent and not answered yet, oldest (running) first


def _run_here_and_forked(fn, items, workers: int, done, max_batch: int) -> None:
    """``done(i, _call(fn, items[i]))`` for every item, run by this process and
    ``workers - 1`` children forked from it at the start: no cluster to start or stop and
    no imports or compiled kernels to load again in a worker (a child is a copy of this
    process), and this process works instead of waiting. The children get batches through
    a pipe, guided self-scheduling: ``ceil(left / (2 * workers))`` items, at most
    ``max_batch``, so the batches shrink as the work does and everything ends together;
    each child holds a second batch while there are plenty, so it never waits for this
    process to finish a run of its own. A child that dies (killed, out of memory) is
    forked again and its batches are run again (by children only), up to
    :data:`ALLOWED_FAILURES` times for the one it was running; then that batch's items are
    :class:`TaskFailed`."""
    import collections
    import multiprocessing
    import multiprocessing.connection

    ctx = multiprocessing.get_context("fork")
    todo = collections.deque(range(len(items)))
    deaths: collections.Counter = collections.Counter()  # item -> children it killed
    kids: list[_Kid] = []

    def fork() -> _Kid:
        mine, theirs = ctx.Pipe()
        p = ctx.Process(target=_child, args=(theirs, fn), daemon=True,
                        name="steadyaim-worker")
        p.start()
        theirs.close()
        return _Kid(p, mine, [])

    def feed(k: int) -> None:
        """Send child ``k`` work up to its depth (a new child first if it has died)."""
        if kids[k].proc.exitcode is not None and not kids[k].batches:
            lost(kids[k])
        kid = kids[k]
        depth = 2 if len(todo) >= 4 * workers else 1
        while todo and len(kid.batches) < depth:
            g = max(1, min(max_batch, -(-len(todo) // (2 * workers))))
            b = [todo.popleft() for _ in range(min(g, len(todo)))]
            kid.batches.append(b)
            try:
                kid.conn.send([items[i] for i in b])
            except OSError:  # it died meanwhile: collect() finds it
                break

    def lost(kid: _Kid) -> None:
        """``kid`` died: its batches back to the front of the work, but the items of the one
        it was running that have now killed too many (:class:`TaskFailed`); a new child."""
        code = kid.proc.exitcode
        kid.conn.close()
        for j, b in enumerate(reversed(kid.batches)):
            if j == len(kid.batches) - 1:  # the oldest: the one it was running
                deaths.update(b)
                for i in [i for i in b if deaths[i] > ALLOWED_FAILURES]:
                    b.remove(i)
                    done(i, TaskFailed(f"KilledWorker: the worker process running it died "
                                       f"{deaths[i]} times (last exit code {code})"))
            todo.extendleft(reversed(b))
        kids[kids.index(kid)] = fork()

    def collect(timeout) -> None:
        """Take in every answer that is ready (waiting up to ``timeout`` s for one)."""
        busy = [k for k in kids if k.batches]
        ready = multiprocessing.connection.wait(
            [k.conn for k in busy] + [k.proc.sentinel for k in busy], timeout)
        for kid in busy:
            if kid.conn in ready:
                try:
                    res = kid.conn.recv()
                except (EOFError, OSError):
                    kid.proc.join()
                    lost(kid)
                    continue
                for i, r in zip(kid.batches.pop(0), res):
                    done(i, r)
            elif kid.proc.sentinel in ready:
                kid.proc.join()
                lost(kid)

    try:
        kids.extend(fork() for _ in range(max(0, workers - 1)))
        while todo or any(k.batches for k in kids):
            for k in range(len(kids)):
                feed(k)
            if todo and not deaths[todo[-1]]:  # never one that has killed a process
                i = todo.pop()  # this process from the back, the children from the front
                done(i, _call(fn, items[i]))
                collect(0)
            else:
                collect(None)
    finally:
        for kid in kids:
            if kid.batches:  # still running one (an interrupt, an error here): stop it
                kid.proc.kill()
            with contextlib.suppress(Exception):
                kid.conn.send(None)  # else it is waiting for work: it exits
            kid.conn.close()
        for kid in kids:
            kid.proc.join(timeout=10.0)
            if kid.proc.is_alive():  # pragma: no cover - a child that would not end
                kid.proc.kill()
                kid.proc.join()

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
