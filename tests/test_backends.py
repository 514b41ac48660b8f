"""Where a study's runs execute. The process pool for real (spawned workers, one BLAS thread, Ctrl-C left to
the driver, a dead worker an infrastructure failure that leaves its task unrecorded); Ray through a stand-in
module that records what the backend asks of it (results delivered once each, at most twice the CPUs in
flight, a lost task unrecorded, a task's own exception raised, cleanup, the command line's signal handlers
kept); an address nothing answers at refused within seconds. The real cluster: tests/test_cluster.py."""

from __future__ import annotations

import os
import signal
import socket
import sys
import time
import types

import pytest

from ppc_mj.errors import InfrastructureError, PPCError
from ppc_mj.studies import backends
from ppc_mj.studies.backends import RAY_RETRIES, LocalPool, RayCluster, check_address, open_backend


def run_local(fn, tasks, workers, on_result):
    with open_backend("local", workers) as pool:
        pool.run(fn, tasks, on_result)


def run_ray(fn, tasks, workers, on_result, address=None):
    with open_backend("ray", workers, address) as cluster:
        cluster.run(fn, tasks, on_result)


def square(raw: dict) -> dict:
    """A task: runs in a worker process and reports where and how."""
    return {"value": raw["x"] ** 2, "pid": os.getpid(), "omp": os.environ.get("OMP_NUM_THREADS"),
            "sigint_ignored": signal.getsignal(signal.SIGINT) == signal.SIG_IGN}


def fail(raw: dict) -> dict:
    raise ValueError(f"bad sample {raw['x']}")


def die(raw: dict) -> dict:
    os._exit(3)


def test_local_pool_runs_every_task_once_in_worker_processes(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    tasks = [(f"run{i}", {"x": i}) for i in range(5)]
    got: dict[str, dict] = {}

    def on_result(run_id, row):
        assert run_id not in got
        got[run_id] = {**row, "driver": os.getpid()}

    run_local(square, tasks, 2, on_result)
    assert sorted(got) == sorted(r for r, _ in tasks)
    for run_id, raw in tasks:
        row = got[run_id]
        assert row["value"] == raw["x"] ** 2
        assert row["pid"] != os.getpid() and row["driver"] == os.getpid()  # computed away, delivered here
        assert row["omp"] == "1" and row["sigint_ignored"]
    assert len({row["pid"] for row in got.values()}) <= 2


def test_a_failing_task_raises_in_the_driver():
    with pytest.raises(ValueError, match="bad sample 0"):
        run_local(fail, [("a", {"x": 0})], 1, lambda *_: None)


def test_a_dead_worker_leaves_its_task_unrecorded_and_the_pool_runs_again():
    got = {}
    pool = LocalPool(1)
    try:
        with pytest.raises(InfrastructureError, match=r"a worker process died.*1 run\(s\) were left unrecorded.*"
                           "rerun the same command to resume"):
            pool.run(die, [("a", {"x": 0})], got.__setitem__)
        assert got == {}
        pool.run(square, [("b", {"x": 3})], got.__setitem__)  # a new pool for the next batch
        assert got["b"]["value"] == 9
    finally:
        pool.close()


def test_a_pool_is_kept_for_the_next_batch():
    got = {}
    with open_backend("local", 1) as pool:
        pool.run(square, [("a", {"x": 1})], got.__setitem__)
        pool.run(square, [("b", {"x": 2})], got.__setitem__)
    assert got["a"]["pid"] == got["b"]["pid"]  # one spawned worker, not one per batch


# --- Ray, through a stand-in ----------------------------------------------------------------------------
class RayError(Exception):
    pass


class RayTaskError(RayError):
    pass


class FakeRay(types.ModuleType):
    """Enough of ray for run_ray: tasks run when their result is fetched; wait returns the newest."""

    def __init__(self, cpus: int, initialized: bool = False) -> None:
        super().__init__("ray")
        self.cpus, self.initialized = cpus, initialized
        self.inits, self.cancelled, self.shutdowns, self.in_flight = [], [], 0, []
        self.exceptions = types.SimpleNamespace(RayError=RayError, RayTaskError=RayTaskError)
        self.pending: dict[object, tuple] = {}
        self.silent, self.gcs_address = False, ""

    def is_initialized(self):
        return self.initialized

    def init(self, **kw):
        self.inits.append(kw)
        self.initialized = True
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(15))  # as Ray does

    def shutdown(self):
        self.shutdowns += 1

    def cluster_resources(self):
        return {"CPU": float(self.cpus)}

    def remote(self, **opts):
        assert opts == {"num_cpus": 1, "max_retries": RAY_RETRIES}

        def wrap(fn):
            def submit(raw):
                ref = object()
                self.pending[ref] = (fn, raw)
                return ref

            return types.SimpleNamespace(remote=submit)

        return wrap

    def wait(self, refs, num_returns, timeout):
        assert num_returns == 1
        self.in_flight.append(len(refs))
        if self.silent:  # nothing finishes: the cluster has gone quiet
            return [], refs
        return [refs[-1]], refs[:-1]

    def get_runtime_context(self):
        return types.SimpleNamespace(gcs_address=self.gcs_address)

    def get(self, ref):
        fn, raw = self.pending.pop(ref)
        if raw.get("lost"):
            raise RayError("worker died")
        try:
            return fn(raw)
        except ValueError as exc:
            raise RayTaskError(str(exc)) from exc

    def cancel(self, ref, force):
        self.cancelled.append((ref, force))


