"""Work that outgrows one core: independent tasks on Dask (``dask.distributed``).

``run_tasks(fn, items)`` maps a picklable function over items: on a local cluster of
processes on this machine by default (one single-threaded worker per core; scheduler,
workers and dashboard bound to 127.0.0.1, the dashboard on a free port), on an existing cluster with
``scheduler="tcp://host:8786"``, or in this process with ``scheduler="serial"``. Tasks carry
their own seeds, so the results do not depend on where or in which order they run.

What the tasks share (``shared``: e.g. the robot and the problem they all use) is one
object, passed as the first argument of every call: as it is in this process, or sent once to
each Dask worker (scattered, broadcast), where its tasks find the same copy. Robots travel by
their ``load_robot`` arguments (``load_robot_of``), not pickled.
"""

from __future__ import annotations

import os
import re

#: seconds to wait for an existing scheduler before giving up (Dask's own default is 30 s)
CONNECT_TIMEOUT = 5.0
_ADDRESS = re.compile(r"tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?):([0-9]{1,5})",
                      re.ASCII)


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


def run_tasks(fn, items, scheduler: str | None = None, workers: int | None = None,
              progress=None, shared=None) -> list:
    """[fn(item) for item in items], or [fn(shared, item) ...] when ``shared`` is given, in
    parallel on Dask (see the module docstring)."""
    items = list(items)
    call = fn if shared is None else (lambda item: fn(shared, item))
    if check_address(scheduler) == "local":
        scheduler = None

    def tell(k):
        if progress is not None and (k % max(1, len(items) // 10) == 0 or k == len(items)):
            progress(f"{k} of {len(items)} tasks done")
    if scheduler == "serial" or len(items) <= 1:
        out = []
        for k, item in enumerate(items, 1):
            out.append(call(item))
            tell(k)
        return out
    from dask.distributed import Client, LocalCluster, as_completed
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, host="127.0.0.1",
                               dashboard_address="127.0.0.1:0")  # None still takes :8787
        client = Client(cluster)
    else:
        client = connect(scheduler)
    try:
        if shared is None:
            futures = client.map(fn, items, pure=False)
        else:  # one copy per worker, which all its tasks receive
            one = client.scatter(shared, broadcast=True, hash=False)
            futures = client.map(fn, [one] * len(items), items, pure=False)
        if progress is not None:
            for k, _ in enumerate(as_completed(futures), 1):
                tell(k)
        return client.gather(futures)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
