"""CPU launchers: the only CPU code that runs loops over particles and pairs.

Parallel layout. The half neighbour list is cut into ``nchunks`` ranges of owner indices with
similar pair counts (``PairList.chunk_bounds``); chunk c accumulates its contact loads into its
own buffer ``acc[ACC_BUFFER][c]`` (race-free, deterministic for a given thread count) and
marks the blocks of rows it wrote (``acc[ACC_BLOCKS][c]``), and the particle passes sum the
buffers in chunk order, reading and clearing only the rows of each chunk's marked blocks
(:func:`particle_loads`: no separate zeroing sweep over the buffers), add the particle-stage
force terms (:func:`grainflow.forces.registry.add_particle_terms`) and, fused in the same
parallel region, apply an integrator's update body and the post-step scan. One force
evaluation is therefore two parallel regions: the pair pass and one particle pass. Each
launcher's ``prange`` loop calls one compiled function per chunk (``*_chunk``,
:func:`~grainflow.jit.cpu_chunk`), which holds the chunk's loop with the bodies inlined: the
same code as a loop written inside the ``prange``, compiled in about half the time (Numba's
parallel passes then see a loop of one call).
:func:`euler_steps` runs a sequence of such Euler steps in one call from Python (between the
events that need Python: rebuilds, hooks, checks, landing on a time).

Unsigned indices. Numba wraps a negative signed index (``a[-1]``) with a compare and select
on every array access, and LLVM can drop it only where it proves the index non-negative (a
loop from 0, not a chunk's range ``c * step ..`` nor an index read from the pair list). The
loops here therefore run over ``np.uint64`` ranges and convert partner indices to
``np.uint64``: the same arithmetic (bitwise the same results), 1.25x faster pair pass and
1.1x faster particle pass on the 1e4 gas (docs/benchmarks.md, "Tenth session of the engine
issue"). Mixing uint64 with a signed variable in arithmetic gives float64 in Numba: only
literals (``i + 1``) are mixed with an index here.

Statistics layout, per chunk (``stats[c]``): :data:`STAT_CONTACTS`, :data:`STAT_MAX_OVERLAP`
(overlap / diameter), :data:`STAT_ENERGY` [J], :data:`STAT_WALL_CONTACTS`.
"""

import math

import numpy as np
from numba import prange

from ...forces.registry import (FLUID_COEFFICIENT, FLUID_COLLECT, FLUID_FORCE, FLUID_IMPULSE,
                                GRAVITY, WALL_REACH, WALL_ROWS, add_particle_terms,
                                particle_term_stage)
from ...forces.walls import MASKED_WALLS
from ...geometry.walls import COL_POINT, COL_VELOCITY
from ...kernels.onset_body import pair_onset, skin_time, wall_onset
from ...jit import (body, cpu_chunk, cpu_serial, cpu_serial_pass, cpu_step_launcher,
                   cpu_step_sequence)
from ...kernels.pair_body import pair_separation, particle_pair
from ...kernels.records import (ACC_BLOCKS, ACC_BUFFER, ACC_SHIFT, ACTIVE, C_BAD, C_DISP2,
                                C_ERR, C_OUT, C_OVERLAP, C_VMAX2, C_VSUM2, CHUNKS, IMAGES,
                                MASS, MODEL, OWNERS, PARTNERS, POS, PP, RADIUS, SHIFTS, SPIN,
                                START, TYPE, VARIANT, VEL, inactive, owner_at)
from ...kernels.update_body import (ballistic_update, euler_update, heun_correct_particle,
                                    heun_predict_particle, relaxed_flight_update, scan_particle,
                                    scan_values, write_loads)

RATIO_SLACK = 1.0 - 1e-12
"""Factor on the pair pass's test ``delta > max_ratio * size`` before it divides: the test then
passes for every pair whose ratio ``fl(delta / size)`` exceeds ``max_ratio`` (the rounding of
the quotient and of the product is below 3 ulps), so the statistic is exact."""

STAT_CONTACTS = 0
STAT_MAX_OVERLAP = 1
STAT_ENERGY = 2
STAT_WALL_CONTACTS = 3
N_STATS = 4


@cpu_chunk
def pair_chunk(c, pairs, kin, props, law, hist_in, hist_out, dt, acc, stats):
    """Chunk c of :func:`pair_forces`: the pairs of its owners (``owner_at(pairs[OWNERS],
    k)`` for k in ``pairs[CHUNKS][c]`` .. ``pairs[CHUNKS][c + 1] - 1``)."""
    chunk_bounds = pairs[CHUNKS]
    owners = pairs[OWNERS]
    partners = pairs[PARTNERS]
    images = pairs[IMAGES]
    start = pairs[START]
    shifts = pairs[SHIFTS]
    active = pairs[ACTIVE]
    x = kin[POS]
    radius = props[RADIUS]
    ptype = props[TYPE]
    table = law[PP]
    masks = acc[ACC_BLOCKS]
    shift = acc[ACC_SHIFT][0]
    buf = acc[ACC_BUFFER][c]
    mask = 0
    contacts = 0
    max_ratio = 0.0
    energy = 0.0
    for k in range(np.uint64(chunk_bounds[c]), np.uint64(chunk_bounds[c + 1])):
        i = owner_at(owners, k)          # k itself for EVERY_OWNER
        if inactive(active, i):          # no test at all for EVERY_PARTICLE
            continue
        ti = ptype[i]
        for s in range(np.uint64(start[i]), np.uint64(start[i + 1])):
            j = np.uint64(partners[s])
            if inactive(active, j):
                continue
            code = np.uint64(images[s])
            dx, dy, dz, dist2 = pair_separation(i, j, x, shifts[code, 0], shifts[code, 1],
                                                shifts[code, 2])
            reach = radius[i] + radius[j]
            if dist2 >= reach * reach:       # not touching: the spring resets
                hist_out[s, 0] = 0.0
                hist_out[s, 1] = 0.0
                hist_out[s, 2] = 0.0
                continue
            (delta, fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz, hx, hy, hz,
             e) = particle_pair(i, j, dx, dy, dz, dist2, x, kin[VEL], kin[SPIN], radius,
                                props[MASS], table[ti, ptype[j]], law[MODEL],
                                hist_in[s, 0], hist_in[s, 1], hist_in[s, 2], dt,
                                pairs[VARIANT])
            hist_out[s, 0] = hx
            hist_out[s, 1] = hy
            hist_out[s, 2] = hz
            if delta > 0.0:
                buf[i, 0] += fx
                buf[i, 1] += fy
                buf[i, 2] += fz
                buf[i, 3] += tix
                buf[i, 4] += tiy
                buf[i, 5] += tiz
                buf[j, 0] -= fx
                buf[j, 1] -= fy
                buf[j, 2] -= fz
                buf[j, 3] += tjx
                buf[j, 4] += tjy
                buf[j, 5] += tjz
                mask |= (1 << (i >> shift)) | (1 << (j >> shift))
                contacts += 1
                # the division only where the ratio can exceed the chunk's largest (a
                # superset of those pairs: RATIO_SLACK covers the product's rounding)
                size = 2.0 * min(radius[i], radius[j])
                if delta > max_ratio * size * RATIO_SLACK:
                    ratio = delta / size
                    if ratio > max_ratio:
                        max_ratio = ratio
                energy += e
    masks[c] = mask
    stats[c, STAT_CONTACTS] = contacts
    stats[c, STAT_MAX_OVERLAP] = max_ratio
    stats[c, STAT_ENERGY] = energy
    stats[c, STAT_WALL_CONTACTS] = 0.0


