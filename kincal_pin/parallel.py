"""Work that outgrows one core: independent tasks in a pool of processes, or on Dask.

``run_tasks(fn, items)`` maps a picklable function over items: in a pool of processes on
this machine by default (``concurrent.futures``, one process per core, started by
``spawn``: nothing of this process but the arguments is copied), on an existing Dask cluster
with ``scheduler="tcp://host:8786"`` (``pip install kincal_pin[dask]``), or in this process
with ``scheduler="serial"``. Tasks carry their own seeds, so the results do not depend on
where or in which order they run.

*(changed, issue 23)* The local default was a Dask LocalCluster; a pool of processes does
the same for one machine without a scheduler, nannies or open ports, and starts far sooner
(40 trivial tasks: ``benchmarks/bench_parallel.py --trivial``). Dask is an extra, needed only
for a scheduler's address.

What the tasks share (``shared``: e.g. the robot and the problem they all use) is one
object, passed as the first argument of every call: as it is in this process, or sent once to
each worker (the pool's initializer; Dask: scattered, broadcast), where its tasks find the
same copy. Robots travel by their ``load_robot`` arguments (``load_robot_of``), not pickled.
"""

from __future__ import annotations

import contextvars
import os
import re

from .progress import bar

#: seconds to wait for an existing scheduler before giving up (Dask's own default is 30 s)
CONNECT_TIMEOUT = 5.0
_ADDRESS = re.compile(r"tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?):([0-9]{1,5})",
                      re.ASCII)
#: the shared object in a worker of the local pool: set by the pool's initializer in each
#: worker process (which runs its tasks in the thread that ran the initializer, so they see
#: it); never set in the calling process
_SHARED: contextvars.ContextVar = contextvars.ContextVar("kincal_pool_shared")


def check_address(scheduler: str | None) -> str | None:
    """``scheduler`` if it is None, "serial", "local" or tcp://HOST:PORT with a port from 1
    to 65535; else a KincalError saying what is expected."""
    from .errors import KincalError
    if scheduler is None or scheduler in ("serial", "local"):
        return scheduler
    m = _ADDRESS.fullmatch(str(scheduler))
    if not m or not 1 <= int(m.group(2)) <= 65535:
        raise KincalError(f"scheduler {scheduler!r}: expected serial, local or a Dask "
                          "scheduler's address tcp://HOST:PORT (port 1 to 65535), e.g. "
                          "tcp://127.0.0.1:8786")
    return scheduler


def connect(scheduler: str):
    """A Dask client of the scheduler at ``scheduler``, or one KincalError naming it."""
    from dask.distributed import Client

    from .errors import KincalError
    try:
        return Client(check_address(scheduler), timeout=CONNECT_TIMEOUT)
    except Exception as exc:  # noqa: BLE001 -- whatever the failure, one error naming the address
        detail = " ".join(str(exc).split())[:200] or type(exc).__name__
        if not isinstance(exc, OSError):  # e.g. MemoryError: bytes that are no Dask frame
            detail = ("what listens there does not answer as a Dask scheduler "
                      f"({type(exc).__name__}: {detail})")
        raise KincalError(f"cannot reach the Dask scheduler at {scheduler}: {detail}") from None


def load_robot_of(load_args: dict):
    """The robot of ``load_args`` (``Robot.load_args``), loaded again."""
    from .robot import load_robot
    return load_robot(load_args["source"], package_dirs=load_args.get("package_dirs", ()),
                      **load_args.get("xacro_args", {}))


def _receive(shared) -> None:
    """The local pool's initializer: keep ``shared`` for this worker's tasks."""
    _SHARED.set(shared)


def _call_shared(fn, item):
    """``fn(shared, item)`` in a worker of the local pool."""
    return fn(_SHARED.get(), item)


def _dask_client(scheduler: str):
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        from .errors import KincalError
        raise KincalError(f"scheduler {scheduler}: Dask is not installed; install the extra "
                          "with pip install 'kincal_pin[dask]', or use serial or local (a "
                          "pool of processes on this machine)") from None
    return connect(scheduler)


def run_tasks(fn, items, scheduler: str | None = None, workers: int | None = None,
              progress=None, shared=None, desc: str = "tasks") -> list:
    """[fn(item) for item in items], or [fn(shared, item) ...] when ``shared`` is given, in
    parallel (see the module docstring): ``scheduler`` None or "local" (a pool of
    ``workers`` processes, default one per core), "serial", or a Dask scheduler's address.
    ``progress(message)`` is told of every tenth of the tasks done; a bar named ``desc``
    (``kincal_pin.progress``) counts them."""
    items = list(items)
    scheduler = check_address(scheduler)
    if scheduler not in (None, "local", "serial"):
        client = _dask_client(scheduler)  # before any work: a wrong address fails at once
    else:
        client = None

    with bar(desc, total=len(items), unit="task") as shown:
        def tell(k):
            shown.update(1)
            if progress is not None and (k % max(1, len(items) // 10) == 0 or k == len(items)):
                progress(f"{k} of {len(items)} tasks done")
        if client is not None:
            return _on_dask(client, fn, items, shared, tell)
        if scheduler == "serial" or len(items) <= 1:
            out = []
            for k, item in enumerate(items, 1):
                out.append(fn(item) if shared is None else fn(shared, item))
                tell(k)
            return out
        return _in_pool(fn, items, shared, workers, tell)


def _in_pool(fn, items, shared, workers, tell) -> list:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    n = max(1, min(workers or os.cpu_count() or 1, len(items)))
    out: list = [None] * len(items)
    # spawn: a fresh interpreter per worker, never a fork of this (threaded) process
    ctx = multiprocessing.get_context("spawn")
    pool_of = (ProcessPoolExecutor(n, mp_context=ctx) if shared is None else
               ProcessPoolExecutor(n, mp_context=ctx, initializer=_receive, initargs=(shared,)))
    with pool_of as pool:
        if shared is None:
            futures = {pool.submit(fn, item): k for k, item in enumerate(items)}
        else:
            futures = {pool.submit(_call_shared, fn, item): k for k, item in enumerate(items)}
        try:
            for k, done in enumerate(as_completed(futures), 1):
                out[futures[done]] = done.result()
                tell(k)
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    return out


def _on_dask(client, fn, items, shared, tell) -> list:
    from dask.distributed import as_completed
    try:
        if shared is None:
            futures = client.map(fn, items, pure=False)
        else:  # one copy per worker, which all its tasks receive
            one = client.scatter(shared, broadcast=True, hash=False)
            futures = client.map(fn, [one] * len(items), items, pure=False)
        for k, _ in enumerate(as_completed(futures), 1):
            tell(k)
        return client.gather(futures)
    finally:
        client.close()
