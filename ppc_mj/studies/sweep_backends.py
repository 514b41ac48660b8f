"""Backends of ``ppc-mj sweep``: where the runs execute. Each calls ``fn(raw)`` once per task and hands
the row to ``on_result(run_id, row)`` in the driver process, which alone writes results (a Ray worker
may be on another machine)."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

from ..errors import PPCError

Task = tuple[str, dict]
Fn = Callable[[dict], dict[str, Any]]
OnResult = Callable[[str, dict[str, Any]], None]


def _init_worker() -> None:
    """Runs in each pool worker before it imports NumPy: one BLAS thread per worker (a run is serial;
    more threads would only compete with the other workers for the same cores, and Ray sets the same
    for its tasks), and Ctrl-C left to the driver, which stops the workers."""
    import signal

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_driver()


def watch_driver(every: float = 1.0) -> None:
    """A worker exits once its driver is gone (killed with SIGKILL, or ended before it could stop the
    pool): otherwise it stays, idle and holding its memory. A daemon thread checks the parent pid."""
    import threading
    import time

    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(every)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="watch-driver", daemon=True).start()


def stop_workers(pool: Any) -> None:
    """End a process pool's workers now: running samples would otherwise finish before the interpreter may
    exit (its exit joins the pool)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()


def run_local(fn: Fn, tasks: Sequence[Task], workers: int, on_result: OnResult) -> None:
    """A process pool on this machine (spawned workers: no state inherited from the driver)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(tasks))),
                               mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker)
    try:
        futures = {pool.submit(fn, raw): run_id for run_id, raw in tasks}
        for fut in as_completed(futures):
            on_result(futures[fut], fut.result())
    except BrokenProcessPool:
        raise PPCError("a worker process died (a crash outside Python); the finished samples are kept, "
                       "rerun the same command to resume") from None
    except BaseException:
        stop_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run_ray(fn: Fn, tasks: Sequence[Task], workers: int, on_result: OnResult,
            address: str | None = None) -> None:
    """Ray tasks: on the cluster at ``address`` (every node needs ppc_mj installed) or on a local Ray
    started for this sweep with ``workers`` CPUs. At most twice the CPU count is in flight."""
    if not address:
        # Read by Ray at import: a Ray without cluster support binds to 127.0.0.1, not the node's network
        # address, which is all a Ray started for one sweep on this machine needs.
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    try:
        import ray
    except ImportError:
        raise PPCError("--backend ray needs Ray: pip install 'ppc_mj[ray]'") from None
    import logging

    started = not ray.is_initialized()
    if started:
        opts = {"logging_level": logging.WARNING, "log_to_driver": False}
        if address:
            print(f"connecting to the Ray cluster at {address}", file=sys.stderr)
            ray.init(address=address, **opts)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, **opts)
    remote = ray.remote(num_cpus=1, max_retries=0)(fn)
    limit = 2 * max(1, int(ray.cluster_resources().get("CPU", workers)))
    queue = iter(tasks)
    pending: dict[Any, str] = {}
    try:
        while True:
            for run_id, raw in queue:
                pending[remote.remote(raw)] = run_id
                if len(pending) >= limit:
                    break
            if not pending:
                break
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            run_id = pending.pop(ref)
            try:
                row = ray.get(ref)
            except ray.exceptions.RayError as exc:  # the worker died: that sample failed
                row = {"status": "error", "envelope_respected": False, "error": f"{type(exc).__name__}: {exc}"}
            on_result(run_id, row)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
