"""How long a waiting OpenMP worker spins before it sleeps: the worker thread's CPU time
[ms] during a 50 ms pause of the main thread after a parallel region (median of 20), for the
``GOMP_SPINCOUNT`` in the environment (docs/benchmarks.md, "Twenty-first session").

    for s in 300000 100000 30000 10000; do GOMP_SPINCOUNT=$s python benchmarks/spin_time.py; done
"""
import os
import sys
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange

sys.path.insert(0, str(Path(__file__).resolve().parent))
from throughput import thread_schedstats  # noqa: E402


@njit(parallel=True)
def region(a):
    for i in prange(a.size):
        a[i] += 1.0


def worker_cpu_ms(pause: float = 0.05, repeats: int = 20) -> float:
    """Median CPU time [ms] of the threads other than the main one during ``pause`` [s]
    after a two-thread region."""
    a = np.zeros(1000)
    numba.set_num_threads(2)
    region(a)
    main = str(os.getpid())
    burn = []
    for _ in range(repeats):
        region(a)
        r0 = thread_schedstats()
        time.sleep(pause)
        r1 = thread_schedstats()
        burn.append(sum(r1[t][0] - r0.get(t, (0, 0, 0))[0] for t in r1 if t != main) * 1e-6)
    return sorted(burn)[repeats // 2]


if __name__ == "__main__":
    print(os.environ.get("GOMP_SPINCOUNT"), "worker CPU [ms] during a 50 ms pause after a "
          f"region: median {worker_cpu_ms():.3f}")
