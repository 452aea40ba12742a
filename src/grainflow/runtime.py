"""How grainflow's parallel kernels run: the threading layer and its waiting policy.

Numba picks its parallel runtime from what the machine happens to have (TBB if libtbb is
installed, else OpenMP, else its own workqueue), and none of the three suits every load: TBB
pays a large launch cost per parallel region (30x slower than OpenMP on the built-in case),
the workqueue is slow on many small regions, and OpenMP's default spin-waiting collapses when
two runs share the cores (docs/benchmarks.md, "Parallel runtime"). grainflow therefore sets
the layer itself, before the first parallel launch: OpenMP first, then the workqueue, then TBB
(``numba.config.THREADING_LAYER_PRIORITY``), with GNU OpenMP's spin-wait bounded
(``GOMP_SPINCOUNT``, :data:`DEFAULT_SPINCOUNT`), so a waiting worker stops spinning soon
and yields the core to whatever else runs (its partner included).

A user who sets ``NUMBA_THREADING_LAYER``, ``NUMBA_THREADING_LAYER_PRIORITY``,
``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT`` keeps that choice; ``GRAINFLOW_THREADING_LAYER``
(omp, workqueue, tbb) forces a layer for grainflow alone.
"""

from __future__ import annotations

import os

DEFAULT_LAYER_PRIORITY = ("omp", "workqueue", "tbb")
DEFAULT_SPINCOUNT = 30000
"""GNU OpenMP spin iterations before a waiting worker sleeps (libgomp's default: 300,000).

A worker that reaches a parallel region's end before its partner spins there. Alone, the spin
is what makes the next region start at once; when other processes want the cores it burns the
worker's share of a core, and where the partner waits for that same core the region stalls
until the spinner's time slice ends. 300,000 spins last 9 ms on this VM, longer than a time
slice (about 3 ms); 30,000 last 1 ms (``benchmarks/spin_time.py``), longer than the gaps
between the regions of a run of steps (microseconds), so an idle machine's steps keep their
workers awake. Measured (``benchmarks/dynamic_passes.py``, two threads beside two busy loops,
the chooser off; docs/benchmarks.md, "Twenty-first session"): at the default spin the threads
got their 50 % of a core each and turned a third of it into work (the 1e4 bed); 30,000 spins
ran the loaded built-in case 2.1x, the 1e4 bed 2.6x (in one round of two 1.0x) and the 1e5
bed 1.7x faster, while idle the runs stayed within the VM's noise (0.00-0.01 sleeps per step
on the built-in case and the 1e4 gas). An earlier engine with several times more Python per
step had measured 10,000 spins 5.8x slower on the built-in case; today's runs it at 0.94x."""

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
