"""The one place that decides how kernel code is compiled.

``body`` marks a loop body or a physics function: pure, scalar, free of NumPy allocation and
Python objects, so the same source can be compiled for the CPU (here) and later for a
numba-cuda device function. ``cpu_launcher`` marks a CPU loop that wraps bodies in ``prange``.
"""

from numba import njit

body = njit(cache=True, inline="always", fastmath=False, error_model="numpy")
"""Decorator for scalar device-agnostic functions (contact laws, per-particle updates)."""


def cpu_launcher(fn):
    """Decorator for CPU launchers: parallel loops over particles or chunks of particles."""
    return njit(cache=True, parallel=True, fastmath=False, error_model="numpy")(fn)


def cpu_serial(fn):
    """Decorator for serial CPU helpers (sorting, lookups) that gain nothing from threads."""
    return njit(cache=True, fastmath=False, error_model="numpy")(fn)
