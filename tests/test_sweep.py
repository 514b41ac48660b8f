"""Monte Carlo sweeps: seeded sample lists, random graphs that satisfy Assumption A, identical results
on the process pool and on a real local Ray, failed runs reported without stopping the sweep, and
resumption after a real interruption."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from ppc_mj.api import load_scenario, scenario_from_dict, simulate
from ppc_mj.errors import GraphError, PPCError, ScenarioError
from ppc_mj.maths.graph import Graph, random_balanced_digraph
from ppc_mj.provenance import provenance
from ppc_mj.studies.sampling import Distribution, Variation
from ppc_mj.studies.sweep import (
    failure_rate_bound,
    load_sweep,
    make_sweep,
    plot_sweep,
    read_results,
    run_sweep,
    write_results,
)

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "scenarios" / "scenario2_1khz.yaml"
SHORT = ["duration=0.5", "controller.backend=reference", "controller.performance.rho_inf=0.15"]
VARY = ["seed", "spacecraft.initial_attitude.random.max_angle_deg=uniform(5, 60)",
        "graph=random_digraph(n_leader=int(1, 3), extra_cycles=choice(0, 1))"]
# A paired sweep whose variants are, by construction, a valid run, an invalid scenario and a run
# whose envelope shrinks far faster than a 1 kHz loop can follow (dt * lambda >> 2).
VARIANTS = {"ok": [], "invalid": ["controller.gains.kp=-1.0"],
            "breach": ["controller.performance.rho_inf=0.001", "controller.performance.decay=20.0"]}


def _sweep(samples: int = 2, variants: dict | None = None, seed: int = 11):
    """The sweep of VARY; a variant named 'invalid' is added after make_sweep (which refuses it up front), as a
    sample that fails only when it runs."""
    valid = {k: v for k, v in (variants or {}).items() if k != "invalid"} or None
    sweep = make_sweep(load_scenario(BASE, SHORT).raw, samples, seed, VARY, valid)
    if variants and "invalid" in variants:
        sweep = dataclasses.replace(sweep, variants={k: tuple(v) for k, v in variants.items()})
    return sweep


def _rows(out: Path) -> list[dict]:
    table = read_results(out)
    return [dict(zip(table, values, strict=True)) for values in zip(*table.values(), strict=True)]


def _strongly_connected(A: np.ndarray) -> bool:
    """(I + A)^(n-1) has no zero entry iff every agent reaches every other (independent of Graph)."""
    n = len(A)
    return bool(np.all(np.linalg.matrix_power(np.eye(n) + A, max(n - 1, 1)) > 0))


@pytest.mark.parametrize(("n", "n_leader", "extra"), [(6, 1, 0), (6, 3, 1), (6, 2, 3), (9, 4, 2), (2, 1, 0), (1, 1, 0)])
def test_random_digraph_is_balanced_strongly_connected_with_the_leader_count(n, n_leader, extra):
    for seed in range(20):
        nb = random_balanced_digraph(n, n_leader, np.random.default_rng(seed), extra)
        assert nb == random_balanced_digraph(n, n_leader, np.random.default_rng(seed), extra)
        A = np.zeros((n, n))
        for i, js in nb.items():
            for j in js:
                if j:
                    A[i - 1, j - 1] = 1.0
        cycles = 1 + extra if n > 1 else 0
        assert np.all(A.sum(axis=1) == cycles) and np.all(A.sum(axis=0) == cycles)  # balanced, no lost edge
        assert np.all(np.diag(A) == 0) and _strongly_connected(A)
        assert sum(0 in js for js in nb.values()) == n_leader
        Graph.from_neighbors(nb, n)  # Assumption A as the scenario loader checks it


def test_random_digraph_rejects_impossible_requests():
    with pytest.raises(GraphError, match="n_leader"):
        random_balanced_digraph(6, 7, np.random.default_rng(0))
    with pytest.raises(GraphError, match="extra_cycles"):
        random_balanced_digraph(6, 1, np.random.default_rng(0), extra_cycles=5)


def test_distributions_draw_from_their_laws():
    rng = np.random.default_rng(0)

    def draws(text, k=4000):
        d = Distribution.parse(text, "--vary x")
        return np.array([d.draw(rng) for _ in range(k)])

    u = draws("uniform(-1, 3)")
    assert u.min() >= -1 and u.max() <= 3 and abs(u.mean() - 1.0) < 0.1
    lu = np.log10(draws("loguniform(0.01, 100)"))
    assert lu.min() >= -2 and lu.max() <= 2 and abs(lu.mean()) < 0.1
    nm = draws("normal(2, 0.5)")
    assert abs(nm.mean() - 2) < 0.03 and abs(nm.std() - 0.5) < 0.03
    assert set(draws("int(1, 3)", 300).tolist()) == {1, 2, 3}
    d = Distribution.parse("choice(RK4, Euler, [1, 2])", "--vary x")
    assert {json.dumps(d.draw(rng)) for _ in range(200)} == {'"RK4"', '"Euler"', "[1, 2]"}
    for bad, why in [("gauss(0, 1)", "not a distribution"), ("uniform(2, 1)", "a <= b"),
                     ("loguniform(0, 1)", "0 < a"), ("int(1.5, 3)", "whole numbers"), ("normal(0, -1)", "std")]:
        with pytest.raises(ScenarioError, match=why):
            Distribution.parse(bad, "--vary x")
    with pytest.raises(ScenarioError, match="random_digraph"):
        Variation.parse("graph=ring(3)")


def test_samples_depend_only_on_the_sweep_seed_and_the_sample_index():
    a, b = _sweep(5).runs(), _sweep(5).runs()
    assert [r.raw for r in a] == [r.raw for r in b]
    assert [r.raw for r in _sweep(3).runs()] == [r.raw for r in a[:3]]  # more samples extend, never reshuffle
    assert len({r.raw["seed"] for r in a}) == 5
    assert [r.raw for r in _sweep(5, seed=12).runs()] != [r.raw for r in a]
    # a further variation does not change what the others draw
    more = make_sweep(load_scenario(BASE, SHORT).raw, 5, 11, [*VARY, "controller.gains.kv=uniform(2, 6)"]).runs()
    for r, m in zip(a, more, strict=True):
        assert {k: m.params[k] for k in r.params} == r.params
        assert r.raw["controller"]["gains"]["kv"] == 4.0 and 2 <= m.raw["controller"]["gains"]["kv"] <= 6
    for r in a:  # every sample is a full, valid scenario
        scn = scenario_from_dict(r.raw)
        assert scn.controller.performance.rho_inf == 0.15 and scn.n == 6
        assert 1 <= scn.graph.a0.sum() <= 3


@pytest.mark.parametrize("written_as", ["offsets", "formation"])
def test_random_graphs_keep_the_base_formation(written_as):
    """A random graph keeps the base's c_i, whether the base gives per-edge c_ij or per-agent c_i."""
    raw = load_scenario(BASE, SHORT).raw
    c = np.array([[0.1, 0, 0], [0, 0.2, 0], [0, 0, 0.3], [-0.1, 0, 0], [0, -0.2, 0], [0.05, 0.05, 0.05]])
    nb = raw["graph"]["neighbors"]
    if written_as == "offsets":
        raw["graph"]["offsets"] = {f"{i},{j}": (c[i - 1] - (c[j - 1] if j else 0)).tolist() for i, js in nb.items()
                                   for j in js}
    else:
        raw["graph"].pop("offsets", None)
        raw["graph"]["formation"] = {i + 1: ci.tolist() for i, ci in enumerate(c)}
    for run in make_sweep(raw, 4, 3, ["graph=random_digraph(n_leader=2, extra_cycles=1)"]).runs():
        graph = scenario_from_dict(run.raw).graph
        assert graph.src.size == 12
        np.testing.assert_allclose(graph.formation_offsets(), c, atol=1e-12)


