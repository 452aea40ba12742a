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

import numpy as np

from .cell import cell_order
from .kdtree import kdtree_leaves, kdtree_order
from .morton import morton_code, morton_order, radix_argsort


def identity_order(x: np.ndarray, radius: np.ndarray, domain, **_) -> np.ndarray:
    """The identity permutation (no reordering)."""
    return np.arange(x.shape[0], dtype=np.int64)


ORDERINGS = {
    "none": identity_order,
    "cell": cell_order,
    "morton": morton_order,
    "morton-kdtree": kdtree_order,
}
METHODS = tuple(ORDERINGS) + ("auto",)


def ordering(method: str):
    """The ordering function registered as ``method``."""
    try:
        return ORDERINGS[method]
    except KeyError:
        raise ValueError(f"unknown ordering '{method}'; known: {', '.join(ORDERINGS)}") from None


from .policy import ReorderPolicy, Reorderer, install  # noqa: E402

__all__ = ["ORDERINGS", "METHODS", "ordering", "identity_order", "cell_order", "morton_order",
           "kdtree_order", "kdtree_leaves", "morton_code", "radix_argsort", "ReorderPolicy",
           "Reorderer", "install"]
