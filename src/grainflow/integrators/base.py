"""The integrator protocol: what every time-stepping scheme provides to the Simulation.

An integrator is a peer of the others behind one call::

    advance(system, backend, terms, dt_limit=None, dt=None) -> StepResult

It computes one accepted step from the committed state of ``system`` using only ``backend``
methods (which launch the kernels) and the force ``terms``, with as many internal tries as its
scheme needs, and returns the accepted step's new state in its own trial arrays. It never
commits: :class:`~grainflow.simulation.Simulation` swaps the trial arrays into the state,
commits the springs, moves the walls, advances time and then calls ``committed(system,
result, released)``, handing back the previous state arrays as the next step's trial buffers.

``dt_limit`` [s] caps this step (landing on a time: :meth:`Simulation.advance_to`); ``dt``
[s] asks a fixed-step scheme for exactly that step (adaptive schemes refuse it).
Other members: ``name``; ``next_dt(system)`` (the step it would take next [s]);
``landing_limit(remaining, system)`` (the dt_limit that lands on a time ``remaining`` [s]
ahead, or None to take a free step); ``attach(system)`` (validate against a system when
installed); ``state_dict()`` / ``load_state_dict(d, system)`` (checkpoints, arrays included);
``diagnostics()`` (monitor columns). A fixed-step scheme may also offer
``advance_steps(system, backend, terms, k_max, t, t_stop, t_end, eps_end, disp2_limit,
overlap_limit, dt=None) -> StepResult``: up to ``k_max`` steps in one backend call, stopping
where the Simulation must act (see ``CpuBackend.euler_steps``), with the results of as many
``advance`` calls and commits, written in place (``StepResult.in_place``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class StepResult:
    """One accepted step. ``dt`` [s]; ``kinematics`` / ``loads``: the integrator's arrays
    holding x, v, omega and force, torque at the end of the step (loads: the forces the step
    used, or with force reuse the ones at the new state); ``stats``: the backend's statistics
    of the step's last force evaluation; ``max_displacement2`` [m^2] from the neighbour
    list's reference positions; ``first_bad`` / ``first_outside``: whether a non-finite value
    or a particle outside the box was seen; ``error`` [-] the scheme's error estimate (nan for
    fixed-step schemes); ``tries`` and ``force_evaluations`` spent on it; ``spring_step`` [s]
    the spring increment of the accepted evaluation; ``extra``: a scheme's own values (the
    adaptive scheme's ``predicted``: the kinematics record of its predictor, x*, v*, w*). A
    result of ``steps`` > 1 (from a
    scheme's ``advance_steps``) is that many steps of ``dt`` ending at ``end_time`` [s]; its
    statistics and scan are the last step's. ``in_place``: the new state, loads and springs
    were written over the committed ones (nothing to swap at the commit). ``walls_moved``:
    the backend advanced the moving walls' rows with the steps (a run of steps in one call;
    the commit then only copies their points to the wall objects)."""

    dt: float
    kinematics: object
    loads: object
    stats: np.ndarray
    max_displacement2: float
    found_bad: bool
    found_outside: bool
    error: float = math.nan
    tries: int = 1
    force_evaluations: int = 1
    walls_moved: bool = False
    extra: dict = field(default_factory=dict)
    steps: int = 1
    end_time: float = math.nan
    in_place: bool = False


def landing_step(remaining: float, trial: float) -> float | None:
    """dt_limit that lands a fixed step ``trial`` [s] on a time ``remaining`` [s] ahead: the
    remainder itself when it is at most one step (within round-off), else None."""
    return remaining if remaining <= trial * (1.0 + 1e-9) else None
