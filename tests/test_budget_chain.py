"""``validate``'s recording estimate for chains: the entity paths it counts are those the recording of a run
writes at every sample, and the size it predicts is the size of the file written, within the factor the
spacecraft estimate meets (written 1.30 x predicted on scenario1_1khz.yaml, 60 s at 100 Hz)."""

from __future__ import annotations

from pathlib import Path

import pytest

import ppc_mj
from ppc_mj.cli import EXIT_OK, main
from ppc_mj.controllers import controller_class
from ppc_mj.loop.log import scenario_layout, series_name
from ppc_mj.outputs import budget
from ppc_mj.outputs.recording import RECORDING_FILE, SHOWN, sampled_paths

rr_chunk = pytest.importorskip("rerun.chunk")

ARMS = Path(__file__).resolve().parents[1] / "scenarios" / "arms"
# Short runs logged at the control rate: the samples weigh, as in a long run, over the static scene.
SHORT = ["duration=0.3", "log_rate=5000"]
TOLERANCE = 1.3  # the spacecraft estimate's, measured


@pytest.mark.parametrize("name", ["arm2_scenario1", "arm3_scenario2"])
def test_a_chains_recording_is_the_size_validate_predicts(tmp_path: Path, name: str):
    path = ARMS / f"{name}.yaml"
    scn = ppc_mj.load_scenario(path, SHORT)
    predicted = budget.estimate(scn, scn.controller.backend).recording_bytes
    sets = [a for s in SHORT for a in ("--set", s)]
    assert main(["run", str(path), *sets, "--out", str(tmp_path), "--quiet"]) == EXIT_OK
    rrd = tmp_path / RECORDING_FILE
    written = rrd.stat().st_size
    assert 1 / TOLERANCE < written / predicted < TOLERANCE, (written, predicted)
    # What the estimate counts is what the file holds at every sample: the per-agent series and the arms' poses
    # (the file's other time-stamped entities are the events at the start and end and the truth's two points).
    temporal = {c.entity_path for c in rr_chunk.RrdReader(rrd).stream() if not c.is_static}
    per_run = {"/events"} | {p for p in temporal if p.startswith("/truth/")}
    series = {series_name(d): w for d, w in scenario_layout(scn, controller_class(scn.controller)).items()
              if series_name(d) not in SHOWN}
    counted = {"/" + p.replace("+", "\\+") for p in sampled_paths(scn, series)}
    assert counted == temporal - per_run
    # per agent: e, +-rho, tau and the reported xi per joint, theta_hat, and the base and one body per joint of
    # the arm and of its target
    assert len(counted) == scn.n * (5 * scn.p + len(scn.theta) + 2 * (scn.p + 1))
