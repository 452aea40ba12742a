"""The parallel runtime grainflow configures for itself (:mod:`grainflow.runtime`): the OpenMP
spin bound is set before libgomp starts, and a user's own choice is kept."""

import os
import subprocess
import sys

from grainflow import runtime


def _spincount_after_import(env_extra: dict) -> str:
    env = {k: v for k, v in os.environ.items()
           if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}
    env.update(env_extra)
    code = "import os, grainflow; print(os.environ.get('GOMP_SPINCOUNT', 'unset'))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True)
    return out.stdout.strip().splitlines()[-1]


def test_import_bounds_the_openmp_spin():
    assert runtime.DEFAULT_SPINCOUNT == 30000
    assert _spincount_after_import({}) == "30000"


def test_a_users_spin_or_wait_policy_is_kept():
    assert _spincount_after_import({"GOMP_SPINCOUNT": "123"}) == "123"
    assert _spincount_after_import({"OMP_WAIT_POLICY": "PASSIVE"}) == "unset"
