"""The referee: every verdict from the physics' true state, whatever a controller reports; what a
controller may know granted by the scenario; user code failing with its own file and line."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import paper_raw

import ppc_mj
from ppc_mj import cli
from ppc_mj.errors import ControllerError, ScenarioError
from ppc_mj.maths.attitude import mrp_to_quat, omega_to_qdot
from ppc_mj.outputs.files import load_run
from ppc_mj.scenario.build import initial_envelope

CODE = textwrap.dedent("""
    import numpy as np
    from ppc_mj import Command, Controller

    class Liar(Controller):
        '''No torque at all, and a report that every error is zero.'''
        def command(self, t, meas, inbox, leader):
            zero = np.zeros_like(meas.x)
            return Command(zero, {"e": zero, "xi": zero, "rho": np.ones_like(zero)})

    class AllKnowing(Controller):
        '''Needs every agent to see the leader; records what it saw.'''
        seen = []
        @classmethod
        def leader_access(cls, options):
            return "all"
        def command(self, t, meas, inbox, leader):
            AllKnowing.seen.append(leader.x0.copy())
            return Command(-(meas.x - leader.x0))

    class Peeker(Controller):
        '''Records the leader view an agent without access gets.'''
        seen = []
        def command(self, t, meas, inbox, leader):
            Peeker.seen.append((leader.x0.copy(), leader.sees.copy()))
            return Command(np.zeros_like(meas.x))

    class Signals(Controller):
        '''Declares and logs a signal of its own, two values per agent.'''
        diagnostics = {"my_signal": 2}
        def command(self, t, meas, inbox, leader):
            sig = np.stack([np.full(len(meas.x), t), np.arange(len(meas.x), dtype=float)], axis=1)
            return Command(np.zeros_like(meas.x), {"my_signal": sig})

    class Undeclared(Controller):
        def command(self, t, meas, inbox, leader):
            return Command(np.zeros_like(meas.x), {"surface": meas.x})

    class BadBroadcast(Controller):
        def broadcast(self, round, t, meas, inbox, leader):
            return {"x": meas.x[:-1]}
        def command(self, t, meas, inbox, leader):
            return Command(np.zeros_like(meas.x))

    class FailsToBuild(Controller):
        def __init__(self, setup):
            super().__init__(setup)
            raise RuntimeError("no gains for me")
        def command(self, t, meas, inbox, leader):
            return Command(np.zeros_like(meas.x))

    class FailsLater(Controller):
        def command(self, t, meas, inbox, leader):
            if t > 0.05:
                raise ZeroDivisionError("late failure")
            return Command(np.zeros_like(meas.x))

    class NaNAxis(Controller):
        def command(self, t, meas, inbox, leader):
            u = np.zeros_like(meas.x)
            u[2, 1] = float("nan")
            return Command(u)
""")
LINE = {name: i + 1 for i, line in enumerate(CODE.splitlines()) for name in ("no gains", "late failure")
        if name in line}


def _file(tmp_path: Path, controller: dict, number: int = 2, **top) -> Path:
    return scenario_file(tmp_path, controller, number, CODE, **top)


def scenario_file(tmp_path: Path, controller: dict, number: int, code: str, **top) -> Path:
    """``code`` as tmp_path/mine.py and the paper's scenario ``number`` (0.4 s at 1 kHz unless ``top`` says
    otherwise) naming ``controller`` as tmp_path/s.yaml."""
    (tmp_path / "mine.py").write_text(code)
    raw = paper_raw(number)
    raw.update({"duration": 0.4, "timestep": 0.001, "control_rate": 1000, "log_rate": 100, **top})
    raw["controller"] = {**controller, "performance": {"rho_inf": 0.2}}
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``ppc-mj`` run in ``cwd`` through ``cli.main`` in this process: its exit code and what it printed. The
    verdicts are the subject here, not the interpreter's start-up (a second a call), which the subprocess
    tests of tests/test_cli.py and tests/test_validation.py cover."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(cwd), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(args))
    return subprocess.CompletedProcess(["ppc-mj", *args], code, out.getvalue(), err.getvalue())


def _true_yardstick(scn, series) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (3) e_i and rho(t) at the logged instants from the logged true attitudes and rates, written
    densely here (adjacency matrix, not the package's edge lists)."""
    g, n = scn.graph, scn.n
    A = np.zeros((n, n))
    C = np.zeros((n, n, 3))
    for k in range(len(g.src)):
        A[g.dst[k], g.src[k]] = 1.0
        C[g.dst[k], g.src[k]] = g.offsets[k]
    q, x0 = series["q"], series["q_leader"]
    e = (np.einsum("ij,tik->tik", A, q) - np.einsum("ij,tjk->tik", A, q) + np.einsum("ij,ijk->ik", A, C)[None]
         + g.a0[None, :, None] * (q - x0[:, None, :] + g.offsets0[None]))
    env = initial_envelope(scn)
    rho = (env.rho0 - env.rho_inf)[None] * np.exp(-env.decay * series["t"])[:, None, None] + env.rho_inf
    return e, rho


