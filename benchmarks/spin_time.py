"""How long a waiting OpenMP worker spins before it sleeps: the worker thread's CPU time
[ms] during a 50 ms pause of the main thread after a parallel region (median of 20), for the
``GOMP_SPINCOUNT`` in the environment (docs/benchmarks.md, "Twenty-first session").

    for s in 300000 100000 30000 10000; do GOMP_SPINCOUNT=$s python benchmarks/spin_time.py; done
"""
import os, time, numpy as np, numba
from numba import njit, prange
@njit(parallel=True)
def region(a):
    for i in prange(a.size):
        a[i] += 1.0
def runtimes():
    out = {}
    for tid in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{tid}/schedstat") as f:
            out[tid] = int(f.read().split()[0])
    return out
a = np.zeros(1000)
numba.set_num_threads(2)
region(a)
main = str(os.getpid())
burn = []
for _ in range(20):
    region(a)
    r0 = runtimes(); time.sleep(0.05); r1 = runtimes()
    burn.append(sum(r1[t] - r0.get(t, 0) for t in r1 if t != main) * 1e-6)
print(os.environ.get("GOMP_SPINCOUNT"), "worker CPU [ms] during a 50 ms pause after a region: median %.3f" % sorted(burn)[10])