def double(raw: dict) -> dict:
    if raw.get("boom"):
        raise KeyboardInterrupt
    if raw.get("bug"):
        raise ValueError("a bug in the task")
    return {"value": 2 * raw["x"]}


@pytest.fixture
def fake_ray(monkeypatch):
    def install(cpus: int, initialized: bool = False) -> FakeRay:
        ray = FakeRay(cpus, initialized)
        monkeypatch.setitem(sys.modules, "ray", ray)
        return ray

    monkeypatch.delenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", raising=False)
    return install


def test_ray_delivers_every_result_with_at_most_twice_the_cpus_in_flight(fake_ray):
    ray = fake_ray(cpus=3)
    tasks = [(f"r{i}", {"x": i}) for i in range(20)]
    got = {}

    def on_result(run_id, row):
        assert run_id not in got
        got[run_id] = row

    run_ray(double, tasks, 3, on_result)
    assert got == {f"r{i}": {"value": 2 * i} for i in range(20)}
    assert max(ray.in_flight) == 6 and ray.pending == {}
    assert ray.inits == [{"num_cpus": 3, "include_dashboard": False, "logging_level": 30, "log_to_driver": False}]
    assert ray.shutdowns == 1  # it started Ray, so it stops it
    assert os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] == "0"


def test_ray_lost_task_is_left_unrecorded_and_a_task_error_is_raised(fake_ray):
    fake_ray(cpus=2)
    got = {}
    tasks = [("a", {"x": 1}), ("b", {"x": 2, "lost": True}), ("c", {"x": 3})]
    with pytest.raises(InfrastructureError, match=r"RayError: worker died.*2 run\(s\) were left unrecorded"):
        run_ray(double, tasks, 2, got.__setitem__)  # the stand-in returns the newest first
    assert got == {"c": {"value": 6}}
    with pytest.raises(RayTaskError, match="a bug in the task"):
        run_ray(double, [("a", {"x": 1, "bug": True})], 1, got.__setitem__)


def test_ray_whose_cluster_stops_answering_leaves_the_batch_unrecorded(fake_ray):
    """A stopped cluster (`ray stop`) ends the batch within seconds, resumable, rather than after the
    minute Ray itself waits before it ends the driver's process."""
    ray = fake_ray(cpus=2)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        ray.gcs_address = f"127.0.0.1:{s.getsockname()[1]}"  # closed once the block ends: nothing answers
    ray.silent = True
    with pytest.raises(InfrastructureError, match=r"stopped answering at 127\.0\.0\.1:\d+.*3 run\(s\) were left "
                       "unrecorded"), open_backend("ray", 2) as backend:
        backend.run(double, [(str(k), {"x": k}) for k in range(3)], lambda *_: pytest.fail("nothing finished"))
    assert len(ray.cancelled) == 3


def test_ray_keeps_the_command_lines_signal_handlers(fake_ray):
    fake_ray(cpus=1)
    mine = signal.signal(signal.SIGTERM, lambda *_: None)
    try:
        handler = signal.getsignal(signal.SIGTERM)
        with open_backend("ray", 1):
            assert signal.getsignal(signal.SIGTERM) is handler  # not Ray's (which exits 15 with its dump)
    finally:
        signal.signal(signal.SIGTERM, mine)


