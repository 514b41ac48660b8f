"""A Ray-backed sweep against the failures of a real cluster, on a local ``ray start --head`` of this machine:
a SIGKILLed worker, the cluster stopped mid-study, a SIGTERM to the driver, and an unreachable address.
Each interrupted sweep is rerun (on a fresh cluster where the old one is gone) and must end with every
sample recorded exactly once (no result.json written twice) and a results table equal, bit for bit but for
the timing columns, to an uninterrupted sweep's. Prints what it did and what it measured.

    python benchmarks/ray_faults.py [--samples 16] [--duration 1.0]

The cluster is stopped the way ``ray stop`` stops it (SIGTERM, then SIGKILL, to its processes), but only
this script's cluster: its processes are found from the head's own ones (they share a temp dir), so other
Ray instances on the machine are left alone. Takes a few minutes on 2 shared cores.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ppc_mj.errors import EXIT_INCOMPLETE  # noqa: E402
from ppc_mj.studies.sweep import read_results  # noqa: E402

BASE = ROOT / "scenarios" / "scenario2_1khz.yaml"
TIMING = ("wall_time_s", "cpu_time_s")
CASES = ("killed", "sigterm", "stopped", "unreachable")


# `ray start`, but waiting up to 5 min (not Ray's fixed 30 s) for the raylet to register: on a loaded machine
# it takes longer, and Ray then gives up on a head that would have come up.
PATIENT_START = """
import sys, time
import ray._private.services as services
from ray.scripts.scripts import main
get_node = services.get_node
def patient(*args, **kwargs):
    end = time.monotonic() + 300
    while True:
        try:
            return get_node(*args, **kwargs)
        except RuntimeError:
            if time.monotonic() > end:
                raise
            time.sleep(0.5)
services.get_node = patient
sys.argv = ["ray", *sys.argv[1:]]
main()
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """A local Ray head of 2 CPUs in its own temp dir; ``stop`` ends its processes only."""

    def __init__(self) -> None:
        self.port = free_port()
        self.temp = Path(tempfile.mkdtemp(prefix="rf", dir="/tmp"))  # short: Ray's socket paths have a limit
        env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
               "RAY_agent_register_timeout_ms": "300000"}  # its agents start slowly on a loaded machine
        # The agents' ports given, the raylet does not wait (about 30 s, then it aborts) for them to be written.
        agents = [f"--{name}-port={free_port()}" for name in ("dashboard-agent-grpc", "dashboard-agent-listen",
                                                               "runtime-env-agent", "metrics-export")]
        args = ["start", "--head", "--num-cpus", "2", "--port", str(self.port), "--temp-dir", str(self.temp),
                "--include-dashboard", "false", "--disable-usage-stats", *agents]
        for attempt in range(3):
            proc = subprocess.run([sys.executable, "-c", PATIENT_START, *args], env=env, capture_output=True, text=True)
            if proc.returncode == 0:
                break
            print(f"  ray start failed (attempt {attempt + 1}): {proc.stderr.strip().splitlines()[-1:]}")
            self.stop()
        else:
            raise SystemExit("could not start a local Ray head")
        self.address = f"127.0.0.1:{self.port}"
        print(f"  cluster up at {self.address} (temp dir {self.temp}), processes {sorted(self.pids())}")

    def processes(self) -> list[psutil.Process]:
        """The cluster's own processes (those that name its temp dir) and everything they started."""
        mine = []
        for p in psutil.process_iter(["cmdline"]):
            try:
                if any(str(self.temp) in part for part in (p.info["cmdline"] or [])):
                    mine.append(p)
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
        out = {p.pid: p for p in mine}
        for p in mine:
            try:
                out.update({c.pid: c for c in p.children(recursive=True)})
            except psutil.NoSuchProcess:
                continue
        return [p for p in out.values() if p.pid != os.getpid()]

    def pids(self) -> set[int]:
        return {p.pid for p in self.processes()}

    def workers(self) -> list[psutil.Process]:
        """The cluster's worker processes running a sweep sample (their title is the task's name)."""
        out = []
        for p in self.processes():
            try:
                if "sweep_sample" in " ".join(p.cmdline()):
                    out.append(p)
            except psutil.NoSuchProcess:
                continue
        return out

    def stop(self) -> None:
        """As ``ray stop`` does, to this cluster's processes only: SIGTERM, then SIGKILL after 5 s."""
        procs = self.processes()
        for p in procs:
            with contextlib.suppress(psutil.NoSuchProcess):
                p.terminate()
        _, alive = psutil.wait_procs(procs, timeout=5)
        for p in alive:
            with contextlib.suppress(psutil.NoSuchProcess):
                p.kill()
        psutil.wait_procs(alive, timeout=5)


def sweep_command(out: Path, address: str, samples: int, duration: float) -> list[str]:
    return [sys.executable, "-m", "ppc_mj", "sweep", str(BASE), "--samples", str(samples), "--vary", "seed",
            "--duration", str(duration), "--backend", "ray", "--address", address, "--out", str(out)]


def run(cmd: list[str]) -> tuple[int, str, float]:
    start = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=1800)
    return proc.returncode, proc.stdout + proc.stderr, time.monotonic() - start


def recorded(out: Path) -> dict[str, int]:
    """Every recorded sample's result.json and its modification time (ns): written once, never again."""
    return {p.parent.name: p.stat().st_mtime_ns for p in sorted((out / "samples").glob("*/result.json"))}