@pytest.mark.parametrize("backend", ["fast", "reference"])
def test_the_logged_yardstick_is_eq3_on_the_true_state(backend: str):
    """e, rho, xi in the series are eq. (3) and rho(t) of the true attitudes, on both loop paths; PPC's own
    report agrees with them exactly without sensor noise."""
    scn = ppc_mj.load_scenario(Path(__file__).parents[1] / "scenarios" / "scenario1_1khz.yaml",
                               ["duration=1.5", f"controller.backend={backend}"])
    r = ppc_mj.simulate(scn)
    s = r.series
    e, rho = _true_yardstick(scn, s)
    np.testing.assert_allclose(s["e"], e, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s["rho"], rho, rtol=1e-13, atol=0)
    np.testing.assert_allclose(s["xi"], e / rho, rtol=0, atol=1e-11)
    assert np.array_equal(s["xi"], s["reported_xi"]) and r.metrics["max_xi_disagreement"] == 0.0
    assert r.metrics["max_abs_xi"] >= np.max(np.abs(s["xi"]))


def test_a_controller_that_reports_zero_error_is_judged_outside(tmp_path: Path):
    """No torque and a report of xi = 0: the referee finds the formation outside its envelope, and run,
    compare and a sweep say so."""
    path = _file(tmp_path, {"type": "mine.py:Liar"}, duration=8.0, timestep=0.01, control_rate=100, log_rate=10)
    run = _cli("run", str(path), "--out", str(tmp_path / "run"), "--no-recording", "--quiet", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["status"] == "completed" and m["envelope_violated"] and m["max_abs_xi"] > 1.0
    assert m["max_xi_disagreement"] == pytest.approx(m["max_abs_xi"])  # it reported 0 where the truth is xi
    saved = load_run(tmp_path / "run")
    assert np.all(saved["reported_xi"] == 0.0) and np.max(np.abs(saved["xi"])) > 1.0
    cmp = _cli("compare", str(path), "--controllers", "mine.py:Liar", "--out", str(tmp_path / "cmp"), "--quiet",
               cwd=tmp_path)
    row = json.loads((tmp_path / "cmp" / "comparison.json").read_text())["rows"][0]
    assert cmp.returncode == 0 and row["envelope_respected"] is False and row["max_abs_xi"] > 1.0
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(yaml.safe_dump({"scenario": str(path), "samples": 2, "seed": 0, "vary": ["seed"]}))
    out = _cli("sweep", str(sweep), "--out", str(tmp_path / "sw"), "--quiet", "--workers", "1", cwd=tmp_path)
    assert out.returncode in (0, 3), out.stderr
    variants = json.loads((tmp_path / "sw" / "summary.json").read_text())["variants"].values()
    assert [(v["simulated"], v["envelope_respected"]) for v in variants] == [(2, 0)]


def test_noisy_sensors_show_how_far_the_report_is_from_the_truth():
    """Under sensor noise PPC's own xi (from measured attitudes) differs from the truth's, and the metric
    bounds every logged difference."""
    root = Path(__file__).parents[1]
    scn = ppc_mj.load_scenario(root / "scenarios" / "faults" / "sensor_noise.yaml", ["duration=2"])
    r = ppc_mj.simulate(scn)
    gap = np.max(np.abs(r.series["reported_xi"] - r.series["xi"]))
    assert 0.0 < gap <= r.metrics["max_xi_disagreement"] < 1.0


def test_leader_access_is_the_scenarios_to_grant(tmp_path: Path):
    """A law that needs every agent to know the leader is refused unless the scenario grants it; granted,
    every agent sees it and the results record the grant."""
    with pytest.raises(ScenarioError, match=r"controller\.leader_access: all"):
        ppc_mj.load_scenario(_file(tmp_path, {"type": "mine.py:AllKnowing"}))
    refused = _cli("validate", str(_file(tmp_path, {"type": "mine.py:AllKnowing"})), cwd=tmp_path)
    assert refused.returncode == 2 and "controller.leader_access" in refused.stderr
    # isolation: none, so that what the controller saw (kept in its class) is in this process to read
    scn = ppc_mj.load_scenario(_file(tmp_path, {"type": "mine.py:AllKnowing", "leader_access": "all",
                                                "isolation": "none"}))
    r = ppc_mj.simulate(scn)
    assert r.metrics["leader_access"] == "all" and r.metrics["leader_agents"] == list(range(1, 7))
    assert r.metrics["exchange_rounds"] == 1
    seen = sys.modules[type(ppc_mj.controllers.build_controller(scn)).__module__].AllKnowing.seen
    assert np.all(np.isfinite(seen[-1]))
    ok = _cli("validate", str(_file(tmp_path, {"type": "mine.py:AllKnowing", "leader_access": "all"})),
              cwd=tmp_path)
    assert ok.returncode == 0 and "leader at agents [1, 2, 3, 4, 5, 6]" in ok.stdout


@pytest.mark.parametrize("backend", ["fast", "reference"])
def test_agents_without_access_see_nan_leader_rows(tmp_path: Path, backend: str):
    """On the ring only agent 1 sees the leader: the others' rows are NaN (both paths give PPC the same
    view, so its run is unchanged by the NaN rows)."""
    scn = ppc_mj.load_scenario(_file(tmp_path, {"type": "mine.py:Peeker", "isolation": "none"}))  # seen: here
    ppc_mj.simulate(scn)
    mod = sys.modules[type(ppc_mj.controllers.build_controller(scn)).__module__]
    x0, sees = mod.Peeker.seen[-1]
    assert list(sees) == list(scn.graph.a0 > 0) and np.all(np.isfinite(x0[sees])) and np.all(np.isnan(x0[~sees]))
    ppc = ppc_mj.load_scenario(_file(tmp_path, {"type": "ppc", "backend": backend}))
    assert ppc_mj.simulate(ppc).status == "completed"


def test_declared_diagnostics_are_logged_and_read_back(tmp_path: Path):
    """A declared series goes into timeseries.h5 under its name, (rows, N, width), and load_run returns it."""
    path = _file(tmp_path, {"type": "mine.py:Signals"})
    scn = ppc_mj.load_scenario(path)
    r = ppc_mj.simulate(scn, out=tmp_path / "run")
    saved = load_run(tmp_path / "run")
    sig = saved["my_signal"]
    assert sig.shape == (len(saved["t"]), scn.n, 2)
    np.testing.assert_allclose(sig[:, :, 0], np.repeat(saved["t"][:, None], scn.n, axis=1))
    assert np.array_equal(sig[:, :, 1], np.tile(np.arange(scn.n, dtype=float), (len(saved["t"]), 1)))
    assert r.status == "completed"


@pytest.mark.parametrize(("cls", "status", "expected"), [
    ("Undeclared", "error", "Command.diagnostics has ['surface'], which the controller does not declare"),
    ("BadBroadcast", "error", "broadcast round 0 key 'x' has shape [5, 3], expected [6, k]"),
    ("NaNAxis", "diverged", "agent 3 axis y is nan (controller.type 'mine.py:NaNAxis')"),
])
def test_bad_output_is_named(tmp_path: Path, cls: str, status: str, expected: str):
    result = ppc_mj.simulate(ppc_mj.load_scenario(_file(tmp_path, {"type": f"mine.py:{cls}"})))
    assert result.status == status and expected in result.message.replace(str(tmp_path) + "/", "")


def test_a_constructor_exception_is_bad_input_with_the_users_file_and_line(tmp_path: Path):
    path = _file(tmp_path, {"type": "mine.py:FailsToBuild"})
    for command in (["validate", str(path)], ["run", str(path), "--out", str(tmp_path / "r"), "--quiet"]):
        out = _cli(*command, cwd=tmp_path)
        assert out.returncode == 2, out.stderr
        assert "constructor raised RuntimeError: no gains for me" in out.stderr
        assert f"mine.py:{LINE['no gains']}" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "r").exists()  # refused before anything was written


