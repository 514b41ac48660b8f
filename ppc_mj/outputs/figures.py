"""Static figures of a run in the style of the paper's (``ppc-mj plot DIR``), from DIR/timeseries.h5 (or .npz)
and DIR/metrics.json, as PNGs in DIR/figures/ (matplotlib, the optional ``plot`` extra, Agg canvas).

errors.png     neighbourhood errors e_i (red, green, blue) inside dashed ±rho_i, one panel per agent (Figs. 2, 12)
estimate_norms.png   |theta_hat_i| per agent against |theta| (Fig. 3), when the controller reports estimates
torques.png    control torques u_i, one panel per agent (Figs. 4, 13)
estimates.png  each estimated parameter per agent against its true value, dotted (Figs. 14, 15), likewise
attitudes.png  each spacecraft's attitude x_i (MRP) beside its target x0 - c_i of eq. (5), dashed (a chain's run:
               joints.png, its joint positions beside x0 - c_i; its panels name the joints, e.g. e_shoulder)
navigation.png, navigation_bias.png, navigation_scale.png   with navigation: the estimator's attitude, gyro
               bias and scale-factor errors per agent within the filter's dashed ±3 sigma
wheel_speed.png, wheel_torque.png, panel_deflection.png, angular_momentum.png   the hardware's series it has
diagnostic_<name>.png   each series the controller declares, one panel per agent, one line per component
A run that ended early has its end marked in every panel. Every panel's time axis spans the run's samples, in
the unit its length reads best in (ms, s, min or h).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from ..controllers.base import DIAGNOSTICS
from ..errors import PPCError
from ..loop.log import HARDWARE_SERIES, RESERVED, series_name
from ..maths.attitude import Array
from ..maths.formation import target_attitude
from ..maths.model import THETA_NAMES
from . import files
from .recording import AGENT_COLOURS, AXES, AXIS_COLOURS, SERIES_TITLES

FIGURES_DIR = "figures"
DPI = 120
PANEL_SIZE = (4.2, 2.6)  # [in] of one panel
# (longest span [s] shown in the unit, seconds per unit, unit): a 50 ms run reads in ms, an hour in min
TIME_UNITS = ((1.0, 1e-3, "ms"), (1200.0, 1.0, "s"), (12 * 3600.0, 60.0, "min"), (math.inf, 3600.0, "h"))
MAX_LEGEND = 12  # components of a series beyond which its panels get no legend


@dataclass(frozen=True)
class TimeAxis:
    """The time axis every panel of a run's figures shares: its samples' span (to the end of a run that
    stopped early, so that its end mark shows) in the unit that suits the span."""

    scale: float  # [s] per unit
    unit: str
    lo: float  # [unit]
    hi: float

    @classmethod
    def of(cls, t: Array, metrics: dict[str, Any]) -> TimeAxis:
        t0, t1 = float(t[0]), float(t[-1])
        if metrics.get("status", "completed") != "completed" and metrics.get("end_time") is not None:
            t1 = max(t1, float(metrics["end_time"]))
        _, scale, unit = next(u for u in TIME_UNITS if t1 - t0 < u[0])
        lo, hi = t0 / scale, t1 / scale
        if hi <= lo:  # one sample: a unit either side of it
            lo, hi = lo - 1.0, hi + 1.0
        return cls(scale, unit, lo, hi)

    def apply(self, ax: Any, label: bool = True) -> None:
        """Limits, plain tick labels (no offset) and, with ``label``, the axis title."""
        ax.set_xlim(self.lo, self.hi)
        ax.ticklabel_format(axis="x", useOffset=False)
        if label:
            ax.set_xlabel(f"t [{self.unit}]")


def _style(t: Array) -> dict[str, Any]:
    """Line options: a single sample is drawn as a dot (a line through one point is invisible)."""
    return {"marker": "o", "ms": 3} if len(t) == 1 else {}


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


def _mark_end(ax: Any, metrics: dict[str, Any], time: TimeAxis) -> None:
    status = metrics.get("status", "completed")
    if status != "completed" and metrics.get("end_time") is not None:
        ax.axvline(metrics["end_time"] / time.scale, color="m", lw=1.2, ls="-.", label=f"run stopped ({status})")


def _title(fig: Any, metrics: dict[str, Any], what: str) -> None:
    status = metrics.get("status", "?")
    end = f" at t = {metrics['end_time']:.4g} s" if status != "completed" and metrics.get("end_time") else ""
    fig.suptitle(f"{metrics.get('scenario', 'run')}: {what} ({status}{end})")


def coordinates(s: dict[str, Array]) -> tuple[str, ...]:
    """The names of x's coordinates in a run's series: a chain's joints (``coordinate_names``), else a
    spacecraft's axes x, y, z."""
    return tuple(str(v) for v in s["coordinate_names"]) if "coordinate_names" in s else AXES


