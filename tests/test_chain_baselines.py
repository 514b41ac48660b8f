"""The tuned baselines of the arm scenarios (scenarios/arms/baselines/): each file is the arm scenario with the
gains its header's `ppc-mj tune` command drew, keeps the envelope over a short horizon, and is what `compare`
runs; a search on a chain writes a file that finds its MJCF from anywhere. Full horizons: docs/comparison.md."""

from __future__ import annotations

import re
import shutil
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import yaml

import ppc_mj
from ppc_mj.controllers import controller_type
from ppc_mj.studies.compare import compare, draw_gains, tuned_scenario_text

ARMS = Path(__file__).resolve().parents[1] / "scenarios" / "arms"
TUNED = [(arm, controller) for arm in ("arm2_scenario1", "arm3_scenario2") for controller in ("chung2009", "smc")]
# where the search found that the defaults leave the envelope over the 8 s (max |xi| 1.23, 5.93 on the planar arms,
# 2.88 for smc on the spatial ones): their files must hold other gains; chung2009's defaults won on the spatial arms
DEFAULTS_LEAVE = {("arm2_scenario1", "chung2009"), ("arm2_scenario1", "smc"), ("arm3_scenario2", "smc")}
COMMAND = re.compile(r"`ppc-mj tune scenarios/arms/(?P<arm>\w+)\.yaml --controller (?P<controller>\w+) "
                     r"--samples (?P<samples>\d+) --seed (?P<seed>\d+)`")


def header(path: Path) -> tuple[dict, int]:
    """The tune command of a tuned file's header (arm, controller, samples, seed) and its best sample."""
    text = path.read_text()
    command, best = COMMAND.search(text), re.search(r"^# Best: sample (\d+),", text, re.M)
    assert command and best, f"{path.name}: no tune command or best sample in its header"
    return command.groupdict(), int(best.group(1))


@pytest.mark.parametrize(("arm", "controller"), TUNED)
def test_a_tuned_arm_baseline_is_its_scenario_with_the_gains_its_tune_command_drew(arm, controller):
    """The header's command names this file's scenario and controller; the file's gains are the draw of the best
    sample of that seeded search (draw_gains, what the command evaluates), other than the defaults where those
    leave the envelope; the task (agents, initial state, leader, graph, envelope, initial estimates) and the
    sampling are the scenario's."""
    path = ARMS / "baselines" / f"{arm}_{controller}.yaml"
    command, best = header(path)
    assert (command["arm"], command["controller"]) == (arm, controller)
    drawn = draw_gains(controller, int(command["samples"]), int(command["seed"]))
    tuned, task = ppc_mj.load_scenario(path), ppc_mj.load_scenario(ARMS / f"{arm}.yaml")
    assert tuned.controller.type == controller and dict(tuned.controller.gains) == drawn[best]
    defaults = {f.name: f.default for f in fields(controller_type(controller).Gains)}
    assert drawn[0] == {k: float(defaults[k]) for k in drawn[0]}  # sample 0 is the defaults
    assert (best != 0) == ((arm, controller) in DEFAULTS_LEAVE)
    assert tuned.controller.performance == task.controller.performance
    np.testing.assert_array_equal(tuned.controller.theta_hat0, task.controller.theta_hat0)
    np.testing.assert_array_equal(tuned.x_init, task.x_init)
    for key in ("agents", "leader", "graph", "seed", "timestep", "integrator", "control_rate", "duration"):
        assert tuned.raw[key] == task.raw[key], key


@pytest.mark.parametrize(("arm", "controller"), TUNED)
def test_a_tuned_arm_baseline_keeps_the_envelope_over_a_short_horizon(arm, controller):
    """0.6 s of each tuned file (3000 control periods at 5 kHz): the run completes and the referee finds every
    |e_ij| < rho_ij (max |xi| < 1), with finite joint torques. The defaults leave the envelope later (at 2.7 s
    for chung2009, 1.6 s for smc on the planar arms), past what a test can afford."""
    r = ppc_mj.simulate(ppc_mj.load_scenario(ARMS / "baselines" / f"{arm}_{controller}.yaml", ["duration=0.6"]),
                        quiet=True)
    assert r.status == "completed", r.message
    assert not r.metrics["envelope_violated"] and r.metrics["max_abs_xi"] < 1.0
    assert np.all(np.isfinite(r.series["u"]))


def test_compare_on_an_arm_scenario_takes_the_tuned_gains(tmp_path):
    """`compare` finds an arm scenario's tuned baselines in its folder's baselines/, as for spacecraft: the rows
    name the file and run its gains."""
    report = compare([ARMS / "arm2_scenario1.yaml"], ["chung2009", "smc"], tmp_path / "out", ["duration=0.002"])
    for row in report["rows"]:
        source = ARMS / "baselines" / f"arm2_scenario1_{row['controller']}.yaml"
        assert row["gains_from"] == str(source)
        assert row["gains"] == dict(ppc_mj.load_scenario(source).controller.gains)


def test_tune_on_a_chain_writes_a_model_path_that_works_elsewhere(tmp_path):
    """The file `tune` writes (tuned_scenario_text, for the --out file's folder) names a shipped arm as
    models/<file> and a user's own MJCF relative to the file's folder, not this checkout's resolved path: both
    run after their folders are moved."""
    own = tmp_path / "mine"
    (own / "tuned").mkdir(parents=True)
    shutil.copy(ARMS.parents[1] / "models" / "arm2.xml", own / "arm.xml")
    doc = yaml.safe_load((ARMS / "arm2_scenario1.yaml").read_text())
    best = {k: float(v) for k, v in draw_gains("smc", 2, 0)[1].items()}
    cases = (("shipped", doc["agents"]["model"], "models/arm2.xml"), ("own", "arm.xml", "../arm.xml"))
    for name, model, written in cases:
        (own / f"{name}.yaml").write_text(yaml.safe_dump({**doc, "agents": {**doc["agents"], "model": model}}))
        raw = ppc_mj.load_scenario(own / f"{name}.yaml", ["controller.type=smc", "duration=0.002"]).raw
        text = tuned_scenario_text(raw, "smc", best, "header", own / "tuned")
        (own / "tuned" / f"{name}.yaml").write_text(text)
        assert yaml.safe_load(text)["agents"]["model"] == written
    moved = tmp_path / "moved"
    own.rename(moved)
    for name in ("shipped", "own"):
        scn = ppc_mj.load_scenario(moved / "tuned" / f"{name}.yaml")
        assert scn.controller.type == "smc" and dict(scn.controller.gains) == best
        r = ppc_mj.simulate(scn, quiet=True)
        assert r.status == "completed", r.message
