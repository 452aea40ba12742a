"""Periodic-box helpers shared by neighbour search and contact kernels."""

import math

from ..jit import body


@body
def minimum_image(d, length, periodic):
    """Shortest periodic image of a separation component d [m] in a box of the given length [m]."""
    if periodic:
        return d - length * math.floor(d / length + 0.5)
    return d
