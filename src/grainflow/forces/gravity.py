"""Gravity as a force term: F = m g [N] on every particle (g [m/s^2], a constant vector)."""

from __future__ import annotations

import numpy as np

from ..jit import body
from ..kernels.records import MASS


@body
def gravity_force(i, props, gravity):
    """m_i g [N] (three components)."""
    m = props[MASS][i]
    return m * gravity[0], m * gravity[1], m * gravity[2]


class GravityTerm:
    """The body force m g of a uniform gravity field ``g`` [m/s^2]. Needs the core field
    ``mass`` only. Particle stage: summed inside the fused particle pass."""

    name = "gravity"
    stage = "particle"
    fields = ()

    def __init__(self, gravity):
        self.gravity = np.ascontiguousarray(gravity, dtype=np.float64).reshape(3)

    def record(self, system) -> tuple:
        return (self.gravity,)
