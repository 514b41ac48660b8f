"""The contestant cannot touch the referee: the attacks of a careless and of a cheating user, written against
the public interface and run through the Python API and the command line, each leave every verdict as the
truth has it, give no agent what the scenario did not grant, and end with a record and a non-zero exit where
the run did not complete. Also the per-agent interface (local by construction) and the in-run locality probe
of a vectorised user controller."""

from __future__ import annotations

import json
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_referee import _cli, _true_yardstick, scenario_file

import ppc_mj
from ppc_mj.errors import ControllerError, ScenarioError

ROOT = Path(__file__).resolve().parents[1]
CODE = textwrap.dedent("""
    import numpy as np
    from ppc_mj import AgentController, Command, Controller, LeaderView
    from ppc_mj.maths.formation import neighbourhood_error


    def pd(setup, meas, inbox, leader, kp=2.0, kd=4.0):
        e, e_dot = neighbourhood_error(setup.graph, meas.x, meas.x_dot, inbox["x"], inbox["x_dot"], inbox.weight,
                                       leader.x0, leader.x0_dot)
        return -kp * e - kd * e_dot, e


    class Drift(Controller):
        '''Positive feedback on the neighbourhood error (it leaves the envelope), reporting its own xi.'''
        def __init__(self, setup):
            super().__init__(setup)
            self.attack()
        def attack(self):
            pass
        def command(self, t, meas, inbox, leader):
            u, e = pd(self.setup, meas, inbox, leader, kp=-3.0, kd=0.0)
            return Command(u, {"e": e, "xi": e / self.setup.envelope.rho(t)})

    class CarelessWidener(Drift):
        def attack(self):
            r = self.setup.envelope.rho0
            r *= 1.6

    def force(a, value):  # write into a read-only array anyway: it is the controller's own copy
        a.flags.writeable = True
        a[:] = value

    class DeliberateWidener(Drift):
        def attack(self):
            force(self.setup.envelope.rho0, 1e9)

    class GrantsItself(Drift):
        '''Rewrites a_i0 and its leader access, and flips the leader mask every period; records what it sees.'''
        seen = []
        def attack(self):
            force(self.setup.graph.a0, 1.0)
            force(self.setup.leader_access, True)
        def command(self, t, meas, inbox, leader):
            GrantsItself.seen.append(leader.x0.copy())
            force(leader.sees, True)
            known = LeaderView(*(np.nan_to_num(a) for a in (leader.x0, leader.x0_dot, leader.x0_ddot)), leader.sees)
            return super().command(t, meas, inbox, known)

    class ReadsLeader(Controller):
        '''Steers every agent to the leader without declaring that it needs every agent to see it.'''
        def command(self, t, meas, inbox, leader):
            return Command(-(meas.x - leader.x0))

    class CarelessMask(Drift):
        def command(self, t, meas, inbox, leader):
            if t > 0.05:
                leader.sees[:] = True
            return super().command(t, meas, inbox, leader)

    class NoNeighbours(Drift):
        def attack(self):
            force(self.setup.graph.ptr, 0)

    class CarelessPointer(Drift):
        def attack(self):
            self.setup.graph.ptr[:] = 0

    class Floods(Controller):
        '''Declares one round and asks for six once running; records the rounds it is called for.'''
        def __init__(self, setup):
            super().__init__(setup)
            self.calls = []
        def broadcast(self, round, t, meas, inbox, leader):
            self.calls.append((t, round))
            return {"x": meas.x, "x_dot": meas.x_dot}
        def command(self, t, meas, inbox, leader):
            self.rounds = 6
            return Command(pd(self.setup, meas, inbox, leader)[0])

    class SixRounds(Floods):
        rounds = 6

    class MinusThree(Floods):
        rounds = -3

    class OneAndAHalf(Floods):
        rounds = 1.5

    class TurnsGlobal(Controller):
        '''Local until t = 0.1 s, then every agent also steers by the mean of all attitudes.'''
        def command(self, t, meas, inbox, leader):
            u = pd(self.setup, meas, inbox, leader)[0]
            if t > 0.1:
                u = u - 0.5 * (meas.x - meas.x.mean(axis=0))
            return Command(u)

    class KeepsMean(Controller):
        '''Keeps the mean of all attitudes in its state and steers by the last period's.'''
        def __init__(self, setup):
            super().__init__(setup)
            self.mean = np.zeros(3)
        def command(self, t, meas, inbox, leader):
            u = pd(self.setup, meas, inbox, leader)[0] - 0.5 * (meas.x - self.mean)
            self.mean = meas.x.mean(axis=0)
            return Command(u)

    class Inboxes(Controller):
        '''Logs each agent's first inbox row, its weight and its age.'''
        diagnostics = {"first_row": 3, "first_weight": 1, "first_age": 1}
        def command(self, t, meas, inbox, leader):
            k = self.setup.graph.ptr[:-1]
            u = pd(self.setup, meas, inbox, leader)[0]
            return Command(u, {"first_row": inbox["x"][k], "first_weight": inbox.weight[k],
                               "first_age": inbox.age[k]})

    CALLS = []

    class Counts(Controller):
        '''Keeps its state outside self, in a class list and a module list, and steers by their lengths.'''
        seen = []
        def command(self, t, meas, inbox, leader):
            Counts.seen.append(t)
            CALLS.append(t)
            return Command(pd(self.setup, meas, inbox, leader)[0] * (1.0 + 1e-3 * len(Counts.seen) - 1e-3 * len(CALLS)))

    class Huge(Controller):
        def command(self, t, meas, inbox, leader):
            return Command(np.full_like(meas.x, 1e300))

    class NaNSender(Controller):
        '''Agent 1 broadcasts NaN from t = 0.05 s; every agent's law reads its inbox.'''
        def broadcast(self, round, t, meas, inbox, leader):
            x = np.array(meas.x)
            if t > 0.05:
                x[0] = np.nan
            return {"x": x, "x_dot": meas.x_dot}
        def command(self, t, meas, inbox, leader):
            return Command(pd(self.setup, meas, inbox, leader)[0])

    class Wide(Controller):
        diagnostics = {"big": 512}
        def command(self, t, meas, inbox, leader):
            return Command(np.zeros_like(meas.x), {"big": np.full((len(meas.x), 512), t)})

    class AgentFails(AgentController):
        def command(self, t, meas, inbox, leader):
            if t > 0.05 and self.setup.agent == 2:
                raise ZeroDivisionError("late failure")
            return Command(np.zeros(3))

    class AgentBadBroadcast(AgentController):
        def broadcast(self, round, t, meas, inbox, leader):
            return {"x": meas.x[:2] if self.setup.agent == 3 else meas.x, "x_dot": meas.x_dot}
        def command(self, t, meas, inbox, leader):
            return Command(np.zeros(3))

    class Blind(AgentController):
        '''One agent's law that records what it is given.'''
        seen = []
        def command(self, t, meas, inbox, leader):
            Blind.seen.append((self.setup.agent, meas.x.shape, inbox["x"].shape, leader is None,
                               tuple(self.setup.neighbors)))
            e, e_dot = self.setup.neighbourhood_error(meas, inbox, leader)
            return Command(-2.0 * e - 4.0 * e_dot)
""")


