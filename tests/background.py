"""Validation measurements started in a background process when the session begins, so that a
long single run (the cooling gas: about two minutes) overlaps the unit tests, which leave a
core idle for most of their time (compilation is single-threaded), instead of running after
them. The measurement is the same call in a fresh interpreter: its result is the one the test
would have computed itself (a run's arithmetic depends only on its chunk count, not on the
load or on which process runs it).

``start(name, module, quick)`` launches ``grainflow.cases.<module>.measure(quick=quick)``;
``result(name)`` waits for it and returns the unpickled result (None if it was not started);
a failed run raises with the tail of its error output. Processes still running when the
session ends are killed.
"""

from __future__ import annotations

import atexit
import os
import pickle
import subprocess
import sys
import tempfile

_RUNS: dict[str, tuple[subprocess.Popen, object, object]] = {}


def start(name: str, module: str, quick: bool) -> None:
    if name in _RUNS:
        return
    code = ("import pickle, sys; from grainflow.cases import " + module + " as case; "
            "sys.stdout.buffer.write(pickle.dumps(case.measure(quick=" + repr(bool(quick))
            + ")))")
    out = tempfile.TemporaryFile()
    err = tempfile.TemporaryFile()
    # its OpenMP workers sleep instead of spinning while they wait: they share the cores with
    # the unit tests (spinning workers of two processes on two cores collapse both, issue 12)
    env = {**os.environ, "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY", "PASSIVE")}
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=out, stderr=err, env=env)
    _RUNS[name] = (proc, out, err)


def result(name: str):
    if name not in _RUNS:
        return None
    proc, out, err = _RUNS[name]
    code = proc.wait()
    out.seek(0)
    err.seek(0)
    if code != 0:
        tail = err.read().decode(errors="replace")[-3000:]
        raise RuntimeError(f"background measurement {name!r} failed (exit {code}):\n{tail}")
    return pickle.loads(out.read())


@atexit.register
def _stop_all() -> None:
    for proc, _, _ in _RUNS.values():
        if proc.poll() is None:
            proc.kill()
