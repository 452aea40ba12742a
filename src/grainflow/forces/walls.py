"""Analytic walls (planes, surfaces of revolution) as a force term, and their prescribed motion.

Each particle loops over the wall rows (:data:`grainflow.geometry.walls.WALL_ROW`) and the
contact body of the row's kind (:func:`grainflow.kernels.pair_body.any_wall_contact`) gives the
force, torque and new tangential spring against that wall. The springs are the per-particle
field ``wall_history`` (one slot of 3 [m] per wall), registered by this term. A particle looks
only at the walls in its reach mask (:func:`walls_within_reach`, computed by the backend when
the neighbour list is built, ``system.wall_reach``): in a walled bed most particles are far
from every wall between two rebuilds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from ..geometry.walls import (COL_MATERIAL, COL_POINT, COL_RIM_FLAGS, COL_VELOCITY,
                              PlaneWall, RevolvedWall, mark_joined_rims)
from ..jit import body, cpu_launcher
from ..landing import landing_tolerance
from ..kernels.pair_body import REACH_MARGIN, any_wall_contact, wall_out_of_reach
from ..state import FieldSpec
from ..kernels.records import MASS, MODEL, POS, PW, RADIUS, SPIN, TYPE, VEL

MASKED_WALLS = 63
"""Walls a reach mask can name (bits 0..62); walls beyond are evaluated for every particle."""

WALL_HISTORY_FIELD = FieldSpec("wall_history", np.float64, ("n_walls", 3), 0.0, unit="m",
                               doc="tangential spring displacement against each wall")


@body
def analytic_wall_forces(i, kin, props, law, rows, reach, hist_in, hist_out, dt):
    """Sum over the walls of particle i's contact loads; springs advanced into ``hist_out``.

    ``rows``: the walls (n_walls, WALL_ROW); only those set in particle i's reach mask
    ``reach[i]`` (:func:`walls_within_reach`) are looked at; the others cannot be touched before the next
    rebuild and their springs are zero in both spring buffers, which they stay. Of those, a
    wall out of reach now is skipped (:func:`wall_out_of_reach`: a plane's gap by the
    contact body's own arithmetic, a surface of revolution by a box test); a skipped wall is
    one the contact body finds no overlap with, so the result is unchanged bitwise.

    Returns (fx, fy, fz [N], tx, ty, tz [N m], contacts, max overlap / diameter, spring
    energy [J])."""
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    contacts = 0
    max_ratio = 0.0
    energy = 0.0
    if rows.shape[0] == 0:
        return fx, fy, fz, tx, ty, tz, contacts, max_ratio, energy
    mask = reach[i]
    if mask == 0:
        return fx, fy, fz, tx, ty, tz, contacts, max_ratio, energy
    ti = props[TYPE][i]
    x = kin[POS]
    r = props[RADIUS][i]
    for w in range(rows.shape[0]):
        if w < MASKED_WALLS and (mask >> w) & 1 == 0:
            continue
        if wall_out_of_reach(x[i, 0], x[i, 1], x[i, 2], r, rows[w]):
            # a wall out of reach now: the spring resets, and the full contact body is
            # skipped (the walls cost 1.5-2x less on the 1e4 bed)
            hist_out[i, w, 0] = 0.0
            hist_out[i, w, 1] = 0.0
            hist_out[i, w, 2] = 0.0
            continue
        (delta, wfx, wfy, wfz, wtx, wty, wtz, hx, hy, hz,
         e) = any_wall_contact(i, x, kin[VEL], kin[SPIN], props[RADIUS], props[MASS],
                               law[PW][ti, int(rows[w, COL_MATERIAL])], law[MODEL],
                               rows[w], hist_in[i, w, 0], hist_in[i, w, 1], hist_in[i, w, 2],
                               dt)
        hist_out[i, w, 0] = hx
        hist_out[i, w, 1] = hy
        hist_out[i, w, 2] = hz
        if delta > 0.0:
            fx += wfx
            fy += wfy
            fz += wfz
            tx += wtx
            ty += wty
            tz += wtz
            contacts += 1
            ratio = delta / (2.0 * r)
            if ratio > max_ratio:
                max_ratio = ratio
            energy += e
    return fx, fy, fz, tx, ty, tz, contacts, max_ratio, energy


@cpu_launcher
def walls_within_reach(n, x_ref, radius, rows, travel, hist_a, hist_b, all_walls, out):
    """Per particle, the bit mask of the walls it may touch before the next neighbour
    rebuild, into ``out`` (n,) int64: bit w is set when wall w's committed spring ``hist_a``
    (n, n_walls, 3) is non-zero, or when the wall is within r + ``travel`` [m] of the
    particle's position at the build ``x_ref`` (travel = skin / 2, the most a particle moves
    before the rebuild; r and travel grown by ``REACH_MARGIN``): not :func:`wall_out_of_reach`
    with that reach. A gap and t, rho change by at most the displacement, so an unset wall has
    a gap above r at every force evaluation until the rebuild. The scratch buffer ``hist_b``,
    which the evaluations write only at set walls, gets zeros at the unset ones (its stale
    springs would otherwise become current at a commit): so the mask depends only on the
    state, not on what an earlier evaluation left in the scratch, and a multirate scheme's
    marking, which reads it, does not depend on how the steps were split into calls.
    ``all_walls`` (moving walls, or more than ``MASKED_WALLS``): every bit set (-1)."""
    nw = rows.shape[0]
    for i in prange(n):
        if all_walls or nw > MASKED_WALLS:
            out[i] = -1
            continue
        reach = (radius[i] + travel) * (1.0 + REACH_MARGIN)
        mask = 0
        for w in range(nw):
            near = False
            for a in range(3):
                if hist_a[i, w, a] != 0.0:
                    near = True
            if not near:
                near = not wall_out_of_reach(x_ref[i, 0], x_ref[i, 1], x_ref[i, 2], reach,
                                             rows[w])
            if near:
                mask |= np.int64(1) << np.int64(w)
            else:
                for a in range(3):
                    hist_b[i, w, a] = 0.0
        out[i] = mask


class AnalyticWallsTerm:
    """Contacts with the system's analytic walls (``system.wall_rows``). Registers
    ``wall_history``; particle stage (inside the fused particle pass)."""

    name = "walls"
    stage = "particle"
    fields = (WALL_HISTORY_FIELD,)

    def record(self, system) -> tuple:
        """(wall rows, per-particle reach masks: ``system.wall_reach``, kept current by the
        backend)."""
        return (system.wall_rows, system.wall_reach)


def motion_tolerance(time: float) -> float:
    """Round-off tolerance [s] on a motion start at ``time`` [s]: a wall moves in a step that
    starts at or after ``motion_start - motion_tolerance(time)``
    (:func:`~grainflow.landing.landing_tolerance`)."""
    return landing_tolerance(time)


def next_motion_start(walls, time: float) -> float:
    """Earliest time [s] after ``time`` at which a wall's motion starts (within
    :func:`motion_tolerance`), inf if none: a run of steps in one call, whose walls keep the
    velocities set at its start, must stop there."""
    stop = math.inf
    for w in walls:
        start = getattr(w, "motion_start", 0.0)
        if any(w.velocity) and start > time:
            stop = min(stop, start - motion_tolerance(start))
    return stop


def sync_wall_motion(system, time: float) -> None:
    """Set each moving wall's (and mesh's) kernel velocity for the step starting at ``time``
    [s]: its ``velocity`` once ``time`` >= its ``motion_start``, zero before (a gate that opens
    at a set time). Re-marks rim joints while a surface of revolution moves."""
    tol = motion_tolerance(time)
    revolved_moving = False
    any_moving = False
    rows = system.wall_rows
    v = COL_VELOCITY
    for k, w in enumerate(system.walls):
        if any(w.velocity):
            active = time >= getattr(w, "motion_start", 0.0) - tol
            rows[k, v:v + 3] = w.velocity if active else (0.0, 0.0, 0.0)
            revolved_moving |= active and isinstance(w, RevolvedWall)
            any_moving |= active
    if system.meshes:
        system.mesh_moving = [bool(any(m.velocity))
                              and time >= getattr(m, "motion_start", 0.0) - tol
                              for m in system.meshes]
        any_moving |= any(system.mesh_moving)
    system.walls_moving = any_moving
    if revolved_moving:          # joints of moving surfaces of revolution may open
        mark_joined_rims(system.walls)
        for k, w in enumerate(system.walls):
            if isinstance(w, RevolvedWall):
                rows[k, COL_RIM_FLAGS] = w.row(0)[COL_RIM_FLAGS]


def wall_points_from_rows(system) -> None:
    """After a run of steps that advanced the moving walls' rows in the compiled loop
    (``launchers.advance_wall_rows``): each moving wall's ``point`` [m] from its row, as
    :func:`advance_walls` would have left it after the same steps (the same sums)."""
    rows = system.wall_rows
    p, v = COL_POINT, COL_VELOCITY
    for k, w in enumerate(system.walls):
        if rows[k, v:v + 3].any():
            w.point = tuple(rows[k, p:p + 3])


def runs_can_move(walls) -> bool:
    """Whether a run of steps in one call may move these walls itself: plane walls only (a
    moving surface of revolution needs its rim joints re-marked from Python every step)."""
    return all(isinstance(w, PlaneWall) or not any(w.velocity) for w in walls)


def advance_walls(system, dt: float) -> None:
    """Move every moving wall and mesh by its velocity times dt [s] (rigid translation)."""
    rows = system.wall_rows
    p, v = COL_POINT, COL_VELOCITY
    for k, w in enumerate(system.walls):
        if rows[k, v:v + 3].any():
            w.point = tuple(np.asarray(w.point) + dt * rows[k, v:v + 3])
            rows[k, p:p + 3] = w.point
    for m, moving in zip(system.meshes, system.mesh_moving):
        if moving:
            m.translate(dt * np.asarray(m.velocity))
