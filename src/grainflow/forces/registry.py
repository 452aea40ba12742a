"""Registration of the particle-stage force terms: the one body the fused particle passes call.

A particle-stage term is a module of :mod:`grainflow.forces` with a ``@body`` that returns the
loads on particle i, a term class with ``name``, ``stage = "particle"``, ``fields`` (the
:class:`~grainflow.state.FieldSpec` it registers) and ``record(system)`` (its arrays). Adding
one: write that module, give it a slot in :data:`TERM_SLOTS` (and a slot constant), and
add its body's call to :func:`add_particle_terms` (ARCHITECTURE.md, "How to add a force term");
a term with a long body that few particles need (the walls) runs instead in
:func:`particle_term_stage`, a loop of its own, and passes its loads through the pass's
output loads.
Every backend's particle pass calls :func:`particle_term_stage` once per chunk and
:func:`add_particle_terms` once per particle and evaluation, so the fixed step, both Heun
evaluations and any later sub-stepping scheme see every term at the state they evaluate.
"""

from __future__ import annotations

import numpy as np

from ..geometry.walls import WALL_ROW
from ..jit import body
from ..kernels.records import FORCE, TORQUE
from ..kernels.update_body import write_loads
from .fluid import FluidForceTerm, fluid_force
from .gravity import GravityTerm, gravity_force
from .walls import AnalyticWallsTerm, analytic_wall_forces

GRAVITY, WALL_ROWS, WALL_REACH = 0, 1, 2
FLUID_COEFFICIENT, FLUID_FORCE, FLUID_IMPULSE, FLUID_COLLECT = 3, 4, 5, 6
"""Slots of the particle-terms record (a flat tuple of arrays): gravity [m/s^2] (3,), wall
rows (n_walls, WALL_ROW), per-particle wall reach masks (n,) int64 (forces.walls); the
fluid force's B (n,) [kg/s], C (n, 3) [N], impulse (n, 3) [N s] and collect flag (1,)
(forces.fluid; empty arrays without a fluid)."""

PER_PARTICLE_SLOTS = (WALL_REACH, FLUID_COEFFICIENT, FLUID_FORCE, FLUID_IMPULSE)
"""The slots whose arrays hold one row per particle (the others: one value or a table for all;
an absent term's arrays are empty). The one-region multirate sub-steps copy these rows of the
active particles (:func:`~grainflow.backends.cpu.cluster_launchers.gather_chunk`, and back in
``scatter_chunk`` where a term writes them): a term with a per-particle array lists its slot
here and in those two functions (tests/unit/test_multirate.py checks the list)."""

TERM_SLOTS = {"gravity": GravityTerm, "walls": AnalyticWallsTerm, "fluid": FluidForceTerm}
"""Term name -> the term class that fills its slots, in slot order."""

SLOTS_OF = {"gravity": (GRAVITY,), "walls": (WALL_ROWS, WALL_REACH),
            "fluid": (FLUID_COEFFICIENT, FLUID_FORCE, FLUID_IMPULSE, FLUID_COLLECT)}
"""Term name -> its slots in the record (the arrays its ``record(system)`` returns, in order)."""

_EMPTY = {"gravity": lambda: (np.zeros(3),),
          "walls": lambda: (np.zeros((0, WALL_ROW)), np.zeros(0, np.int64)),
          "fluid": lambda: (np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(1))}


def particle_record(terms, system) -> tuple:
    """The record (flat tuple, slots :data:`GRAVITY` .. :data:`FLUID_COLLECT`) of the
    particle-stage ``terms``: each term's arrays in its slots (absent terms contribute
    nothing: zero gravity, no wall rows, no fluid force). Flat, because Numba's parallel loops take a tuple of
    arrays but not a tuple of tuples."""
    by_name = {t.name: t for t in terms if t.stage == "particle"}
    unknown = set(by_name) - set(TERM_SLOTS)
    if unknown:
        raise ValueError(f"force terms {sorted(unknown)} are not registered in "
                         f"grainflow.forces.registry (known: {sorted(TERM_SLOTS)})")
    values = []
    for name in TERM_SLOTS:
        arrays = by_name[name].record(system) if name in by_name else _EMPTY[name]()
        if len(arrays) != len(SLOTS_OF[name]):
            raise ValueError(f"force term {name!r}: record has {len(arrays)} arrays, its "
                             f"slots {SLOTS_OF[name]} take {len(SLOTS_OF[name])}")
        values.extend(arrays)
    return tuple(values)


@body
def particle_term_stage(lo, hi, kin, props, law, terms, wall_in, wall_out, dt, loads):
    """The particle-stage terms whose bodies are long and needed by few particles (the
    analytic walls), for particles ``lo`` .. ``hi - 1``, in a loop of their own that a fused
    particle pass runs over its chunk before its particle loop: each particle whose reach
    mask is non-zero gets its wall loads written into the pass's output ``loads`` (force
    [N], torque [N m] of particle i, which the particle loop reads back through
    :func:`add_particle_terms` before it writes the totals there), its springs advanced from
    ``wall_in`` into ``wall_out``. Returns the walls' (contacts, max overlap / diameter,
    spring energy [J]).

    Kept out of the particle loop so that loop stays short enough to run from registers:
    with the wall bodies inside it the pass ran 1.25x slower on the 1e4 gas, which has no
    wall (docs/benchmarks.md, "Tenth session of the engine issue"; the same sums,
    bitwise)."""
    contacts = 0
    max_ratio = 0.0
    energy = 0.0
    rows = terms[WALL_ROWS]
    if rows.shape[0] == 0:
        return contacts, max_ratio, energy
    reach = terms[WALL_REACH]
    for i in range(lo, hi):
        if reach[i] != 0:
            (fx, fy, fz, tx, ty, tz, nw, ratio,
             e) = analytic_wall_forces(i, kin, props, law, rows, reach, wall_in, wall_out, dt)
            write_loads(i, loads, fx, fy, fz, tx, ty, tz)
            contacts += nw
            if ratio > max_ratio:
                max_ratio = ratio
            energy += e
    return contacts, max_ratio, energy


@body
def add_particle_terms(i, kin, props, terms, loads, dt, fx, fy, fz, tx, ty, tz):
    """Add every particle-stage term's loads on particle i to (fx, fy, fz [N], tx, ty, tz
    [N m]) (the summed pair buffers): the walls' (read from ``loads[i]``, where
    :func:`particle_term_stage` wrote them in the same pass; nothing when i's reach mask is
    zero, where the walls' loads are zero), then gravity, then the fluid force (if the record
    has one). Returns the totals."""
    if terms[WALL_ROWS].shape[0] != 0 and terms[WALL_REACH][i] != 0:
        fx += loads[FORCE][i, 0]
        fy += loads[FORCE][i, 1]
        fz += loads[FORCE][i, 2]
        tx += loads[TORQUE][i, 0]
        ty += loads[TORQUE][i, 1]
        tz += loads[TORQUE][i, 2]
    gx, gy, gz = gravity_force(i, props, terms[GRAVITY])
    fx += gx
    fy += gy
    fz += gz
    if terms[FLUID_COEFFICIENT].shape[0] != 0:
        ux, uy, uz = fluid_force(i, kin, terms[FLUID_COEFFICIENT], terms[FLUID_FORCE],
                                 terms[FLUID_IMPULSE], terms[FLUID_COLLECT], dt)
        fx += ux
        fy += uy
        fz += uz
    return fx, fy, fz, tx, ty, tz