def start_driver(cmd: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def wait_for(out: Path, n: int, driver: subprocess.Popen, timeout: float = 900) -> None:
    """Until ``n`` samples are recorded (or the driver ended)."""
    end = time.monotonic() + timeout
    while len(recorded(out)) < n and driver.poll() is None and time.monotonic() < end:
        time.sleep(0.2)


def table(out: Path) -> dict[str, list]:
    return {k: v for k, v in read_results(out).items() if k not in TIMING}


def same_table(a: Path, b: Path) -> bool:
    ta, tb = table(a), table(b)
    if list(ta) != list(tb):
        return False
    try:
        np.testing.assert_equal(ta, tb)  # NaN equal to NaN: bit for bit otherwise
    except AssertionError:
        return False
    return True


def tail(text: str, n: int = 4) -> str:
    return "\n".join("    | " + line for line in text.strip().splitlines()[-n:])


def check(name: str, out: Path, reference: Path, before: dict[str, int], samples: int) -> bool:
    after = recorded(out)
    once = all(after[k] == t for k, t in before.items())  # a sample recorded before was not written again
    ok = len(after) == samples and once and same_table(out, reference)
    print(f"  {name}: {len(after)}/{samples} samples recorded, the {len(before)} recorded before the rerun "
          f"{'untouched' if once else 'WRITTEN AGAIN'}, results table "
          f"{'equal to' if same_table(out, reference) else 'DIFFERENT from'} the uninterrupted sweep's "
          f"(timing columns aside): {'OK' if ok else 'FAILED'}")
    return ok


def interrupt(out: Path, address: str, args: argparse.Namespace, action, what: str, expected: int) -> bool:
    """Start the sweep, and once a third of its samples are recorded do ``action(driver)``; print how the
    driver ended, and return whether with exit code ``expected``."""
    driver = start_driver(sweep_command(out, address, args.samples, args.duration))
    wait_for(out, args.samples // 3, driver)
    t0 = time.monotonic()
    action(driver)
    done = len(recorded(out))
    text = driver.communicate()[0]
    ok = driver.returncode == expected
    print(f"  {what} after {done} samples: driver exit {driver.returncode} {time.monotonic() - t0:.1f} s "
          f"later (expected {expected}): {'OK' if ok else 'FAILED'}\n{tail(text, 3)}")
    return ok


def rerun(name: str, out: Path, reference: Path, address: str, args: argparse.Namespace) -> bool:
    """The interrupted sweep's command again, on the cluster at ``address``, and its check."""
    before = recorded(out)
    code, text, _ = run(sweep_command(out, address, args.samples, args.duration))
    print(f"  rerun: exit {code}\n{tail(text, 2)}")
    return check(name, out, reference, before, args.samples)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES), help="which failures to try")
    args = parser.parse_args()
    n = args.samples
    work = Path(tempfile.mkdtemp(prefix="ray_faults_"))
    print(f"{time.strftime('%Y-%m-%d %H:%M')} on {os.uname().nodename} ({os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f}); {n}-sample sweeps of {BASE.name} ({args.duration:g} s each), folders in {work}")
    results = []
    cluster = Cluster()
    try:
        print("uninterrupted sweep")
        code, text, wall = run(sweep_command(work / "reference", cluster.address, n, args.duration))
        print(f"  exit {code} in {wall:.0f} s\n{tail(text, 3)}")
        reference = work / "reference"

        if "killed" in args.cases:
            print("a worker SIGKILLed mid-study")
            out = work / "killed_worker"
            driver = start_driver(sweep_command(out, cluster.address, n, args.duration))
            deadline = time.monotonic() + 900
            victim = None
            while victim is None and driver.poll() is None and time.monotonic() < deadline:
                running = cluster.workers()
                if running and len(recorded(out)) >= 2:
                    victim = running[0]
                    victim.send_signal(signal.SIGKILL)
                    print(f"  SIGKILL to worker pid {victim.pid} ({' '.join(victim.cmdline())[:40]}) after "
                          f"{len(recorded(out))} samples")
                time.sleep(0.1)
            text = driver.communicate()[0]
            print(f"  driver exit {driver.returncode}\n{tail(text, 3)}")
            results.append(rerun("killed worker", out, reference, cluster.address, args))

        if "sigterm" in args.cases:
            print("SIGTERM to the driver mid-study")
            out = work / "sigterm"
            results.append(interrupt(out, cluster.address, args, lambda driver: driver.send_signal(signal.SIGTERM),
                                     "SIGTERM", 128 + signal.SIGTERM))
            results.append(rerun("SIGTERM to the driver", out, reference, cluster.address, args))

        if "stopped" in args.cases:
            print("the cluster stopped mid-study (as `ray stop`), the rerun on a fresh cluster")
            out = work / "cluster_stopped"
            results.append(interrupt(out, cluster.address, args, lambda driver: cluster.stop(), "cluster stopped",
                                     EXIT_INCOMPLETE))
            cluster = Cluster()
            results.append(rerun("cluster stopped", out, reference, cluster.address, args))
    finally:
        cluster.stop()
        shutil.rmtree(cluster.temp, ignore_errors=True)

    if "unreachable" in args.cases:
        print("an unreachable address")
        for address in (f"127.0.0.1:{free_port()}", "10.255.255.1:6379"):  # nothing listens; nothing answers
            out = work / f"unreachable_{address.replace(':', '_')}"
            code, text, wall = run(sweep_command(out, address, n, args.duration))
            ok = code == 2 and wall < 30 and not out.exists()
            print(f"  --address {address}: exit {code} after {wall:.1f} s (the interpreter's start-up included), "
                  f"folder {'not written' if not out.exists() else 'WRITTEN'}: {'OK' if ok else 'FAILED'}\n"
                  f"{tail(text, 1)}")
            results.append(ok)
    print(f"{sum(results)}/{len(results)} checks passed")
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
