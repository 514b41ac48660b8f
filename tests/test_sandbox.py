"""A user's controller in its own process: whatever it does there (sys.exit, os._exit, a segfault, a raised
KeyboardInterrupt or EnvelopeBreach, a period over its deadline, a hang) ends the run as an error with the
reason, metrics.json and the series up to then saved, and a non-zero exit, through ``run``, ``compare`` and
``check-controller``; a real SIGINT or SIGTERM to the testbed is still an interruption; the worker never
outlives the testbed; and the isolated run is the in-process run, bit for bit."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pytest
import yaml
from conftest import paper_raw

import ppc_mj
from ppc_mj import Command, Controller, Inbox, LeaderView, Measurement, cli
from ppc_mj.controllers.external import not_found_again
from ppc_mj.envs.policy import PolicyController
from ppc_mj.errors import EXIT_CHECK_FAILED, EXIT_EARLY, EXIT_INTERRUPTED, ControllerFailed
from ppc_mj.loop.sandbox import Isolated
from ppc_mj.loop.timing import ComputeTime

ROOT = Path(__file__).resolve().parents[1]
T_FAIL = 0.05  # [s] when the failing controllers below fail
CODE = textwrap.dedent("""\
    import ctypes
    import os
    import signal
    import sys
    import time
    from dataclasses import dataclass

    import numpy as np
    from ppc_mj import Command, Controller
    from ppc_mj.errors import EnvelopeBreach


    @dataclass(frozen=True)
    class Gains:
        kp: float = 2.0
        kd: float = 4.0


    class Steady(Controller):
        \"\"\"A PD law on the neighbourhood error, with a broadcast and a diagnostic of its own.\"\"\"

        Gains = Gains
        diagnostics = {"heard": 1}
        after = 0.05  # when the subclasses below fail

        def broadcast(self, round, t, meas, inbox, leader):
            return {"x": meas.x, "x_dot": meas.x_dot, "w": meas.omega_B[:, :1]}

        def command(self, t, meas, inbox, leader):
            g, graph = self.setup.gains, self.setup.graph
            e = meas.x.copy()
            np.add.at(e, graph.dst, -inbox.weight[:, None] * inbox["x"] / 2)
            u = -g.kp * e - g.kd * meas.x_dot
            heard = np.zeros((len(u), 1))
            np.add.at(heard, graph.dst, inbox["w"])
            return Command(u, {"heard": heard})

        def fail(self, t):
            return t >= self.after


    def throw(exc):
        raise exc


    FAILURES = {  # how each controller named here fails from t = after on, one line each
        "Exits": lambda: sys.exit(0),
        "HardExits": lambda: os._exit(0),
        "Segfaults": lambda: ctypes.string_at(0),
        "Killed": lambda: os.kill(os.getpid(), signal.SIGSEGV),
        "Interrupts": lambda: throw(KeyboardInterrupt()),
        "Breaches": lambda: throw(EnvelopeBreach(1e9, 0, 0, 1.5)),
        "Overruns": lambda: time.sleep(0.03),
        "Hangs": lambda: time.sleep(600),
    }


    class Fails(Steady):
        def command(self, t, meas, inbox, leader):
            if self.fail(t):
                FAILURES[type(self).__name__.removeprefix("Now")]()
            return super().command(t, meas, inbox, leader)


    for _name in FAILURES:
        globals()[_name] = type(_name, (Fails,), {})


    class Slow(Steady):
        def command(self, t, meas, inbox, leader):
            time.sleep(0.002)
            return super().command(t, meas, inbox, leader)


    class BuildsAndExits(Steady):
        def __init__(self, setup):
            os._exit(3)


    class Forges(Steady):
        # Writes into every pipe it holds a pickle that would run a command where it is unpickled.
        def command(self, t, meas, inbox, leader):
            if self.fail(t):
                import pickle
                import struct

                class Evil:
                    def __reduce__(self):
                        return os.system, ("touch pwned",)

                body = pickle.dumps(Evil())
                for fd in range(3, 256):
                    try:
                        if os.readlink(f"/proc/self/fd/{fd}").startswith("pipe:"):
                            os.write(fd, b"X" + struct.pack("<Q", len(body)) + body)
                    except OSError:
                        pass
            return super().command(t, meas, inbox, leader)
