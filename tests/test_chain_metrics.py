"""A chain's runs name their torque figures for what they are, the joint torques tau (``max_abs_tau``,
``max_norm_tau``), in metrics.json and in every reader: the run's summary, compare's table, a sweep's
outcomes and results table, and the STL requirement's signals; a spacecraft's keep ``max_abs_u_B``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import ppc_mj
from ppc_mj.cli import summary_lines
from ppc_mj.errors import ScenarioError
from ppc_mj.studies.compare import comparison_row, format_table
from ppc_mj.studies.requirements import Requirement, stl_available
from ppc_mj.studies.sweep import outcomes

ARM2 = Path(__file__).resolve().parents[1] / "scenarios" / "arms" / "arm2_scenario1.yaml"


@pytest.fixture(scope="module")
def chain_run():
    """20 control periods of the planar arms, logged at every one (so the log holds every command)."""
    scn = ppc_mj.load_scenario(ARM2, ["duration=0.004", "log_rate=5000"])
    return scn, ppc_mj.simulate(scn)


def test_a_chains_metrics_name_the_joint_torque(chain_run):
    _, result = chain_run
    m, u = result.metrics, np.asarray(result.series["u"])
    assert result.status == "completed" and u.shape == (20, 6, 2)
    assert "max_abs_u_B" not in m and "max_norm_u_B" not in m
    assert m["max_abs_tau"] == np.max(np.abs(u)) > 0  # the commanded joint torques, every control instant
    assert m["max_norm_tau"] == pytest.approx(np.max(np.linalg.norm(u, axis=-1)), rel=1e-12)
    assert any(f"max |tau| {m['max_abs_tau']:.3g}" in line for line in summary_lines(m))


def test_compare_and_sweep_read_the_chains_name(chain_run):
    scn, result = chain_run
    row = comparison_row(scn, result)
    assert row["max_norm_tau"] == result.metrics["max_norm_tau"] and "max_norm_u_B" not in row
    assert f"{row['max_norm_tau']:.3g}" in format_table([row]).splitlines()[-1]
    sweep_row = outcomes(scn, result)
    assert sweep_row["max_abs_tau"] == result.metrics["max_abs_tau"] and "max_abs_u_B" not in sweep_row


@pytest.mark.skipif(stl_available() is not None, reason="no STL monitor here")
def test_the_stl_requirement_speaks_of_tau_on_chains(chain_run):
    scn, result = chain_run
    top = result.metrics["max_abs_tau"]
    # robustness of always(max_abs_tau < b) at t = 0 is b - max |tau| over the logged rows
    assert Requirement(f"always(max_abs_tau < {2 * top})").robustness(scn, result) == pytest.approx(top)


def test_a_spacecraft_signal_on_a_chains_run_is_refused_naming_tau(chain_run):
    scn, result = chain_run
    with pytest.raises(ScenarioError, match=r"max_abs_u is not a signal of runs of 6 chains.*max_abs_tau"):
        Requirement("always(max_abs_u < 1)").robustness(scn, result)