def test_shipped_sweeps_are_valid():
    cert = load_sweep(ROOT / "scenarios" / "sweeps" / "certify_scenario2.yaml")
    pe = load_sweep(ROOT / "scenarios" / "sweeps" / "pe_gamma.yaml")
    assert cert.samples >= 200 and cert.base["leader"]["frequency"] == 1.0
    assert set(pe.variants) == {"gamma0", "gamma1"}
    for sweep in (cert, pe):
        for run in sweep.runs():
            scenario_from_dict(run.raw)
    gamma = {r.variant: r.raw["controller"]["gains"]["gamma"] for r in pe.runs()[:2]}
    assert gamma == {"gamma0": 0.0, "gamma1": 1.0}


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory) -> tuple:
    """The VARIANTS sweep (two samples of each) on the process pool: (sweep, its folder, its report). Read
    only, and copied by a test that changes it."""
    sweep, out = _sweep(2, VARIANTS), tmp_path_factory.mktemp("sweep") / "local"
    return sweep, out, run_sweep(sweep, out, "local", workers=2, quiet=True)


def test_local_and_ray_give_identical_results_and_failed_runs_are_reported(tmp_path, local_sweep):
    sweep, folder, local = local_sweep
    shutil.copytree(folder, tmp_path / "local")
    rows = _rows(tmp_path / "local")
    assert local.ran == len(rows) == 6
    by_variant = {v: [r for r in rows if r["variant"] == v] for v in VARIANTS}
    for r in by_variant["ok"]:
        assert r["status"] == "completed" and r["envelope_respected"] and r["max_abs_xi"] < 1.0
        assert r["error"] is None and r["max_abs_u_B"] > 0
    for r in by_variant["invalid"]:
        assert r["status"] == "error" and "controller.gains.kp" in r["error"] and not r["envelope_respected"]
    for r in by_variant["breach"]:
        assert r["status"] == "breach" and r["max_abs_xi"] >= 1.0 and r["first_violation_time"] < 0.5
    summary = json.loads((tmp_path / "local" / "summary.json").read_text())
    record = json.loads((tmp_path / "local" / "sweep.json").read_text())
    assert record["provenance"] == provenance() and "earlier_provenance" not in record
    assert summary["variants"]["ok"]["fraction_envelope_respected"] == 1.0
    assert summary["variants"]["breach"]["fraction_envelope_respected"] == 0.0
    assert summary["variants"]["invalid"]["simulated"] == 0
    assert summary["variants"]["invalid"]["fraction_envelope_respected"] == 0.0  # every sample drawn counts
    worst = summary["variants"]["breach"]["worst_case"]
    assert worst["max_abs_xi"] == max(r["max_abs_xi"] for r in by_variant["breach"])

    # Each sample's scenario.yaml reruns to the same outcome.
    first = tmp_path / "local" / "samples" / "0000-ok" / "scenario.yaml"
    rerun = simulate(load_scenario(first))
    assert rerun.metrics["max_abs_xi"] == by_variant["ok"][0]["max_abs_xi"]

    pytest.importorskip("ray", reason="Ray is not installed (pip install 'ppc_mj[ray]')")
    remote = run_sweep(sweep, tmp_path / "ray", "ray", workers=2, quiet=True)
    assert remote.ran == 6
    ray_rows = _rows(tmp_path / "ray")
    for a, b in zip(rows, ray_rows, strict=True):
        for timing in ("wall_time_s", "cpu_time_s"):
            assert a.pop(timing) > 0 and b.pop(timing) > 0
        np.testing.assert_equal(a, b)  # bit for bit (NaN equal to NaN)
    for run in sweep.runs():
        rel = Path("samples") / run.run_id / "scenario.yaml"
        assert (tmp_path / "local" / rel).read_bytes() == (tmp_path / "ray" / rel).read_bytes()

    # The same table as CSV when pyarrow is missing, and the figures.
    paths = plot_sweep(tmp_path / "local")
    assert all(p.stat().st_size > 10_000 for p in paths) and len(paths) == 2


