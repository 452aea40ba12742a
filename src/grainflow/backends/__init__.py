"""Backends: the only code that launches kernels or allocates their scratch.

A backend implements the methods of :class:`grainflow.backends.cpu.CpuBackend` (neighbour list
layout, force evaluation, the fused update passes of each integrator, spring commit,
statistics); integrators and force terms see only those methods and the records of
:mod:`grainflow.backends.records`, so a CUDA backend (or an MPI halo stage in front of the CPU
one) slots in without changing them. :func:`make_backend` is the one place the choice is made.
"""

from __future__ import annotations

BACKENDS = ("cpu",)


def make_backend(name: str = "cpu", threads: int | None = None, adapt_workers: bool = True):
    """The backend called ``name`` ("cpu"; the CUDA backend is a later issue)."""
    if name == "cpu":
        from .cpu import CpuBackend
        return CpuBackend(threads, adapt_workers=adapt_workers)
    raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {name!r}")
