"""Static figures of a run in the style of the paper's (``ppc-mj plot DIR``), from DIR/timeseries.h5 (or .npz)
and DIR/metrics.json, as PNGs in DIR/figures/ (matplotlib, the optional ``plot`` extra, Agg canvas).

errors.png     neighbourhood errors e_i (red, green, blue) inside dashed ±rho_i, one panel per agent (Figs. 2, 12)
estimate_norms.png   |theta_hat_i| per agent against |theta| (Fig. 3)
torques.png    control torques u_i, one panel per agent (Figs. 4, 13)
estimates.png  each estimated parameter per agent against its true value, dotted (Figs. 14, 15)
attitudes.png  each spacecraft's attitude x_i (MRP) beside its target x0 - c_i of eq. (5), dashed
navigation.png, navigation_bias.png, navigation_scale.png   with navigation: the estimator's attitude, gyro
               bias and scale-factor errors per agent within the filter's dashed ±3 sigma
A run that ended early has its end marked in every panel.
"""

from __future__ import annotations

import argparse
import math
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import PPCError
from ..maths.attitude import Array
from ..maths.formation import target_attitude
from ..maths.model import THETA_NAMES
from . import files
from .recording import AGENT_COLOURS, AXES, AXIS_COLOURS

FIGURES_DIR = "figures"
DPI = 120
PANEL_SIZE = (4.2, 2.6)  # [in] of one panel


def _figure(rows: float, cols: float) -> Any:
    """A matplotlib Figure on an Agg canvas (no pyplot, no GUI backend, no global state)."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise PPCError("plot: matplotlib is not installed; install the plot extra: "
                       "pip install 'ppc_mj[plot]'") from exc
    fig = Figure(figsize=(PANEL_SIZE[0] * cols, PANEL_SIZE[1] * rows), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _rgb(c: tuple[int, int, int]) -> tuple[float, ...]:
    return tuple(v / 255 for v in c)


def _grid(n: int) -> tuple[int, int]:
    cols = min(n, 2 if n <= 4 else 3)
    return math.ceil(n / cols), cols


def _mark_end(ax: Any, metrics: dict[str, Any]) -> None:
    status = metrics.get("status", "completed")
    if status != "completed" and metrics.get("end_time") is not None:
        ax.axvline(metrics["end_time"], color="m", lw=1.2, ls="-.", label=f"run stopped ({status})")


def _title(fig: Any, metrics: dict[str, Any], what: str) -> None:
    status = metrics.get("status", "?")
    end = f" at t = {metrics['end_time']:.4g} s" if status != "completed" and metrics.get("end_time") else ""
    fig.suptitle(f"{metrics.get('scenario', 'run')}: {what} ({status}{end})")


def _per_agent(s: dict[str, Array], metrics: dict[str, Any], key: str, ylabel: str, envelope: bool,
               dashed: Array | None = None, dashed_label: str = "") -> Any:
    t, y = s["t"], s[key]
    n = y.shape[1]
    rows, cols = _grid(n)
    fig = _figure(rows, cols)
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False).ravel()
    for i in range(n):
        ax = axes[i]
        for j, name in enumerate(AXES):
            ax.plot(t, y[:, i, j], color=_rgb(AXIS_COLOURS[j]), lw=1.2, label=f"{ylabel}_{name}")
        if envelope:
            ax.plot(t, s["rho"][:, i], "k--", lw=0.9, label=["±ρ", None, None])
            ax.plot(t, -s["rho"][:, i], "k--", lw=0.9)
        if dashed is not None:
            for j, name in enumerate(AXES):
                ax.plot(t, dashed[:, i, j], color=_rgb(AXIS_COLOURS[j]), lw=1.0, ls="--",
                        label=f"{dashed_label}_{name}")
        _mark_end(ax, metrics)
        ax.set_title(f"spacecraft {i + 1}", fontsize=10)
        ax.grid(alpha=0.3)
        if i % cols == 0:
            ax.set_ylabel(f"{ylabel}_{i + 1}")
        if i >= n - cols:
            ax.set_xlabel("t [s]")
    axes[0].legend(fontsize=8, loc="upper right")
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig


def errors_figure(s: dict[str, Array], metrics: dict[str, Any]) -> Any:
    """Figs. 2/12: e_i(t) per agent with the dashed envelope ±rho_i(t)."""
    fig = _per_agent(s, metrics, "e", "e", envelope=True)
    _title(fig, metrics, "neighbourhood errors and performance bounds")
    return fig


def torques_figure(s: dict[str, Array], metrics: dict[str, Any]) -> Any:
    """Figs. 4/13: control torques u_i(t) per agent."""
    fig = _per_agent(s, metrics, "u", "u", envelope=False)
    _title(fig, metrics, "control torques [N m]")
    return fig


def estimate_norms_figure(s: dict[str, Array], metrics: dict[str, Any]) -> Any:
    """Fig. 3: |theta_hat_i(t)| per agent, with |theta| dotted."""
    fig = _figure(1.5, 2)
    ax = fig.subplots()
    norms = np.linalg.norm(s["theta_hat"], axis=-1)
    for i in range(norms.shape[1]):
        ax.plot(s["t"], norms[:, i], color=_rgb(AGENT_COLOURS[i % len(AGENT_COLOURS)]), lw=1.2,
                label=f"|θ̂_{i + 1}|")
    ax.axhline(float(np.linalg.norm(s["theta"])), color="k", ls=":", lw=1.2, label="|θ| (true)")
    _mark_end(ax, metrics)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|θ̂_i|")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    _title(fig, metrics, "norms of the parameter estimates")
    return fig


def estimates_figure(s: dict[str, Array], metrics: dict[str, Any]) -> Any:
    """Figs. 14/15: each parameter's estimate per agent, with its true value dotted."""
    names = [str(v) for v in s.get("theta_names", THETA_NAMES)]
    rows, cols = _grid(len(names))
    fig = _figure(rows, cols)
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False).ravel()
    th = s["theta_hat"]
    for m, name in enumerate(names):
        ax = axes[m]
        for i in range(th.shape[1]):
            ax.plot(s["t"], th[:, i, m], color=_rgb(AGENT_COLOURS[i % len(AGENT_COLOURS)]), lw=1.1,
                    label=f"agent {i + 1}")
        ax.axhline(float(s["theta"][m]), color="k", ls=":", lw=1.4, label="true")
        _mark_end(ax, metrics)
        ax.set_title(name, fontsize=10)
        ax.grid(alpha=0.3)
        if m >= len(names) - cols:
            ax.set_xlabel("t [s]")
    axes[0].legend(fontsize=7, ncol=2)
    _title(fig, metrics, "parameter estimates and true values")
    return fig


