"""Nothing is lost: atomic writes, Ctrl-C saves what a run has, no silent overwrite, bit-identical
reruns, and memory that does not grow with the number of physics steps."""

from __future__ import annotations

import gc
import json
import signal
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import paper_raw

from ppc_mj import cli
from ppc_mj.api import load_scenario, simulate
from ppc_mj.outputs import files
from ppc_mj.outputs.files import atomic_write_bytes, save, write_json

FEASIBLE = {"controller.performance.rho_inf": 0.2}


def _leftovers(folder: Path) -> list[str]:
    """Temporary files an interrupted atomic write would leave behind."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _scenario_file(tmp_path: Path, overrides: dict, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(paper_raw(1, {**FEASIBLE, **overrides}), sort_keys=False))
    return path


# --- atomic writes ---------------------------------------------------------------------------------------
def test_failed_write_keeps_the_previous_file(tmp_path: Path):
    """A write that dies half-way (disk full) leaves the old file whole and no temporary file."""
    path = tmp_path / "metrics.json"
    write_json(path, {"status": "completed", "max_abs_xi": 0.5})
    before = path.read_bytes()
    new = json.dumps({"status": "breach", "series": list(range(10_000))}).encode()

    def half_then_fail(fh) -> None:
        fh.write(new[: len(new) // 2])
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        atomic_write_bytes(path, half_then_fail)
    assert path.read_bytes() == before
    assert json.loads(path.read_text())["status"] == "completed"
    assert _leftovers(tmp_path) == []


def test_failed_sync_leaves_no_half_written_metrics(tmp_path: Path, monkeypatch):
    """Everything written but the sync fails: metrics.json is still the old, complete one."""
    path = tmp_path / "metrics.json"
    write_json(path, {"status": "completed"})

    def fail(_fd: int) -> None:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(files.os, "fsync", fail)
    with pytest.raises(OSError, match="Input/output"):
        write_json(path, {"status": "breach", "end_time": 1.0})
    assert json.loads(path.read_text()) == {"status": "completed"}
    assert _leftovers(tmp_path) == []


def test_results_have_the_permissions_of_a_plain_write(tmp_path: Path):
    """The temporary file's private mode (0600) does not leak into the results."""
    plain = tmp_path / "plain.json"
    plain.write_text("{}")
    write_json(tmp_path / "metrics.json", {})
    assert (tmp_path / "metrics.json").stat().st_mode == plain.stat().st_mode


def test_failure_while_saving_series_writes_no_metrics(paper_scenario, tmp_path: Path, monkeypatch):
    """metrics.json is written last, so its presence means the series beside it are complete."""
    scn = paper_scenario(1, {**FEASIBLE, "duration": 0.05})
    result = simulate(scn)

    def broken_write(fh, series) -> None:
        fh.write(b"PK\x03\x04 partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files, "write_npz", broken_write)
    with pytest.raises(OSError):
        save(result, scn, tmp_path / "run")
    assert list((tmp_path / "run").iterdir()) == []


# --- Ctrl-C ----------------------------------------------------------------------------------------------
def test_ctrl_c_saves_partial_results(tmp_path: Path):
    """SIGINT during `ppc-mj run` of a long scenario: exit 130, status "interrupted", partial series."""
    duration = 600.0
    path = _scenario_file(tmp_path, {"duration": duration})
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ppc_mj", "run", str(path), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:  # progress lines appear once the run has advanced for ~2 s
            if line.lstrip().startswith("t ="):
                break
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == cli.EXIT_INTERRUPTED
    assert "Traceback" not in stderr
    metrics = json.loads((out / "metrics.json").read_text())
    series = np.load(out / "timeseries.npz")
    rows = len(series["t"])
    assert metrics["status"] == "interrupted" and "status: interrupted" in stdout
    assert 0 < rows < duration * 100
    assert np.all(np.diff(series["t"]) > 0) and series["t"][-1] <= metrics["end_time"] < duration
    for key in ("q", "omega", "e", "u", "theta_hat"):
        assert len(series[key]) == rows and np.all(np.isfinite(series[key]))
    assert _leftovers(out) == []


# --- the output folder -----------------------------------------------------------------------------------
def test_output_folder_is_never_overwritten_silently(tmp_path: Path, capsys):
    path = _scenario_file(tmp_path, {"duration": 0.05})
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out), "--quiet"]) == cli.EXIT_OK
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    assert cli.main(["run", str(path), "--out", str(out), "--quiet", "--duration", "0.02"]) == cli.EXIT_BAD_INPUT
    assert "already holds results; pass --force" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == first
    assert cli.main(["run", str(path), "--out", str(out), "--quiet", "--duration", "0.02", "--force"]) == 0
    assert json.loads((out / "metrics.json").read_text())["duration"] == 0.02