def _per_agent(s: dict[str, Array], metrics: dict[str, Any], key: str, ylabel: str, envelope: bool,
               dashed: Array | None = None, dashed_label: str = "", components: tuple[str, ...] | None = None) -> Any:
    """One panel per agent of series ``key``: its components named ``components`` (default: x's coordinates,
    ``coordinates``) in the axes' colours (x, y, z) or, for a chain's joints, matplotlib's colour cycle, or,
    when they are not that many, ``key[m]`` in that cycle."""
    time = TimeAxis.of(s["t"], metrics)
    t, y, style = s["t"] / time.scale, s[key], _style(s["t"])
    n, width = y.shape[1], y.shape[2]
    components = coordinates(s) if components is None else components
    who = "agent" if "coordinate_names" in s else "spacecraft"
    if len(components) == width:
        labels = [f"{ylabel}_{c}" for c in components]
        colours = ([_rgb(c) for c in AXIS_COLOURS] if components == AXES else
                   [f"C{m % 10}" for m in range(width)])
    else:
        components = tuple(str(m) for m in range(width))
        labels, colours = [f"{ylabel}[{m}]" for m in range(width)], [f"C{m % 10}" for m in range(width)]
    rows, cols = _grid(n)
    fig = _figure(rows, cols)
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False).ravel()
    for i in range(n):
        ax = axes[i]
        for j, label in enumerate(labels):
            ax.plot(t, y[:, i, j], color=colours[j], lw=1.2, label=label, **style)
        if envelope:
            ax.plot(t, s["rho"][:, i], "k--", lw=0.9, label=["±ρ"] + [None] * (s["rho"].shape[2] - 1), **style)
            ax.plot(t, -s["rho"][:, i], "k--", lw=0.9, **style)
        if dashed is not None:
            for j, name in enumerate(components[:dashed.shape[2]]):
                ax.plot(t, dashed[:, i, j], color=colours[j], lw=1.0, ls="--", label=f"{dashed_label}_{name}",
                        **style)
        _mark_end(ax, metrics, time)
        ax.set_title(f"{who} {i + 1}", fontsize=10)
        ax.grid(alpha=0.3)
        if i % cols == 0:
            ax.set_ylabel(f"{ylabel}_{i + 1}")
        time.apply(ax, label=i >= n - cols)
    if width <= MAX_LEGEND:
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
    """Figs. 4/13: control torques u_i(t) per agent (a spacecraft's body torques, a chain's joint torques)."""
    fig = _per_agent(s, metrics, "u", "u", envelope=False)
    _title(fig, metrics, "joint torques [N m]" if "coordinate_names" in s else "control torques [N m]")
    return fig


def estimate_norms_figure(s: dict[str, Array], metrics: dict[str, Any]) -> Any:
    """Fig. 3: |theta_hat_i(t)| per agent, with |theta| dotted."""
    time = TimeAxis.of(s["t"], metrics)
    fig = _figure(1.5, 2)
    ax = fig.subplots()
    norms = np.linalg.norm(s["theta_hat"], axis=-1)
    for i in range(norms.shape[1]):
        ax.plot(s["t"] / time.scale, norms[:, i], color=_rgb(AGENT_COLOURS[i % len(AGENT_COLOURS)]), lw=1.2,
                label=f"|θ̂_{i + 1}|", **_style(s["t"]))
    ax.axhline(float(np.linalg.norm(s["theta"])), color="k", ls=":", lw=1.2, label="|θ| (true)")
    _mark_end(ax, metrics, time)
    time.apply(ax)
    ax.set_ylabel("|θ̂_i|")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    _title(fig, metrics, "norms of the parameter estimates")
    return fig


