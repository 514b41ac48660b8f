"""The wheels' demand before a run (loop/demand.py): the predicted first command is the run's first logged
u_B, and the warnings name the wheel limit it exceeds."""

from __future__ import annotations

import numpy as np
from test_hardware_loop import WHEELS, _scenario

from ppc_mj.api import simulate
from ppc_mj.loop.demand import wheel_demand
from ppc_mj.loop.runner import first_period


def test_torque_demand_prediction_is_the_first_command_and_warns_past_max_torque():
    """The predicted first command equals the first logged u_B of the run; with 0.2 N m wheels the
    prediction warns naming spacecraft.actuators.max_torque, with 100 N m wheels it does not."""
    scn = _scenario({"spacecraft.actuators": WHEELS, "duration": 0.02, "controller.backend": "reference"})
    run = simulate(scn)
    np.testing.assert_allclose(first_period(scn), run.series["u"][0], rtol=0.0, atol=1e-12)
    demand = wheel_demand(scn)
    assert demand is not None and any("spacecraft.actuators.max_torque" in w for w in demand.warnings())
    big = _scenario({"spacecraft.actuators": {**WHEELS, "max_torque": 100.0, "max_speed": 1e4}})
    assert wheel_demand(big).warnings() == [] and wheel_demand(_scenario({})) is None
