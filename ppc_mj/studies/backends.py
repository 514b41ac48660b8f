"""Where the runs of a study (sweep, tune, falsify) execute: a process pool on this machine or a Ray cluster.

A backend is opened once per study (``open_backend``) and runs batches of tasks: it calls ``fn(payload)``
once per task and hands each row to ``on_result(task_id, row)`` in the driver process, which alone writes
results (a Ray worker may be on another machine). A task whose *run* fails is a row like any other (``fn``
never raises for it); a task that the *infrastructure* fails (a pool worker killed, a Ray worker or node
dead, the cluster gone) is retried where the engine can (Ray retries a task whose worker died) and is
otherwise left unrecorded: the batch stops with an ``InfrastructureError`` saying how many tasks were left,
and rerunning the study's command runs them. An unreachable ``--address`` is refused before anything runs.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from ..errors import InfrastructureError, PPCError

Task = tuple[str, Any]
Fn = Callable[[Any], dict[str, Any]]
OnResult = Callable[[str, dict[str, Any]], None]
BACKENDS = ("local", "ray")
RAY_RETRIES = 3  # a task whose Ray worker died runs again on another (Ray's own retry)
CONNECT_TIMEOUT_S = 5.0  # how long --address HOST:PORT may take to answer before it is refused
HEALTH_EVERY_S = 2.0  # a batch waiting on Ray checks this often that the cluster still answers
RESUME_HINT = "rerun the same command to resume"


def _init_worker() -> None:
    """Runs in each pool worker before it imports NumPy: one BLAS thread per worker (a run is serial;
    more threads would only compete with the other workers for the same cores, and Ray sets the same
    for its tasks), and Ctrl-C left to the driver, which stops the workers."""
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


def left_unrecorded(what: str, left: int) -> InfrastructureError:
    """The error of a batch that the infrastructure stopped, with the study's resume hint (``what`` and
    ``left`` kept as attributes, for a study that words its own)."""
    err = InfrastructureError(f"{what}; {left} run(s) were left unrecorded (the finished ones are kept): "
                              f"{RESUME_HINT}")
    err.what, err.left = what, left
    return err


class LocalPool:
    """A process pool on this machine (spawned workers: no state inherited from the driver), kept for the
    study's batches."""

    name = "local"

    def __init__(self, workers: int) -> None:
        self.workers, self.pool = max(1, workers), None

    def where(self) -> str:
        return f"with {self.workers} workers"

    def run(self, fn: Fn, tasks: Sequence[Task], on_result: OnResult) -> None:
        """Every task once; a worker that dies (killed, a crash outside Python) stops the batch."""
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        if not tasks:
            return
        if self.pool is None:
            self.pool = ProcessPoolExecutor(max_workers=max(1, min(self.workers, len(tasks))),
                                            mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker)
        futures = {self.pool.submit(fn, payload): task_id for task_id, payload in tasks}
        done = 0
        try:
            for fut in as_completed(futures):
                on_result(futures[fut], fut.result())
                done += 1
        except BrokenProcessPool:
            self.close()
            raise left_unrecorded("a worker process died (killed, or a crash outside Python)", len(tasks) - done) \
                from None
        except BaseException:
            stop_workers(self.pool)
            self.close()
            raise

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None