def test_csv_results_without_pyarrow(tmp_path, monkeypatch, local_sweep):
    sweep, folder, _ = local_sweep
    shutil.copytree(folder, tmp_path, dirs_exist_ok=True)
    parquet = _rows(tmp_path)
    assert len(parquet) == 6 and {r["status"] for r in parquet} == {"completed", "error", "breach"}
    (tmp_path / "results.parquet").unlink()
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow now raises ImportError
    write_results(tmp_path, sweep.runs())
    assert (tmp_path / "results.csv").exists() and not (tmp_path / "results.parquet").exists()
    csv_rows = _rows(tmp_path)
    for a, b in zip(parquet, csv_rows, strict=True):
        assert a.keys() == b.keys()
        np.testing.assert_equal(a, b)


def test_interrupted_sweep_resumes_without_rerunning_finished_samples(tmp_path):
    out = tmp_path / "sweep"
    args = [sys.executable, "-m", "ppc_mj", "sweep", str(BASE), "--samples", "6", "--seed", "5", "--workers", "1",
            "--out", str(out), *[a for s in SHORT for a in ("--set", s)], *[a for v in VARY for a in ("--vary", v)]]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not list(out.glob("samples/*/result.json")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    done = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("samples/*/result.json")}
    assert 1 <= len(done) < 6
    assert len(list(out.glob("samples/*/scenario.yaml"))) == len(done)  # a sample is written when it has run
    assert len(_rows(out)) == len(done)  # the partial table holds what finished

    with pytest.raises(PPCError, match="different sweep"):
        run_sweep(make_sweep(load_scenario(BASE, SHORT).raw, 6, 6, VARY), out, quiet=True)
    sweep = make_sweep(load_scenario(BASE, SHORT).raw, 6, 5, VARY, source=str(BASE))
    report = run_sweep(sweep, out, "local", workers=1, quiet=True)
    assert (report.skipped, report.ran) == (len(done), 6 - len(done))
    assert {k: (out / "samples" / k / "result.json").stat().st_mtime_ns for k in done} == done
    rows = _rows(out)
    assert [r["run_id"] for r in rows] == [f"{k:04d}" for k in range(6)]
    assert all(r["status"] == "completed" for r in rows)
    assert yaml.safe_load((out / "samples" / "0003" / "scenario.yaml").read_text())["seed"] == rows[3]["seed"]
    assert os.path.exists(out / "summary.json")
    # sweep.json says what produced the sweep: this process (the resume), and the interrupted command before it.
    record = json.loads((out / "sweep.json").read_text())
    assert record["provenance"] == provenance()
    assert len(record["earlier_provenance"]) == 1
    assert record["earlier_provenance"][0]["git_commit"] == provenance()["git_commit"]


def test_failure_rate_bound_matches_the_closed_forms():
    # zero failures: 1 - (1 - c)^(1/n) ("rule of three" ~ 3/n); all failures: 1
    for n in (10, 200, 1000):
        assert failure_rate_bound(0, n) == pytest.approx(1 - 0.05 ** (1 / n), rel=1e-9)
    assert failure_rate_bound(5, 5) == 1.0
    # one failure in n: P(X <= 1 | p) = 0.05 at the bound
    p = failure_rate_bound(1, 50)
    assert (1 - p) ** 50 + 50 * p * (1 - p) ** 49 == pytest.approx(0.05, rel=1e-9)
