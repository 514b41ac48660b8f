"""The consistency tables and figure of docs/navigation.md: the shipped navigation scenarios
`scenario1_1khz_mekf.yaml` and `scenario1_1khz_mekf_outage.yaml` (scenario 1 at 1 kHz, the shipped
sensors with the gyro's 500 ppm scale factor, the 9-state MEKF), 30 seeds of 60 s each (six spacecraft, so
180 filters per scenario; about ten minutes on 2 shared cores). It prints the filter's consistency (the
full-covariance NEES, per-state normalised errors) and the noise floor `validate` prints beside the
estimation part of e the runs show, then the date and machine, and draws docs/figures/navigation_consistency.png
(one spacecraft's errors against the filter's ±3σ, and the seed-averaged NEES in its 95 % bounds).

    python docs/figures/navigation_consistency.py
"""

from __future__ import annotations

import datetime
import os
import platform
import sys

import numpy as np
from _common import ROOT, SIMULATION, scenario, table
from scipy import stats

import ppc_mj
from ppc_mj.scenario.analysis import noise_floor

MEASURES = (*SIMULATION, "scenarios/navigation")
CHEAP = False  # 60 runs of 60 s: the page names this command, the date and the machine
SEEDS = range(1, 31)
CASES = {"nominal": "navigation/scenario1_1khz_mekf.yaml", "outage": "navigation/scenario1_1khz_mekf_outage.yaml"}
OUTAGE = (10.0, 14.0)  # the outage scenario's window [s]
STATES = ["δθx", "δθy", "δθz", "δβx", "δβy", "δβz", "δsx", "δsy", "δsz"]
FIGURE = ROOT / "docs" / "figures" / "navigation_consistency.png"


def runs(path: str) -> dict[str, np.ndarray]:
    """The navigation series of every seed, stacked (seed, t, agent, ...), and the estimation part of e."""
    out: dict[str, list] = {}
    for seed in SEEDS:
        s = ppc_mj.simulate(ppc_mj.load_scenario(scenario(path), [f"seed={seed}"])).series
        err = np.concatenate([s["nav_attitude_error"], s["nav_bias_error"], s["nav_scale_error"]], axis=-1)
        for key, value in (("err", err), ("three", s["nav_3sigma"]), ("nees", s["nav_nees"][..., 0]),
                           ("est", s["reported_e"] - s["e"])):
            out.setdefault(key, []).append(value)
        print(f"  {path} seed {seed}", file=sys.stderr, flush=True)
    return {"t": s["t"], **{k: np.stack(v) for k, v in out.items()}}


def consistency(r: dict[str, np.ndarray], when: np.ndarray) -> list[str]:
    """NEES mean and variance over the instants ``when`` and filters (9 and 18 for a chi-square of 9), the share
    of instants whose filter-averaged NEES lies in its two-sided 95 % chi-square bounds, and each state's mean
    (e / sigma)^2."""
    nees = r["nees"][:, when]  # (seed, t, agent)
    filters = nees.shape[0] * nees.shape[2]
    mean = nees.mean(axis=(0, 2))
    lo, hi = stats.chi2.ppf([0.025, 0.975], 9 * filters) / filters
    z2 = ((r["err"] / (r["three"] / 3.0)) ** 2)[:, when].mean(axis=(0, 1, 2))
    return [f"{nees.mean():.2f}", f"{nees.var():.1f}", f"{100 * np.mean((mean > lo) & (mean < hi)):.0f} %",
            f"{lo:.2f} … {hi:.2f}", " ".join(f"{v:.2f}" for v in z2)]