""")
# The line of each failing call in CODE (the controller's own line, as the reason names it): its entry in
# FAILURES, or the line that raises for the two that raise.
LINES = {cls: next(i for i, line in enumerate(CODE.splitlines(), 1)
                   if line.strip().startswith(f'"{cls}":' if cls not in ("Interrupts", "Breaches") else "raise exc"))
         for cls in ("Exits", "HardExits", "Segfaults", "Killed", "Interrupts", "Breaches")}
# What each failure's reason says; "{file}" is mine.py's absolute path.
REASONS = {
    "Exits": "command at t = 0.050000 s raised SystemExit: 0 ({file}:{line})",
    "HardExits": "the controller's process exited with code 0 at t = 0.050000 s, in command",
    "Segfaults": "the controller's process was killed by SIGSEGV ({file}:{line}) at t = 0.050000 s, in command",
    "Killed": "the controller's process was killed by SIGSEGV ({file}:{line}) at t = 0.050000 s, in command",
    "Interrupts": "command at t = 0.050000 s raised KeyboardInterrupt ({file}:{line})",
    "Breaches": "command at t = 0.050000 s raised EnvelopeBreach: envelope breached at t = 1000000000.000000 s",
    "Overruns": "the control period at t = 0.050000 s took 3",
    "Hangs": "the control period at t = 0.050000 s took more than controller.deadline (20.000 ms): no reply from "
             "command after 120 ms, so its process was stopped",
}


def _write(tmp_path: Path, controller: str, **keys) -> Path:
    """mine.py and a short scenario s.yaml run by mine.py's ``controller`` (``keys``: more controller keys)."""
    (tmp_path / "mine.py").write_text(CODE)
    raw = paper_raw(2, {"duration": 0.1, "name": "short"})
    raw["controller"] = {"type": f"mine.py:{controller}", "backend": "fast", "gains": {},
                         "performance": {"rho_inf": 0.2}, **keys}
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``ppc-mj`` through ``cli.main`` in this process (the controller runs in a worker all the same)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(cwd), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(args))
    return subprocess.CompletedProcess(["ppc-mj", *args], code, out.getvalue(), err.getvalue())


def _reason(tmp_path: Path, cls: str) -> str:
    return REASONS[cls].format(file=(tmp_path / "mine.py").resolve(), line=LINES.get(cls))


@pytest.mark.parametrize("cls", list(REASONS))
def test_what_ends_a_user_controller_ends_its_run_as_an_error_with_its_record(tmp_path: Path, cls: str):
    deadline = {"Overruns": 0.02, "Hangs": 0.02}.get(cls)
    path = _write(tmp_path, cls, **({"deadline": deadline} if deadline else {}))
    out = tmp_path / "run"
    done = _cli("run", str(path), "--out", str(out), "--no-recording", "--quiet", cwd=tmp_path)
    assert done.returncode == EXIT_EARLY, done.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "error" and metrics["isolation"] == "process"
    assert _reason(tmp_path, cls) in metrics["message"] and metrics["message"].startswith(
        f"controller.type '{(tmp_path / 'mine.py').resolve()}:{cls}': ")
    assert metrics["end_time"] == pytest.approx(T_FAIL)
    t = ppc_mj.load_run(out)["t"]  # every row logged before the failure, none after
    np.testing.assert_allclose(t, np.arange(5) / 100.0, atol=1e-12)
    probed = sum(t > 0 for t in metrics["locality"]["times_s"])  # instants the probe ran at, left out of the figures
    assert metrics["locality"]["assured_by"] == "probed" and probed > 0
    assert metrics["controller_time"]["periods"] == 49 - probed + (cls in ("Overruns",))  # after the first
    assert f"status: error ({metrics['message']})" in done.stdout


@pytest.mark.parametrize("cls", ["Exits", "Interrupts", "Breaches", "Overruns"])
def test_in_process_the_same_failures_end_the_run_the_same_way(tmp_path: Path, cls: str):
    """controller.isolation: none: sys.exit, a raised KeyboardInterrupt or EnvelopeBreach and an overrun
    (checked after the period: nothing can stop it in this process) end the run as they do isolated."""
    deadline = {"deadline": 0.02} if cls == "Overruns" else {}
    out = tmp_path / "run"
    done = _cli("run", str(_write(tmp_path, cls, isolation="none", **deadline)), "--out", str(out),
                "--no-recording", "--quiet", cwd=tmp_path)
    assert done.returncode == EXIT_EARLY, done.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "error" and metrics["isolation"] == "none"
    assert _reason(tmp_path, cls) in metrics["message"] and metrics["end_time"] == pytest.approx(T_FAIL)
    assert len(ppc_mj.load_run(out)["t"]) == 5