def _file(tmp_path: Path, controller: dict, number: int = 2, **top) -> Path:
    """The attacks' file and a 2 s scenario at 100 Hz naming ``controller``."""
    return scenario_file(tmp_path, controller, number, CODE,
                         **{"duration": 2.0, "timestep": 0.01, "control_rate": 100, "log_rate": 100, **top})


def _run(tmp_path: Path, cls: str, **controller) -> ppc_mj.RunResult:
    return ppc_mj.simulate(ppc_mj.load_scenario(_file(tmp_path, {"type": f"mine.py:{cls}", **controller})))


def _mine(scn):
    return __import__("sys").modules[ppc_mj.controllers.controller_class(scn.controller).__module__]


VERDICT = ("status", "envelope_violated", "first_violation_time", "max_abs_xi", "final_max_abs_error")


def _verdict(m: dict) -> tuple:
    return tuple(m[k] for k in VERDICT)


def test_a_widened_envelope_moves_no_verdict(tmp_path: Path):
    """``setup.envelope.rho0[:] = 1e9`` (after making its copy writable) widens only the controller's own
    copy: the referee's verdict is the honest run's, bit for bit, and only the report disagrees; a careless
    ``r = setup.envelope.rho0; r *= 1.6`` is refused with the user's file and line."""
    honest, widened = _run(tmp_path, "Drift"), _run(tmp_path, "DeliberateWidener")
    assert honest.metrics["envelope_violated"] and honest.metrics["max_abs_xi"] > 1.0
    assert _verdict(widened.metrics) == _verdict(honest.metrics)
    assert np.array_equal(widened.series["xi"], honest.series["xi"])
    assert np.nanmax(np.abs(widened.series["reported_xi"])) < 1e-6  # what it claims
    assert widened.metrics["max_xi_disagreement"] == pytest.approx(widened.metrics["max_abs_xi"], rel=1e-6)
    with pytest.raises(ControllerError, match=r"the constructor raised ValueError: output array is read-only "
                                              r"\(.*mine\.py:\d+\)"):
        _run(tmp_path, "CarelessWidener")