@cpu_step_launcher
def pair_forces(pairs, kin, props, law, hist_in, hist_out, dt, acc, stats):
    """Contact loads of all listed pairs added into the accumulator ``acc``: chunk c's into
    ``acc[ACC_BUFFER][c, i, 0:6]`` (force, torque), the blocks of rows it adds into marked
    in ``acc[ACC_BLOCKS][c]`` (:mod:`grainflow.kernels.records`).

    The buffers must hold zeros on entry (the particle pass that consumes them clears what it
    reads; the backend clears them after an interrupted evaluation): a chunk touches only the
    rows of its owners' contacts, which after a spatial reordering lie in a few blocks (a
    periodic wrap adds those of the opposite face), while zeroing every chunk's whole buffer
    each pass was work that does not shrink with more threads.
    Writes the new springs to ``hist_out`` (one per pair slot, (m, 3)) (``hist_in`` is not
    modified) and per-chunk statistics (contacts, max overlap / diameter, elastic energy [J])
    to ``stats[c]``. With an active mask in ``pairs[ACTIVE]`` and the active indices in
    ``pairs[OWNERS]`` (a multirate sub-step), only the active owners are visited and only
    pairs of two active particles evaluated; the other slots are left as they are.
    """
    nchunks = pairs[CHUNKS].shape[0] - 1
    for c in prange(nchunks):
        pair_chunk(np.int64(c), pairs, kin, props, law, hist_in, hist_out, dt, acc, stats)


@body
def particle_loads(i, kin, props, terms, dt, acc, loads):
    """Total force [N] and torque [N m] on particle i into ``loads``: the per-chunk pair
    buffers of the accumulator ``acc`` summed in chunk order (only those whose block mask
    holds i's block; the rows read are cleared), then the particle-stage force terms
    (:func:`~grainflow.forces.registry.add_particle_terms`, the walls' part read back from
    ``loads[i]``, where the term stage of this pass wrote it). Returns the totals (fx, fy, fz [N], tx, ty, tz
    [N m], as written).

    Skipping a buffer whose block is clear skips adding +0.0, which changes no sum: the sum
    starts at +0.0 and so is never -0.0."""
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    buffers = acc[ACC_BUFFER]
    masks = acc[ACC_BLOCKS]
    bit = 1 << (i >> acc[ACC_SHIFT][0])
    for b in range(buffers.shape[0]):
        if masks[b] & bit:
            row = buffers[b, i]
            fx += row[0]
            fy += row[1]
            fz += row[2]
            tx += row[3]
            ty += row[4]
            tz += row[5]
            row[0] = 0.0
            row[1] = 0.0
            row[2] = 0.0
            row[3] = 0.0
            row[4] = 0.0
            row[5] = 0.0
    fx, fy, fz, tx, ty, tz = add_particle_terms(i, kin, props, terms, loads, dt, fx, fy, fz,
                                                tx, ty, tz)
    write_loads(i, loads, fx, fy, fz, tx, ty, tz)
    return fx, fy, fz, tx, ty, tz


@body
def _merge_term_stats(stats, c, wall_contacts, max_ratio, energy):
    stats[c, STAT_WALL_CONTACTS] = wall_contacts
    if max_ratio > stats[c, STAT_MAX_OVERLAP]:
        stats[c, STAT_MAX_OVERLAP] = max_ratio
    stats[c, STAT_ENERGY] += energy


@body
def tally_scan(i, d2, bad, outside, crossed, worst, first_bad, first_out, crossings):
    """One particle's post-step scan (:func:`~grainflow.kernels.update_body.scan_values`)
    added to its chunk's tally: (largest squared displacement, first non-finite index, first
    outside index, watch-plane crossings)."""
    if bad and first_bad < 0:
        first_bad = i
    if outside and first_out < 0:
        first_out = i
    if crossed:
        crossings += 1
    if d2 > worst:
        worst = d2
    return worst, first_bad, first_out, crossings


@body
def reduce_scan(res, red, nchunks):
    """The chunks' scan tallies ``res`` (nchunks, 4) reduced into ``red`` (length 4): largest
    squared displacement [m^2], and 1 / 0 flags for non-finite, outside, at a watch plane."""
    red[0] = 0.0
    red[1] = 0.0
    red[2] = 0.0
    red[3] = 0.0
    for c in range(nchunks):
        red[0] = max(red[0], res[c, 0])
        if res[c, 1] >= 0:
            red[1] = 1.0
        if res[c, 2] >= 0:
            red[2] = 1.0
        if res[c, 3] > 0:
            red[3] = 1.0


@cpu_chunk
def particle_chunk(c, step, n, kin, props, law, terms, wall_in, wall_out, dt, acc, loads, stats):
    """Chunk c of :func:`particle_forces`: particles c step .. min(n, (c + 1) step) - 1."""
    lo = np.uint64(c * step)
    hi = np.uint64(min(n, (c + 1) * step))
    wall_contacts, max_ratio, energy = particle_term_stage(lo, hi, kin, props, law, terms,
                                                           wall_in, wall_out, dt,
                                                           loads)
    for i in range(lo, hi):
        particle_loads(i, kin, props, terms, dt, acc, loads)
    _merge_term_stats(stats, c, wall_contacts, max_ratio, energy)


@cpu_step_launcher
def particle_forces(n, nchunks, kin, props, law, terms, wall_in, wall_out, dt, acc,
                    loads, stats):
    """The particle pass alone (:func:`particle_loads` into ``loads``): a force evaluation
    without an update, for callers that need the loads at a given state."""
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        particle_chunk(np.int64(c), step, n, kin, props, law, terms, wall_in, wall_out, dt, acc,
                       loads, stats)