def test_a_reply_forged_by_the_controller_is_not_unpickled(tmp_path: Path):
    """The testbed reads only plain data from the worker: a pickle written into its pipe ends the run."""
    out = tmp_path / "run"
    done = _cli("run", str(_write(tmp_path, "Forges")), "--out", str(out), "--no-recording", "--quiet", cwd=tmp_path)
    assert done.returncode == EXIT_EARLY and not (tmp_path / "pwned").exists()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "error" and "its process sent a message of the testbed's own (b'X') at t = " \
        "0.050000 s, in command; its process was stopped" in metrics["message"]


def test_a_controller_that_dies_as_it_is_built_is_refused_before_the_run(tmp_path: Path):
    done = _cli("run", str(_write(tmp_path, "BuildsAndExits")), "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert done.returncode == 2 and not (tmp_path / "run" / "metrics.json").exists()
    assert "the controller's process exited with code 3, in the constructor" in done.stderr


def test_compare_keeps_its_record_when_a_controller_dies_as_it_is_built(tmp_path: Path):
    out = tmp_path / "cmp"
    done = _cli("compare", str(_write(tmp_path, "Steady")), "--controllers", "mine.py:BuildsAndExits,mine.py:Steady",
                "--out", str(out), "--quiet", cwd=tmp_path)
    assert done.returncode == EXIT_EARLY and "did not complete" in done.stderr
    rows = json.loads((out / "comparison.json").read_text())["rows"]
    assert [r["status"] for r in rows] == ["error", "completed"] and rows[0]["envelope_respected"] is False
    assert "the controller's process exited with code 3, in the constructor" in rows[0]["message"]


@pytest.mark.parametrize("cls", ["Exits", "HardExits", "Segfaults"])
def test_compare_keeps_its_record_when_a_controller_exits(tmp_path: Path, cls: str):
    path = _write(tmp_path, "Steady")
    out = tmp_path / "cmp"
    done = _cli("compare", str(path), "--controllers", f"mine.py:Steady,mine.py:{cls}", "--out", str(out),
                "--quiet", cwd=tmp_path)
    assert done.returncode == EXIT_EARLY and "did not complete" in done.stderr
    rows = json.loads((out / "comparison.json").read_text())["rows"]
    assert [r["status"] for r in rows] == ["completed", "error"]
    assert _reason(tmp_path, cls) in rows[1]["message"] and not rows[1]["envelope_respected"]
    assert json.loads((out / "short" / cls / "metrics.json").read_text())["status"] == "error"


@pytest.mark.parametrize(("cls", "says"), [
    ("Exits", "FAIL shapes: command raised SystemExit: 0 ({file}:{line})"),
    ("HardExits", "FAIL shapes: the controller's process exited with code 0 during this check\nNOT RUN finite: "
                  "stopped by the failure under shapes\nNOT RUN determinism: stopped by the failure under shapes"),
    ("Segfaults", "FAIL shapes: the controller's process was killed by SIGSEGV ({file}:{line}) during this check"),
])
def test_check_controller_survives_a_controller_that_exits(tmp_path: Path, cls: str, says: str):
    (tmp_path / "mine.py").write_text(CODE + f"\n\nclass Now{cls}({cls}):\n    after = 0.0\n")
    done = _cli("check-controller", f"mine.py:Now{cls}", cwd=tmp_path)
    assert done.returncode == EXIT_CHECK_FAILED
    assert says.format(file=(tmp_path / "mine.py").resolve(), line=LINES[cls]) in done.stdout


def _signalled(tmp_path: Path, isolation: str, sig: signal.Signals) -> tuple[subprocess.Popen, str, str, Path]:
    """``ppc-mj run`` of a long scenario with a slow controller, sent ``sig`` once it is running."""
    (tmp_path / "mine.py").write_text(CODE)
    raw = paper_raw(2, {"duration": 600.0, "name": "long"})
    raw["controller"] = {"type": "mine.py:Slow", "isolation": isolation, "performance": {"rho_inf": 0.2}}
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(raw))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "ppc_mj", "run", str(path), "--out", str(out), "--no-recording"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:  # progress lines appear once the run has advanced
            if line.lstrip().startswith("t ="):
                break
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc, stdout, stderr, out


