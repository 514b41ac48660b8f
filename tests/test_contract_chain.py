"""``ppc-mj check-controller`` on chain scenarios: the package's Lagrangian laws pass on both shipped arm
scenarios; a law that reads other agents' joint angles fails locality (also one that does so only after t = 0);
a command of the wrong field or width fails shapes saying what to return; and the probed states are the
scenario's, moved by the documented spread in the chain's own units."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

import ppc_mj
from ppc_mj.cli import main
from ppc_mj.scenario.build import initial_envelope
from ppc_mj.studies.contract import LATE_SPREAD, check_contract, contract_scenario, perturbed, probe_points

ROOT = Path(__file__).resolve().parents[1]
ARM2 = ROOT / "scenarios" / "arms" / "arm2_scenario1.yaml"
ARM3 = ROOT / "scenarios" / "arms" / "arm3_scenario2.yaml"
BAD_CODE = textwrap.dedent("""\
    import numpy as np
    from ppc_mj import Command, Controller

    class GlobalMean(Controller):
        def command(self, t, meas, inbox, leader):
            return Command(tau=-(meas.x - meas.x.mean(axis=0)))  # every agent's joint angles

    class GlobalLater(Controller):
        def command(self, t, meas, inbox, leader):
            spread = meas.x.mean(axis=0) if t > 0 else 0.0  # local at t = 0 only
            return Command(tau=-(meas.x - spread))

    class BodyTorque(Controller):
        def command(self, t, meas, inbox, leader):
            return Command(np.zeros((len(meas.x), 3)))  # a spacecraft's u_B

    class WrongWidth(Controller):
        def command(self, t, meas, inbox, leader):
            return Command(tau=np.zeros((len(meas.x), 3)))
""")


@pytest.fixture(scope="module")
def bad(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("chain_contract") / "bad_chain.py"
    path.write_text(BAD_CODE)
    return path


def contract(type_name: str, scenario: Path = ARM2) -> dict[str, ppc_mj.studies.contract.Check]:
    scn = contract_scenario(type_name, ppc_mj.load_scenario(scenario).raw, scenario.parent)
    return {c.name: c for c in check_contract(scn)}


@pytest.mark.parametrize("scenario", [ARM2, ARM3], ids=["arm2", "arm3"])
@pytest.mark.parametrize("type_name", ["ppc", "chung2009", "smc"])
def test_the_packages_laws_pass_on_both_arm_scenarios(type_name: str, scenario: Path):
    checks = contract(type_name, scenario)
    assert [c.status for c in checks.values()] == ["PASS"] * 5, [c.line() for c in checks.values()]
    p = ppc_mj.load_scenario(scenario).p
    assert checks["shapes"].message.startswith(f"Command with tau (6, {p})")
    assert checks["locality"].details["pairs"] > 0 and checks["locality"].details["leaks"] == 0


@pytest.mark.parametrize("cls", ["GlobalMean", "GlobalLater"])
def test_a_law_reading_every_agents_joint_angles_fails_locality(bad: Path, cls: str):
    checks = contract(f"{bad}:{cls}")
    assert checks["shapes"].passed and checks["determinism"].passed
    assert checks["locality"].status == "FAIL" and checks["locality"].details["leaks"] > 0
    assert "cannot reach agent" in checks["locality"].message
    if cls == "GlobalLater":  # local in the period at t = 0, caught in the next one
        assert checks["locality"].message.startswith("at t = 0 s: agent ") and " 1 period(s) after" in \
            checks["locality"].message


def test_a_body_torque_or_a_wrong_width_fails_shapes_saying_what_to_return(bad: Path, capsys):
    shapes = contract(f"{bad}:BodyTorque")["shapes"]
    assert shapes.status == "FAIL" and "without tau" in shapes.message and "Command(tau=" in shapes.message
    assert main(["check-controller", f"{bad}:WrongWidth", "--scenario", str(ARM2)]) == 1
    out = capsys.readouterr().out
    assert ("FAIL shapes: controller.type '" in out and "Command.tau has shape [6, 3], expected [6, 2] (one torque "
            "per joint, P = 2 per agent: joint shoulder, joint elbow)" in out)
    assert "NOT RUN finite" in out


def test_the_probed_states_are_the_scenarios_moved_by_the_documented_spread():
    """At t = 0: the initial joint angles and rates plus a seeded normal perturbation of std LATE_SPREAD min
    rho(0) (rad, rad/s), pooled over seeds; the measurement is that state; later: the formation's place
    x0(t) - c_i with the same rule at rho(t)."""
    scn = contract_scenario("ppc", ppc_mj.load_scenario(ARM2).raw, ARM2.parent)
    env = initial_envelope(scn)
    spread = LATE_SPREAD * float(np.min(env.rho(0.0)))
    assert spread == pytest.approx(0.05)  # rho(0) >= 1 rad on this scenario
    dx, dv = [], []
    for seed in range(400):
        state = perturbed(scn, seed)
        dx.append(state.x_init - scn.x_init)
        dv.append(state.x_dot_init - scn.x_dot_init)
    for d in (np.array(dx), np.array(dv)):
        assert abs(np.std(d) / spread - 1.0) < 0.05 and abs(np.mean(d)) < 5 * spread / np.sqrt(d.size)
    state = perturbed(scn, 0)
    points = probe_points(state, 0)
    assert [p.t for p in points] == [0.0, 4.0, 8.0]
    np.testing.assert_array_equal(points[0].meas.x, state.x_init)
    np.testing.assert_array_equal(points[0].meas.x_dot, state.x_dot_init)
    assert points[0].meas.omega_B.shape == (6, 0)  # a chain has no gyro
    c = state.graph.formation_offsets()
    for p in points[1:]:
        x0, x0_dot, _ = state.leader.evaluate(p.t)
        late = LATE_SPREAD * float(np.min(initial_envelope(state).rho(p.t)))
        assert p.spread == late
        assert 0.2 * late < np.std(p.meas.x - (x0 - c)) < 3 * late
        assert 0.2 * late < np.std(p.meas.x_dot - x0_dot) < 3 * late