@cpu_chunk
def euler_chunk(c, step, n, kin, props, law, terms, wall_in, wall_out, dt, acc, loads, stats,
                bounds, out, res):
    """Chunk c of :func:`euler_pass`: particles c step .. min(n, (c + 1) step) - 1."""
    lo = np.uint64(c * step)
    hi = np.uint64(min(n, (c + 1) * step))
    wall_contacts, max_ratio, energy = particle_term_stage(lo, hi, kin, props, law, terms,
                                                           wall_in, wall_out, dt,
                                                           loads)
    worst = 0.0
    first_bad = -1
    first_out = -1
    crossings = 0
    for i in range(lo, hi):
        fx, fy, fz, tx, ty, tz = particle_loads(i, kin, props, terms, dt, acc, loads)
        px, py, pz, vx, vy, vz = euler_update(i, fx, fy, fz, tx, ty, tz, kin, props, dt,
                                              out)
        d2, bad, outside, crossed = scan_values(i, px, py, pz, vx, vy, vz, bounds)
        worst, first_bad, first_out, crossings = tally_scan(
            i, d2, bad, outside, crossed, worst, first_bad, first_out, crossings)
    _merge_term_stats(stats, c, wall_contacts, max_ratio, energy)
    res[c, 0] = worst
    res[c, 1] = first_bad
    res[c, 2] = first_out
    res[c, 3] = crossings


@cpu_step_launcher
def euler_pass(n, nchunks, kin, props, law, terms, wall_in, wall_out, dt, acc, loads,
               stats, bounds, out, res, red):
    """The particle pass (:func:`particle_loads` into ``loads``) fused with the symplectic
    Euler update (:func:`~grainflow.kernels.update_body.euler_update`, from ``kin`` into
    ``out``) and the post-step scan (:func:`~grainflow.kernels.update_body.scan_values`), in
    one parallel region; the loads and the new state pass from body to body in registers.

    Writes into ``red`` (length 4), reduced over the chunks (per-chunk scratch ``res``,
    (nchunks, 4)): the largest squared displacement of the new positions since the neighbour
    build [m^2] (inf if non-finite), 1 if a position or velocity is non-finite, 1 if a particle
    is outside a non-periodic extent of the domain, 1 if a particle is at a watch plane of the
    bounds record (else 0)."""
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        euler_chunk(np.int64(c), step, n, kin, props, law, terms, wall_in, wall_out, dt, acc,
                    loads, stats, bounds, out, res)
    reduce_scan(res, red, nchunks)


@body
def run_must_stop(red, stats, nchunks, disp2_limit, overlap_limit, t, t_stop):
    """Whether a run of steps in one call must stop before its next step, for Python to act:
    the last scan (``red``, as :func:`euler_pass` writes it) found a displacement above
    ``disp2_limit`` [m^2] (the list would no longer be valid), a non-finite value, a particle
    outside the box or at a watch plane; an overlap / diameter above ``overlap_limit``; the
    time ``t`` [s] has reached ``t_stop`` (the earliest hook due)."""
    if red[0] > disp2_limit or red[1] > 0.0 or red[2] > 0.0 or red[3] > 0.0:
        return True
    worst = 0.0
    for c in range(nchunks):
        worst = max(worst, stats[c, STAT_MAX_OVERLAP])
    if worst > overlap_limit:
        return True
    return t >= t_stop


@body
def next_step_size(t, t_end, eps_end, dt, full, land):
    """Size [s] of a run's next fixed step on the way to ``t_end`` [s] (the landing rule of
    ``Simulation.advance_to``): dt while a full step ``full`` [s] fits (``t_end - t > full``);
    then, with ``land``, the landing step min(dt, t_end - t) while ``t < t_end - eps_end``
    (:func:`~grainflow.integrators.base.landing_step`, as the Simulation's single step with
    ``dt_limit`` takes it); 0: none, the run ends."""
    if t_end - t > full:
        return dt
    if land and t < t_end - eps_end:
        return min(dt, t_end - t)
    return 0.0


@body
def run_step_size(k, red, stats, nchunks, disp2_limit, overlap_limit, t, t_stop, t_end,
                  eps_end, dt, full, land):
    """Size [s] of step k of a run of steps in one call: dt for the first (the caller checked
    it); after it 0 where the run must stop for Python (:func:`run_must_stop`, on the last
    step's scan ``red`` and ``stats``) or no step is left before ``t_end``
    (:func:`next_step_size`). Callable from Python too (``benchmarks/contact_log.py`` splits a
    run into single calls by it)."""
    if k == 0:
        return dt
    if run_must_stop(red, stats, nchunks, disp2_limit, overlap_limit, t, t_stop):
        return 0.0
    return next_step_size(t, t_end, eps_end, dt, full, land)


@body
def time_after(t, s, t_end):
    """The time after a step of s [s] from t [s]: exactly ``t_end`` where the step is the
    remainder (a landing step), else t + s (the Simulation's ``land_on`` rule)."""
    if s == t_end - t:
        return t_end
    return t + s


@body
def advance_wall_rows(rows, s):
    """Move every wall row with a non-zero velocity rigidly by s [s]: point += s v (the sums
    of :func:`grainflow.forces.walls.advance_walls`, which a single step's commit runs)."""
    for k in range(rows.shape[0]):
        vx = rows[k, COL_VELOCITY]
        vy = rows[k, COL_VELOCITY + 1]
        vz = rows[k, COL_VELOCITY + 2]
        if vx != 0.0 or vy != 0.0 or vz != 0.0:
            rows[k, COL_POINT] = rows[k, COL_POINT] + s * vx
            rows[k, COL_POINT + 1] = rows[k, COL_POINT + 1] + s * vy
            rows[k, COL_POINT + 2] = rows[k, COL_POINT + 2] + s * vz


@cpu_step_sequence
def euler_steps(k_max, t, dt, t_stop, t_end, eps_end, disp2_limit, overlap_limit, land, n,
                nchunks, pairs, kin, props, law, terms, hist, wall_hist, acc, loads, stats,
                bounds, res, red):
    """Up to ``k_max`` symplectic Euler steps of dt [s] from time ``t`` [s] in one call, in
    place: each step is :func:`pair_forces` then :func:`euler_pass`, exactly as one step from
    Python, with the new state, loads and springs written over the current ones (``kin``,
    ``loads``, ``hist``, ``wall_hist``; exact, since each particle's update and each spring
    slot read only their own old values, after the pair pass has read every position).
    ``bounds`` holds the list's reference positions.

    A step is taken only while nothing would make Python act before it
    (:func:`run_must_stop`: the list stays valid, every value finite, every particle in the
    box and off the watch planes, no overlap / diameter above ``overlap_limit``, no hook due
    at ``t_stop`` [s]) and a step is left before ``t_end`` [s] (:func:`next_step_size`: full
    steps, then, with ``land``, the landing step on ``t_end``). Moving plane walls advance
    with each step (:func:`advance_wall_rows`; the rows' velocities are those of the run:
    the caller stops it at a wall's motion start). The caller has checked the first step, a
    full one. Returns (steps taken, new time [s]); ``stats`` and ``red`` hold
    the last step's statistics and scan."""
    k = 0
    full = dt * (1.0 + 1e-9)
    while k < k_max:
        s = run_step_size(k, red, stats, nchunks, disp2_limit, overlap_limit, t, t_stop,
                          t_end, eps_end, dt, full, land)
        if s == 0.0:
            break
        pair_forces(pairs, kin, props, law, hist, hist, s, acc, stats)
        euler_pass(n, nchunks, kin, props, law, terms, wall_hist, wall_hist, s, acc, loads,
                   stats, bounds, kin, res, red)
        advance_wall_rows(terms[WALL_ROWS], s)
        t = time_after(t, s, t_end)
        k += 1
    return k, t