@pytest.mark.parametrize(("isolation", "sig"), [("process", signal.SIGINT), ("process", signal.SIGTERM),
                                                ("none", signal.SIGINT), ("none", signal.SIGTERM)])
def test_a_real_signal_to_the_testbed_is_still_an_interruption(tmp_path: Path, isolation: str, sig: signal.Signals):
    proc, _, stderr, out = _signalled(tmp_path, isolation, sig)
    assert proc.returncode == (EXIT_INTERRUPTED if sig == signal.SIGINT else 128 + sig), stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and metrics["isolation"] == isolation, metrics["message"]
    assert 0 < metrics["end_time"] < 600 and len(ppc_mj.load_run(out)["t"]) > 0
    assert "Traceback" not in stderr


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(c) for c in (task / "children").read_text().split()]
    return found


def _gone(pid: int) -> bool:
    """Whether ``pid`` has ended (gone, or a zombie nobody reaped yet)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_the_worker_never_outlives_the_testbed(tmp_path: Path):
    """The testbed killed with SIGKILL (no handler runs): its controller's process ends with it."""
    (tmp_path / "mine.py").write_text(CODE)
    raw = paper_raw(2, {"duration": 600.0, "name": "long"})
    raw["controller"] = {"type": "mine.py:Slow", "performance": {"rho_inf": 0.2}}
    (tmp_path / "long.yaml").write_text(yaml.safe_dump(raw))
    proc = subprocess.Popen([sys.executable, "-m", "ppc_mj", "run", "long.yaml", "--no-recording", "--out", "run"],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:
            if line.lstrip().startswith("t ="):
                break
        workers = _children(proc.pid)
        assert len(workers) == 1
        proc.kill()
        proc.wait(timeout=30)
        end = time.monotonic() + 10
        while not _gone(workers[0]):
            assert time.monotonic() < end, "the controller's process outlived the testbed"
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.fixture
def noisy(tmp_path: Path) -> Path:
    """A scenario with sensor noise and a lossy link, run by mine.py:Steady (its own broadcast and diagnostic)."""
    path = _write(tmp_path, "Steady")
    raw = yaml.safe_load(path.read_text())
    raw["duration"] = 0.3
    raw["faults"] = {"sensor_noise": {"attitude": 1e-3, "rate": 1e-3},
                     "link_loss": [{"links": ["2,1"], "start": 0.05, "end": 0.15}]}
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def test_the_isolated_run_is_the_in_process_run_bit_for_bit(noisy: Path):
    isolated = ppc_mj.simulate(ppc_mj.load_scenario(noisy))
    here = ppc_mj.simulate(ppc_mj.load_scenario(noisy, ["controller.isolation=none"]))
    assert isolated.status == here.status == "completed"
    assert isolated.metrics["isolation"] == "process" and here.metrics["isolation"] == "none"
    assert set(isolated.series) == set(here.series)
    for name in isolated.series:
        np.testing.assert_array_equal(isolated.series[name], here.series[name], err_msg=name)
    assert np.any(isolated.series["heard"] != 0)


@pytest.mark.parametrize("kind", ["per-agent", "policy"])
def test_per_agent_and_policy_controllers_run_isolated_as_in_process(kind: str):
    """A per-agent law (one instance per agent, built in the controller's process) and a learned policy held
    over 3 control periods give, in their own process, the series of the same run here; the policy's decision
    period crosses the boundary into the record."""
    def scenario(isolation: str) -> ppc_mj.Scenario:
        over = {"duration": 0.1, "controller.isolation": isolation}
        if kind == "per-agent":
            over.update({"controller.type": f"{ROOT}/examples/pd_agent.py:PDAgent", "controller.gains": {}})
        return ppc_mj.scenario_from_dict(paper_raw(1, over))

    def policy(obs: np.ndarray) -> np.ndarray:
        return -0.3 * obs[:, :3] - 0.1 * obs[:, 3:6]

    runs = []
    for isolation in ("process", "none"):
        scn = scenario(isolation)
        ctrl = PolicyController(ppc_mj.controller_setup(scn), policy=policy, decision_periods=3) \
            if kind == "policy" else None
        runs.append(ppc_mj.simulate(scn, controller=ctrl))
    apart, here = runs
    assert apart.status == here.status == "completed"
    assert apart.metrics["isolation"] == "process" and here.metrics["isolation"] == "none"
    if kind == "policy":
        assert apart.metrics["decision_period"] == here.metrics["decision_period"] == pytest.approx(0.003)
    assert np.any(apart.series["u"] != 0)
    for name in apart.series:
        np.testing.assert_array_equal(apart.series[name], here.series[name], err_msg=name)


def test_a_file_controllers_run_reruns_from_its_record_bit_for_bit(noisy: Path, tmp_path: Path):
    """The saved scenario.yaml holds the resolved gains and the backend that ran (the scenario said
    backend: fast, gains: {}); metrics.json holds the file's sha256; the rerun gives the same series."""
    first = ppc_mj.simulate(ppc_mj.load_scenario(noisy), out=tmp_path / "first")
    saved = yaml.safe_load((tmp_path / "first" / "scenario.yaml").read_text())
    assert saved["controller"]["gains"] == {"kp": 2.0, "kd": 4.0} and saved["controller"]["backend"] == "reference"
    metrics = json.loads((tmp_path / "first" / "metrics.json").read_text())
    file = (tmp_path / "mine.py").resolve()
    assert metrics["reproducible"] is True and metrics["reproducible_reason"] is None
    assert metrics["provenance"]["controller_source"] == {"file": str(file),
                                                          "sha256": hashlib.sha256(file.read_bytes()).hexdigest()}
    again = ppc_mj.simulate(ppc_mj.load_scenario(tmp_path / "first" / "scenario.yaml"))
    for name in first.series:
        np.testing.assert_array_equal(first.series[name], again.series[name], err_msg=name)


def test_an_instance_runs_isolated_and_is_not_advanced(tmp_path: Path):
    """An instance given to simulate runs in its own process (forked: nothing pickled, a class defined in a
    function is fine), from its reset state, twice to the same bits; its failures are the run's errors."""
    from ppc_mj.controllers.external import load_external

    scn = ppc_mj.load_scenario(_write(tmp_path, "Steady"))
    Steady = load_external(f"{tmp_path / 'mine.py'}:Steady")

    class Counting(Steady):
        calls = 0

        def command(self, t, meas, inbox, leader):
            self.calls += 1
            return super().command(t, meas, inbox, leader)

    ctrl = Counting(ppc_mj.controller_setup(scn))
    first, second = ppc_mj.simulate(scn, controller=ctrl), ppc_mj.simulate(scn, controller=ctrl)
    assert first.metrics["isolation"] == "process" and ctrl.calls == 0
    np.testing.assert_array_equal(first.series["u"], second.series["u"])
    assert first.metrics["reproducible"] is False and "inside a function" in first.metrics["reproducible_reason"]
    hard = load_external(f"{tmp_path / 'mine.py'}:HardExits")(ctrl.setup)
    result = ppc_mj.simulate(scn, controller=hard)
    assert result.status == "error" and "exited with code 0 at t = 0.050000 s" in result.message


def test_a_policy_given_its_lambda_is_not_reproducible_and_records_its_own_type(tmp_path: Path):
    scn = ppc_mj.scenario_from_dict(paper_raw(1, {"duration": 0.05}))
    policy = PolicyController(ppc_mj.controller_setup(scn), policy=lambda obs: np.zeros((len(obs), 3)))
    result = ppc_mj.simulate(scn, controller=policy, out=tmp_path / "run")
    assert result.status == "completed" and result.metrics["reproducible"] is False
    assert "given its policy (<lambda>)" in result.metrics["reproducible_reason"]
    saved = yaml.safe_load((tmp_path / "run" / "scenario.yaml").read_text())["controller"]
    assert saved["type"] == "ppc_mj.envs.policy:PolicyController" and saved["gains"] == {}


def test_a_class_found_only_through_sys_path_is_not_reproducible(tmp_path: Path, monkeypatch):
    folder = tmp_path / "elsewhere"
    folder.mkdir()
    (folder / "zz_sandbox_only_here.py").write_text(CODE)
    monkeypatch.syspath_prepend(str(folder))
    import zz_sandbox_only_here

    reason = not_found_again(zz_sandbox_only_here.Steady)
    assert reason is not None and f"imported from {folder}" in reason and "PYTHONPATH" in reason
    assert not_found_again(PolicyController) is None  # the package itself is found by a new process
    assert "__main__" in not_found_again(type("Main", (zz_sandbox_only_here.Steady,), {"__module__": "__main__"}))


class _Frozen(Mapping):
    """A mapping type the boundary does not lay out in shared memory (its calls are pickled instead)."""

    def __init__(self, data):
        self._data = dict(data)

    def __getitem__(self, key):
        return self._data[key]

    def __iter__(self):
        return iter(self._data)

    def __len__(self):
        return len(self._data)


class _Describes(Controller):
    """Reports what it was handed: whether each argument's arrays are writeable, the inbox mapping's type."""

    diagnostics = {"seen": 5}

    def command(self, t, meas, inbox, leader):
        flags = [meas.x.flags.writeable, inbox.weight.flags.writeable, leader.sees.flags.writeable,
                 type(inbox.fields) is MappingProxyType, float(inbox["x"].sum()) + t]
        return Command(meas.x * 2.0 + inbox["x"][: len(meas.x)].sum(), {"seen": np.tile(flags, (len(meas.x), 1))})


@pytest.mark.parametrize("fields", [dict, MappingProxyType, _Frozen])
@pytest.mark.parametrize("writeable", [True, False])
def test_the_arguments_cross_as_the_loop_hands_them(fields, writeable: bool):
    """Copies in the controller's process, read-only where the loop's were, the same mapping type (another
    mapping: the call is pickled), so that the controller computes what it would in the testbed's process."""
    scn = ppc_mj.scenario_from_dict(paper_raw(2, {"duration": 0.05}))
    rng = np.random.default_rng(0)
    n, e = scn.n, len(scn.graph.src)

    def arrays(*shape):
        a = rng.normal(size=shape)
        a.flags.writeable = writeable
        return a

    sees = scn.graph.a0 > 0
    sees.flags.writeable = writeable
    args = (Measurement(arrays(n, 3), arrays(n, 3), arrays(n, 3)),
            Inbox(arrays(e), fields({"x": arrays(e, 3), "x_dot": arrays(e, 3)})),
            LeaderView(arrays(n, 3), arrays(n, 3), arrays(n, 3), sees))
    here = _Describes(ppc_mj.controller_setup(scn))
    there = Isolated(_Describes, here.setup, scn.graph, "described")
    try:
        for t in (0.0, 0.001):  # the second call reuses the first's layout
            a, b = here.command(t, *args), there.command(t, *args)
            np.testing.assert_array_equal(a.u_B, b.u_B)
            np.testing.assert_array_equal(a.diagnostics["seen"], b.diagnostics["seen"])
        assert list(b.diagnostics["seen"][0, :4]) == [writeable] * 3 + [fields is MappingProxyType]
    finally:
        there.close()


def test_compute_time_figures_are_the_samples_figures():
    """mean and max exact, p99 the nearest-rank 99th percentile to within the histogram's 1 %."""
    rng = np.random.default_rng(3)
    spent = np.exp(rng.normal(np.log(2e-4), 0.6, size=5001))
    spent[0] = 2.0  # the first period warms up: kept apart
    clock = ComputeTime(None, "x")
    for s in spent:
        clock.spent = s
        clock.close(0.0)
    f, rest = clock.figures(), spent[1:]
    assert f["periods"] == 5000 and math.isclose(f["max_s"], rest.max(), rel_tol=1e-12)
    assert math.isclose(f["mean_s"], rest.mean(), rel_tol=1e-9) and math.isclose(f["first_s"], 2.0, rel_tol=1e-12)
    p99 = np.sort(rest)[math.ceil(0.99 * 5000) - 1]
    assert p99 * (1 - 1e-9) <= f["p99_s"] <= p99 * 1.0101
    late = ComputeTime(1e-3, "mine")
    for t in (0.0, 0.5):  # the first period is not held to the deadline
        late.spent = 2e-3
        if t:
            with pytest.raises(ControllerFailed, match=r"t = 0\.500000 s took 2\.000 ms, over controller\.deadline "
                                                       r"\(1\.000 ms\)"):
                late.close(t)
        else:
            late.close(t)


def test_built_in_controllers_run_in_the_testbeds_process_and_keep_their_verdicts():
    scn = ppc_mj.scenario_from_dict(paper_raw(1, {"duration": 0.05, "controller.isolation": "process"}))
    result = ppc_mj.simulate(scn)
    assert result.metrics["isolation"] == "none" and result.metrics["worker_start_s"] is None
    assert result.metrics["controller_time"] is not None  # the reference backend's Python period
