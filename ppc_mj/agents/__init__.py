"""Kinds of agent (``base.AgentKind``): the spacecraft of the paper's case study and fixed-base kinematic
chains from MJCF files. A kind declares what differs between agents of eq. (1) and nothing else; adding a
kind is one new module here, which registers itself in ``AGENT_KINDS``."""

from __future__ import annotations

from . import chain, spacecraft
from .base import AGENT_KINDS, MODELS_DIR, AgentKind, LagrangianModel, kappa, mass_matrix_of

__all__ = ["AGENT_KINDS", "MODELS_DIR", "AgentKind", "LagrangianModel", "chain", "kappa", "mass_matrix_of",
           "spacecraft"]