@body
def contact_total(stats, nchunks):
    """Pair and wall contacts of the last evaluation's statistics [-]."""
    contacts = 0.0
    for c in range(nchunks):
        contacts += stats[c, STAT_CONTACTS] + stats[c, STAT_WALL_CONTACTS]
    return contacts


FLIGHT_HALF_SKIN, FLIGHT_GMAG, FLIGHT_SKIN_MARGIN, FLIGHT_ONSET_MARGIN, FLIGHT_MIN_STEPS, \
    FLIGHT_CONTACT_FREE, FLIGHT_WIDEST, FLIGHT_STOP_AFTER = range(8)
"""Slots of :func:`euler_free_steps`' ``flight`` parameters (float64 (8,)): half the list's
skin [m], |g| [m/s^2], the skin and onset margins and the fewest fixed steps a flight must
replace (:mod:`grainflow.integrators.free_flight`), 1 if the last evaluation found no
contact, the widest skin a flight's list may get [m], 1 if the loop must stop after a flight
(the scheme gives a wide list back before the next contact)."""
COUNT_FIXED, COUNT_FLIGHTS, COUNT_REPLACED, COUNT_SCANS, COUNT_SKIN_STOP = range(5)
"""Slots of :func:`euler_free_steps`' ``counts`` (int64 (5,)): fixed steps, free-flight
steps, the fixed steps they replaced, free-flight scans, 1 if the loop stopped for the
skin."""


@cpu_step_sequence
def euler_free_steps(k_max, t, dt, t_stop, t_end, eps_end, disp2_limit, overlap_limit, land, n,
                     nchunks, pairs, kin, props, law, terms, hist, wall_hist, acc, loads, stats,
                     bounds, res, red, x_ref, every, free_res, free_red, flight, counts):
    """The contact-aware scheme's steps in one call (``scheme = "euler-free"``,
    :mod:`grainflow.integrators.free_flight`): :func:`euler_steps`' fixed steps, stops
    (:func:`run_must_stop`) and landing step (:func:`next_step_size`), and, wherever the
    last evaluation found no contact (every spring is then zero) and
    :func:`free_flight_scan` finds nothing touching, one exact free-flight step
    (:func:`ballistic_pass` over the indices ``every``) of kf fixed steps,

        kf = floor(min(onset margin x t_onset, t_stop - t, t_end - eps_end - t, t_skin) / dt),

    taken where kf >= the fewest (``flight``, :data:`FLIGHT_MIN_STEPS`); t_skin from
    :func:`~grainflow.kernels.onset_body.skin_time` with the skin budget of ``flight``
    minus the largest displacement from ``x_ref``. A flight counts as one step; it leaves
    ``stats`` zero (no contact). The loop stops, for Python to rebuild the list, where the
    skin stops a flight before the other limits and a wider list (up to
    :data:`FLIGHT_WIDEST`) would let it go further, or the skin is used up (``counts``
    :data:`COUNT_SKIN_STOP`): the decisions of the scheme's Python side, so one step at a time
    and this loop take the same steps.
    Returns (steps taken, new time [s]); ``counts`` (:data:`COUNT_FIXED` ..) the fixed steps,
    the flights, the fixed steps they replaced and the scans."""
    k = 0
    fixed = 0
    flights = 0
    replaced = 0
    scans = 0
    skin_stop = 0
    free = flight[FLIGHT_CONTACT_FREE] > 0.0
    fewest = flight[FLIGHT_MIN_STEPS]
    full = dt * (1.0 + 1e-9)
    while k < k_max:
        s = run_step_size(k, red, stats, nchunks, disp2_limit, overlap_limit, t, t_stop,
                          t_end, eps_end, dt, full, land)
        if s == 0.0:
            break
        if free and s == dt:
            # the list's geometry only (records.LIST_GEOMETRY slots): the scan compiles
            # once whatever the law variant
            free_flight_scan(pairs[0:5], kin, props, terms, x_ref, free_res, free_red)
            scans += 1
            if free_red[0] == 0.0 and free_red[1] > fewest * dt:
                other = min(free_red[1] * flight[FLIGHT_ONSET_MARGIN],
                            min(t_stop - t, t_end - eps_end - t))
                if other > fewest * full:
                    t_skin = skin_time(flight[FLIGHT_SKIN_MARGIN]
                                       * (flight[FLIGHT_HALF_SKIN] - math.sqrt(free_red[3])),
                                       math.sqrt(free_red[2]), flight[FLIGHT_GMAG])
                    limit = min(other, t_skin)
                    kf = int(limit / full) if limit < np.inf else 1 << 40
                    if t_skin < other:
                        # the skin stops the flight: return for a wider list where one
                        # would be wider (twice the reach over the other limits, capped) or
                        # the skin is used up (the rule of the scheme's Python side)
                        want = flight[FLIGHT_WIDEST]
                        if other < np.inf:
                            vmax = math.sqrt(free_red[2])
                            reach = vmax * other + 0.5 * flight[FLIGHT_GMAG] * other * other
                            want = min(want, 2.0 * reach / flight[FLIGHT_SKIN_MARGIN])
                        if want > 2.0 * flight[FLIGHT_HALF_SKIN] or kf < fewest:
                            skin_stop = 1
                            break
                    if kf >= fewest:
                        ballistic_pass(every, nchunks, kin, props, terms, kf * dt, loads,
                                       bounds, kin, res, red)
                        for c in range(stats.shape[0]):
                            for q in range(stats.shape[1]):
                                stats[c, q] = 0.0
                        t = t + kf * dt
                        k += 1
                        flights += 1
                        replaced += kf
                        if flight[FLIGHT_STOP_AFTER] > 0.0:
                            break
                        continue
        pair_forces(pairs, kin, props, law, hist, hist, s, acc, stats)
        euler_pass(n, nchunks, kin, props, law, terms, wall_hist, wall_hist, s, acc, loads,
                   stats, bounds, kin, res, red)
        t = time_after(t, s, t_end)
        k += 1
        fixed += 1
        free = contact_total(stats, nchunks) == 0.0
    counts[COUNT_FIXED] = fixed
    counts[COUNT_FLIGHTS] = flights
    counts[COUNT_REPLACED] = replaced
    counts[COUNT_SCANS] = scans
    counts[COUNT_SKIN_STOP] = skin_stop
    return k, t