def estimates_figure(s: dict[str, Array], metrics: dict[str, Any]) -> Any:
    """Figs. 14/15: each parameter's estimate per agent, with its true value dotted."""
    names = [str(v) for v in s.get("theta_names", THETA_NAMES)]
    time = TimeAxis.of(s["t"], metrics)
    rows, cols = _grid(len(names))
    fig = _figure(rows, cols)
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False).ravel()
    th = s["theta_hat"]
    for m, name in enumerate(names):
        ax = axes[m]
        for i in range(th.shape[1]):
            ax.plot(s["t"] / time.scale, th[:, i, m], color=_rgb(AGENT_COLOURS[i % len(AGENT_COLOURS)]), lw=1.1,
                    label=f"agent {i + 1}", **_style(s["t"]))
        ax.axhline(float(s["theta"][m]), color="k", ls=":", lw=1.4, label="true")
        _mark_end(ax, metrics, time)
        ax.set_title(name, fontsize=10)
        ax.grid(alpha=0.3)
        time.apply(ax, label=m >= len(names) - cols)
    axes[0].legend(fontsize=7, ncol=2)
    _title(fig, metrics, "parameter estimates and true values")
    return fig


def attitudes_figure(s: dict[str, Array], metrics: dict[str, Any]) -> Any:
    """x_i(t) per agent (solid) beside its target x0(t) - c_i of eq. (5) (dashed); c_i = 0 in runs saved
    without formation offsets."""
    c = s["formation"] if "formation" in s else np.zeros(s["q"].shape[1:])
    if "coordinate_names" in s:  # a chain's joint positions: the target is x0 - c_i itself
        fig = _per_agent(s, metrics, "q", "x", envelope=False, dashed=s["q_leader"][:, None, :] - c,
                         dashed_label="target")
        _title(fig, metrics, "joint positions [rad] (solid) and their targets x0 − c_i (dashed)")
        return fig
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


def series_figure(s: dict[str, Array], metrics: dict[str, Any], name: str, what: str) -> Any:
    """Any per-agent series (a hardware series, a diagnostic the controller declares): one panel per agent,
    one line per component."""
    fig = _per_agent(s, metrics, name, name, envelope=False, components=())
    _title(fig, metrics, what)
    return fig


FIGURES = {"errors": errors_figure, "estimate_norms": estimate_norms_figure, "torques": torques_figure,
           "estimates": estimates_figure, "attitudes": attitudes_figure}
ESTIMATE_FIGURES = ("estimate_norms", "estimates")  # drawn when the controller reported some estimate
# Per-agent series every run may have that are no controller's own (the standard diagnostics' series included).
STANDARD_SERIES = RESERVED | {series_name(d) for d in DIAGNOSTICS}
Figure = Callable[[dict[str, Array], dict[str, Any]], Any]


def declared_diagnostics(series: dict[str, Array]) -> list[str]:
    """The series of a run that its controller declared (``diagnostics = {"name": width}``), in log order."""
    return [k for k in series if k not in STANDARD_SERIES and np.ndim(series[k]) == 3]


def figures_for(series: dict[str, Array]) -> dict[str, Figure]:
    """The figures a run's series make, by file name: FIGURES (the estimates' only when the controller reported
    an estimate), the navigation's, one per hardware series and one per declared diagnostic."""
    estimates = bool(np.isfinite(series["theta_hat"]).any())
    out: dict[str, Figure] = {k: f for k, f in FIGURES.items() if estimates or k not in ESTIMATE_FIGURES}
    if "coordinate_names" in series:  # a chain's: its joints, not attitudes
        out = {("joints" if k == "attitudes" else k): f for k, f in out.items()}
    for name, (key, *_) in NAVIGATION_FIGURES.items():
        if key in series:
            out[name] = partial(navigation_figure, name=name)
    for name in HARDWARE_SERIES:
        if name in series:
            out[name] = partial(series_figure, name=name, what=SERIES_TITLES[name])
    for name in declared_diagnostics(series):
        out[f"diagnostic_{name}"] = partial(series_figure, name=name, what=f"{name}, as the controller declares it")
    return out


def load_run(run_dir: Path) -> tuple[dict[str, Array], dict[str, Any]]:
    """A run folder's series and metrics, or a PPCError that says what is missing."""
    series = run_dir / files.SERIES_FILE
    for path in (series if series.is_file() else run_dir / files.NPZ_FILE, run_dir / "metrics.json"):
        if not path.is_file():
            raise PPCError(f"plot: {path} is missing; give a folder written by `ppc-mj run ... --out DIR`")
    run = files.load_run(run_dir)
    if len(run["t"]) == 0:
        raise PPCError(f"plot: {run_dir} holds no logged sample (the run ended before its first log instant)")
    return {k: v for k, v in run.items() if k not in ("metrics", "scenario")}, run["metrics"]


def plot_run(run_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Write the run's figures as PNGs (default DIR/figures/, see ``figures_for``); returns their paths."""
    series, metrics = load_run(run_dir)
    out_dir = out_dir if out_dir is not None else run_dir / FIGURES_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, make in figures_for(series).items():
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