def test_ray_on_a_cluster_and_already_running(fake_ray, capsys, monkeypatch):
    ray = fake_ray(cpus=2)
    listener = socket.create_server(("127.0.0.1", 0))  # something answers at the address
    address = f"127.0.0.1:{listener.getsockname()[1]}"
    try:
        run_ray(double, [("a", {"x": 1})], 8, lambda *_: None, address=address)
    finally:
        listener.close()
    assert ray.inits == [{"address": address, "logging_level": 30, "log_to_driver": False}]
    assert f"connecting to the Ray cluster at {address}" in capsys.readouterr().err
    assert "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER" not in os.environ
    ray = fake_ray(cpus=2, initialized=True)
    run_ray(double, [("a", {"x": 1})], 8, lambda *_: None)
    assert ray.inits == [] and ray.shutdowns == 0  # someone else's Ray is left running


def test_ray_interrupted_cancels_what_is_in_flight(fake_ray):
    ray = fake_ray(cpus=2)
    tasks = [(f"r{i}", {"x": i, "boom": i == 3}) for i in range(10)]
    with pytest.raises(KeyboardInterrupt):
        run_ray(double, tasks, 2, lambda *_: None)
    assert ray.cancelled and all(force for _, force in ray.cancelled)
    assert {ref for ref, _ in ray.cancelled} == set(ray.pending)  # exactly the unfinished tasks
    assert ray.shutdowns == 1


def test_ray_missing_is_a_ppc_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(PPCError, match=r"--backend ray needs Ray: pip install 'ppc_mj\[ray\]'"):
        run_ray(double, [("a", {"x": 1})], 1, lambda *_: None)
    assert backends.PPCError is PPCError


def test_an_address_nothing_answers_at_is_refused_within_seconds(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # refused before Ray is even imported
    closed = socket.create_server(("127.0.0.1", 0))
    port = closed.getsockname()[1]
    closed.close()
    start = time.monotonic()
    with pytest.raises(PPCError, match=rf"--address 127.0.0.1:{port}: no Ray cluster answers there"):
        RayCluster(1, f"127.0.0.1:{port}")
    assert time.monotonic() - start < 10
    for bad in ("nowhere", "host:", ":6379", "host:port"):
        with pytest.raises(PPCError, match="expected HOST:PORT"):
            check_address(bad)
    with pytest.raises(PPCError, match="needs --backend ray"), open_backend("local", 1, "127.0.0.1:6379"):
        pass


def test_a_workers_own_system_exit_leaves_its_sample_unrecorded(monkeypatch, tmp_path):
    """Ray turns the SIGTERM of a stopping cluster into SystemExit in its workers: a sample's run that ends so
    is not a result (the backend retries it or leaves it for a resume), while a controller's own sys.exit ends
    its run as an error row, inside the run."""
    from conftest import paper_raw

    import ppc_mj
    from ppc_mj.studies import sampling

    def stopped(*args, **kwargs):
        raise SystemExit(1)

    raw = paper_raw(1, {"duration": 0.02})
    before = signal.getsignal(signal.SIGINT)  # the default, or ignored where the suite was started in the background
    monkeypatch.setattr(sampling, "simulate", stopped)
    # run_sample ignores SIGINT as a worker should; this process must get its handler back, or every later
    # subprocess would inherit SIGINT ignored.
    monkeypatch.setattr(sampling.signal, "signal", lambda *args: None)
    with pytest.raises(SystemExit):
        sampling.run_sample(raw)
    monkeypatch.setattr(sampling, "simulate", ppc_mj.simulate)
    (tmp_path / "quits.py").write_text("import sys\nfrom ppc_mj import Controller\n\n\nclass Quits(Controller):\n"
                                       "    def command(self, t, meas, inbox, leader):\n        sys.exit(0)\n")
    raw["controller"] = {"type": f"{tmp_path / 'quits.py'}:Quits", "gains": {}}
    row = sampling.run_sample(raw)
    assert row["status"] == "error" and "raised SystemExit" in row["error"]
    assert signal.getsignal(signal.SIGINT) is before
