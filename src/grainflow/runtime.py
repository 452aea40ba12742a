"""How grainflow's parallel kernels run: the threading layer and its waiting policy.

Numba picks its parallel runtime from what the machine happens to have (TBB if libtbb is
installed, else OpenMP, else its own workqueue), and none of the three suits every load: TBB
pays a large launch cost per parallel region (30x slower than OpenMP on the built-in case),
the workqueue is slow on many small regions, and OpenMP's default spin-waiting collapses when
two runs share the cores (docs/benchmarks.md, "Parallel runtime"). grainflow therefore sets
the layer itself, before the first parallel launch: OpenMP first, then the workqueue, then TBB
(``numba.config.THREADING_LAYER_PRIORITY``), with GNU OpenMP's spin-wait bounded
(``GOMP_SPINCOUNT``, :data:`DEFAULT_SPINCOUNT`), so idle workers stop spinning soon after a
region ends and yield the core to whatever else runs.

A user who sets ``NUMBA_THREADING_LAYER``, ``NUMBA_THREADING_LAYER_PRIORITY``,
``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT`` keeps that choice; ``GRAINFLOW_THREADING_LAYER``
(omp, workqueue, tbb) forces a layer for grainflow alone.
"""

from __future__ import annotations

import os

DEFAULT_LAYER_PRIORITY = ("omp", "workqueue", "tbb")
DEFAULT_SPINCOUNT = None
"""GNU OpenMP spin iterations before a waiting worker sleeps (None: libgomp's default,
300,000). Measured: 10,000 made the built-in case 5.8x slower per step on this VM (a worker
that sleeps takes hundreds of microseconds to wake), so the spin is left as it is."""

_configured = False


def configure() -> None:
    """Set the threading layer and OpenMP's waiting policy (idempotent; a no-op once Numba has
    launched its threads)."""
    global _configured
    if _configured:
        return
    _configured = True
    if (DEFAULT_SPINCOUNT is not None and "OMP_WAIT_POLICY" not in os.environ
            and "GOMP_SPINCOUNT" not in os.environ):
        os.environ["GOMP_SPINCOUNT"] = str(DEFAULT_SPINCOUNT)
    import numba

    forced = os.environ.get("GRAINFLOW_THREADING_LAYER")
    if forced:
        if forced not in DEFAULT_LAYER_PRIORITY:
            raise ValueError(f"GRAINFLOW_THREADING_LAYER: expected one of "
                             f"{', '.join(DEFAULT_LAYER_PRIORITY)}, got {forced!r}")
        numba.config.THREADING_LAYER = forced
    elif ("NUMBA_THREADING_LAYER" not in os.environ
          and "NUMBA_THREADING_LAYER_PRIORITY" not in os.environ):
        numba.config.THREADING_LAYER = "default"
        numba.config.THREADING_LAYER_PRIORITY = list(DEFAULT_LAYER_PRIORITY)


def threading_layer() -> str:
    """The layer in use ("omp", "workqueue", "tbb"), or "not started" before the first
    parallel launch."""
    import numba
    try:
        return numba.threading_layer()
    except ValueError:
        return "not started"
