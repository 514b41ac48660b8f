"""``ppc-mj check-controller``: it passes the package's controllers and the example, fails (exit 1, on the
check's own line) controllers that break the contract, names the phase and the user's line of an
exception, and exits 2 for bad input. Also the probe it runs on: one period as the loop runs it."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import paper_raw

import ppc_mj
from ppc_mj.cli import main
from ppc_mj.controllers import build_controller
from ppc_mj.loop.probe import probe_period, reachable
from ppc_mj.maths.attitude import mrp_to_quat
from ppc_mj.scenario.build import initial_envelope
from ppc_mj.studies.contract import CHECKS, DEFAULT_SCENARIO

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = f"{ROOT / 'examples' / 'pd_consensus.py'}:PDConsensus"
AGENT_EXAMPLE = f"{ROOT / 'examples' / 'pd_agent.py'}:PDAgent"
# Controllers that each break one part of the contract (the constructor's raise is on line 6).
BAD_CODE = textwrap.dedent("""\
    import numpy as np
    from ppc_mj import Command, Controller

    class Raises(Controller):
        def __init__(self, setup):
            raise ValueError("no gains for me")

        def command(self, t, meas, inbox, leader):
            return Command(np.zeros_like(meas.x))

    class RaisesInBroadcast(Controller):
        def broadcast(self, round, t, meas, inbox, leader):
            return {"x": meas.x, "y": undefined_name}

        def command(self, t, meas, inbox, leader):
            return Command(np.zeros_like(meas.x))

    class Peeks(Controller):
        def command(self, t, meas, inbox, leader):
            return Command(-np.roll(meas.x, -2, axis=0))  # agent i reads agent (i + 2)'s own sensor

    class Noisy(Controller):
        def __init__(self, setup):
            super().__init__(setup)
            self.rng = np.random.default_rng()

        def command(self, t, meas, inbox, leader):
            return Command(-meas.x + 1e-3 * self.rng.normal(size=meas.x.shape))

    class Counts(Controller):
        def __init__(self, setup):
            super().__init__(setup)
            self.calls = 0

        def reset(self):
            pass  # forgets to restore self.calls

        def command(self, t, meas, inbox, leader):
            self.calls += 1
            return Command(-self.calls * meas.x)

    class BadShapes(Controller):
        def broadcast(self, round, t, meas, inbox, leader):
            return {"x": meas.x, "x_dot": meas.x_dot}

        def command(self, t, meas, inbox, leader):
            return Command(-meas.x, {"e": meas.x[:, :2]})

    class Declares(Controller):
        diagnostics = {"mine": 3}

        def command(self, t, meas, inbox, leader):
            return Command(-meas.x, {"e": meas.x, "mine": meas.x.ravel(), "other": meas.x})
