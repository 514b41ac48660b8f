"""Series and recordings streamed to disk: a run drained through a tiny buffer (many flushes) equals the
same run held whole, bit for bit, on both backends; a run killed with SIGKILL leaves every row up to its
last flush readable and equal to a completed run's, and a recording that reads back."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from conftest import paper_raw

from ppc_mj import load_run
from ppc_mj.api import scenario_from_dict, simulate
from ppc_mj.loop.log import Log, write_row_into
from ppc_mj.maths import attitude
from ppc_mj.outputs.files import CONSTANTS, SERIES_FILE, StoredSeries
from ppc_mj.outputs.recording import RECORDING_FILE

FEASIBLE = {"controller.performance.rho_inf": 0.2}
RUN_FIGURES = ("wall_time_s", "real_time_factor", "provenance", "controller_time", "worker_start_s")  # wall times


def _equal(a, b) -> None:
    assert list(a) == list(b)
    for key in a:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), key


@pytest.mark.parametrize("backend", ["fast", "reference"])
def test_a_run_through_a_tiny_buffer_equals_the_run_held_whole(backend, tmp_path: Path):
    """Three rows a buffer: 16 flushes of the native callback's (or the Python path's) log into
    timeseries.h5, and the series, the saved folder and the metrics are those of one buffer."""
    scn = scenario_from_dict(paper_raw(1, {**FEASIBLE, "duration": 0.5, "controller.backend": backend}))
    whole = simulate(scn)
    seen: list[tuple[int, int]] = []
    streamed = simulate(scn, out=tmp_path / "run", buffer_rows=3,
                        on_sample=lambda log, rows: seen.append((log.start, rows)))
    assert whole.status == streamed.status == "completed" and len(whole.series["t"]) == 50
    assert isinstance(streamed.series, StoredSeries)
    assert max(rows for _, rows in seen) == 3 and seen[-1][0] == 48  # drained every third row
    _equal(whole.series, streamed.series)
    _equal(whole.series, {k: v for k, v in load_run(tmp_path / "run").items() if k not in ("metrics", "scenario")})
    with np.load(tmp_path / "run" / "timeseries.npz") as npz:
        _equal(whole.series, {k: npz[k] for k in npz.files})
    assert ({k: v for k, v in whole.metrics.items() if k not in RUN_FIGURES}
            == {k: v for k, v in streamed.metrics.items() if k not in RUN_FIGURES})
    _equal(whole.series, simulate(scn, buffer_rows=3).series)  # drained into memory, the same


def test_drained_blocks_keep_the_attitude_branch_continuous():
    """An agent spinning through 180 degrees, drained every two rows: the same MRPs as in one piece."""
    n, rows = 1, 9
    e = np.array([0.0, 0.0, 1.0])
    phis = np.linspace(0.5, 5.5, rows)
    whole, small = Log.allocate(rows, n), Log.allocate(2, n)
    blocks = []
    for k in range(rows):
        quat = attitude.axis_angle_to_quat(e, phis[k])[None] * (-1.0 if k % 2 else 1.0)
        for log in (whole, small):
            write_row_into(log.rows, 0.1 * k, np.zeros(3), quat, np.zeros((n, 3)), np.zeros((n, 9)),
                           np.zeros((n, 18)), np.zeros((n, 3)), *log.arrays())
            log.rows += 1
        if small.rows == small.capacity:
            blocks.append(small.drain(np.zeros((n, 3))))
    blocks.append(small.drain(np.zeros((n, 3))))
    q = np.concatenate([b["q"] for b in blocks])
    np.testing.assert_array_equal(q, whole.trimmed(np.zeros((n, 3)))["q"])
    np.testing.assert_allclose(q[:, 0], np.tan(phis / 4)[:, None] * e, atol=1e-12)
    assert np.abs(q).max() > 1.0  # past 180 degrees: the continuous branch, not the shadow set


def _wait_rows(path: Path, rows: int, proc: subprocess.Popen, timeout: float = 60.0) -> int:
    """Poll the streamed file (read as SWMR reader, as the run writes it) until it holds ``rows`` rows."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        if path.is_file():
            try:
                have = StoredSeries(path).length
            except OSError:  # created, not yet flushed
                have = 0
            if have >= rows:
                return have
        time.sleep(0.05)
    raise AssertionError(f"{path} held fewer than {rows} rows after {timeout:g} s")


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a killed writer wrote none: read as a stream
def test_sigkill_leaves_every_flushed_row_and_a_readable_recording(tmp_path: Path):
    """`ppc-mj run` of a 600 s scenario killed with SIGKILL once its files hold rows: the series file opens
    with h5py, its rows equal a completed run's first rows, and the recording reads back up to its last
    block with the same values."""
    raw = paper_raw(1, {**FEASIBLE, "duration": 600.0})
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ppc_mj", "run", str(path), "--out", str(out), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        first = _wait_rows(out / SERIES_FILE, 1, proc)
        _wait_rows(out / SERIES_FILE, first + 1, proc)  # at least two flushes
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    with h5py.File(out / SERIES_FILE, "r", swmr=True) as f:  # the writer died holding the SWMR flag
        killed = {k: f[k][:] for k in f}
    rows = min(len(v) for k, v in killed.items() if k not in CONSTANTS)
    assert rows >= 2 and all(len(killed[k]) == rows for k in ("t", "q", "e", "theta_hat"))
    assert not (out / "metrics.json").exists()  # the folder says it is incomplete
    done = simulate(scenario_from_dict({**raw, "duration": rows / raw["log_rate"]}))
    for key, value in done.series.items():
        expected = value if key in CONSTANTS else value[:rows]
        got = killed[key].astype(str) if key == "theta_names" else killed[key][:rows]
        assert got.tobytes() == np.asarray(expected).tobytes(), key

    rr_chunk = pytest.importorskip("rerun.chunk")
    times, values = [], []
    for chunk in rr_chunk.RrdReader(out / RECORDING_FILE).stream():
        if chunk.entity_path == "/agents/sc1/error/x" and not chunk.is_static:
            batch = chunk.to_record_batch()
            times += list(np.asarray(batch.column("sim_time").cast("int64")) * 1e-9)
            values += [v[0] for v in batch.column("Scalars:scalars").to_pylist()]
    assert len(times) >= 1
    order = np.argsort(times)
    recorded = len(times)
    assert recorded <= rows  # each block goes to the recording once the series file has flushed it
    common = min(recorded, rows)
    np.testing.assert_allclose(np.asarray(times)[order][:common], done.series["t"][:common], atol=1e-9)
    np.testing.assert_array_equal(np.asarray(values)[order][:common], done.series["e"][:common, 0, 0])


class _FailingSink:
    """A recording whose disk fills up at its third block."""

    def __init__(self) -> None:
        self.blocks = 0

    def append(self, block) -> None:
        self.blocks += 1
        if self.blocks == 3:
            raise OSError(28, "No space left on device")


def test_a_sink_that_fails_ends_the_run_with_its_rows_kept(tmp_path: Path):
    """The run stops with status "error" naming the sink; the series file keeps every row it was given."""
    scn = scenario_from_dict(paper_raw(1, {**FEASIBLE, "duration": 0.5}))
    result = simulate(scn, out=tmp_path / "run", sinks=[_FailingSink()], buffer_rows=4)
    assert result.status == "error" and "_FailingSink" in result.message and "No space left" in result.message
    rows = len(result.series["t"])
    assert 12 <= rows < 50  # the failing block and the chunk after it are in the file, then the run stopped
    whole = simulate(scn)
    for key in ("t", "q", "e", "theta_hat"):
        assert result.series[key].tobytes() == whole.series[key][:rows].tobytes(), key
    assert load_run(tmp_path / "run")["metrics"]["status"] == "error"