# --- reproducibility -------------------------------------------------------------------------------------
def test_rerun_reproduces_bit_identical_arrays(tmp_path: Path):
    """The same scenario and seed, with seeded sensor noise and a delay on, run twice through the CLI."""
    faults = {"faults": {"sensor_noise": {"attitude": 0.001, "rate": 0.001}, "delay": 0.002}}
    path = _scenario_file(tmp_path, {"duration": 0.2, **faults})
    for name in ("a", "b"):
        assert cli.main(["run", str(path), "--out", str(tmp_path / name), "--quiet"]) == 0
    a, b = np.load(tmp_path / "a" / "timeseries.npz"), np.load(tmp_path / "b" / "timeseries.npz")
    assert sorted(a.files) == sorted(b.files) and len(a["t"]) == 20
    for key in a.files:
        assert a[key].dtype == b[key].dtype and a[key].tobytes() == b[key].tobytes(), key
    assert (tmp_path / "a" / "scenario.yaml").read_bytes() == (tmp_path / "b" / "scenario.yaml").read_bytes()


def test_saved_scenario_reruns_identically(paper_scenario, tmp_path: Path):
    """scenario.yaml written beside the results is enough to reproduce them."""
    scn = paper_scenario(1, {**FEASIBLE, "duration": 0.1, "faults.sensor_noise": {"attitude": 0.001}})
    first = simulate(scn)
    save(first, scn, tmp_path / "run")
    again = simulate(load_scenario(tmp_path / "run" / "scenario.yaml"))
    for key in ("q", "omega", "e", "u", "theta_hat"):
        assert np.array_equal(first.series[key], again.series[key])


# --- memory ----------------------------------------------------------------------------------------------
def test_memory_does_not_grow_with_physics_steps(paper_scenario):
    """After the log is allocated, stepping allocates nothing that stays: traced memory is flat."""
    scn = paper_scenario(1, {**FEASIBLE, "duration": 0.6})
    simulate(scn)  # one-off costs (kernel compilation on a fresh checkout, lazy imports) come first
    samples, current = [], {}

    def sample(log, rows) -> None:
        samples.append(rows)
        if len(samples) in (11, 60):  # 0.1 s and 0.6 s: 500 physics steps apart
            # collect cycles first: garbage that the collector has not reached yet is not kept memory
            gc.collect()
            current[len(samples)] = tracemalloc.get_traced_memory()[0]

    # Objects alive before the run are frozen out of the collector's passes: it then walks only what the
    # run allocates, not the rest of the process (the whole test session's heap).
    gc.collect()
    gc.freeze()
    tracemalloc.start()
    try:
        simulate(scn, on_sample=sample)
    finally:
        tracemalloc.stop()
        gc.unfreeze()
    early, late = current[11], current[60]
    assert len(samples) == 60
    # one array kept per step would be >= 50 kB; a few one-off caches are a few kB
    assert late - early < 16 * 1024, f"{(late - early) / 1024:.1f} kB kept over 500 steps"


def test_log_is_sized_by_log_rate_not_by_steps(paper_scenario):
    """Ten times more physics steps with the same log rate allocate the same series."""
    coarse = paper_scenario(1, {**FEASIBLE, "duration": 0.1})
    fine = paper_scenario(1, {**FEASIBLE, "duration": 0.1, "timestep": 0.0001, "control_rate": 10000.0})
    assert fine.steps == 10 * coarse.steps
    sizes = []
    for scn in (coarse, fine):
        captured = []
        simulate(scn, on_sample=lambda log, rows, c=captured: c.append(log))
        log = captured[0]
        sizes.append((len(log.t), sum(a.nbytes for a in log.arrays())))
    assert sizes[0] == sizes[1] and sizes[0][0] == 10

