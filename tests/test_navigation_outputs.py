"""The navigation's series where a user reads them: ``ppc-mj plot`` of a run with navigation draws its
navigation figures, attitude, gyro bias and scale factor each within its 3-sigma (and one without draws
none), and the recording carries every navigation series, one row per logged sample, equal to the run's own,
in tabs of the default blueprint."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import pytest
from test_recording import Run, _blueprint

from ppc_mj.cli import EXIT_OK, main
from ppc_mj.loop.navigation import NAV_SERIES
from ppc_mj.outputs.figures import FIGURES, NAVIGATION_FIGURES

mpl_image = pytest.importorskip("matplotlib.image")

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "navigation" / "scenario1_1khz_mekf.yaml"


@pytest.fixture(scope="module")
def navigated(tmp_path_factory) -> Run:
    """One second of the shipped navigation scenario, with its recording."""
    out = tmp_path_factory.mktemp("navigated")
    code = main(["run", str(SCENARIO), "--duration", "1", "--out", str(out), "--force", "--quiet"])
    return Run(out, code)


def test_plot_of_a_navigation_run_writes_its_navigation_figures(navigated):
    assert navigated.code == EXIT_OK
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["plot", str(navigated.out)])
    printed = buf.getvalue().split()
    assert code == EXIT_OK
    assert list(NAVIGATION_FIGURES) == ["navigation", "navigation_bias", "navigation_scale"]
    assert printed == [str(navigated.out / "figures" / f"{name}.png") for name in (*FIGURES, *NAVIGATION_FIGURES)]
    for path in printed[-3:]:
        img = mpl_image.imread(path)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 400
        assert img[..., :3].std() > 0.01  # something is drawn on the white canvas


def test_the_recording_carries_every_navigation_series(navigated):
    r = navigated
    t = r.series["t"]
    assert len(t) > 5
    for name, width in NAV_SERIES.items():
        values = r.series[name]
        assert values.shape == (len(t), r.scn.n, width)
        for k in range(1, r.scn.n + 1):
            for m in range(width):
                path = f"/agents/sc{k}/{name}/{m}"
                assert path in r.temporal, path
                column = r.temporal[path]
                np.testing.assert_allclose(column["sim_time"], t, atol=1e-9, err_msg=path)
                np.testing.assert_array_equal([v[0] for v in column["Scalars:scalars"]], values[:, k - 1, m],
                                              err_msg=path)
    assert np.all(np.isfinite(r.series["nav_3sigma"])) and np.abs(r.series["nav_attitude_error"]).max() > 0.0
    origins = {c.get("ViewBlueprint:space_origin", [None])[0] for c in _blueprint(r.rrd).values()}
    assert {f"/agents/sc{k}/{name}" for k in range(1, r.scn.n + 1) for name in NAV_SERIES} <= origins
