"""The one place that decides how kernel code is compiled.

``body`` marks a loop body or a physics function: pure, scalar, free of NumPy allocation and
Python objects, so the same source can be compiled for the CPU (here) and later for a
numba-cuda device function. ``cpu_launcher`` marks a CPU loop that wraps bodies in ``prange``.

Disk cache. Numba keys a cached function on its own source file only, but a launcher also
contains the bodies it inlines (and the module constants it reads) from other files. Every
function compiled here is therefore cached with a stamp that adds ``source_hash()``, a hash of
the kernel sources of the whole package, to Numba's own: editing any of them recompiles every
launcher on its next use. The cache stays where Numba puts it (``__pycache__`` beside the
source, or under ``NUMBA_CACHE_DIR`` when set); a stale index is overwritten in place.
"""

import functools
import hashlib
import os

from numba import njit
from numba.core.caching import CompileResultCacheImpl, FunctionCache, _CacheLocator
from numba.core.dispatcher import Dispatcher

PACKAGE_ROOT = os.path.dirname(os.path.abspath(__file__))

NOT_KERNEL_SOURCES = frozenset({"cli.py", "simulation.py", "io", "cases"})
"""Top-level entries of the package left out of ``source_hash``: the layers above the engine,
which no kernel module may import (arrows point down), so no kernel inlines their code or
constants. A kernel defined in one of them is still keyed on its own file by Numba's stamp."""


@functools.lru_cache(maxsize=None)
def source_hash(root=PACKAGE_ROOT):
    """SHA-256 over the relative paths and contents of the package's kernel sources (*.py)."""
    digest = hashlib.sha256()
    for directory, subdirs, files in os.walk(root):
        rel_dir = os.path.relpath(directory, root)
        if rel_dir == ".":
            subdirs[:] = [d for d in subdirs if d not in NOT_KERNEL_SOURCES]
            files = [f for f in files if f not in NOT_KERNEL_SOURCES]
        subdirs[:] = sorted(d for d in subdirs if d != "__pycache__")
        for name in sorted(f for f in files if f.endswith(".py")):
            path = os.path.join(directory, name)
            digest.update(os.path.relpath(path, root).replace(os.sep, "/").encode())
            digest.update(b"\0")
            with open(path, "rb") as f:
                digest.update(f.read())
            digest.update(b"\0")
    return digest.hexdigest()


class _PackageStampedLocator(_CacheLocator):
    """Numba's chosen locator (same cache path, same names) with the package hash in its stamp."""

    def __init__(self, inner):
        self._inner = inner

    def ensure_cache_path(self):
        self._inner.ensure_cache_path()

    def get_cache_path(self):
        return self._inner.get_cache_path()

    def get_source_stamp(self):
        return (self._inner.get_source_stamp(), source_hash())

    def get_disambiguator(self):
        return self._inner.get_disambiguator()

    @classmethod
    def from_function(cls, py_func, py_file):
        raise NotImplementedError("wraps the locator Numba selects; see _PackageCacheImpl")


class _PackageCacheImpl(CompileResultCacheImpl):
    def __init__(self, py_func):
        super().__init__(py_func)  # selects the locator (NUMBA_CACHE_DIR, __pycache__, ...)
        self._locator = _PackageStampedLocator(self._locator)


class _PackageFunctionCache(FunctionCache):
    _impl_class = _PackageCacheImpl


def _compile(fn, **options):
    """``njit(cache=True, **options)(fn)``, cached under the package stamp."""
    dispatcher = njit(**options)(fn)
    if isinstance(dispatcher, Dispatcher):  # not under NUMBA_DISABLE_JIT
        dispatcher._cache = _PackageFunctionCache(dispatcher.py_func)  # = enable_caching()
    return dispatcher


def body(fn):
    """Decorator for scalar device-agnostic functions (contact laws, per-particle updates)."""
    return _compile(fn, inline="always", fastmath=False, error_model="numpy")


def contact_body(fn):
    """Decorator for a :func:`body` that several launchers call but that runs only where a
    contact is possible (the wall dispatch, behind the plane skip): compiled once as its own
    function, not inlined, and without reference counting (it allocates nothing).

    Inlined, its code is copied into each fused particle pass (three of them) and compiled
    again there: measured in a fresh cache (``benchmarks/compile_time.py``; docs/benchmarks.md),
    the first Euler step plus the first adaptive steps compiled in 94 s with every body
    inlined and in 39 s with the wall dispatch called; the
    particle and pair passes ran equally fast (``benchmarks/step_profile.py``, built-in case
    and bed, within the machine's noise) and the built-in case's state after 3,000 steps was
    bitwise the same. The pair body stays inlined: called per contact, it ran 10-35 % slower
    on the bed when it was not."""
    return _compile(fn, fastmath=False, error_model="numpy", _nrt=False)


def cpu_launcher(fn):
    """Decorator for CPU launchers: parallel loops over particles or chunks of particles."""
    return _compile(fn, parallel=True, fastmath=False, error_model="numpy")


def cpu_step_launcher(fn):
    """Decorator for the per-step CPU launchers (the pair pass and the fused particle passes):
    a :func:`cpu_launcher` compiled without Numba's reference counting (``_nrt=False``).

    With reference counting on, every array a loop body takes out of a record or slices (a
    wall row, a table row) costs an atomic increment and a decrement call per use that Numba's
    pruning does not remove across the bodies' branches: measured 2.3x on the built-in case's
    particle pass (docs/benchmarks.md, "Profile"). Such a launcher cannot allocate: its
    outputs and per-chunk scratch come from the backend, which owns them anyway."""
    return _compile(fn, parallel=True, fastmath=False, error_model="numpy", _nrt=False)


def cpu_chunk(fn):
    """Decorator for the work of one chunk of a parallel launcher (the loop over its particles
    or pairs, with the bodies inlined into it), which the launcher calls once per chunk from
    its ``prange`` loop: compiled as its own serial function, without reference counting.

    Numba's parallel passes (parfor fusion, pre-lowering, and the gufunc's second typing and
    lowering) scale with the size of the ``prange`` loop's body; with the bodies inlined
    there, they were most of a fresh machine's compile time (``benchmarks/compile_time.py``,
    docs/benchmarks.md, "Thirteenth session"). Behind one call per chunk they see a loop of
    one call; the chunk's code, its inlining and LLVM's optimisation of it are the same."""
    return _compile(fn, fastmath=False, error_model="numpy", _nrt=False)


def cpu_step_sequence(fn):
    """Decorator for a sequential driver that calls per-step launchers in a loop (several
    steps in one call from Python): compiled like a :func:`cpu_step_launcher` (no reference
    counting, allocates nothing) but not parallel itself; its launchers run their own
    parallel regions."""
    return _compile(fn, fastmath=False, error_model="numpy", _nrt=False)


def cpu_serial_pass(fn):
    """Decorator for a serial loop over particles or pairs that allocates nothing (its
    scratch comes from the backend): compiled without reference counting, like a
    :func:`cpu_step_launcher`. With it on, the multirate closure search (array arguments
    handed to inlined bodies per pair) ran 4.7x slower: 218 against 46 us on the N = 1e4
    cooling gas at omega_c t_c = 0.04, 798 of 1e4 particles active (a scratch timing,
    docs/adaptive.md, seventeenth session)."""
    return _compile(fn, fastmath=False, error_model="numpy", _nrt=False)


def cpu_serial(fn):
    """Decorator for serial CPU helpers (sorting, lookups) that gain nothing from threads."""
    return _compile(fn, fastmath=False, error_model="numpy")