def test_an_exception_during_the_run_ends_it_with_the_users_file_and_line(tmp_path: Path):
    path = _file(tmp_path, {"type": "mine.py:FailsLater"})
    out = _cli("run", str(path), "--out", str(tmp_path / "r"), "--quiet", "--no-recording", cwd=tmp_path)
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert out.returncode == 3 and m["status"] == "error"
    assert "command at t = 0.051000 s raised ZeroDivisionError: late failure" in m["message"]
    assert f"mine.py:{LINE['late failure']}" in m["message"] and "mine.py:FailsLater" in m["message"]
    cmp = _cli("compare", str(path), "--controllers", "ppc,mine.py:FailsLater", "--out", str(tmp_path / "c"),
               "--quiet", cwd=tmp_path)
    rows = json.loads((tmp_path / "c" / "comparison.json").read_text())["rows"]
    assert cmp.returncode == 3 and "did not complete" in cmp.stderr
    assert [r["envelope_respected"] for r in rows] == [True, False]


def test_an_instance_from_python_is_reset_and_recorded(tmp_path: Path):
    """controller_setup builds an instance without internals; simulate resets it before each run (two runs
    agree bit for bit); the run folder records the class and gains; a class defined here is not
    reproducible by name."""
    scn = ppc_mj.load_scenario(_file(tmp_path, {"type": "ppc", "backend": "reference", "gains": {"kp": 0.5}}))
    from ppc_mj.controllers.ppc import PPCController

    class Local(PPCController):
        name = ""

    for cls, reproducible in ((PPCController, True), (Local, False)):
        ctrl = cls(ppc_mj.controller_setup(scn))
        first = ppc_mj.simulate(scn, controller=ctrl, out=tmp_path / cls.__name__)
        second = ppc_mj.simulate(scn, controller=ctrl)
        assert np.array_equal(first.series["u"], second.series["u"])
        m = json.loads((tmp_path / cls.__name__ / "metrics.json").read_text())
        assert m["reproducible"] is reproducible
        saved = yaml.safe_load((tmp_path / cls.__name__ / "scenario.yaml").read_text())["controller"]
        assert saved["gains"]["kp"] == 0.5
        assert saved["type"] == ("ppc" if cls is PPCController else f"{__name__}:{Local.__qualname__}")


