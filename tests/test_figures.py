"""``ppc-mj plot``: the paper-style PNGs exist, are drawn from the run's own series (the dashed envelope is
±rho of the run), are reproducible, and change when the data change; missing inputs say what to do. It draws
what the run has (estimates only when the controller reports them, a figure per declared diagnostic) on time
axes that suit a 50 ms run as well as a 600 s one."""

from __future__ import annotations

import contextlib
import io
import sys
from pathlib import Path

import numpy as np
import pytest

from ppc_mj.cli import EXIT_BAD_INPUT, EXIT_OK, main
from ppc_mj.outputs.figures import (
    FIGURES,
    TimeAxis,
    attitudes_figure,
    errors_figure,
    estimates_figure,
    figures_for,
    load_run,
)

mpl_image = pytest.importorskip("matplotlib.image")

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "scenario1.yaml"
FAST = ["--set", "controller.backend=reference", "--set", "timestep=0.001", "--set", "control_rate=1000",
        "--set", "integrator=RK4", "--duration", "1", "--no-recording", "--quiet", "--force"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple[Path, Path]:
    """Two runs that differ in their envelope (rho_inf) and initial attitudes (seed)."""
    a, b = tmp_path_factory.mktemp("a"), tmp_path_factory.mktemp("b")
    assert main(["run", str(SCENARIO), *FAST, "--set", "controller.performance.rho_inf=0.2", "--out", str(a)]) == 0
    assert main(["run", str(SCENARIO), *FAST, "--set", "controller.performance.rho_inf=0.3", "--set", "seed=7",
                 "--out", str(b)]) == 0
    return a, b


@pytest.fixture(scope="module")
def plotted(runs, tmp_path_factory) -> dict[str, tuple[int, list[str]]]:
    """``ppc-mj plot`` of run a (twice, into DIR/figures and elsewhere) and of run b: exit code, printed paths."""
    a, b = runs
    other = tmp_path_factory.mktemp("a_again")
    out = {}
    for key, argv in (("a", [str(a)]), ("a_again", [str(a), "--out", str(other)]), ("b", [str(b)])):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            code = main(["plot", *argv])
        out[key] = (code, buf.getvalue().split())
    return out


def pixels(path: str | Path) -> np.ndarray:
    return mpl_image.imread(path)


def test_plot_writes_every_figure_as_a_nonempty_png(runs, plotted):
    code, printed = plotted["a"]
    assert code == EXIT_OK
    assert printed == [str(runs[0] / "figures" / f"{name}.png") for name in FIGURES]
    for path in printed:
        img = pixels(path)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 400
        assert img[..., :3].std() > 0.01  # something is drawn on the white canvas


def test_pixels_follow_the_data(plotted):
    a, again, b = (plotted[key][1] for key in ("a", "a_again", "b"))
    for name, pa, pa2, pb in zip(FIGURES, a, again, b, strict=True):
        img_a, img_a2, img_b = pixels(pa), pixels(pa2), pixels(pb)
        np.testing.assert_array_equal(img_a, img_a2, err_msg=f"{name}: the same run must give the same picture")
        assert img_a.shape != img_b.shape or np.any(img_a != img_b), f"{name}: another run, another picture"


def test_dashed_envelope_is_plus_minus_rho_and_truth_is_dotted(runs):
    series, metrics = load_run(runs[0])
    fig = errors_figure(series, metrics)
    for i, ax in enumerate(fig.axes[: series["e"].shape[1]]):
        dashed = [line.get_ydata() for line in ax.lines if line.get_linestyle() == "--"]
        expected = [series["rho"][:, i, j] for j in range(3)] + [-series["rho"][:, i, j] for j in range(3)]
        np.testing.assert_array_equal(np.array(dashed), np.array(expected))
        solid = [line.get_ydata() for line in ax.lines if line.get_linestyle() == "-"]
        np.testing.assert_array_equal(np.array(solid), series["e"][:, i].T)
    fig = estimates_figure(series, metrics)
    for m, ax in enumerate(fig.axes[:6]):
        (truth,) = [line for line in ax.lines if line.get_linestyle() == ":"]
        assert np.all(np.asarray(truth.get_ydata()) == series["theta"][m])


def test_plot_says_what_is_missing(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == EXIT_BAD_INPUT
    assert "timeseries.npz is missing" in capsys.readouterr().err


def test_plot_without_matplotlib_says_how_to_install_it(runs, tmp_path, capsys, monkeypatch):
    for mod in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.setitem(sys.modules, mod, None)  # import of any of them now raises ImportError
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert main(["plot", str(runs[0]), "--out", str(tmp_path)]) == EXIT_BAD_INPUT
    assert "pip install 'ppc_mj[plot]'" in capsys.readouterr().err


def test_attitudes_are_solid_and_their_targets_dashed(runs):
    """attitudes.png: per agent the run's MRPs (solid) and x0 - c_i (dashed), with c_i given per agent; a run
    without offsets has the leader's attitude as every target."""
    series, metrics = load_run(runs[0])
    np.testing.assert_array_equal(series["formation"], 0.0)
    c = np.random.default_rng(0).normal(scale=0.1, size=series["formation"].shape)
    for offsets in (series["formation"], c):
        fig = attitudes_figure({**series, "formation": offsets}, metrics)
        for i, ax in enumerate(fig.axes[: series["q"].shape[1]]):
            solid = [line.get_ydata() for line in ax.lines if line.get_linestyle() == "-"]
            np.testing.assert_array_equal(np.array(solid), series["q"][:, i].T)
            dashed = [line.get_ydata() for line in ax.lines if line.get_linestyle() == "--"]
            np.testing.assert_array_equal(np.array(dashed), (series["q_leader"] - offsets[i]).T)


SIGNALS = '''
import numpy as np
from ppc_mj import Command, Controller


class Signals(Controller):
    """Rate damping, no estimates, and two series of its own: a flag and a three-wide signal."""

    diagnostics = {"mode": 1, "gain_hat": 3}

    def command(self, t, meas, inbox, leader):
        n = len(meas.x)
        mode = np.full((n, 1), float(t > 0.02))
        return Command(-0.1 * meas.omega_B, {"mode": mode, "gain_hat": meas.x + t})
'''


@pytest.fixture(scope="module")
def signals_run(tmp_path_factory) -> Path:
    """A non-adaptive controller of one's own with declared diagnostics, run for 0.05 s (five samples)."""
    folder = tmp_path_factory.mktemp("signals")
    (folder / "signals.py").write_text(SIGNALS)
    out = folder / "run"
    assert main(["run", str(SCENARIO.with_name("scenario1_1khz.yaml")), "--set",
                 f"controller.type={folder / 'signals.py'}:Signals", "--set", "controller.gains={}", "--duration",
                 "0.05", "--no-recording", "--quiet", "--out", str(out)]) == 0
    return out


def test_plot_draws_what_the_run_has(signals_run, capsys):
    """No estimate figure without estimates; a figure per declared diagnostic, its panels the series' own
    values; the time axes span the five samples of a 50 ms run, in ms."""
    assert main(["plot", str(signals_run)]) == EXIT_OK
    names = [Path(p).stem for p in capsys.readouterr().out.split()]
    assert names == ["errors", "torques", "attitudes", "diagnostic_mode", "diagnostic_gain_hat"]
    series, metrics = load_run(signals_run)
    assert np.isnan(series["theta_hat"]).all() and len(series["t"]) == 5
    made = figures_for(series)
    for name in ("mode", "gain_hat"):
        fig = made[f"diagnostic_{name}"](series, metrics)
        for i, ax in enumerate(fig.axes[: series[name].shape[1]]):
            np.testing.assert_array_equal(np.array([line.get_ydata() for line in ax.lines]), series[name][:, i].T)
            for line in ax.lines:
                np.testing.assert_allclose(line.get_xdata(), 1e3 * series["t"])
            assert ax.get_xlim() == pytest.approx((0.0, 1e3 * series["t"][-1])) and ax.get_xlabel() in ("", "t [ms]")
        assert "t [ms]" in [ax.get_xlabel() for ax in fig.axes]


def test_a_600_s_run_reads_in_seconds_over_its_whole_length(tmp_path):
    """600 s of scenario 1 at 20 Hz (a loose envelope that rate holds): every panel spans 0 to the last sample,
    in s, without an offset on the axis."""
    out = tmp_path / "long"
    assert main(["run", str(SCENARIO.with_name("scenario1_1khz.yaml")), "--duration", "600", "--set", "timestep=0.05",
                 "--set", "control_rate=20", "--set", "log_rate=1", "--set", "controller.performance.rho_inf=1",
                 "--no-recording", "--quiet", "--out", str(out)]) == 0
    series, metrics = load_run(out)
    assert series["t"][-1] == pytest.approx(599.0) and metrics["status"] == "completed"
    for name, make in figures_for(series).items():
        for ax in [a for a in make(series, metrics).axes if a.get_visible()]:
            assert ax.get_xlim() == pytest.approx((0.0, 599.0)), name
            assert ax.get_xlabel() in ("", "t [s]") and ax.xaxis.get_major_formatter().get_useOffset() is False


@pytest.mark.parametrize("t,metrics,unit,limits", [
    (np.arange(5) * 0.01, {"status": "completed"}, "ms", (0.0, 40.0)),
    (np.arange(600.0), {"status": "completed"}, "s", (0.0, 599.0)),
    (np.arange(3601.0), {"status": "completed"}, "min", (0.0, 60.0)),
    (np.arange(0.0, 86400.0 * 2, 60.0), {"status": "completed"}, "h", (0.0, (86400.0 * 2 - 60.0) / 3600.0)),
    (np.arange(30.0), {"status": "breach", "end_time": 29.4}, "s", (0.0, 29.4)),  # to the end mark
    (np.array([0.0]), {"status": "diverged", "end_time": 0.0}, "ms", (-1.0, 1.0)),  # one sample
], ids=["50 ms", "600 s", "1 h", "2 days", "stopped", "one sample"])
def test_time_axis_suits_the_runs_length(t, metrics, unit, limits):
    time = TimeAxis.of(t, metrics)
    assert time.unit == unit and (time.lo, time.hi) == pytest.approx(limits)
