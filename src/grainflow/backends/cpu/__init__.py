"""The CPU backend (Numba, OpenMP threads)."""

from .backend import CpuBackend, MeshSlotOverflow

__all__ = ["CpuBackend", "MeshSlotOverflow"]
