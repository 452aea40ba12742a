"""Cell binning, Verlet neighbour lists with skin and automatic capacity growth, and the
transfer of contact history (keyed by persistent ids) across list rebuilds."""

from .verlet import NeighborList

__all__ = ["NeighborList"]