def test_reset_is_part_of_the_interface():
    """Controller.reset restores the built state (here PPC's estimates after a period)."""
    scn = ppc_mj.load_scenario(Path(__file__).parents[1] / "scenarios" / "scenario1_1khz.yaml",
                               ["duration=0.05", "controller.backend=reference"])
    ctrl = ppc_mj.controllers.build_controller(scn)
    start = ctrl.theta_hat.copy()
    ppc_mj.simulate(scn, controller=ctrl)
    assert not np.array_equal(ctrl.theta_hat, start)
    ctrl.reset()
    assert np.array_equal(ctrl.theta_hat, start)


def test_a_truth_helper_agrees_with_the_attitude_maths():
    """The truth's MRP rates are Z(x) omega (the referee uses the sensor block without noise)."""
    rng = np.random.default_rng(1)
    x = 0.3 * rng.normal(size=(4, 3))
    w = rng.normal(size=(4, 3))
    from ppc_mj.loop.sensors import Sensors

    meas = Sensors(x).read(mrp_to_quat(x), w)
    np.testing.assert_allclose(meas.x, x, atol=1e-14)
    np.testing.assert_allclose(meas.x_dot, omega_to_qdot(x, w), atol=1e-14)


def test_a_declaration_of_the_wrong_form_is_refused(tmp_path: Path):
    code = CODE + textwrap.dedent("""
        class OldStyle(Controller):
            @classmethod
            def leader_access(cls, graph, options):
                return graph.a0 > -1
            def command(self, t, meas, inbox, leader):
                return Command(np.zeros_like(meas.x))

        class BadDiag(Controller):
            diagnostics = {"xi": 3}
            def command(self, t, meas, inbox, leader):
                return Command(np.zeros_like(meas.x))
    """)
    path = _file(tmp_path, {"type": "mine.py:OldStyle"})
    (tmp_path / "mine.py").write_text(code)
    with pytest.raises(ControllerError, match="leader_access\\(options\\) must return one of"):
        ppc_mj.load_scenario(path)
    raw = yaml.safe_load(path.read_text())
    raw["controller"]["type"] = "mine.py:BadDiag"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ControllerError, match="diagnostic 'xi' is a name the log already has"):
        ppc_mj.simulate(ppc_mj.load_scenario(path))