def check_address(address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """A PPCError unless something answers at ``HOST:PORT`` (``ray://HOST:PORT`` for Ray Client) within
    ``timeout``: Ray itself retries an unreachable address for minutes. ``auto`` is Ray's to resolve."""
    if address == "auto":
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise PPCError(f"--address: expected HOST:PORT (the head node's GCS address, e.g. 127.0.0.1:6379), "
                       f"'ray://HOST:PORT' or 'auto', got {address!r}")
    why = _silent(host, int(port), timeout)
    if why is not None:
        raise PPCError(f"--address {address}: no Ray cluster answers there ({why}); start one with "
                       "`ray start --head` or give the head node's address")


def _silent(host: str, port: int, timeout: float) -> str | None:
    """Why nothing answers a TCP connection at ``host:port`` within ``timeout``, or None if something does."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return None
    except OSError as exc:
        return f"no answer within {timeout:g} s" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))


class RayCluster:
    """Ray tasks: on the cluster at ``address`` (every node needs ppc_mj installed) or on a local Ray
    started for the study with ``workers`` CPUs. At most twice the cluster's CPU count is in flight."""

    name = "ray"

    def __init__(self, workers: int, address: str | None = None) -> None:
        self.workers, self.address = workers, address
        if address:
            check_address(address)
        else:
            # Read by Ray at import: a Ray without cluster support binds to 127.0.0.1, not the node's network
            # address, which is all a Ray started for one study on this machine needs.
            os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        try:
            import ray
        except ImportError:
            raise PPCError("--backend ray needs Ray: pip install 'ppc_mj[ray]'") from None
        import logging

        self.ray, self.remotes = ray, {}
        self.started = not ray.is_initialized()
        if self.started:
            opts = {"logging_level": logging.WARNING, "log_to_driver": False}
            # ray.init installs its own SIGTERM handler (exit 15, Ray's dump): the study keeps the command line's.
            kept = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)} \
                if _main_thread() else {}
            try:
                if address:
                    print(f"connecting to the Ray cluster at {address}", file=sys.stderr)
                    ray.init(address=address, **opts)
                else:
                    ray.init(num_cpus=workers, include_dashboard=False, **opts)
            except Exception as exc:  # Ray raises a bare Exception too (a raylet that did not start in time)
                where = (f"--address {address}: cannot connect to a Ray cluster" if address else
                         "--backend ray: could not start a local Ray for the study")
                raise PPCError(f"{where} ({_first_line(exc)})") from None
            finally:
                for s, handler in kept.items():
                    signal.signal(s, handler)

    def where(self) -> str:
        return f"at {self.address}" if self.address else f"with {self.workers} workers"

    def run(self, fn: Fn, tasks: Sequence[Task], on_result: OnResult) -> None:
        """Every task once: a task whose worker died is retried by Ray (RAY_RETRIES times); a task that the
        cluster cannot run any more (its node or the cluster gone) stops the batch, unrecorded."""
        ray = self.ray
        if fn not in self.remotes:
            self.remotes[fn] = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(fn)
        remote = self.remotes[fn]
        try:
            limit = 2 * max(1, int(ray.cluster_resources().get("CPU", self.workers)))
        except ray.exceptions.RayError as exc:
            raise left_unrecorded(f"the Ray cluster is gone ({_first_line(exc)})", len(tasks)) from None
        queue = iter(tasks)
        pending: dict[Any, str] = {}
        done = 0
        try:
            while True:
                for task_id, payload in queue:
                    pending[remote.remote(payload)] = task_id
                    if len(pending) >= limit:
                        break
                if not pending:
                    break
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=HEALTH_EVERY_S)
                if not ready:  # Ray itself would wait a minute for a cluster that is gone, then end the process
                    self._check_alive(len(tasks) - done)
                    continue
                task_id = pending.pop(ready[0])
                ref = ready[0]
                try:
                    row = ray.get(ref)
                except ray.exceptions.RayTaskError:
                    raise  # fn itself raised (a bug, not a failed run): as on the local pool
                except ray.exceptions.RayError as exc:
                    raise left_unrecorded(f"the Ray cluster could not run a task ({type(exc).__name__}: "
                                          f"{_first_line(exc)})", len(tasks) - done) from None
                on_result(task_id, row)
                done += 1
        except BaseException:
            for ref in pending:
                with contextlib.suppress(Exception):  # the cluster is gone: nothing left to cancel
                    ray.cancel(ref, force=True)
            raise

    def _check_alive(self, left: int) -> None:
        """An InfrastructureError (``left`` runs unrecorded) if the cluster's GCS no longer answers."""
        gcs = self.ray.get_runtime_context().gcs_address
        host, _, port = gcs.rpartition(":")
        why = _silent(host, int(port), CONNECT_TIMEOUT_S)
        if why is not None:
            raise left_unrecorded(f"the Ray cluster stopped answering at {gcs} ({why})", left)

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:300] if text else type(exc).__name__


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


@contextmanager
def open_backend(name: str, workers: int, address: str | None = None) -> Iterator[LocalPool | RayCluster]:
    """The backend ``name`` (one of BACKENDS) for one study, closed however the study ends; a Ray cluster is
    reached (or refused, PPCError) here, before the study writes anything."""
    if name not in BACKENDS:
        raise PPCError(f"--backend: '{name}' is not one of {list(BACKENDS)}")
    if address and name != "ray":
        raise PPCError("--address: a cluster address needs --backend ray")
    backend = LocalPool(workers) if name == "local" else RayCluster(workers, address)
    try:
        yield backend
    finally:
        backend.close()
