"""``ppc-mj compare`` and ``ppc-mj tune``: the same task for every controller, table figures recomputed
independently from the saved series, gains taken from a baseline file or from prefixed --set, and a seeded
search whose written scenario reproduces its best row."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import paper_raw

from ppc_mj.api import load_scenario, simulate
from ppc_mj.cli import main
from ppc_mj.controllers import controller_type
from ppc_mj.controllers.chung2009 import Chung2009Gains
from ppc_mj.scenario.build import initial_envelope
from ppc_mj.studies.compare import objective


def _write(path: Path, raw: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """compare on 1.5 s of scenario 1 (rho_inf 0.2, logged at the control rate), with a chung2009 file in
    baselines/ that also changes the baseline's sampling to Euler, and smc's phi set on the command line."""
    root = tmp_path_factory.mktemp("compare")
    raw = paper_raw(1, {"duration": 1.5, "log_rate": 1000.0, "controller.performance.rho_inf": 0.2})
    path = _write(root / "s1.yaml", raw)
    tuned = paper_raw(1, {"integrator": "Euler", "controller.performance.rho_inf": 0.9, "controller.type": "chung2009",
                          "controller.gains": {"lam": 0.9, "k1": 4.0, "k2": 0.5, "Gamma": 0.02},
                          "controller.leader_knowledge": "all", "controller.leader_access": "all"})
    _write(root / "baselines" / "s1_chung2009.yaml", tuned)
    out = root / "out"
    code = main(["compare", str(path), "--controllers", "ppc,chung2009,smc", "--out", str(out), "--quiet",
                 "--transient", "0.5", "--set", "smc:controller.gains.phi=0"])
    return code, out, json.loads((out / "comparison.json").read_text())


def test_compare_runs_every_controller_on_the_same_task(compared):
    """Three rows; every run starts from the same attitudes with the same envelope rho(0) and rho_inf (the
    baseline file's own rho_inf is not used), the baseline's gains, options and integrator come from its
    file, and the prefixed --set reaches smc only."""
    code, out, report = compared
    assert code == 0
    rows = {r["controller"]: r for r in report["rows"]}
    assert list(rows) == ["ppc", "chung2009", "smc"]
    series = {c: np.load(out / "paper1" / c / "timeseries.npz") for c in rows}
    saved = {c: load_scenario(out / "paper1" / c / "scenario.yaml") for c in rows}
    for c in ("chung2009", "smc"):
        np.testing.assert_array_equal(series[c]["q"][0], series["ppc"]["q"][0])
        # same envelope: the spec exactly; rho(t) to rounding (PPC's compiled law vs the loop's yardstick)
        np.testing.assert_array_equal(initial_envelope(saved[c]).rho0, initial_envelope(saved["ppc"]).rho0)
        np.testing.assert_allclose(series[c]["rho"], series["ppc"]["rho"], rtol=1e-15, atol=0)
        np.testing.assert_array_equal(saved[c].x_init, saved["ppc"].x_init)
        np.testing.assert_array_equal(saved[c].controller.theta_hat0, saved["ppc"].controller.theta_hat0)
    assert all(r["rho_inf"] == 0.2 for r in rows.values())
    assert rows["chung2009"]["gains"] == {"lam": 0.9, "k1": 4.0, "k2": 0.5, "Gamma": 0.02}
    assert rows["chung2009"]["options"] == {"leader_knowledge": "all"}
    assert rows["chung2009"]["integrator"] == "Euler" and rows["ppc"]["integrator"] == "RK4"
    assert rows["chung2009"]["gains_from"].endswith("baselines/s1_chung2009.yaml")
    assert rows["smc"]["gains"] == {"phi": 0} and rows["smc"]["gains_from"] == "defaults"
    assert rows["ppc"]["gains"]["kp"] == 1.0


def test_compare_figures_match_the_saved_series(compared):
    """Each row's effort, peak torque, chattering, settling time and RMS error, recomputed from the run's
    series logged at the control rate: integral sum_i |u_i|^2 dt (rectangle rule, relative 1e-9), max |u_i|,
    sum_k sum_i |u_i,k - u_i,k-1|, the last exit from |e| <= rho_inf and the RMS of e over t >= 0.5 s."""
    _, out, report = compared
    for row in report["rows"]:
        s = np.load(out / "paper1" / row["controller"] / "timeseries.npz")
        u, e, t = s["u"], s["e"], s["t"]
        norm = np.linalg.norm(u, axis=-1)
        assert len(t) == 1500
        assert row["effort_sampled_at"] == "control rate"
        assert row["control_effort"] == pytest.approx(np.sum(norm**2) * 1e-3, rel=1e-9)
        assert row["max_norm_u_B"] == pytest.approx(norm.max(), rel=1e-12)
        assert row["torque_total_variation"] == pytest.approx(np.linalg.norm(np.diff(u, axis=0), axis=-1).sum(),
                                                              rel=1e-9)
        assert row["rms_error_after_transient"] == pytest.approx(np.sqrt(np.mean(e[t >= 0.5] ** 2)), rel=1e-12)
        worst = np.abs(e).max(axis=(1, 2))
        assert row["max_abs_xi"] >= np.abs(s["xi"]).max()
        assert row["envelope_respected"] == bool(row["max_abs_xi"] < 1.0)
        if row["settling_time"] is None:
            assert worst[-1] > 0.2
        else:
            k = int(np.flatnonzero(t == row["settling_time"])[0])
            assert np.all(worst[k:] <= 0.2) and (k == 0 or worst[k - 1] > 0.2)
    rows = {r["controller"]: r for r in report["rows"]}
    # The sign law (phi = 0) chatters: its torque varies far more than the smooth adaptive law's.
    assert rows["smc"]["torque_total_variation"] > 3.0 * rows["chung2009"]["torque_total_variation"]


def test_compare_prints_the_table(tmp_path, capsys):
    """The printed table has one line per run under the documented headers."""
    path = _write(tmp_path / "s2.yaml", paper_raw(2, {"duration": 0.2, "controller.performance.rho_inf": 0.2}))
    assert main(["compare", str(path), "--controllers", "smc,chung2009", "--out", str(tmp_path / "o"),
                 "--quiet"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:5] == ["scenario", "controller", "status", "inside", "1st"]
    assert [ln.split()[1] for ln in lines[2:4]] == ["smc", "chung2009"]
    assert all(ln.split()[2:4] == ["completed", "yes"] for ln in lines[2:4])


@pytest.mark.parametrize(("argv", "message"), [
    (["--controllers", "ppc,lqr"], "--controllers: controller.type: 'lqr' is not a registered controller"),
    (["--set", "lqr:controller.gains.k=1"], "--set lqr:controller.gains.k=1: 'lqr' is not a controller"),
])
def test_compare_bad_input_names_the_option(tmp_path, capsys, argv, message):
    """A controller that does not exist is bad input (exit 2) named by its option."""
    path = _write(tmp_path / "s.yaml", paper_raw(1, {"duration": 0.1}))
    assert main(["compare", str(path), "--out", str(tmp_path / "o"), "--quiet", *argv]) == 2
    assert message in capsys.readouterr().err


def test_tune_writes_the_best_sample_and_it_reproduces(tmp_path, capsys):
    """A 4-sample search on 0.5 s: sample 0 is the defaults, the others lie in the log-uniform ranges; the
    rank-1 row of the table minimises the objective; the written file carries its gains and, run again,
    reproduces its effort and max |e|/rho exactly (same initial conditions)."""
    path = _write(tmp_path / "s1.yaml", paper_raw(1, {"duration": 0.5, "controller.performance.rho_inf": 0.2}))
    out, table = tmp_path / "tuned.yaml", tmp_path / "search.csv"
    assert main(["tune", str(path), "--controller", "chung2009", "--samples", "4", "--seed", "3", "--workers", "1",
                 "--out", str(out), "--table", str(table), "--quiet"]) == 0
    with table.open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["sample"]) for r in rows] == [0, 1, 2, 3]
    defaults, ranges = Chung2009Gains(), controller_type("chung2009").search_ranges
    assert {k: float(rows[0][k]) for k in ranges} == {k: getattr(defaults, k) for k in ranges}
    for r in rows[1:]:
        for k, (lo, hi) in ranges.items():
            assert lo * 0.995 <= float(r[k]) <= hi * 1.005
    typed = [{"status": r["status"], "max_abs_xi": float(r["max_abs_xi"]), "end_time": float(r["end_time"]),
              "control_effort": float(r["control_effort"])} for r in rows]
    best = min(range(4), key=lambda k: objective(typed[k]))
    assert int(rows[best]["rank"]) == 1
    scn = load_scenario(out)
    assert scn.controller.type == "chung2009" and scn.name == "paper1_chung2009"
    assert dict(scn.controller.gains) == {k: float(rows[best][k]) for k in ranges}
    again = simulate(scn).metrics
    assert again["control_effort"] == pytest.approx(typed[best]["control_effort"], rel=1e-12)
    assert again["max_abs_xi"] == pytest.approx(typed[best]["max_abs_xi"], rel=1e-12)
    assert out.read_text().startswith("# chung2009 gains tuned on")
    assert main(["tune", str(path), "--controller", "chung2009", "--samples", "1", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err


def test_a_tune_sample_that_errors_keeps_its_row_counts_as_not_kept_and_the_search_exits_3(tmp_path, capsys):
    """Every sample drawn is a row: the controller's error is recorded with its reason and ranked last, the
    pass rate is kept / drawn, the best kept sample is written, and the exit code says some did not complete."""
    import weak_spot

    path = _write(tmp_path / "weak.yaml", weak_spot.scenario(0.05))
    out, table = tmp_path / "tuned.yaml", tmp_path / "search.csv"
    code = main(["tune", str(path), "--controller", f"{weak_spot.__file__}:Fussy", "--samples", "4", "--seed", "0",
                 "--workers", "2", "--out", str(out), "--table", str(table), "--quiet"])
    captured = capsys.readouterr()
    assert code == 3, captured.err
    with table.open() as fh:
        rows = {int(r["sample"]): r for r in csv.DictReader(fh)}
    assert sorted(rows) == [0, 1, 2, 3]
    failed = [k for k, r in rows.items() if r["status"] == "error"]
    assert failed == [k for k, r in rows.items() if float(r["kick"]) > 100.0] == [0, 1]  # the defaults' 1400 too
    for k in failed:
        assert "too large to command" in rows[k]["error"] and "weak_spot.py:" in rows[k]["error"]
        assert int(rows[k]["rank"]) > 2  # behind both that ran
    assert "2/4 samples kept the envelope (50.0 %)" in captured.out
    assert "2 sample(s) did not complete (sample 0: error; sample 1: error)" in captured.err
    assert load_scenario(out).controller.gains["kick"] <= 100.0
