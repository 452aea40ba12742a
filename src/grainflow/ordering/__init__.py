"""Spatial reordering of particle memory (issue 5).

An ordering is a function ``fn(x, radius, domain, **options) -> perm`` from positions x [m]
(n, 3), radii [m] and the :class:`~grainflow.geometry.domain.Domain` to a permutation:
new index k holds old index perm[k], as :meth:`Simulation.permute` takes it. Registry:

- ``none``: the identity (keep the insertion order);
- ``cell``: row-major order of the neighbour-grid cells (AMReX / MFiX; the baseline);
- ``morton``: Z-order of a uniform grid of about one mean diameter (:mod:`.morton`);
- ``morton-kdtree``: Z-order inside the leaves of a median-split kD-tree (:mod:`.kdtree`).

:class:`ReorderPolicy` / :func:`install` apply one of them (or ``auto``, which times the
candidates on the running system) during a run; see docs/reordering.md.
"""

from __future__ import annotations

from .cell import cell_order
from .kdtree import kdtree_leaves, kdtree_order
from .morton import morton_code, morton_order, radix_argsort
from .policy import ReorderPolicy, Reorderer, install, uninstall
from .registry import METHODS, ORDERINGS, identity_order, ordering

__all__ = ["ORDERINGS", "METHODS", "ordering", "identity_order", "cell_order", "uninstall", "morton_order",
           "kdtree_order", "kdtree_leaves", "morton_code", "radix_argsort", "ReorderPolicy",
           "Reorderer", "install"]
