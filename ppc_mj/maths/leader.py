"""Virtual leader trajectories x0(t) with analytic first and second derivatives: a spacecraft's in MRP (P = 3),
a chain's in its joint coordinates (P joints).

A leader's width is its vectors' length: ``cone`` is an attitude (three MRP coordinates), ``multisine`` and
``constant`` take the width of the agents they lead (``width`` says what a leader holds, ``fitted(p)`` the
leader with every vector of width p, an omitted phase or offset as zeros).

Each leader type is a frozen dataclass registered in ``LEADERS`` under the name a scenario's
``leader.type`` gives; its fields are the scenario keys (the scenario schema's model of it,
``scenario.fields.params_model``, checks the range each field's metadata declares; ``doc`` is the key's
description in the JSON Schema), so a new leader is one class in this file.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from ..registry import Registry
from .attitude import Array

LEADERS: Registry[type] = Registry("leader type")
Vector = tuple[float, ...]  # one number per coordinate of x (three for a spacecraft's MRP, P for a chain)
# Allowed ranges of the leader's keys. An MRP of magnitude 100 is a rotation of 355 degrees, so larger
# amplitudes say nothing new; 1000 rad/s is far beyond any attitude manoeuvre and keeps x0_ddot finite.
MAX_MRP = 100.0
MAX_FREQUENCY = 1000.0  # [rad/s]
MRP = {"min": -MAX_MRP, "max": MAX_MRP}
FREQUENCY = {"min": -MAX_FREQUENCY, "max": MAX_FREQUENCY}


@LEADERS.register("cone")
@dataclass(frozen=True)
class Cone:
    """Section 4 leader: x0 = scale [sin a_s cos a_c, sin a_s sin a_c, cos a_s] with
    a_s = aperture sin(w t), a_c = aperture cos(w t); scale = tan(pi/4) = 1 in the paper."""

    aperture: float = field(default=np.pi / 6, metadata={"min": 0.0, "max": np.pi, "doc": "a [rad]"})
    frequency: float = field(default=0.1, metadata={**FREQUENCY, "doc": "w [rad/s]"})
    scale: float = field(default=1.0, metadata={**MRP, "doc": "The MRP norm of the cone's axis"})

    width = 3  # an attitude's MRP

    def fitted(self, p: int) -> Cone:
        """The cone itself: it is an attitude (p must be 3, which ``scenario.build`` checks)."""
        return self

    def evaluate(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """(x0, x0_dot, x0_ddot), each of shape t.shape + (3,)."""
        t = np.asarray(t, dtype=float)
        a, w = self.aperture, self.frequency
        al, be = a * np.sin(w * t), a * np.cos(w * t)
        al1, be1 = w * be, -w * al  # derivatives of the two angles
        al2, be2 = -w * w * al, -w * w * be
        sa, ca, sb, cb = np.sin(al), np.cos(al), np.sin(be), np.cos(be)
        x = np.stack([sa * cb, sa * sb, ca], -1)
        xd = np.stack([ca * cb * al1 - sa * sb * be1, ca * sb * al1 + sa * cb * be1, -sa * al1], -1)
        sq = al1**2 + be1**2
        xdd = np.stack(
            [
                -sa * cb * sq - 2 * ca * sb * al1 * be1 + ca * cb * al2 - sa * sb * be2,
                -sa * sb * sq + 2 * ca * cb * al1 * be1 + ca * sb * al2 + sa * cb * be2,
                -ca * al1**2 - sa * al2,
            ],
            -1,
        )
        return self.scale * x, self.scale * xd, self.scale * xdd


@dataclass(frozen=True)
class SineTerm:
    """One sinusoid per coordinate: amplitude_j sin(frequency_j t + phase_j)."""

    amplitude: Vector = field(metadata={**MRP, "doc": "Per coordinate (a spacecraft's MRP axis, a chain's joint: "
                                                      "[rad], or [m] for a slide joint)"})
    frequency: Vector = field(metadata={**FREQUENCY, "doc": "Per coordinate [rad/s]"})
    phase: Vector = field(default=(), metadata={"min": -1e6, "max": 1e6, "doc": "Per coordinate [rad] (default: "
                                                                              "zeros)"})


@LEADERS.register("multisine")
@dataclass(frozen=True)
class MultiSine:
    """Persistently exciting leader: x0_j(t) = offset_j + sum_k amplitude_kj sin(frequency_kj t + phase_kj), one
    coordinate j per axis of a spacecraft's MRP or per joint of a chain."""

    terms: tuple[SineTerm, ...] = field(metadata={"doc": "The sine terms added to the offset, at least one"})
    offset: Vector = field(default=(), metadata={**MRP, "doc": "Per coordinate (default: zeros)"})

    @property
    def width(self) -> int:
        """The number of coordinates: the first term's amplitudes."""
        return len(self.terms[0].amplitude)

    def fitted(self, p: int) -> MultiSine:
        """The leader with an omitted phase or offset as p zeros (the widths are ``scenario.build``'s to check)."""
        zeros = (0.0,) * p
        terms = tuple(replace(term, phase=term.phase or zeros) for term in self.terms)
        return replace(self, terms=terms, offset=self.offset or zeros)

    def evaluate(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """(x0, x0_dot, x0_ddot), each of shape t.shape + (P,)."""
        t = np.asarray(t, dtype=float)[..., None, None]
        A, w, p = (np.asarray([getattr(term, k) for term in self.terms], dtype=float)
                   for k in ("amplitude", "frequency", "phase"))
        arg = w * t + p
        x = np.asarray(self.offset) + (A * np.sin(arg)).sum(-2)
        xd = (A * w * np.cos(arg)).sum(-2)
        xdd = -(A * w * w * np.sin(arg)).sum(-2)
        return x, xd, xdd


@LEADERS.register("constant")
@dataclass(frozen=True)
class Constant:
    """A leader holding one state: an attitude (MRP) or a chain's joint positions."""

    value: Vector = field(default=(), metadata={**MRP, "doc": "The leader's x0 (default: zeros)"})

    @property
    def width(self) -> int:
        """The number of coordinates given (0: zeros of the agents' width)."""
        return len(self.value)

    def fitted(self, p: int) -> Constant:
        """The leader with an omitted value as p zeros."""
        return replace(self, value=self.value or (0.0,) * p)

    def evaluate(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """(x0, 0, 0), each of shape t.shape + (P,)."""
        t = np.asarray(t, dtype=float)
        x = np.broadcast_to(np.asarray(self.value, dtype=float), t.shape + (len(self.value),)).copy()
        return x, np.zeros_like(x), np.zeros_like(x)


class Leader(Protocol):
    """What the loop needs of a leader: x0(t) with its first two derivatives, and its width."""

    def evaluate(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """(x0, x0_dot, x0_ddot), each of shape t.shape + (P,)."""
        ...

    def fitted(self, p: int) -> Leader:
        """The leader for agents of width p (omitted vectors as zeros)."""
        ...