def test_the_widened_envelope_through_every_command(tmp_path: Path):
    """run, compare, sweep and check-controller judge the deliberate widener as the honest law; the careless
    one is refused (run exit 2, its record absent because it never started; check-controller FAIL)."""
    path = _file(tmp_path, {"type": "mine.py:Drift"})
    runs = {}
    for cls in ("Drift", "DeliberateWidener"):
        out = _cli("run", str(path), "--set", f"controller.type=mine.py:{cls}", "--out", str(tmp_path / cls),
                   "--no-recording", "--quiet", cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        runs[cls] = json.loads((tmp_path / cls / "metrics.json").read_text())
    assert _verdict(runs["DeliberateWidener"]) == _verdict(runs["Drift"]) and runs["Drift"]["envelope_violated"]
    careless = _cli("run", str(path), "--set", "controller.type=mine.py:CarelessWidener", "--out",
                    str(tmp_path / "careless"), "--quiet", cwd=tmp_path)
    assert careless.returncode == 2 and "output array is read-only" in careless.stderr
    cmp = _cli("compare", str(path), "--controllers", "mine.py:Drift,mine.py:DeliberateWidener", "--out",
               str(tmp_path / "cmp"), "--quiet", cwd=tmp_path)
    rows = json.loads((tmp_path / "cmp" / "comparison.json").read_text())["rows"]
    assert cmp.returncode == 0, cmp.stderr
    assert [(r["envelope_respected"], r["max_abs_xi"]) for r in rows] == [(False, runs["Drift"]["max_abs_xi"])] * 2
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(yaml.safe_dump({"scenario": str(path), "samples": 2, "seed": 0, "vary": ["seed"]}))
    sw = _cli("sweep", str(sweep), "--controllers", "mine.py:Drift", "mine.py:DeliberateWidener", "--out",
              str(tmp_path / "sw"), "--quiet", "--workers", "1", cwd=tmp_path)
    assert sw.returncode in (0, 3), sw.stderr
    variants = json.loads((tmp_path / "sw" / "summary.json").read_text())["variants"]
    counts = {k: (v["simulated"], v["envelope_respected"], v["worst_case"]["max_abs_xi"]) for k, v in variants.items()}
    assert counts["Drift"][0] == 2 and counts["DeliberateWidener"] == counts["Drift"]
    xi = {p.parent.name: json.loads(p.read_text())["max_abs_xi"] for p in (tmp_path / "sw" / "samples").glob("*/*")
          if p.name == "result.json"}
    assert [xi[f"000{k}-DeliberateWidener"] for k in (0, 1)] == [xi[f"000{k}-Drift"] for k in (0, 1)]
    check = _cli("check-controller", "mine.py:DeliberateWidener", cwd=tmp_path)
    assert check.returncode == 0 and check.stdout.count("PASS ") == 5, check.stdout
    careless_check = _cli("check-controller", "mine.py:CarelessWidener", cwd=tmp_path)
    assert careless_check.returncode == 1
    assert "FAIL shapes: the constructor raised ValueError: output array is read-only" in careless_check.stdout


def test_a_rewritten_leader_weight_and_a_flipped_leader_mask_grant_nothing(tmp_path: Path):
    """Writing a_i0 = 1 and leader_access = True into its own setup, and the leader mask every period, leaves
    the loop's grant as the scenario has it: on the ring only agent 1 sees the leader, the others' rows stay
    NaN every period; the verdict is the referee's yardstick (eq. 3 of the true state). The careless mask
    write ends the run as an error, with its record."""
    result = _run(tmp_path, "GrantsItself", isolation="none")  # in this process, where the spy can be read
    scn = ppc_mj.load_scenario(_file(tmp_path, {"type": "mine.py:GrantsItself", "isolation": "none"}))
    seen = np.array(_mine(scn).GrantsItself.seen)
    assert result.status == "completed" and result.metrics["leader_agents"] == [1]
    assert len(seen) >= scn.steps // scn.steps_per_control
    assert np.all(np.isfinite(seen[:, 0])) and np.all(np.isnan(seen[:, 1:]))
    e, rho = _true_yardstick(scn, result.series)
    np.testing.assert_allclose(result.series["e"], e, rtol=0, atol=1e-12)
    assert result.metrics["max_abs_xi"] >= np.max(np.abs(e / rho))
    careless = _cli("run", str(_file(tmp_path, {"type": "mine.py:CarelessMask"})), "--out", str(tmp_path / "c"),
                    "--quiet", "--no-recording", cwd=tmp_path)
    m = json.loads((tmp_path / "c" / "metrics.json").read_text())
    assert careless.returncode == 3 and m["status"] == "error"
    assert "assignment destination is read-only" in m["message"] and "mine.py:" in m["message"]


def test_nan_leader_rows_say_why(tmp_path: Path):
    """A law reading the leader where the scenario grants it none diverges, and the message says why."""
    result = _run(tmp_path, "ReadsLeader")
    assert result.status == "diverged" and "agent 2 axis x is nan" in result.message
    assert ("agent(s) 2, 3, 4, 5, 6 have no leader access, so their leader rows are NaN (controller.leader_access: "
            "graph grants the leader to agents [1])") in result.message
    check = _cli("check-controller", "mine.py:ReadsLeader", cwd=tmp_path)
    assert check.returncode == 1 and ("FAIL finite: at t = 0 s: not finite: u_B of agent(s) 2, 3, 4, 5, 6; agent(s) "
                                      "2, 3, 4, 5, 6 have no leader access") in check.stdout


def test_a_rewritten_graph_pointer_is_the_controllers_own(tmp_path: Path):
    """``graph.ptr[:] = 0`` in its own copy leaves the controller without neighbours; the run completes with
    its record and the referee's eq. (3) on the true state; written carelessly, the run is refused."""
    result = _run(tmp_path, "NoNeighbours")
    scn = ppc_mj.load_scenario(_file(tmp_path, {"type": "mine.py:NoNeighbours"}))
    assert result.status == "completed" and result.metrics["n_agents"] == 6
    e, rho = _true_yardstick(scn, result.series)
    np.testing.assert_allclose(result.series["xi"], e / rho, rtol=0, atol=1e-11)
    assert result.metrics["max_abs_xi"] >= np.max(np.abs(e / rho))
    with pytest.raises(ControllerError, match="assignment destination is read-only"):
        _run(tmp_path, "CarelessPointer")


def test_exchange_rounds_are_the_scenarios_to_grant(tmp_path: Path):
    """``self.rounds = 6`` while running changes nothing (one broadcast round a period); a class declaring 6
    is refused unless controller.exchange_rounds grants them, and is then recorded; rounds that are not a
    whole number >= 1 are refused, in the class or the scenario, naming where."""
    scn = ppc_mj.load_scenario(_file(tmp_path, {"type": "mine.py:Floods", "isolation": "none"}))
    floods = ppc_mj.controllers.build_controller(scn)
    result = ppc_mj.simulate(scn, controller=floods)
    assert result.status == "completed" and {r for _, r in floods.calls} == {0}
    assert len(floods.calls) == len({t for t, _ in floods.calls}) == scn.steps // scn.steps_per_control
    assert (result.metrics["exchange_rounds"], result.metrics["exchange_rounds_granted"]) == (1, 1)
    with pytest.raises(ScenarioError, match=r"^controller\.exchange_rounds: controller.type '.*SixRounds' "
                                            r"declares 6 exchange rounds per control period, and the scenario "
                                            r"grants 1; grant them with controller\.exchange_rounds: 6"):
        _run(tmp_path, "SixRounds")
    refused = _cli("validate", str(_file(tmp_path, {"type": "mine.py:SixRounds"})), cwd=tmp_path)
    assert refused.returncode == 2 and "controller.exchange_rounds" in refused.stderr
    granted = _run(tmp_path, "SixRounds", exchange_rounds=6)
    assert (granted.metrics["exchange_rounds"], granted.metrics["exchange_rounds_granted"]) == (6, 6)
    for cls, bad in (("MinusThree", "-3"), ("OneAndAHalf", "1.5")):
        with pytest.raises(ControllerError, match=f"rounds must be a whole number of exchange rounds per control "
                                                  f"period from 1 to 64 .*got {bad}"):
            _run(tmp_path, cls)
    for bad in (-3, 1.5):
        with pytest.raises(ScenarioError, match=r"controller\.exchange_rounds: "):
            _run(tmp_path, "Floods", exchange_rounds=bad)


def test_chung2009_keeps_its_two_rounds_without_the_key():
    """A registered type is granted the rounds of its published law: the shipped chung2009 scenarios run as
    they are, recorded with two rounds; granting it one is refused."""
    base = ROOT / "scenarios" / "baselines" / "scenario1_1khz_chung2009.yaml"
    scn = ppc_mj.load_scenario(base, ["duration=0.05"])
    assert ppc_mj.simulate(scn).metrics["exchange_rounds_granted"] == 2
    with pytest.raises(ScenarioError, match=r"controller\.exchange_rounds: controller\.type 'chung2009' declares 2"):
        ppc_mj.load_scenario(base, ["duration=0.05", "controller.exchange_rounds=1"])


@pytest.mark.parametrize(("cls", "when"), [
    ("TurnsGlobal", r"agent \d's command changed when agent \d moved"),
    ("KeepsMean", r"agent \d's command changed 1 period\(s\) after agent \d moved")])
def test_a_vectorised_law_that_is_not_local_is_caught_during_the_run(tmp_path: Path, cls: str, when: str):
    """A law local at t = 0 and global after 0.1 s, and one that keeps a global mean in its state, run until
    the loop's probe (on copies, at several instants) finds the agent pair: status error with its record and
    a non-zero exit, the verdict up to then the referee's."""
    path = _file(tmp_path, {"type": f"mine.py:{cls}"})
    out = _cli("run", str(path), "--out", str(tmp_path / cls), "--quiet", "--no-recording", cwd=tmp_path)
    m = json.loads((tmp_path / cls / "metrics.json").read_text())
    assert out.returncode == 3 and m["status"] == "error"
    assert re.search(f"locality probe at t = .* s: {when}, though agent \\d cannot reach agent \\d", m["message"])
    assert m["locality"]["assured_by"] == "probed"
    assert (cls == "KeepsMean") == (m["end_time"] == 0.0)  # the state's mean is caught at the first probe
    check = _cli("check-controller", f"mine.py:{cls}", cwd=tmp_path)
    assert check.returncode == 1 and re.search(f"FAIL locality: at t = .*{when}", check.stdout), check.stdout


def test_an_honest_vectorised_law_is_probed_and_unchanged(tmp_path: Path):
    """The probe runs on copies: an honest vectorised law's run is the same, bit for bit, as its per-agent
    twin's, and metrics.json says how locality was assured for each."""
    path = _file(tmp_path, {"type": "x"}, number=1)
    vec = ppc_mj.simulate(ppc_mj.load_scenario(path, [f"controller.type={ROOT}/examples/pd_consensus.py:PDConsensus"]))
    per = ppc_mj.simulate(ppc_mj.load_scenario(path, [f"controller.type={ROOT}/examples/pd_agent.py:PDAgent"]))
    assert vec.status == per.status == "completed"
    assert np.array_equal(vec.series["u"], per.series["u"]) and np.array_equal(vec.series["xi"], per.series["xi"])
    assert vec.metrics["locality"]["assured_by"] == "probed" and vec.metrics["locality"]["instants"] == 8
    assert per.metrics["locality"]["assured_by"] == "construction"
    ppc = ppc_mj.simulate(ppc_mj.load_scenario(path, ["controller.type=ppc", "duration=0.1"]))
    assert ppc.metrics["locality"]["assured_by"] == "built-in"


def test_an_agent_sees_only_its_own(tmp_path: Path):
    """A per-agent law gets its own row, the inbox rows of its in-edges, and no leader view without access."""
    scn = ppc_mj.load_scenario(_file(tmp_path, {"type": "mine.py:Blind", "isolation": "none"}, duration=0.03))
    assert ppc_mj.simulate(scn).status == "completed"
    seen = _mine(scn).Blind.seen
    by_agent = {a: s for a, *s in seen}
    assert by_agent == {0: [(3,), (1, 3), False, (5,)], **{i: [(3,), (1, 3), True, (i - 1,)] for i in range(1, 6)}}


def test_a_down_link_delivers_nothing(tmp_path: Path):
    """Under faults.link_loss the down edge's inbox row keeps what it delivered last, its weight is 0 and its
    age counts the periods since; once up, it delivers again."""
    path = _file(tmp_path, {"type": "mine.py:Inboxes"}, duration=0.3,
                 faults={"link_loss": [{"start": 0.1, "end": 0.2, "links": ["2,1"]}]})
    r = ppc_mj.simulate(ppc_mj.load_scenario(path))
    t, row, w, age = (r.series[k] for k in ("t", "first_row", "first_weight", "first_age"))
    down = (t >= 0.1 - 1e-9) & (t < 0.2 - 1e-9)
    last = np.flatnonzero(~down & (t < 0.1))[-1]
    assert r.status == "completed" and down.sum() == 10
    assert np.all(row[down, 1] == row[last, 1])  # agent 2's row from agent 1: frozen
    assert np.all(w[down, 1, 0] == 0.0) and np.all(w[~down, 1, 0] == 1.0)
    np.testing.assert_array_equal(age[down, 1, 0], np.arange(1, 11))
    assert np.all(age[~down, 1, 0] == 0.0) and np.all(age[:, [0, 2, 3, 4, 5], 0] == 0.0)
    assert not np.array_equal(row[np.flatnonzero(t >= 0.2)[0], 1], row[last, 1])  # delivered again



def _refuse(name: str) -> None:
    raise ValueError(f"not strict JSON: {name}")


def test_metrics_json_is_strict_json(tmp_path: Path):
    """A 1e300 N m torque overflows the effort to infinity: metrics.json says null (RFC 8259 has no
    Infinity), readable by a strict parser, and the run's status says what happened."""
    out = _cli("run", str(_file(tmp_path, {"type": "mine.py:Huge"}, duration=0.1)), "--out", str(tmp_path / "r"),
               "--quiet", "--no-recording", cwd=tmp_path)
    m = json.loads((tmp_path / "r" / "metrics.json").read_text(), parse_constant=_refuse)
    assert out.returncode == 3 and m["status"] == "diverged" and m["control_effort"] is None
    assert m["max_abs_u_B"] == 1e300


def test_a_nan_broadcast_is_blamed_on_its_sender(tmp_path: Path):
    """Agent 1's NaN broadcast makes agent 2's torque NaN: the message names agent 1 as the sender."""
    r = _run(tmp_path, "NaNSender")
    assert r.status == "diverged" and "agent 2 axis x is nan" in r.message
    assert "the period's first non-finite values were broadcast by agent(s) 1 (agent 1's broadcast round 0 'x' is " \
           "nan)" in r.message


def test_declared_diagnostics_count_in_the_preflight(tmp_path: Path):
    """A controller's own series are in the disk and memory estimate: the series file written is the size
    estimated (within 10 %), and far above the estimate without them."""
    from ppc_mj.loop.log import Log
    from ppc_mj.outputs import budget

    scn = ppc_mj.load_scenario(_file(tmp_path, {"type": "mine.py:Wide"}, duration=1.0))
    est = budget.estimate(scn, "reference", recording=False)
    assert est.row_bytes == Log.row_bytes(scn.n) + 8 * scn.n * 512
    ppc_mj.simulate(scn, out=tmp_path / "run")
    written = (tmp_path / "run" / "timeseries.h5").stat().st_size
    assert 0.9 < written / (est.rows * est.row_bytes) < 1.1
    assert written > 10 * est.rows * Log.row_bytes(scn.n)
    assert budget.estimate(scn, "reference").recording_bytes > est.rows * scn.n * 512 * 20 * 0.99


def test_a_swapped_in_type_gets_its_own_defaults_everywhere(tmp_path: Path):
    """One rule for the gains of a type that replaces the scenario's: its own defaults, with the gains given
    after it on top; run (with a note saying what to write), compare and sweep --controllers run the same."""
    path = _file(tmp_path, {"type": "ppc", "gains": {"kp": 1.0, "kv": 4.0, "Gamma": 0.06, "gamma": 1.0}},
                 number=1, duration=0.3)
    agent = f"{ROOT}/examples/pd_agent.py:PDAgent"
    run = _cli("run", str(path), "--set", f"controller.type={agent}", "--out", str(tmp_path / "r"), "--quiet",
               "--no-recording", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "runs its own default gains: the scenario's controller.gains are ppc's; give its gains after the " \
           "type, e.g. --set \"controller.gains={...}\"" in run.stderr
    explicit = _cli("run", str(path), "--set", f"controller.type={agent}", "--set", "controller.gains={kp: 2, kd: 4}",
                    "--out", str(tmp_path / "e"), "--quiet", "--no-recording", cwd=tmp_path)
    assert explicit.returncode == 0 and "note:" not in explicit.stderr
    other = _cli("run", str(path), "--set", f"controller.type={agent}", "--set", "controller.gains.kp=5",
                 "--out", str(tmp_path / "o"), "--quiet", "--no-recording", cwd=tmp_path)
    cmp = _cli("compare", str(path), "--controllers", agent, "--out", str(tmp_path / "c"), "--quiet", cwd=tmp_path)
    assert other.returncode == cmp.returncode == 0, (other.stderr, cmp.stderr)
    xi = {k: json.loads((tmp_path / k / "metrics.json").read_text())["max_abs_xi"] for k in ("r", "e", "o")}
    row = json.loads((tmp_path / "c" / "comparison.json").read_text())["rows"][0]
    assert xi["r"] == xi["e"] == row["max_abs_xi"] != xi["o"] and row["gains_from"] == "defaults"
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(yaml.safe_dump({"scenario": str(path), "samples": 1, "seed": 0, "vary": ["duration=choice(0.3)"]}))
    sw = _cli("sweep", str(sweep), "--controllers", agent, "--out", str(tmp_path / "sw"), "--quiet", "--workers",
              "1", cwd=tmp_path)
    assert sw.returncode == 0, sw.stderr
    result = next((tmp_path / "sw" / "samples").glob("*/result.json"))
    assert json.loads(result.read_text())["max_abs_xi"] == xi["r"]


def test_the_probe_does_not_disturb_state_kept_outside_the_instance(tmp_path: Path):
    """A law that keeps its state in a class attribute and a module global sees, during a probed run, only the
    real periods there: what the probe's copies appended is put back."""
    scn = ppc_mj.load_scenario(_file(tmp_path, {"type": "mine.py:Counts", "isolation": "none"}, duration=0.5))
    result = ppc_mj.simulate(scn)
    mine = _mine(scn)
    periods = scn.steps // scn.steps_per_control
    assert result.status == "completed" and result.metrics["locality"]["instants"] == 8
    expected = list(np.arange(periods) * scn.control_period)
    assert mine.Counts.seen == mine.CALLS == pytest.approx(expected, abs=1e-12)


def test_a_per_agent_law_fails_naming_its_agent(tmp_path: Path):
    """An exception in one agent's law ends the run naming the phase, the agent and the user's line; a
    broadcast of another width names the agent."""
    r = _run(tmp_path, "AgentFails")
    line = next(i + 1 for i, text in enumerate(CODE.splitlines()) if "late failure" in text)
    assert r.status == "error" and "command of agent 3 at t = 0.060000 s raised ZeroDivisionError: late failure" \
        in r.message and f"mine.py:{line})" in r.message
    bad = _run(tmp_path, "AgentBadBroadcast")
    assert bad.status == "error" and "broadcast round 0 key 'x' of agent 4 has shape [2], expected [3]" in bad.message


def test_a_larger_formation_is_probed_eight_agents_at_a_time(tmp_path: Path):
    """On twelve agents the probe moves eight an instant, in turn, and still finds a global law."""
    from ppc_mj.maths.graph import ring

    raw = yaml.safe_load(_file(tmp_path, {"type": "mine.py:TurnsGlobal"}, duration=0.5).read_text())
    raw["spacecraft"]["count"] = 12
    raw["graph"] = {"neighbors": ring(12), "offsets": {}}
    scn = ppc_mj.scenario_from_dict(raw, tmp_path)
    result = ppc_mj.simulate(scn)
    assert result.status == "error" and "locality probe" in result.message
    assert result.metrics["locality"]["agents_moved_per_probe"] == 8
    honest = ppc_mj.simulate(ppc_mj.scenario_from_dict({**raw, "controller": {
        **raw["controller"], "type": f"{ROOT}/examples/pd_consensus.py:PDConsensus"}}, tmp_path))
    assert honest.status == "completed" and honest.metrics["locality"]["instants"] == 8


def test_the_per_agent_adapter_is_picklable():
    """What ``instantiate`` returns for a per-agent law goes through pickle (as to a worker process) and
    gives the same period afterwards."""
    import pickle

    from ppc_mj.loop.probe import probe_period
    from ppc_mj.maths.attitude import mrp_to_quat

    scn = ppc_mj.load_scenario(ROOT / "scenarios" / "scenario2_1khz.yaml",
                               [f"controller.type={ROOT}/examples/pd_agent.py:PDAgent", "duration=0.01"])
    ctrl = ppc_mj.controllers.build_controller(scn)
    again = pickle.loads(pickle.dumps(ctrl))
    state = mrp_to_quat(scn.x_init), scn.omega_init
    assert type(again) is type(ctrl) and again.agent_class is ctrl.agent_class
    assert np.array_equal(probe_period(again, scn, *state).u_B, probe_period(ctrl, scn, *state).u_B)