def attitudes_figure(s: dict[str, Array], metrics: dict[str, Any]) -> Any:
    """x_i(t) per agent (solid) beside its target x0(t) - c_i of eq. (5) (dashed); c_i = 0 in runs saved
    without formation offsets."""
    c = s["formation"] if "formation" in s else np.zeros(s["q"].shape[1:])
    fig = _per_agent(s, metrics, "q", "x", envelope=False, dashed=target_attitude(s["q_leader"], c),
                     dashed_label="target")
    _title(fig, metrics, "attitudes (MRP, solid) and their targets x0 − c_i (dashed)")
    return fig


ARCSEC_PER_RAD = 180.0 * 3600.0 / np.pi
# A navigation figure per estimated quantity: its series, its columns of nav_3sigma, the unit it is drawn in
# (per SI unit; 1 deg/h is 1 arcsec/s), its symbol and what it shows.
NAVIGATION_FIGURES = {
    "navigation": ("nav_attitude_error", slice(0, 3), ARCSEC_PER_RAD, "δθ", "attitude estimation error [arcsec]"),
    "navigation_bias": ("nav_bias_error", slice(3, 6), ARCSEC_PER_RAD, "δβ", "gyro bias estimation error [deg/h]"),
    "navigation_scale": ("nav_scale_error", slice(6, 9), 1e6, "δs", "gyro scale-factor estimation error [ppm]"),
}


def navigation_figure(s: dict[str, Array], metrics: dict[str, Any], name: str = "navigation") -> Any:
    """An estimator's error per agent (solid; estimate - truth, body axes) within its filter's +-3 sigma
    (dashed): the attitude's (``name`` navigation), the gyro bias's or its scale factor's (NAVIGATION_FIGURES)."""
    key, columns, unit, symbol, what = NAVIGATION_FIGURES[name]
    view = {"t": s["t"], "err": np.asarray(s[key]) * unit}
    three = np.asarray(s["nav_3sigma"])[:, :, columns] * unit
    fig = _per_agent(view, metrics, "err", symbol, envelope=False, dashed=three, dashed_label="3σ")
    for ax in fig.axes:
        for line in [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]:
            ax.plot(line.get_xdata(), -line.get_ydata(), color=line.get_color(), lw=1.0, ls="--")
    _title(fig, metrics, f"{what} (estimate - truth, body axes) and the filter's ±3σ")
    return fig


FIGURES = {"errors": errors_figure, "estimate_norms": estimate_norms_figure, "torques": torques_figure,
           "estimates": estimates_figure, "attitudes": attitudes_figure}


def load_run(run_dir: Path) -> tuple[dict[str, Array], dict[str, Any]]:
    """A run folder's series and metrics, or a PPCError that says what is missing."""
    series = run_dir / files.SERIES_FILE
    for path in (series if series.is_file() else run_dir / files.NPZ_FILE, run_dir / "metrics.json"):
        if not path.is_file():
            raise PPCError(f"plot: {path} is missing; give a folder written by `ppc-mj run ... --out DIR`")
    run = files.load_run(run_dir)
    return {k: v for k, v in run.items() if k not in ("metrics", "scenario")}, run["metrics"]


def plot_run(run_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Write the run's figures as PNGs (default DIR/figures/); returns their paths."""
    series, metrics = load_run(run_dir)
    out_dir = out_dir if out_dir is not None else run_dir / FIGURES_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    navigation = [name for name, (key, *_) in NAVIGATION_FIGURES.items() if key in series]
    figures = {**FIGURES, **{name: partial(navigation_figure, name=name) for name in navigation}}
    for name, make in figures.items():
        path = out_dir / f"{name}.png"
        make(series, metrics).savefig(path, dpi=DPI)
        paths.append(path)
    return paths


def cmd_plot(args: argparse.Namespace) -> int:
    """Figures of a run folder (the command line sends a sweep folder, one with sweep.json, to the sweep's
    figures: outputs do not import the studies)."""
    paths = plot_run(args.dir, args.out)
    for path in paths:
        print(path)
    return 0


def register(subparsers: Any) -> None:
    """Add ``ppc-mj plot``."""
    p = subparsers.add_parser("plot", help="write PNG figures of a run folder (errors with envelopes, estimates, "
                                           "torques) in the style of the paper's")
    p.add_argument("dir", type=Path, metavar="DIR", help="run folder (timeseries.npz, metrics.json) or sweep folder")
    p.add_argument("--out", type=Path, help="folder for a run's PNGs (default DIR/figures/; a sweep's go there always)")
    p.set_defaults(func=cmd_plot)