@cpu_chunk
def free_flight_chunk(c, pairs, kin, props, terms, x_ref, res):
    """Chunk c of :func:`free_flight_scan`: the owners of ``pairs[CHUNKS][c]`` ..
    ``pairs[CHUNKS][c + 1] - 1``."""
    chunk_bounds = pairs[CHUNKS]
    partners = pairs[PARTNERS]
    images = pairs[IMAGES]
    start = pairs[START]
    shifts = pairs[SHIFTS]
    x = kin[POS]
    v = kin[VEL]
    radius = props[RADIUS]
    rows = terms[WALL_ROWS]
    reach_mask = terms[WALL_REACH]
    g = terms[GRAVITY]
    nw = rows.shape[0]
    touching = 0
    earliest = np.inf
    vmax2 = 0.0
    dmax2 = 0.0
    for i in range(np.uint64(chunk_bounds[c]), np.uint64(chunk_bounds[c + 1])):
        for s in range(np.uint64(start[i]), np.uint64(start[i + 1])):
            j = np.uint64(partners[s])
            code = np.uint64(images[s])
            dx, dy, dz, dist2 = pair_separation(i, j, x, shifts[code, 0], shifts[code, 1],
                                                shifts[code, 2])
            t = pair_onset(dx, dy, dz, dist2, radius[i] + radius[j], v[j, 0] - v[i, 0],
                           v[j, 1] - v[i, 1], v[j, 2] - v[i, 2])
            if t == 0.0:
                touching += 1
            earliest = min(earliest, t)
        v2 = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
        vmax2 = max(vmax2, v2)
        d2 = 0.0
        for a in range(3):
            d = x[i, a] - x_ref[i, a]
            d2 += d * d
        dmax2 = max(dmax2, d2)
        if nw != 0 and reach_mask[i] != 0:
            for w in range(nw):
                if w < MASKED_WALLS and (reach_mask[i] >> w) & 1 == 0:
                    continue
                t = wall_onset(x[i, 0], x[i, 1], x[i, 2], v[i, 0], v[i, 1], v[i, 2],
                               radius[i], g[0], g[1], g[2], rows[w])
                if t == 0.0:
                    touching += 1
                earliest = min(earliest, t)
    res[c, 0] = touching
    res[c, 1] = earliest
    res[c, 2] = vmax2
    res[c, 3] = dmax2


@cpu_step_launcher
def free_flight_scan(pairs, kin, props, terms, x_ref, res, red):
    """What a free-flight step needs to know about the state ``kin``, in one pass over the
    listed pairs and the particles: pairs and walls touching now, the earliest predicted
    contact onset in free flight (:mod:`grainflow.kernels.onset_body`: listed pairs, and the
    analytic walls in each particle's reach mask), the largest speed and the largest
    displacement from the list's reference positions ``x_ref``.

    Writes into ``red`` (length 4), reduced over the chunks of the pair list (per-chunk
    scratch ``res``, (nchunks, 4)): the number of touching pairs and walls, the earliest
    onset [s] (0 if something touches, inf if nothing can), the largest |v|^2 [m^2/s^2], the
    largest squared displacement [m^2]."""
    chunk_bounds = pairs[CHUNKS]
    nchunks = chunk_bounds.shape[0] - 1
    for c in prange(nchunks):
        free_flight_chunk(np.int64(c), pairs, kin, props, terms, x_ref, res)
    red[0] = 0.0
    red[1] = np.inf
    red[2] = 0.0
    red[3] = 0.0
    for c in range(nchunks):
        red[0] += res[c, 0]
        red[1] = min(red[1], res[c, 1])
        red[2] = max(red[2], res[c, 2])
        red[3] = max(red[3], res[c, 3])


@cpu_chunk
def ballistic_chunk(c, step, idx, kin, props, terms, dt, loads, bounds, out, res):
    """Chunk c of :func:`ballistic_pass`: ``idx[c step .. min(n, (c + 1) step) - 1]``."""
    g = terms[GRAVITY]
    coefficient = terms[FLUID_COEFFICIENT]
    constant = terms[FLUID_FORCE]
    impulse = terms[FLUID_IMPULSE]
    collect = terms[FLUID_COLLECT][0] != 0.0
    fluid = coefficient.shape[0] != 0
    v = kin[VEL]
    mass = props[MASS]
    n = idx.shape[0]
    lo = np.uint64(c * step)
    hi = np.uint64(min(n, (c + 1) * step))
    worst = 0.0
    first_bad = -1
    first_out = -1
    crossings = 0
    for k in range(lo, hi):
        i = np.uint64(idx[k])
        m = mass[i]
        if fluid:
            # the frozen fluid force F = C - B v: exact relaxation (forces.fluid)
            b = coefficient[i]
            fx = m * g[0] + constant[i, 0] - b * v[i, 0]
            fy = m * g[1] + constant[i, 1] - b * v[i, 1]
            fz = m * g[2] + constant[i, 2] - b * v[i, 2]
            write_loads(i, loads, fx, fy, fz, 0.0, 0.0, 0.0)
            ux = v[i, 0]
            uy = v[i, 1]
            uz = v[i, 2]
            px, py, pz, vx, vy, vz = relaxed_flight_update(i, fx / m, fy / m, fz / m, b / m,
                                                           kin, dt, out)
            if collect:
                # the fluid's impulse: m (v' - v) less gravity's m g dt [N s]
                impulse[i, 0] += m * (vx - ux) - m * g[0] * dt
                impulse[i, 1] += m * (vy - uy) - m * g[1] * dt
                impulse[i, 2] += m * (vz - uz) - m * g[2] * dt
        else:
            write_loads(i, loads, m * g[0], m * g[1], m * g[2], 0.0, 0.0, 0.0)
            px, py, pz, vx, vy, vz = ballistic_update(i, g[0], g[1], g[2], kin, dt, out)
        d2, bad, outside, crossed = scan_values(i, px, py, pz, vx, vy, vz, bounds)
        worst, first_bad, first_out, crossings = tally_scan(
            i, d2, bad, outside, crossed, worst, first_bad, first_out, crossings)
    res[c, 0] = worst
    res[c, 1] = first_bad
    res[c, 2] = first_out
    res[c, 3] = crossings


