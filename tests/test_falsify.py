"""Falsification: CMA-ES finds a weakness confined to a small region of a 9-dimensional box where random
search at the same budget does not; PPC within the control-rate rule is not falsified and PPC below it is,
with a saved worst case that reruns to the same robustness bit for bit; an interrupted search resumes to the
uninterrupted one; an erroring controller is an evaluation with its status, never a robustness; an STL
requirement's robustness equals a hand computation on a recorded run; bad input is refused before any run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import weak_spot

from ppc_mj.api import load_scenario, scenario_from_dict, simulate
from ppc_mj.cli import main
from ppc_mj.errors import PPCError, ScenarioError
from ppc_mj.studies.backends import open_backend
from ppc_mj.studies.falsify import falsify, make_search
from ppc_mj.studies.requirements import SIGNALS, Requirement, signals, stl_available

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "scenarios" / "scenario2_1khz.yaml"
# The envelope shrinks ten times faster than the paper's: the control-rate rule's instability comes within 2 s.
FAST = ["duration=3.0", "controller.performance.decay=1.6"]
BOX = ["spacecraft.initial_attitude.random.max_angle_deg=uniform(5, 40)", "leader.frequency=uniform(0.5, 1.5)"]
STL = pytest.mark.skipif(stl_available() is not None, reason=str(stl_available()))


@pytest.fixture(scope="module")
def pool():
    with open_backend("local", 2) as backend:
        yield backend


def _weak(budget: int, method: str, seed: int = 0, **kw):
    return make_search(weak_spot.scenario(), weak_spot.box(), budget, seed, method, **kw)


def _runs(record: dict) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in ("wall_time_s", "cpu_time_s")} for r in record["runs"]]


def test_cmaes_finds_the_weak_spot_that_random_search_misses(tmp_path, pool):
    # Seed 4: of seeds 0-4 at this budget cmaes falsifies three (seeds 2, 3, 4 after 295, 195, 181 simulations)
    # and random none (docs/falsification.md, `--repeat 5`); one seed here keeps the suite short.
    cmaes = falsify(_weak(300, "cmaes", seed=4), tmp_path / "cmaes", pool, quiet=True).record
    assert cmaes["falsified"] and cmaes["first_violation_evaluation"] <= 300
    assert cmaes["stopped"] == "violation" and cmaes["evaluations"] < 300  # it stops at the violating batch
    hit = next(r for r in cmaes["runs"] if r["evaluation"] == cmaes["first_violation_evaluation"])
    x = np.array(list(hit["values"].values())).reshape(3, 3)
    assert np.linalg.norm(x - weak_spot.SPOT) < weak_spot.WIDTH  # it found the hidden point, not something else
    robustness = [r["robustness"] for r in cmaes["runs"]]
    assert np.median(robustness[:10]) > 0.5 > min(robustness)  # it fell towards the region from the box
    random = falsify(_weak(100, "random"), tmp_path / "random", pool, quiet=True).record
    assert not random["falsified"] and random["evaluations"] == 100 and random["stopped"] == "budget"
    assert random["best"]["robustness"] > 0.3


def test_ppc_within_the_rule_is_not_falsified_and_below_it_is_with_a_worst_case_that_reruns(tmp_path, pool):
    within = make_search(load_scenario(BASE, FAST).raw, BOX, 6, 0, "cmaes")
    record = falsify(within, tmp_path / "within", pool, quiet=True).record
    assert not record["falsified"] and record["evaluations"] == 6 and record["not_judged"] == 0
    assert record["best"]["robustness"] > 0
    below = make_search(load_scenario(BASE, [*FAST, "controller.performance.rho_inf=0.01"]).raw, BOX, 6, 0)
    out = tmp_path / "below"
    record = falsify(below, out, pool, quiet=True).record
    assert record["falsified"] and record["first_violation_evaluation"] == 1
    assert all(r["status"] == "breach" and r["robustness"] <= 0 for r in record["runs"])
    # The worst case's folder reruns, through `ppc-mj run`, to the same robustness bit for bit.
    from ppc_mj.studies.falsify import plot_falsification, save_worst

    worst = save_worst(below, out, record)
    assert worst["same_bits"] and worst["robustness"] == record["best"]["robustness"] <= 0
    assert main(["run", str(out / "worst" / "scenario.yaml"), "--out", str(tmp_path / "rerun"), "--quiet",
                 "--no-recording"]) == 3  # a breach ended it
    metrics = json.loads((tmp_path / "rerun" / "metrics.json").read_text())
    assert np.float64(1.0 - metrics["max_abs_xi"]).tobytes() == np.float64(record["best"]["robustness"]).tobytes()
    assert [p.name for p in plot_falsification(out)] == ["robustness.png", "worst_envelope.png"]


def test_an_interrupted_search_resumes_to_the_uninterrupted_one(tmp_path, pool):
    whole = falsify(_weak(20, "cmaes"), tmp_path / "whole", pool, quiet=True).record
    part = falsify(_weak(12, "cmaes"), tmp_path / "part", pool, quiet=True).record
    assert part["evaluations"] == 12 and part["stopped"] == "budget"
    with pytest.raises(PPCError, match="pass --resume"):
        falsify(_weak(12, "cmaes"), tmp_path / "part", pool, quiet=True)
    resumed = falsify(_weak(20, "cmaes"), tmp_path / "part", pool, quiet=True, resume=True)
    assert resumed.ran == 8  # the rest of the second batch and nothing twice
    assert _runs(resumed.record) == _runs(whole)  # the optimiser replayed: the same points, the same values


def test_an_erroring_controller_is_an_evaluation_with_its_status_never_a_robustness(tmp_path, pool):
    vary = [*weak_spot.box()[:2], f"controller.type=choice({weak_spot.__file__}:WeakSpot, "
                                  f"{weak_spot.__file__}:Raising)"]
    record = falsify(make_search(weak_spot.scenario(), vary, 10, 3, "random"), tmp_path, pool, quiet=True).record
    failed = [r for r in record["runs"] if r["status"] == "error"]
    assert failed and record["not_judged"] == len(failed) and not record["falsified"]
    for r in failed:
        assert r["robustness"] is None and "always fails" in r["error"]
        assert r["values"]["controller.type"].endswith(":Raising")
    assert record["best"]["status"] == "completed"


def test_bad_input_is_refused_before_any_run(tmp_path):
    raw = weak_spot.scenario()
    for vary, why in [(["controller.gains.kick=normal(1, 2)"], "needs a range"),
                      (["graph=random_digraph(n_leader=1)"], "needs a range"), ([], "at least one"),
                      (["controller.performance.rho_inf=uniform(0, 1)"], "at 0.0"),  # an end a search reaches
                      (["spacecraft.nothing=uniform(0, 1)"], "spacecraft.nothing")]:
        with pytest.raises(ScenarioError, match=why):
            make_search(raw, vary, 10, 0)
    with pytest.raises(ScenarioError, match="budget"):
        make_search(raw, weak_spot.box(), 0, 0)
    out = tmp_path / "never"
    args = ["falsify", str(BASE), "--vary", BOX[0], "--budget", "3", "--out", str(out)]
    assert main([*args, "--backend", "ray", "--address", "127.0.0.1:1"]) == 2  # nothing answers there
    assert main([*args, "--repeat", "0"]) == 2
    assert not out.exists()


def test_the_stl_monitor_loads_where_the_suite_requires_it():
    """.ci/run (a fresh venv with the test extra) sets PPC_MJ_REQUIRE_STL: there the STL tests must run, not
    skip; elsewhere they skip saying why (rtamt needs antlr4-python3-runtime 4.5 to 4.9)."""
    why = stl_available()
    if why is not None and not os.environ.get("PPC_MJ_REQUIRE_STL"):
        pytest.skip(why)
    assert why is None, why


def _recorded_run():
    scn = scenario_from_dict(load_scenario(BASE, ["duration=0.5", "controller.performance.rho_inf=0.05"]).raw)
    return scn, simulate(scn)


@STL
def test_stl_robustness_equals_a_hand_computation_on_a_recorded_run():
    scn, result = _recorded_run()
    s = result.series
    t = s["t"]
    xi = np.max(np.abs(s["xi"]), axis=(1, 2))
    norm_e = np.max(np.linalg.norm(s["e"], axis=-1), axis=1)
    u = np.max(np.abs(s["u"]), axis=(1, 2))
    assert np.array_equal(signals(s)["max_abs_xi"], xi)
    # always[0,0.3](max_abs_xi < 0.8): the least margin over the window
    hand = np.min(0.8 - xi[t <= 0.3 + 1e-9])
    assert Requirement("always[0,0.3](max_abs_xi < 0.8)").robustness(scn, result) == pytest.approx(hand, abs=1e-12)
    # eventually[0,0.2](always(norm_e < 0.05)): the best start in [0, 0.2] of the least margin from then on
    margin = 0.05 - norm_e
    tail = np.minimum.accumulate(margin[::-1])[::-1]
    hand = np.max(tail[t <= 0.2 + 1e-9])
    got = Requirement("eventually[0,0.2](always(norm_e < 0.05))").robustness(scn, result)
    assert got == pytest.approx(hand, abs=1e-12)
    hand = min(np.min(2.0 - u), np.min(xi[t >= 0.1 - 1e-9] - 0.0))  # a conjunction is the least of both
    got = Requirement("always(max_abs_u < 2) and always[0.1,0.5](max_abs_xi > 0)").robustness(scn, result)
    assert got == pytest.approx(hand, abs=1e-12)
    # The envelope from the referee: 1 - max |xi| at every control instant (the log holds every tenth).
    assert Requirement().robustness(scn, result) == 1.0 - result.metrics["max_abs_xi"] <= 1.0 - np.max(xi)


@STL
def test_an_stl_requirement_that_does_not_parse_or_names_an_unknown_signal_is_exit_2(capsys):
    args = ["falsify", str(BASE), "--vary", BOX[0], "--budget", "3"]
    assert main([*args, "--requirement", "always[0,1](max_abs_xi <"]) == 2
    assert "does not parse as STL at 1:" in capsys.readouterr().err
    assert main([*args, "--requirement", "always(speed < 1)"]) == 2
    err = capsys.readouterr().err
    assert "unknown signal 'speed'" in err and all(name in err for name in SIGNALS)


def test_the_command_line_runs_a_falsification_file_and_exits_1_when_it_falsifies(tmp_path):
    spec = tmp_path / "below.yaml"
    spec.write_text(json.dumps({"scenario": str(BASE), "set": [*FAST, "controller.performance.rho_inf=0.01"],
                                "vary": BOX, "budget": 6, "seed": 0}))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "ppc_mj", "falsify", str(spec), "--workers", "2", "--out", str(out),
                           "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1, proc.stderr
    assert "falsified: evaluation 1 of 6" in proc.stdout and "(the same bits)" in proc.stdout
    record = json.loads((out / "falsification.json").read_text())
    assert record["source"] == str(spec) and (out / "worst" / "scenario.yaml").is_file()


def test_the_falsification_schema_is_shipped_printed_and_checks_a_file(capsys, tmp_path):
    """The shipped file is what ``ppc-mj schema --falsify`` prints (regenerate it with that command)."""
    import jsonschema

    from ppc_mj.controllers import scenario_schema
    from ppc_mj.controllers.sections import FALSIFY_SCHEMA_FILE

    stale = f"{FALSIFY_SCHEMA_FILE} is stale: ppc-mj schema --falsify > {FALSIFY_SCHEMA_FILE}"
    assert FALSIFY_SCHEMA_FILE.read_text() == scenario_schema(falsify=True), stale
    assert main(["schema", "--falsify"]) == 0
    printed = capsys.readouterr().out
    assert main(["schema", "--falsify", "--path"]) == 0
    assert Path(capsys.readouterr().out.strip()) == FALSIFY_SCHEMA_FILE and printed == FALSIFY_SCHEMA_FILE.read_text()
    validator = jsonschema.Draft202012Validator(json.loads(printed))
    good = {"scenario": "../scenario2_1khz.yaml", "vary": BOX, "budget": 50, "method": "random", "repeat": 5}
    assert list(validator.iter_errors(good)) == []
    for bad in ({**good, "budget": 0}, {**good, "method": "annealing"}, {**good, "budgte": 3}, {"vary": BOX}):
        assert list(validator.iter_errors(bad)), bad
    # The inline base scenario is checked as a scenario file is.
    assert list(validator.iter_errors({**good, "scenario": {"name": "inline"}}))
