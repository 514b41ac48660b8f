"""The spacecraft's Lagrangian attitude model (eq. 20), importable here as before: it lives with the rest of
the spacecraft kind of agent in ``ppc_mj.agents.spacecraft``."""

from __future__ import annotations

from ..agents.spacecraft import (
    CORIOLIS_FORMS,
    DEFAULT_MASS,
    MIN_MOMENT,
    MIN_MOMENT_RATIO,
    MODEL_PATH,
    THETA_NAMES,
    AttitudeModel,
    check_inertia,
    closed_form_coriolis,
    closed_form_mass_matrix,
    closed_form_paper_regressor,
    inertia_from_theta,
    regressor_from_tensors,
    theta_from_inertia,
)

__all__ = ["CORIOLIS_FORMS", "DEFAULT_MASS", "MIN_MOMENT", "MIN_MOMENT_RATIO", "MODEL_PATH", "THETA_NAMES",
           "AttitudeModel", "check_inertia", "closed_form_coriolis", "closed_form_mass_matrix",
           "closed_form_paper_regressor", "inertia_from_theta", "regressor_from_tensors", "theta_from_inertia"]
