"""The metrics module: one definition per figure, and the settle-time function on known sequences."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ppc_mj import metrics
from ppc_mj.api import load_scenario, simulate
from ppc_mj.metrics import IN_METRICS_JSON, METRICS, estimate_convergence_time, settle_time
from ppc_mj.outputs.files import StoredSeries


def test_settle_time_on_known_sequences():
    """The first sample from which the condition holds to the end; None when it fails at the end."""
    t = np.arange(6.0)
    assert settle_time(t, np.array([0, 1, 0, 1, 1, 1], bool)) == 3.0
    assert settle_time(t, np.ones(6, bool)) == 0.0
    assert settle_time(t, np.array([1, 1, 1, 1, 1, 0], bool)) is None
    assert settle_time(t[:0], np.zeros(0, bool)) is None


def test_estimate_convergence_uses_the_settle_time():
    """||theta_hat_i - theta|| / ||theta|| <= 5 % from t = 2 on (error 10 %, 4 %, 3 %...)."""
    theta = np.array([1.0, 2.0, 3.0])
    scale = np.array([0.1, 0.06, 0.04, 0.03, 0.02])[:, None, None]
    theta_hat = theta * (1.0 + scale * np.ones((5, 2, 3)))
    assert estimate_convergence_time(np.arange(5.0), theta_hat, theta) == 2.0


def test_every_figure_is_declared_once_with_a_unit_and_rate():
    """metrics.json's keys are registry entries; each has a rate and a definition."""
    assert len(set(METRICS.names())) == len(METRICS.names())
    for name in IN_METRICS_JSON:
        m = METRICS.get(name, "metric")
        assert m.rate in ("control", "log", "run") and m.definition


def test_figures_read_in_blocks_equal_those_of_the_whole_series(tmp_path, monkeypatch):
    """A streamed run's figures are computed block by block from its file; with blocks of 7 rows they equal
    those computed from the series held whole (wheels and panels included)."""
    root = Path(__file__).resolve().parents[1] / "scenarios" / "hardware"
    for name in ("wheels.yaml", "panels.yaml"):
        scn = load_scenario(root / name, ["duration=0.5", "log_rate=100"])
        whole = simulate(scn)
        stored = simulate(scn, out=tmp_path / name)
        assert isinstance(stored.series, StoredSeries) and len(whole.series["t"]) == 50
        expected = {k: v for k, v in whole.metrics.items() if k not in VARYING}
        monkeypatch.setattr(metrics, "BLOCK_ROWS", 7)
        blocks = metrics.evaluate(scn, stored, stored.extra["feasibility"])
        assert {k: v for k, v in blocks.items() if k not in VARYING} == expected
        monkeypatch.undo()


VARYING = ("wall_time_s", "real_time_factor", "provenance", "controller_time", "worker_start_s")  # wall times
