"""The registry of orderings: name -> ``fn(x, radius, domain, **options) -> perm``."""

from __future__ import annotations

import numpy as np

from .cell import cell_order
from .kdtree import kdtree_order
from .morton import morton_order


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
