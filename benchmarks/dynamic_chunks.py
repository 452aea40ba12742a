"""A first look at handing a parallel region's chunks out dynamically: an LLVM ``atomicrmw add``
through a Numba intrinsic as the shared chunk counter (checked: every item claimed exactly
once, and the cost of a claim), then one region of fixed work (sin/cos over N doubles), static
(one chunk per worker) against 2, 8 and 32 claimed chunks and one worker, idle and beside two
busy loops (docs/benchmarks.md, "Twentieth session"). Synthetic: the real passes are not
changed.

    python benchmarks/dynamic_chunks.py [N ...]
"""
import subprocess
import sys
import time

import numba
import numpy as np
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def atomic_add_i64(typingctx, arr, idx, val):
    """arr[idx] += val atomically (LLVM atomicrmw add, seq_cst); returns the old value."""
    sig = types.int64(arr, idx, val)
    def codegen(context, builder, signature, args):
        a, i, v = args
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, a)
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [i])
        return builder.atomic_rmw("add", ptr, v, "seq_cst")
    return sig, codegen


@njit(inline="always")
def work(x, lo, hi):
    s = 0.0
    for i in range(lo, hi):
        s += np.sin(x[i]) * np.cos(x[i])
    return s


@njit(parallel=True)
def static(x, out, chunks):
    n = x.size
    for c in prange(chunks):
        out[c] = work(x, c * n // chunks, (c + 1) * n // chunks)


@njit(parallel=True)
def dynamic(x, out, chunks, counter, workers):
    n = x.size
    for w in prange(workers):
        while True:
            c = atomic_add_i64(counter, 0, 1)
            if c >= chunks:
                break
            out[c] = work(x, c * n // chunks, (c + 1) * n // chunks)

@njit(parallel=True)
def claim_all(counter, seen, workers):
    for w in prange(workers):
        while True:
            k = atomic_add_i64(counter, 0, 1)
            if k >= seen.size:
                break
            seen[k] += 1


def check_claims(n_items=1000000, reps=20):
    """Every item claimed exactly once by two workers; [ns] per claim."""
    counter, seen = np.zeros(1, np.int64), np.zeros(n_items, np.int64)
    claim_all(counter, seen, 2)
    once = bool((seen == 1).all())
    t = time.perf_counter()
    for _ in range(reps):
        counter[0] = 0
        seen[:] = 0
        claim_all(counter, seen, 2)
    ns = (time.perf_counter() - t) / reps / n_items * 1e9
    print(f"claims: every item exactly once: {once}; {ns:.1f} ns per claim "
          f"({numba.threading_layer()})", flush=True)


def timed(f, reps: int = 300) -> float:
    """Mean [ms] of ``reps`` calls of ``f``."""
    t = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - t) / reps * 1e3


def regions(n: int, rounds: int = 2) -> None:
    """[ms] per region of each setting, idle and beside two busy loops."""
    x = np.random.default_rng(0).random(n)
    out, counter = np.zeros(64), np.zeros(1, np.int64)

    def claimed(chunks):
        def f():
            counter[0] = 0
            dynamic(x, out, chunks, counter, 2)
        return f

    def one_worker():
        numba.set_num_threads(1)
        try:
            static(x, out, 2)
        finally:
            numba.set_num_threads(2)

    static(x, out, 2)
    claimed(8)()
    for load in (0, 2):
        loops = [subprocess.Popen([sys.executable, "-S", "-c", "while True: pass"])
                 for _ in range(load)]
        time.sleep(0.2)
        try:
            for _ in range(rounds):
                r = {"static2": timed(lambda: static(x, out, 2))}
                for k in (2, 8, 32):
                    r[f"dyn{k}"] = timed(claimed(k))
                r["one_worker"] = timed(one_worker)
                print(n, "busy loops", load, {k: round(v, 3) for k, v in r.items()},
                      "ms per region", flush=True)
        finally:
            for p in loops:
                p.kill()
                p.wait()


if __name__ == "__main__":
    check_claims()
    for n in [int(a) for a in sys.argv[1:]] or [200000, 1000000]:
        regions(n)
