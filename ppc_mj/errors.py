"""Typed errors. Each message names where the problem is and what to change."""

from __future__ import annotations


class PPCError(Exception):
    """Base class of every error this package raises on purpose."""


class ScenarioError(PPCError, ValueError):
    """A scenario file or override is invalid; the message starts with the key path."""


class ModelError(PPCError, ValueError):
    """A physical model parameter is impossible (e.g. an inertia that is not a rigid body's)."""


class GraphError(ScenarioError):
    """A communication graph breaks Assumption A or refers to agents that do not exist."""