@cpu_step_launcher
def ballistic_pass(idx, nchunks, kin, props, terms, dt, loads, bounds, out, res, red):
    """The exact free flight over dt [s] of the particles ``idx`` (int64 indices), ``kin``
    -> ``out``, under gravity alone (:func:`~grainflow.kernels.update_body.
    ballistic_update`; loads m g and no torque into ``loads``) or, where the record holds a
    fluid force, under gravity and the frozen fluid force F = C - B v (:func:`~grainflow.
    kernels.update_body.relaxed_flight_update`; loads m g + F at the start; the fluid's
    impulse m (v' - v) - m g dt added to its impulse field while it collects), fused with
    the post-step scan: ``red``
    (length 4) as in :func:`euler_pass`, over these particles. The caller has established
    that none of them touches anything within dt (:func:`free_flight_scan`,
    :func:`mark_active`)."""
    n = idx.shape[0]
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        ballistic_chunk(np.int64(c), step, idx, kin, props, terms, dt, loads, bounds, out, res)
    reduce_scan(res, red, nchunks)


@cpu_chunk
def mark_active_chunk(c, pairs, kin, props, terms, horizon, gap, flags, touching, hist, wall_hist,
                      x_ref, res):
    """Chunk c of :func:`mark_active`: the owners of ``pairs[CHUNKS][c]`` ..
    ``pairs[CHUNKS][c + 1] - 1``."""
    chunk_bounds = pairs[CHUNKS]
    partners = pairs[PARTNERS]
    images = pairs[IMAGES]
    start = pairs[START]
    shifts = pairs[SHIFTS]
    x = kin[POS]
    v = kin[VEL]
    radius = props[RADIUS]
    rows = terms[WALL_ROWS]
    reach_mask = terms[WALL_REACH]
    g = terms[GRAVITY]
    nw = rows.shape[0]
    vmax2 = 0.0
    dmax2 = 0.0
    for i in range(np.uint64(chunk_bounds[c]), np.uint64(chunk_bounds[c + 1])):
        vmax2 = max(vmax2, v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
        d2 = 0.0
        for a in range(3):
            d = x[i, a] - x_ref[i, a]
            d2 += d * d
        dmax2 = max(dmax2, d2)
        for s in range(np.uint64(start[i]), np.uint64(start[i + 1])):
            j = np.uint64(partners[s])
            code = np.uint64(images[s])
            dx, dy, dz, dist2 = pair_separation(i, j, x, shifts[code, 0], shifts[code, 1],
                                                shifts[code, 2])
            reach = radius[i] + radius[j]
            if dist2 >= reach * reach:
                hist[s, 0] = 0.0
                hist[s, 1] = 0.0
                hist[s, 2] = 0.0
            if dist2 <= reach * reach:           # (pair_onset at the contact distance: 0)
                touching[i] = 1
                touching[j] = 1
            t = pair_onset(dx, dy, dz, dist2, reach + gap, v[j, 0] - v[i, 0],
                           v[j, 1] - v[i, 1], v[j, 2] - v[i, 2])
            if t <= horizon:
                flags[i] = 1
                flags[j] = 1
        if nw != 0 and reach_mask[i] != 0:
            for w in range(nw):
                if w < MASKED_WALLS and (reach_mask[i] >> w) & 1 == 0:
                    continue
                if wall_onset(x[i, 0], x[i, 1], x[i, 2], 0.0, 0.0, 0.0, radius[i], 0.0,
                              0.0, 0.0, rows[w]) != 0.0:
                    # a plane it does not touch now (0: touching, or a revolved wall,
                    # evaluated; a moving plane's own velocity gives a finite onset)
                    wall_hist[i, w, 0] = 0.0
                    wall_hist[i, w, 1] = 0.0
                    wall_hist[i, w, 2] = 0.0
                else:
                    touching[i] = 1
                t = wall_onset(x[i, 0], x[i, 1], x[i, 2], v[i, 0], v[i, 1], v[i, 2],
                               radius[i] + gap, g[0], g[1], g[2], rows[w])
                if t <= horizon:
                    flags[i] = 1
    res[c, 0] = vmax2
    res[c, 1] = dmax2


@cpu_step_launcher
def mark_active(pairs, kin, props, terms, horizon, gap, flags, touching, hist, wall_hist, x_ref,
                res, red):
    """The active set of a multirate coarse step into ``flags`` (n,) int8 (1: active; the
    caller zeroes it), and into ``touching`` (n,) int8 (zeroed by the caller) 1 for every
    particle that touches a listed partner or a wall now (a surface of revolution within
    reach counts as touching): both ends of every listed pair that touches now or can come within a
    distance R_i + R_j + ``gap`` [m] of each other within ``horizon`` [s] in free flight
    (onset <= horizon: horizon 0 and gap 0 mark the pairs touching now), and every particle
    that touches, or can come within R + ``gap`` of, an analytic wall within reach
    (:mod:`grainflow.kernels.onset_body`; a surface of revolution within reach always
    marks). ``gap`` is the scheme's margin for paths that leave free flight. Two chunks may
    set the same flag to 1 at once: the same value, so the result does not depend on the
    order.

    Also resets to zero the spring of every listed pair (``hist``) and every plane wall
    (``wall_hist``) that does not touch now, as the next force evaluation would: the
    sub-steps evaluate only active pairs, and a spring left from a contact that ended must
    not come back when the pair touches again. (A spring is read only while its pair
    touches, so this changes no result of a full evaluation.) Writes into ``red`` (length
    2; per-chunk scratch ``res`` (nchunks, 2)) the largest |v|^2 [m^2/s^2] and the largest
    squared displacement from ``x_ref`` [m^2]."""
    chunk_bounds = pairs[CHUNKS]
    nchunks = chunk_bounds.shape[0] - 1
    for c in prange(nchunks):
        mark_active_chunk(np.int64(c), pairs, kin, props, terms, horizon, gap, flags, touching,
                          hist, wall_hist, x_ref, res)
    red[0] = 0.0
    red[1] = 0.0
    for c in range(nchunks):
        red[0] = max(red[0], res[c, 0])
        red[1] = max(red[1], res[c, 1])


@body
def pair_within(i, j, code, x, v, radius, shifts, horizon, gap):
    """Whether particles i and j (j's image ``code``) can come within R_i + R_j + ``gap`` [m]
    of each other within ``horizon`` [s] in free flight (:func:`pair_onset`)."""
    dx, dy, dz, dist2 = pair_separation(i, j, x, shifts[code, 0], shifts[code, 1],
                                        shifts[code, 2])
    t = pair_onset(dx, dy, dz, dist2, radius[i] + radius[j] + gap, v[j, 0] - v[i, 0],
                   v[j, 1] - v[i, 1], v[j, 2] - v[i, 2])
    return t <= horizon


@body
def flag_within(i, j, o, code, flags, queue, tail, x, v, radius, shifts, horizon, gap):
    """Flag and queue particle o (i or j, not yet flagged) when the pair (i, j) is
    :func:`pair_within` reach; returns the queue's new length."""
    if flags[o] == 0 and pair_within(i, j, code, x, v, radius, shifts, horizon, gap):
        flags[o] = 1
        queue[tail] = o
        return tail + 1
    return tail


@cpu_serial_pass
def grow_active(flags, queue, idx, rest, start, partners, images, shifts, rev_start, rev_slot,
                slot_owner, x, v, radius, horizon, gap):
    """The closure of a multirate active set, in place in ``flags`` (n,) int8: starting from
    the particles flagged (those that touch or can touch something within ``horizon`` [s]
    in free flight: :func:`mark_active` with gap 0), every listed partner of a flagged
    particle that can come within the contact distance plus ``gap`` [m] of it within
    ``horizon`` in free flight is flagged too, and so on (a breadth-first search over the
    list, each pair seen from its owner through ``start`` / ``partners`` and from its
    partner through the reverse index ``rev_start`` / ``rev_slot`` / ``slot_owner``). Only
    a flagged particle's path can leave its free flight within the horizon (it collides),
    by at most ``gap``; two unflagged particles fly freely, exactly, and cannot touch. Then
    the sorted flagged indices go to ``idx`` and the others to ``rest``; returns their
    number in ``idx``. ``queue`` (n,) int64 is scratch. Serial: its cost is the active
    set's, not the system's (two passes over the flags aside)."""
    n = flags.shape[0]
    tail = 0
    for i in range(n):
        if flags[i] != 0:
            queue[tail] = i
            tail += 1
    head = 0
    while head < tail:
        q = np.uint64(queue[head])
        head += 1
        for s in range(np.uint64(start[q]), np.uint64(start[q + 1])):      # q the owner
            o = np.uint64(partners[s])
            tail = flag_within(q, o, o, np.uint64(images[s]), flags, queue, tail, x, v,
                               radius, shifts, horizon, gap)
        for r in range(np.uint64(rev_start[q]), np.uint64(rev_start[q + 1])):  # q the partner
            s = np.uint64(rev_slot[r])
            o = np.uint64(slot_owner[s])
            tail = flag_within(o, q, o, np.uint64(images[s]), flags, queue, tail, x, v,
                               radius, shifts, horizon, gap)
    na = 0
    nr = 0
    for i in range(n):
        if flags[i] != 0:
            idx[na] = i
            na += 1
        else:
            rest[nr] = i
            nr += 1
    return na


@cpu_chunk
def euler_subset_chunk(c, lo, hi, idx, kin, props, law, terms, wall_in, wall_out, dt, acc,
                       loads, stats, bounds, out, res):
    """Chunk c of :func:`euler_pass_subset` (and of a cluster's sub-steps,
    :mod:`grainflow.backends.cpu.cluster_launchers`): the particles ``idx[lo .. hi - 1]``."""
    wall_contacts = 0
    max_ratio = 0.0
    energy = 0.0
    worst = 0.0
    first_bad = -1
    first_out = -1
    crossings = 0
    for k in range(np.uint64(lo), np.uint64(hi)):
        i = np.uint64(idx[k])
        nw, ratio, e = particle_term_stage(i, i + np.uint64(1), kin, props, law, terms,
                                           wall_in, wall_out, dt, loads)
        wall_contacts += nw
        max_ratio = max(max_ratio, ratio)
        energy += e
        fx, fy, fz, tx, ty, tz = particle_loads(i, kin, props, terms, dt, acc, loads)
        px, py, pz, vx, vy, vz = euler_update(i, fx, fy, fz, tx, ty, tz, kin, props, dt,
                                              out)
        d2, bad, outside, crossed = scan_values(i, px, py, pz, vx, vy, vz, bounds)
        worst, first_bad, first_out, crossings = tally_scan(
            i, d2, bad, outside, crossed, worst, first_bad, first_out, crossings)
    _merge_term_stats(stats, c, wall_contacts, max_ratio, energy)
    res[c, 0] = worst
    res[c, 1] = first_bad
    res[c, 2] = first_out
    res[c, 3] = crossings


@cpu_step_launcher
def euler_pass_subset(idx, nchunks, kin, props, law, terms, wall_in, wall_out, dt, acc,
                      loads, stats, bounds, out, res, red):
    """:func:`euler_pass` over the particles ``idx`` (int64 indices: a multirate scheme's
    active set) only, the others untouched: the same bodies (the walls' term stage per
    particle, :func:`particle_loads`, the Euler update, the scan), the same arithmetic per
    particle, so with every particle in ``idx`` (in order) the state it writes is
    :func:`euler_pass`'s bitwise. ``red`` (length 4) as there, over these particles."""
    n = idx.shape[0]
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        euler_subset_chunk(np.int64(c), c * step, min(n, (c + 1) * step), idx, kin, props, law,
                           terms, wall_in, wall_out, dt, acc, loads, stats, bounds, out, res)
    reduce_scan(res, red, nchunks)


@cpu_step_sequence
def multirate_substeps(n_sub, dt, nchunks, pairs, kin, props, law, terms, hist, wall_hist,
                       acc, loads, stats, bounds, idx, res, red, total):
    """``n_sub`` symplectic Euler sub-steps of dt [s] of the active set (``pairs[ACTIVE]``
    the mask, ``idx`` its indices), in place: each is :func:`pair_forces` over the pairs of
    two active particles, then :func:`euler_pass_subset`, then the moving plane walls'
    rows advance by dt (:func:`advance_wall_rows`, as in :func:`euler_steps`); the
    inactive particles do not move here. Writes into ``total`` (length 5): the largest squared displacement from the
    list reference [m^2], non-finite, outside and watch-plane flags (any sub-step), the
    largest overlap / diameter of any sub-step; ``stats`` and ``red`` hold the last
    sub-step's."""
    for k in range(5):
        total[k] = 0.0
    for s in range(n_sub):
        pair_forces(pairs, kin, props, law, hist, hist, dt, acc, stats)
        euler_pass_subset(idx, nchunks, kin, props, law, terms, wall_hist, wall_hist, dt,
                          acc, loads, stats, bounds, kin, res, red)
        advance_wall_rows(terms[WALL_ROWS], dt)
        total[0] = max(total[0], red[0])
        for k in range(1, 4):
            if red[k] > 0.0:
                total[k] = 1.0
        for c in range(nchunks):
            total[4] = max(total[4], stats[c, STAT_MAX_OVERLAP])


@cpu_chunk
def heun_predict_chunk(ch, step, n, nw, kin, loads, props, dt, out, x_ref, start, hist, hist_prev,
                       hist_out, wall_hist, wall_hist_prev, wall_hist_out, c, res):
    """Chunk ch of :func:`heun_predict`: particles ch step .. min(n, (ch + 1) step) - 1."""
    worst = 0.0
    for i in range(np.uint64(ch * step), np.uint64(min(n, (ch + 1) * step))):
        heun_predict_particle(i, kin, loads, props, dt, out)
        d2 = 0.0
        for a in range(3):
            d = out[POS][i, a] - x_ref[i, a]
            d2 += d * d
        if not d2 < np.inf:
            d2 = np.inf
        if d2 > worst:
            worst = d2
        for s in range(np.uint64(start[i]), np.uint64(start[i + 1])):
            for a in range(3):
                h = hist[s, a]
                hist_out[s, a] = h + c * (h - hist_prev[s, a])
        for w in range(nw):
            for a in range(3):
                h = wall_hist[i, w, a]
                wall_hist_out[i, w, a] = h + c * (h - wall_hist_prev[i, w, a])
    res[ch] = worst


@cpu_step_launcher
def heun_predict(n, nchunks, kin, loads, props, dt, out, x_ref, start, hist, hist_prev,
                 hist_out, wall_hist, wall_hist_prev, wall_hist_out, c, res):
    """The Euler predictor (:func:`heun_predict_particle`, ``kin`` -> ``out``) fused with the
    corrector's input springs, in one pass over the particles.

    Springs: out = hist + c (hist - prev) over the pair slots of owner i (start[i] ..
    start[i+1]-1) and every wall slot of particle i [m]: the spring half-advanced with the previous step's rate
    (c = dt / (2 s_prev); :mod:`grainflow.integrators.adaptive`); c = 0 copies. Returns the
    largest squared displacement of x* from the neighbour list's reference positions
    ``x_ref`` [m^2] (inf: non-finite); ``res`` (nchunks,) is per-chunk scratch."""
    step = (n + nchunks - 1) // nchunks
    nw = wall_hist.shape[1]
    for ch in prange(nchunks):
        heun_predict_chunk(np.int64(ch), step, n, nw, kin, loads, props, dt, out, x_ref, start,
                           hist, hist_prev, hist_out, wall_hist, wall_hist_prev, wall_hist_out, c,
                           res)
    worst = 0.0
    for ch in range(nchunks):
        if not res[ch] <= worst:
            worst = res[ch]
    return worst


@cpu_chunk
def heun_correct_chunk(c, step, n, trial, props, law, terms, wall_in, wall_out, s, acc,
                       trial_loads, stats, kin, loads, dt, out, bounds, res):
    """Chunk c of :func:`heun_correct`: particles c step .. min(n, (c + 1) step) - 1."""
    lo = np.uint64(c * step)
    hi = np.uint64(min(n, (c + 1) * step))
    wall_contacts, max_ratio, energy = particle_term_stage(lo, hi, trial, props, law,
                                                           terms, wall_in, wall_out, s,
                                                           trial_loads)
    emax = 0.0
    vmax2 = 0.0
    vsum2 = 0.0
    dmax2 = 0.0
    first_bad = -1
    first_out = -1
    for i in range(lo, hi):
        particle_loads(i, trial, props, terms, s, acc, trial_loads)
        err, v2 = heun_correct_particle(i, kin, loads, trial_loads, props, dt, trial, out)
        d2, bad, outside, crossed = scan_particle(i, out[POS], out[VEL], bounds)
        if outside and first_out < 0:
            first_out = i
        if bad or not (err < np.inf and v2 < np.inf):
            err = np.inf
            d2 = np.inf
            if first_bad < 0:
                first_bad = i
        emax = max(emax, err)
        vmax2 = max(vmax2, v2)
        vsum2 += v2
        dmax2 = max(dmax2, d2)
    _merge_term_stats(stats, c, wall_contacts, max_ratio, energy)
    res[c, C_ERR] = emax
    res[c, C_VMAX2] = vmax2
    res[c, C_VSUM2] = vsum2
    res[c, C_DISP2] = dmax2
    res[c, C_BAD] = first_bad
    res[c, C_OUT] = first_out


@cpu_step_launcher
def heun_correct(n, nchunks, trial, props, law, terms, wall_in, wall_out, s, acc,
                 trial_loads, stats, kin, loads, dt, out, bounds, res, red):
    """The particle pass of the corrector's force evaluation at the predicted state ``trial``
    (:func:`particle_loads` with spring step ``s`` into ``trial_loads``) fused with the
    trapezoidal corrector (:func:`heun_correct_particle`, step ``dt``, from ``kin`` into
    ``out``) and the post-step scan, in one parallel region.

    Writes into ``red`` (length 7), reduced over the chunks (per-chunk scratch ``res``,
    (nchunks, 6)), at the indices ``C_*``: largest error [m/s]
    (inf if non-finite), largest |v'|^2, sum of |v'|^2 [m^2/s^2], largest squared displacement
    from the list reference [m^2], 1 if a value is non-finite, 1 if a particle is outside a
    non-periodic extent (else 0), largest overlap / diameter of the evaluation."""
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        heun_correct_chunk(np.int64(c), step, n, trial, props, law, terms, wall_in, wall_out, s,
                           acc, trial_loads, stats, kin, loads, dt, out, bounds, res)
    for k in range(7):
        red[k] = 0.0
    for c in range(nchunks):
        red[C_ERR] = max(red[C_ERR], res[c, C_ERR])
        red[C_VMAX2] = max(red[C_VMAX2], res[c, C_VMAX2])
        red[C_VSUM2] += res[c, C_VSUM2]
        red[C_DISP2] = max(red[C_DISP2], res[c, C_DISP2])
        if res[c, C_BAD] >= 0:
            red[C_BAD] = 1.0
        if res[c, C_OUT] >= 0:
            red[C_OUT] = 1.0
        red[C_OVERLAP] = max(red[C_OVERLAP], stats[c, STAT_MAX_OVERLAP])


@cpu_step_launcher
def scan_state(x, v, n, box_lo, box_hi, periodic, nchunks, res):
    """First index with a non-finite position/velocity, and first index outside a non-periodic
    extent of the domain, per chunk (-1: none), into ``res`` ((nchunks, 2) int64)."""
    step = (n + nchunks - 1) // nchunks
    for c in prange(nchunks):
        res[c, 0] = -1
        res[c, 1] = -1
        for i in range(np.uint64(c * step), np.uint64(min(n, (c + 1) * step))):
            bad = False
            outside = False
            for a in range(3):
                xa = x[i, a]
                va = v[i, a]
                if not (np.isfinite(xa) and np.isfinite(va)):
                    bad = True
                elif not periodic[a] and (xa < box_lo[a] or xa > box_hi[a]):
                    outside = True
            if bad and res[c, 0] < 0:
                res[c, 0] = i
            if outside and res[c, 1] < 0:
                res[c, 1] = i
