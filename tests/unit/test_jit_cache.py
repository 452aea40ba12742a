"""The Numba disk cache recompiles a launcher when a body it inlines from another module changes.

A tiny package (a copy of ``grainflow/jit.py``, a body module, a launcher module) is run in fresh
subprocesses, so the launchers come from the disk cache. After the body is edited, the launcher
built with ``grainflow.jit`` returns the new result; its twin built with plain
``numba.njit(cache=True)`` (the old mechanism) is served stale from the cache.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import grainflow.jit

BODY = """\
from .jit import body


@body
def value(x):
    return x + {increment}
"""

LAUNCHERS = """\
import numba

from .jit import cpu_launcher
from .body import value


@cpu_launcher
def fixed(a):
    s = 0.0
    for i in numba.prange(a.shape[0]):
        s += value(a[i])
    return s


@numba.njit(cache=True)
def plain(a):
    s = 0.0
    for i in range(a.shape[0]):
        s += value(a[i])
    return s
"""

RUN = """\
import json
import numpy as np
from tinypkg.launchers import fixed, plain

a = np.ones(4)
print(json.dumps({"fixed": fixed(a), "plain": plain(a),
                  "fixed_hits": sum(fixed.stats.cache_hits.values()),
                  "plain_hits": sum(plain.stats.cache_hits.values())}))
"""


def _write_body(pkg: Path, increment: str) -> None:
    (pkg / "body.py").write_text(BODY.format(increment=increment))


def _run(root: Path, cache_dir: Path | None) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["PYTHONPATH"] = str(root)
    env["NUMBA_NUM_THREADS"] = "2"
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(cache_dir)
    out = subprocess.run([sys.executable, "-B", "-c", RUN], cwd=root, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("user_cache_dir", [False, True], ids=["in-tree", "NUMBA_CACHE_DIR"])
def test_edited_body_is_recompiled_into_launcher(tmp_path, user_cache_dir):
    pkg = tmp_path / "tinypkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    shutil.copy(grainflow.jit.__file__, pkg / "jit.py")
    (pkg / "launchers.py").write_text(LAUNCHERS)
    _write_body(pkg, "1.0")
    cache_dir = tmp_path / "numba_cache" if user_cache_dir else None

    first = _run(tmp_path, cache_dir)
    assert first == {"fixed": 8.0, "plain": 8.0, "fixed_hits": 0, "plain_hits": 0}

    _write_body(pkg, "2.0")  # the launcher module is untouched
    edited = _run(tmp_path, cache_dir)
    assert edited["fixed"] == 12.0 and edited["fixed_hits"] == 0  # recompiled with the new body
    # the twin: plain cache=True serves the launcher compiled from the old body (the bug)
    assert edited["plain"] == 8.0 and edited["plain_hits"] == 1

    again = _run(tmp_path, cache_dir)
    assert again["fixed"] == 12.0 and again["fixed_hits"] == 1  # the cache still serves it

    cached = list((cache_dir if user_cache_dir else pkg / "__pycache__").rglob("launchers.fixed-*.nbi"))
    assert cached, "the launcher's cache is where Numba puts it (NUMBA_CACHE_DIR or __pycache__)"
    if user_cache_dir:
        assert not list(pkg.rglob("*.nbi"))


def test_source_hash_covers_kernel_sources_only(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "physics").mkdir(parents=True)
    (pkg / "io").mkdir()
    (pkg / "physics" / "law.py").write_text("K = 1\n")
    (pkg / "io" / "out.py").write_text("X = 1\n")
    (pkg / "cli.py").write_text("Y = 1\n")
    h0 = grainflow.jit.source_hash.__wrapped__(str(pkg))
    (pkg / "io" / "out.py").write_text("X = 2\n")
    (pkg / "cli.py").write_text("Y = 2\n")
    assert grainflow.jit.source_hash.__wrapped__(str(pkg)) == h0
    (pkg / "physics" / "law.py").write_text("K = 2\n")
    assert grainflow.jit.source_hash.__wrapped__(str(pkg)) != h0