def floor_row(name: str, path: str, r: dict[str, np.ndarray]) -> list[str]:
    """What validate prints of the noise floor beside 3 x RMS of the runs' estimation part of e over the second
    half, pooled over the seeds, where the floor is highest, and that ratio over all agents and axes (RMS)."""
    scn = ppc_mj.load_scenario(scenario(path))
    nf = noise_floor(scn)
    late = r["t"] >= 0.5 * scn.duration
    measured = 3.0 * np.sqrt(np.mean(r["est"][:, late] ** 2, axis=(0, 1)))  # (N, 3), pooled over the seeds
    i, c = np.unravel_index(np.argmax(nf.late_by_agent), measured.shape)
    pooled = float(np.sqrt(np.mean((measured / nf.late_by_agent) ** 2)))
    return [name, f"{nf.late:.3g}", f"{nf.steady:.3g}", f"{measured[i, c]:.3g} (agent {i + 1}, {'xyz'[c]})",
            f"{measured[i, c] / nf.late - 1:+.0%}", f"{pooled - 1:+.0%}"]


def figure(results: dict[str, dict[str, np.ndarray]]) -> None:
    """One spacecraft's (seed 1, agent 1) errors within +-3 sigma per state, and the averaged NEES."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 10), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 3, sharex=True)
    r = results["outage"]
    t = r["t"]
    units = [(180 * 3600 / np.pi, "arcsec")] * 3 + [(180 * 3600 / np.pi, "deg/h")] * 3 + [(1e6, "ppm")] * 3
    for k, (scale, unit) in enumerate(units):
        ax = axes.ravel()[k]
        ax.plot(t, scale * r["err"][0, :, 0, k], lw=0.8, color="C0", label="error")
        ax.plot(t, scale * r["three"][0, :, 0, k], "k--", lw=0.8, label="±3σ")
        ax.plot(t, -scale * r["three"][0, :, 0, k], "k--", lw=0.8)
        ax.axvspan(*OUTAGE, color="0.9")
        ax.set_title(f"{STATES[k]} [{unit}]", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax, (name, res) in zip(axes[3, :2], results.items(), strict=True):
        filters = res["nees"].shape[0] * res["nees"].shape[2]
        lo, hi = stats.chi2.ppf([0.025, 0.975], 9 * filters) / filters
        ax.plot(res["t"], res["nees"].mean(axis=(0, 2)), lw=0.8, label=f"NEES, mean of {filters} filters")
        ax.axhspan(lo, hi, color="C2", alpha=0.25, label="95 % bounds")
        ax.set_title(f"{name}: full-covariance NEES (9 states)", fontsize=10)
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[3, 2].set_axis_off()
    fig.suptitle("scenario1_1khz_mekf_outage.yaml, seed 1, spacecraft 1: estimation errors within the filter's "
                 "±3σ (the outage shaded)\nbelow: the NEES averaged over 30 seeds x 6 spacecraft, in its 95 % bounds")
    fig.savefig(FIGURE, dpi=100)


def main() -> None:
    results = {name: runs(path) for name, path in CASES.items()}
    t = results["outage"]["t"]
    rows = [[f"`{CASES['nominal'].split('/')[1]}`", "0-60 s", *consistency(results["nominal"], t >= 0)],
            [f"`{CASES['nominal'].split('/')[1]}`", "0-5 s", *consistency(results["nominal"], t < 5.0)],
            [f"`{CASES['outage'].split('/')[1]}`", "0-60 s", *consistency(results["outage"], t >= 0)],
            [f"`{CASES['outage'].split('/')[1]}`", "10-14 s (outage)",
             *consistency(results["outage"], (t >= OUTAGE[0]) & (t < OUTAGE[1]))]]
    print(table(["scenario", "instants", "NEES mean (9 states)", "its variance", "inside 95 % bounds", "bounds",
                 "mean (e/σ)² per state: δθ xyz, δβ xyz, δs xyz"], rows))
    print()
    print(table(["scenario", "floor, second half (`validate`)", "steady state (`validate`)",
                 "3 x RMS of e's estimation part there", "measured / floor - 1", "over all agents and axes"],
                [floor_row(f"`{path.split('/')[1]}`", path, results[name]) for name, path in CASES.items()]))
    figure(results)
    print(f"\n(`python docs/figures/navigation_consistency.py`, {datetime.date.today().isoformat()}, "
          f"{platform.machine()} {platform.system()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"wrote {FIGURE.relative_to(ROOT)})")


if __name__ == "__main__":
    main()
