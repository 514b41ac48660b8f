"""The controller interface: the contract (locality, shapes, determinism, reset) for every registered
controller and the example template, controllers from outside the package, and the errors a broken one
gives."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import paper_raw

import ppc_mj
from ppc_mj.controllers import build_controller, registered
from ppc_mj.errors import ControllerError, ScenarioError
from ppc_mj.scenario.build import initial_envelope
from ppc_mj.studies.contract import check_contract

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = f"{ROOT / 'examples' / 'pd_consensus.py'}:PDConsensus"
TYPES = [(name, backend) for name, backends in registered().items() for backend in backends] + [(EXAMPLE, None)]
# Variants other than the default: each one's locality is checked too.
VARIANTS = [("chung2009", {"leader_knowledge": "all", "leader_access": "all"}),
            ("ppc", {"coriolis": "christoffel"})]
CASES = [(k, b, {}) for k, b in TYPES] + [(k, None, o) for k, o in VARIANTS]


@pytest.mark.parametrize(("kind", "backend", "options"), CASES,
                         ids=[f"{k.rpartition(':')[2]}-{b}{''.join(f'-{v}' for v in o.values())}" for k, b, o in CASES])
def test_every_controller_keeps_the_contract(kind: str, backend: str | None, options: dict):
    """The checks ``ppc-mj check-controller`` runs pass for every registered controller, its variants and
    the example template: among them, moving an agent that cannot reach agent i within the controller's
    exchange rounds leaves u_B,i bit-identical; and moving an in-neighbour changes it (the check bites)."""
    raw = paper_raw(2)  # directed ring: agent i hears agent i-1 only
    raw["controller"] = {"type": kind, **({"backend": backend} if backend else {}), **options,
                         "performance": {"rho0": 3.0, "rho_inf": 0.2}}
    results = check_contract(ppc_mj.scenario_from_dict(raw))
    assert [r.line() for r in results if not r.passed] == []
    locality = next(r for r in results if r.name == "locality").details
    assert locality["pairs"] > 0
    assert locality["in_neighbour_felt"] == locality["agents_with_in_neighbours"] == 6


def _scenario_file(tmp_path: Path, controller: dict) -> Path:
    raw = paper_raw(1)
    raw.update(duration=0.2, timestep=0.001, control_rate=1000, log_rate=100)
    raw["controller"] = {**controller, "performance": {"rho_inf": 0.2}}
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def test_example_from_a_file_relative_to_the_scenario(tmp_path: Path):
    """controller.type 'file.py:Class' relative to the scenario file runs, and its torque is the PD law."""
    (tmp_path / "ctl").mkdir()
    (tmp_path / "ctl" / "pd.py").write_text((ROOT / "examples" / "pd_consensus.py").read_text())
    scn = ppc_mj.load_scenario(_scenario_file(tmp_path, {"type": "ctl/pd.py:PDConsensus", "gains": {"kp": 3.0}}))
    assert scn.controller.type == f"{(tmp_path / 'ctl' / 'pd.py').resolve()}:PDConsensus"  # absolute from here on
    result = ppc_mj.simulate(scn)
    assert result.status == "completed"
    s = result.series
    # tau = -kp e - kd e_dot; at t = 0 the rates are zero, so e_dot = 0 for agents that do not see the
    # (moving) leader, and e_dot = -x0_dot for those that do.
    a0 = scn.graph.a0[:, None]
    x0_dot = scn.leader.evaluate(0.0)[1]
    assert np.allclose(s["tau"][0], -3.0 * s["e"][0] - 4.0 * (-a0 * x0_dot), atol=1e-12)


def test_example_from_a_module(tmp_path: Path, monkeypatch):
    """'package.module:Class' imports the module from sys.path."""
    (tmp_path / "mypkg").mkdir()
    (tmp_path / "mypkg" / "__init__.py").write_text("")
    (tmp_path / "mypkg" / "pd.py").write_text((ROOT / "examples" / "pd_consensus.py").read_text())
    monkeypatch.syspath_prepend(str(tmp_path))
    scn = ppc_mj.load_scenario(_scenario_file(tmp_path, {"type": "mypkg.pd:PDConsensus"}))
    assert ppc_mj.simulate(scn).status == "completed"


def test_example_from_an_entry_point(tmp_path: Path, example_entry_point: str):
    """A name registered in the entry-point group ppc_mj.controllers by an installed distribution."""
    scn = ppc_mj.load_scenario(_scenario_file(tmp_path, {"type": example_entry_point}))
    assert ppc_mj.simulate(scn).status == "completed"


BROKEN = {
    "no-file": ("nowhere.py:X", "controller.type: no file 'nowhere.py'"),
    "no-class": ("{file}:Missing", "has no class 'Missing'"),
    "not-a-controller": ("{file}:NotOne", "is not a ppc_mj.AgentController or ppc_mj.Controller subclass"),
    "abstract": ("{file}:NoCommand", "does not implement ['command']"),
    "unknown-gain": ("{file}:Fine", "controller.gains.kq: not a"),
}
BROKEN_CODE = textwrap.dedent("""
    from ppc_mj import Command, Controller
    class NotOne:
        pass
    class NoCommand(Controller):
        pass
    class Fine(Controller):
        def command(self, t, meas, inbox, leader):
            return Command(meas.x * 0.0)
    class WrongShape(Controller):
        def command(self, t, meas, inbox, leader):
            return Command(meas.x[:, :2])
    class NaNTorque(Controller):
        def command(self, t, meas, inbox, leader):
            return Command(meas.x * float("nan"))
""")


@pytest.mark.parametrize(("kind", "expected"), BROKEN.values(), ids=BROKEN)
def test_broken_controller_is_refused_before_the_run(tmp_path: Path, kind: str, expected: str):
    (tmp_path / "broken.py").write_text(BROKEN_CODE)
    gains = {"gains": {"kq": 1.0}} if "gain" in expected else {}
    path = _scenario_file(tmp_path, {"type": kind.format(file="broken.py"), **gains})
    with pytest.raises((ControllerError, ScenarioError)) as info:
        ppc_mj.load_scenario(path)
    assert expected in str(info.value)


@pytest.mark.parametrize(("cls", "status", "expected"), [
    ("WrongShape", "error", "Command.u_B has shape [6, 2], expected [6, 3]"),
    ("NaNTorque", "diverged", "non-finite torque at t = 0.000000 s"),
])
def test_bad_command_ends_the_run_with_a_message(tmp_path: Path, cls: str, status: str, expected: str):
    (tmp_path / "broken.py").write_text(BROKEN_CODE)
    result = ppc_mj.simulate(ppc_mj.load_scenario(_scenario_file(tmp_path, {"type": f"broken.py:{cls}"})))
    assert result.status == status and expected in result.message


def test_a_controller_instance_from_a_notebook(tmp_path: Path):
    """simulate(scn, controller=instance) runs that instance (its state is what the log shows)."""
    scn = ppc_mj.load_scenario(_scenario_file(tmp_path, {"type": "ppc", "backend": "reference"}))
    ctrl = build_controller(scn, initial_envelope(scn))
    result = ppc_mj.simulate(scn, controller=ctrl)
    assert np.array_equal(result.series["theta_hat"][-1], ctrl.theta_hat) or result.series["t"][-1] < scn.duration
    assert sys.modules["ppc_mj"] is ppc_mj
