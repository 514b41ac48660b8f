"""Shared fixtures of the truth-model tests: the paper's inertia, an asymmetric one, random states."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ppc_mj.maths.model import AttitudeModel, inertia_from_theta

# Section 4 of the paper, THETA_NAMES order (Jxx, Jyy, Jzz, Jxy, Jxz, Jyz).
PAPER_THETA = np.array([4.0, 3.5, 4.5, 0.5, 0.25, 0.35])


@pytest.fixture(scope="session")
def theta() -> np.ndarray:
    """The paper's true inertia parameters."""
    return PAPER_THETA.copy()


@pytest.fixture(scope="session")
def J(theta) -> np.ndarray:
    """The paper's inertia matrix."""
    return inertia_from_theta(theta)


@pytest.fixture(scope="session")
def model(theta) -> AttitudeModel:
    """The Pinocchio-backed attitude model with the paper's inertia (read-only in tests)."""
    return AttitudeModel(theta)


@pytest.fixture
def random_mrp():
    """``random_mrp(rng, n)``: n MRPs with random axes and |q| uniform in (0.05, 3), so that about two
    thirds lie on the |q| > 1 branch (rotations beyond 180 degrees)."""

    def draw(rng: np.random.Generator, n: int) -> np.ndarray:
        axis = rng.normal(size=(n, 3))
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        return axis * rng.uniform(0.05, 3.0, size=(n, 1))

    return draw


# --- scenarios built from the paper's data (Section 4, see PAPER-NOTES.md) -------------------------
PAPER_GRAPHS = {
    1: {1: [0, 2, 6], 2: [1, 3], 3: [2, 4], 4: [0, 3, 5], 5: [4, 6], 6: [1, 5]},  # undirected (Fig. 1)
    2: {1: [0, 6], 2: [1], 3: [2], 4: [3], 5: [4], 6: [5]},  # directed ring
}
PAPER_LEADER_FREQUENCY = {1: 0.1, 2: 1.0}  # [rad/s]


def paper_raw(number: int = 1, overrides: dict | None = None) -> dict:
    """A raw scenario mapping of the paper's scenario 1 or 2 at 1 kHz (RK4, 1 ms, reference backend),
    with ``{"key.path": value}`` overrides applied (intermediate mappings are created)."""
    raw = {
        "name": f"paper{number}",
        "duration": 1.0,
        "timestep": 0.001,
        "integrator": "RK4",
        "control_rate": 1000.0,
        "log_rate": 100.0,
        "seed": 1,
        "spacecraft": {
            "count": 6,
            "inertia": dict(zip(("xx", "yy", "zz", "xy", "xz", "yz"), PAPER_THETA.tolist(), strict=True)),
            "mass": 10.0,
            "initial_attitude": {"random": {"around": "leader", "max_angle_deg": 40.0}},
            "initial_rate": {"zeros": True},
        },
        "leader": {"type": "cone", "aperture": float(np.pi / 6), "frequency": PAPER_LEADER_FREQUENCY[number],
                   "scale": 1.0},
        "graph": {"neighbors": {i: list(js) for i, js in PAPER_GRAPHS[number].items()}, "offsets": {}},
        "controller": {
            "type": "ppc",
            "backend": "reference",
            "gains": {"kp": 1.0, "kv": 4.0, "Gamma": 0.06, "gamma": 1.0},
            "performance": {"decay": 0.16, "rho_inf": 0.01, "rho0": "auto"},
            "initial_estimate": {"relative_error": 0.5},
        },
    }
    for path, value in (overrides or {}).items():
        *parents, last = path.split(".")
        node = raw
        for key in parents:
            node = node.setdefault(key, {})
        node[last] = value
    return raw


@pytest.fixture(scope="session")
def paper_scenario():
    """``paper_scenario(number, {"key.path": value, ...})``: the validated Scenario of ``paper_raw``."""
    from ppc_mj.api import scenario_from_dict

    def build(number: int = 1, overrides: dict | None = None):
        return scenario_from_dict(paper_raw(number, overrides))

    return build


def fastest_backend() -> str:
    """The compiled PPC backend where it exists, else the NumPy reference (for the long runs)."""
    import importlib.util

    return "fast" if importlib.util.find_spec("ppc_mj.controllers.ppc_fast") else "reference"


@pytest.fixture
def baseline_inputs():
    """Fixed states of six agents (|x| < 0.6), the leader's x0 and derivatives, and estimates."""
    rng = np.random.default_rng(501)
    x = rng.uniform(-0.6, 0.6, (6, 3)) / np.sqrt(3)
    xd, x0d, x0dd = rng.normal(scale=0.3, size=(3, 6, 3))
    x0 = np.array([0.3, -0.2, 0.5])
    theta_hat0 = PAPER_THETA * (1.0 + rng.uniform(-0.5, 0.5, (6, 6)))
    return x, xd, x0, x0d[0], x0dd[0], theta_hat0


# --- the example controller installed as a distribution ------------------------------------------
@pytest.fixture
def example_entry_point(tmp_path: Path, monkeypatch) -> str:
    """examples/pd_consensus.py installed on sys.path as package ``pdpkg``, which registers ``PDConsensus``
    in the entry-point group ppc_mj.controllers as ``pd``; returns that name."""
    site = tmp_path / "site"
    (site / "pdpkg").mkdir(parents=True)
    example = Path(__file__).resolve().parents[1] / "examples" / "pd_consensus.py"
    (site / "pdpkg" / "__init__.py").write_text(example.read_text())
    info = site / "pdpkg-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: pdpkg\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[ppc_mj.controllers]\npd = pdpkg:PDConsensus\n")
    monkeypatch.syspath_prepend(str(site))
    return "pd"
