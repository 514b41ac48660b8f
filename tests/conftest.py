"""Shared fixtures of the truth-model tests: the paper's inertia, an asymmetric one, random states."""

from __future__ import annotations

import numpy as np
import pytest

from ppc_mj.model import AttitudeModel, inertia_from_theta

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