""")


def check(capsys, *args: str | Path) -> tuple[int, dict[str, str], str]:
    """``ppc-mj check-controller ARGS`` in this process: (exit code, check name -> its line, stderr)."""
    code = main(["check-controller", *map(str, args)])
    out, err = capsys.readouterr()
    lines = {m.group(2): m.group(0) for m in re.finditer(r"^(PASS|FAIL|NOT RUN) (\w+): .*$", out, re.M)}
    return code, lines, err


@pytest.fixture
def bad(tmp_path: Path) -> Path:
    path = tmp_path / "bad.py"
    path.write_text(BAD_CODE)
    return path


@pytest.mark.parametrize("kind", [EXAMPLE, AGENT_EXAMPLE, "ppc", "chung2009", "smc"])
def test_check_controller_passes_the_examples_and_the_registered_types(capsys, kind: str):
    code, lines, _ = check(capsys, kind)
    assert code == 0 and list(lines) == list(CHECKS)
    assert all(line.startswith("PASS") for line in lines.values()), lines
    assert "at t = 0, 0.5, 1 s" in lines["locality"]  # several instants, not only the first
    assert ("local by construction" in lines["locality"]) == (kind == AGENT_EXAMPLE)


def test_a_controller_reading_a_non_neighbours_sensor_fails_locality(capsys, bad: Path):
    code, lines, _ = check(capsys, f"{bad}:Peeks")
    assert code == 1
    assert lines["locality"] == ("FAIL locality: at t = 0 s: agent 1's command changed when agent 3 moved, though "
                                 "agent 3 cannot reach agent 1 within 1 exchange round(s) (and 17 more such case(s))")
    assert all(lines[name].startswith("PASS") for name in CHECKS if name != "locality")


def test_an_unseeded_random_fails_determinism(capsys, bad: Path):
    code, lines, _ = check(capsys, f"{bad}:Noisy")
    assert code == 1 and lines["determinism"].startswith("FAIL determinism: at t = 0 s: two fresh instances given "
                                                         "the same inputs differ: u_B of agent(s) 1, 2, 3, 4, 5, 6")
    assert lines["locality"] == ("NOT RUN locality: two fresh instances disagree on the same state (see "
                                 "determinism)")  # not blamed on locality


def test_state_kept_past_reset_fails_reset(capsys, bad: Path):
    code, lines, _ = check(capsys, f"{bad}:Counts")
    assert code == 1 and lines["reset"] == ("FAIL reset: after one period and reset(), the same period's u_B "
                                            "differs for agent(s) 1, 2, 3, 4, 5, 6")
    assert lines["determinism"].startswith("PASS") and lines["locality"].startswith("PASS")


def test_declared_diagnostics_are_checked_and_undeclared_ones_refused_as_run_refuses_them(capsys, bad: Path,
                                                                                        tmp_path: Path):
    """The standard widths and a class's own ``diagnostics``; a key declared nowhere fails the check with the
    message ``run`` ends the run with."""
    code, lines, _ = check(capsys, f"{bad}:BadShapes")
    assert code == 1 and lines["shapes"] == "FAIL shapes: at t = 0 s: diagnostic 'e' has shape [6, 2], expected [6, 3]"
    code, lines, _ = check(capsys, f"{bad}:Declares")
    said = (f"controller.type '{bad}:Declares': Command.diagnostics has ['other'], which the controller does not "
            "declare")
    assert code == 1 and lines["shapes"].startswith(f"FAIL shapes: at t = 0 s: {said}")
    raw = paper_raw(2, {"duration": 0.01, "controller.type": f"{bad}:Declares", "controller.gains": {}})
    result = ppc_mj.simulate(ppc_mj.scenario_from_dict(raw))
    assert result.status == "error" and result.message.startswith(said)


@pytest.mark.parametrize(("cls", "phase", "line"), [
    ("Raises", "the constructor raised ValueError: no gains for me", 6),
    ("RaisesInBroadcast", "broadcast round 0 raised NameError: name 'undefined_name' is not defined", 13),
])
def test_an_exception_in_the_controller_is_its_checks_fail_line(capsys, bad: Path, cls: str, phase: str, line: int):
    """No traceback: the failure is printed once, naming the phase and the user's file and line; the checks it
    stopped are listed as not run."""
    code, lines, err = check(capsys, f"{bad}:{cls}")
    assert code == 1 and "Traceback" not in err
    assert lines["shapes"] == f"FAIL shapes: {phase} ({bad}:{line})"
    assert [lines[name] for name in CHECKS if name != "shapes"] == [
        f"NOT RUN {name}: stopped by the failure under shapes" for name in CHECKS if name != "shapes"]


def test_a_graph_where_everyone_hears_everyone_is_reported_not_passed(capsys, tmp_path: Path):
    raw = paper_raw(1, {"spacecraft.count": 3})
    raw["graph"] = {"neighbors": {1: [0, 2, 3], 2: [1, 3], 3: [1, 2]}, "offsets": {}}
    path = tmp_path / "complete.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    code, lines, _ = check(capsys, EXAMPLE, "--scenario", path)
    assert code == 1 and lines["locality"].startswith("NOT RUN locality: on this graph (3 agents) every agent "
                                                      "reaches every other within 1 exchange round(s)")
    assert all(lines[name].startswith("PASS") for name in CHECKS if name != "locality")


@pytest.mark.parametrize(("args", "message"), [
    (["nonesuch"], "'nonesuch' is not a registered controller"),
    (["ppc", "--scenario", "nowhere.yaml"], "cannot read the scenario file"),
])
def test_bad_input_exits_2(capsys, args: list[str], message: str):
    code, lines, err = check(capsys, *args)
    assert code == 2 and not lines and message in err


def test_the_default_task_is_scenario_2s_directed_ring():
    """DEFAULT_SCENARIO is scenarios/scenario2_1khz.yaml's task, and its ring leaves far agents for two rounds."""
    shipped = yaml.safe_load((ROOT / "scenarios" / "scenario2_1khz.yaml").read_text())
    for key in ("spacecraft", "leader", "graph", "seed"):
        assert DEFAULT_SCENARIO[key] == shipped[key], key
    graph = ppc_mj.scenario_from_dict(DEFAULT_SCENARIO).graph
    assert not reachable(graph, 2).all(axis=1).any()


def test_probe_gives_the_loops_first_command():
    """probe_period on the initial state is the loop's first period (the leader rows it hides are NaN)."""
    raw = paper_raw(2, {"duration": 0.002})
    scn = ppc_mj.scenario_from_dict(raw)
    period = probe_period(build_controller(scn, initial_envelope(scn)), scn, mrp_to_quat(scn.x_init),
                          scn.omega_init)
    result = ppc_mj.simulate(scn)
    assert np.array_equal(period.u_B, result.series["u"][0])


def test_module_and_entry_point_names_are_checked(capsys, example_entry_point: str):
    """'package.module:Class' and an entry-point name reach the same checks as a file."""
    for kind in ("pdpkg:PDConsensus", example_entry_point):
        code, lines, _ = check(capsys, kind)
        assert code == 0 and list(lines) == list(CHECKS), kind
