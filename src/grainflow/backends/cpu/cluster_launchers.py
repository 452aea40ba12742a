"""A multirate coarse step's sub-steps in one parallel region (issue 14): the active set cut
into its clusters, each thread stepping its own clusters through every sub-step.

The sub-steps of :func:`~grainflow.backends.cpu.launchers.multirate_substeps` evaluate the pairs
of two active particles only. The active particles joined by such pairs form *clusters*
(connected components of the list restricted to the active set); no force acts between two
clusters during the sub-steps, and the inactive particles do not move, so the clusters' sub-steps
are independent. :func:`cluster_partition` labels the clusters (union-find over the active
owners' pair slots) and deals them to the chunks in order of their first particle, each to the
chunk where the middle of its weight (particles plus pair slots) falls; :func:`cluster_substeps`
then runs every sub-step of a chunk's clusters inside one ``prange`` iteration: one parallel
region per coarse step instead of two per sub-step, and a chunk never waits for another between
sub-steps (on a loaded machine a descheduled worker stalls every region it is part of:
docs/adaptive.md, sixteenth session).

Each chunk works on a gathered copy of its clusters (:func:`gather_chunk`: the rows of its
particles, contiguous, and their list rows restricted to active partners, renumbered), then
writes back what the sub-steps changed (:func:`scatter_chunk`): the active particles lie
scattered through the particle arrays, and in place every sub-step touched a cache line of each
of a dozen arrays per particle (:mod:`grainflow.backends.cpu.cluster_scratch`). The copy
changes no operation and no order, so the results are bitwise those in place.

Each chunk adds its pair loads into its own buffer ``acc[ACC_BUFFER][c]`` (the layout of
:mod:`grainflow.backends.cpu.launchers`); a particle's pairs all lie in its own cluster, so only
its chunk's buffer holds loads for it (another chunk's buffer row for it stays zero: reading it
adds +0.0, which changes no sum), and its loads are summed in the order its chunk visits the
owners, ascending: the same order for any number of chunks and any dealing of the clusters, so
the result does not depend on the thread count. (The two-region sub-steps sum a particle's loads
per list chunk, so the two differ by round-off.)

Not for moving walls (their rows advance by dt each sub-step, shared by every chunk): the backend
keeps the two-region sub-steps there, and where one cluster holds most of the work (a dense bed)
so that one chunk would do it alone (:data:`BALANCE_LIMIT`, :data:`EXCESS_LIMIT`).
"""

import numpy as np
from numba import prange

from ...forces.registry import FLUID_COEFFICIENT, FLUID_FORCE, FLUID_IMPULSE, WALL_REACH
from ...jit import cpu_chunk, cpu_serial, cpu_step_launcher
from ...kernels.records import (ACTIVE, CHUNKS, FORCE, IMAGES, INERTIA, MASS, PARTNERS, POS,
                                RADIUS, SPIN, START, TORQUE, TYPE, VEL, XREF)
from .launchers import STAT_MAX_OVERLAP, euler_subset_chunk, pair_chunk

GATHER_ORDER, GATHER_POSITION, GATHER_SLOT, GATHER_INDEX = 0, 1, 2, 3
"""Slots of the gather map: the active indices dealt by chunk (row k holds particle
``order[k]``), each particle's row (valid for the active ones), the global list slot of each
gathered slot, and 0 .. m - 1 (the rows a chunk's particle pass visits)."""

BALANCE_LIMIT = 1.5
"""The one-region sub-steps run where the heaviest chunk's weight is at most this multiple of
the mean (the sub-steps take as long as the heaviest chunk), or where it exceeds the mean by at
most :data:`EXCESS_LIMIT`; else the two-region sub-steps, which cut the work by owner ranges
whatever the clusters."""
EXCESS_LIMIT = 500.0
"""The most weight (particles plus pair slots) by which the heaviest chunk may exceed the mean
for the one-region sub-steps to run however uneven the dealing: below it, one chunk's extra work
per sub-step costs less than the two parallel regions per sub-step it saves (a few clusters, a
small active set). From the sixteenth session's measurements (docs/adaptive.md): the two
regions' fixed cost 13-25 us per sub-step, the sub-steps' work about 47 ns per unit of weight
on one thread (1889 us for 25 sub-steps of 798 particles with 0.9 pair slots each), so the
break-even excess is 280-530 units."""


@cpu_serial
def _root(parent, k):
    """The root of k's tree in the union-find forest ``parent``, halving the path on the way."""
    while parent[k] != k:
        parent[k] = parent[parent[k]]
        k = parent[k]
    return k


@cpu_serial
def cluster_partition(flags, idx, start, partners, nchunks, position, order, cuts,
                      local_start):
    """Deal the clusters of the active set to ``nchunks`` chunks: ``flags`` (n,) int8 the
    active mask, ``idx`` its sorted int64 indices, ``start`` / ``partners`` the half list;
    ``position`` (n,) int64 scratch. Writes into ``order`` (len(idx),) the active indices
    grouped by chunk, ascending within each, and into ``cuts`` (nchunks + 1,) the groups'
    bounds in ``order``; then ``position[order[k]] = k`` (each active particle's row in the
    gathered copy) and into ``local_start`` (len(idx) + 1,) the gathered list's row starts
    (row k: the slots of ``order[k]`` whose partner is active, in list order). Returns (the
    heaviest chunk's weight, the mean chunk's weight); a particle weighs 1 plus its pair
    slots. Raises ValueError unless ``idx`` holds exactly the flagged particles."""
    na = idx.shape[0]
    flagged = 0
    for i in range(flags.shape[0]):
        if flags[i] != 0:
            flagged += 1
    for k in range(na):
        if flags[idx[k]] == 0:
            flagged = -1
    if flagged != na:
        # the gathered copy renumbers every active partner through ``position``: an index
        # set that is not the mask would read rows of other particles
        raise ValueError("cluster_partition: idx must hold exactly the flagged particles")
    parent = np.arange(na)
    for k in range(na):
        position[idx[k]] = k
    for k in range(na):
        i = idx[k]
        for s in range(start[i], start[i + 1]):
            j = partners[s]
            if flags[j] != 0:
                a = _root(parent, k)
                b = _root(parent, position[j])
                if a != b:
                    if a < b:
                        parent[b] = a
                    else:
                        parent[a] = b
    weight = np.zeros(na)
    total = 0.0
    for k in range(na):
        i = idx[k]
        w = 1.0 + (start[i + 1] - start[i])
        weight[_root(parent, k)] += w
        total += w
    chunk_of = np.full(na, -1, dtype=np.int64)
    load = np.zeros(nchunks)
    done = 0.0
    for k in range(na):                       # clusters in order of their first particle
        r = _root(parent, k)
        if chunk_of[r] < 0:
            c = int((done + 0.5 * weight[r]) * nchunks / total) if total > 0.0 else 0
            c = min(max(c, 0), nchunks - 1)
            chunk_of[r] = c
            load[c] += weight[r]
            done += weight[r]
    counts = np.zeros(nchunks + 1, dtype=np.int64)
    for k in range(na):
        counts[chunk_of[_root(parent, k)] + 1] += 1
    for c in range(nchunks):
        counts[c + 1] += counts[c]
        cuts[c] = counts[c]
    cuts[nchunks] = na
    for k in range(na):                       # ascending k: each group stays sorted
        c = chunk_of[_root(parent, k)]
        order[counts[c]] = idx[k]
        counts[c] += 1
    local_start[0] = 0
    for k in range(na):
        i = order[k]
        position[i] = k
        slots = 0
        for s in range(start[i], start[i + 1]):
            if flags[partners[s]] != 0:
                slots += 1
        local_start[k + 1] = local_start[k] + slots
    heaviest = 0.0
    for c in range(nchunks):
        heaviest = max(heaviest, load[c])
    return heaviest, total / nchunks


@cpu_chunk
def gather_chunk(c, pairs, kin, props, terms, hist, wall_hist, bounds, lpairs, lkin, lprops,
                 lterms, lhist, lwall, lbounds, gmap):
    """Copy chunk c's particles (rows ``lpairs[CHUNKS][c]`` .. ``lpairs[CHUNKS][c + 1] - 1``
    of the gathered arrays, particle ``order[k]`` into row k) and their active pairs into the
    gathered records: kinematics, properties, the per-particle slots of the terms record
    (:data:`~grainflow.forces.registry.PER_PARTICLE_SLOTS`), wall springs, the list
    reference, and the list rows restricted to active partners (partner renumbered to its
    row, image, spring; ``local_slot[p]``: the global slot of gathered slot p)."""
    order = gmap[GATHER_ORDER]
    position = gmap[GATHER_POSITION]
    local_slot = gmap[GATHER_SLOT]
    start = pairs[START]
    partners = pairs[PARTNERS]
    images = pairs[IMAGES]
    flags = pairs[ACTIVE]
    lstart = lpairs[START]
    lpartners = lpairs[PARTNERS]
    limages = lpairs[IMAGES]
    reach = terms[WALL_REACH].shape[0] != 0
    fluid = terms[FLUID_COEFFICIENT].shape[0] != 0
    nw = wall_hist.shape[1]
    for k in range(lpairs[CHUNKS][c], lpairs[CHUNKS][c + 1]):
        i = order[k]
        for a in range(3):
            lkin[POS][k, a] = kin[POS][i, a]
            lkin[VEL][k, a] = kin[VEL][i, a]
            lkin[SPIN][k, a] = kin[SPIN][i, a]
            lbounds[XREF][k, a] = bounds[XREF][i, a]
        lprops[RADIUS][k] = props[RADIUS][i]
        lprops[MASS][k] = props[MASS][i]
        lprops[INERTIA][k] = props[INERTIA][i]
        lprops[TYPE][k] = props[TYPE][i]
        if reach:
            lterms[WALL_REACH][k] = terms[WALL_REACH][i]
        if fluid:
            lterms[FLUID_COEFFICIENT][k] = terms[FLUID_COEFFICIENT][i]
            for a in range(3):
                lterms[FLUID_FORCE][k, a] = terms[FLUID_FORCE][i, a]
                lterms[FLUID_IMPULSE][k, a] = terms[FLUID_IMPULSE][i, a]
        for w in range(nw):
            for a in range(3):
                lwall[k, w, a] = wall_hist[i, w, a]
        q = lstart[k]
        for s in range(start[i], start[i + 1]):
            j = partners[s]
            if flags[j] != 0:
                lpartners[q] = position[j]
                limages[q] = images[s]
                local_slot[q] = s
                for a in range(3):
                    lhist[q, a] = hist[s, a]
                q += 1


@cpu_chunk
def scatter_chunk(c, kin, terms, hist, wall_hist, loads, lpairs, lkin, lterms, lhist, lwall,
                  lloads, gmap):
    """Write chunk c's gathered rows back (:func:`gather_chunk`'s inverse for what the
    sub-steps change: kinematics, loads, the fluid impulse, wall and pair springs)."""
    order = gmap[GATHER_ORDER]
    local_slot = gmap[GATHER_SLOT]
    fluid = terms[FLUID_COEFFICIENT].shape[0] != 0
    nw = wall_hist.shape[1]
    lo = lpairs[CHUNKS][c]
    hi = lpairs[CHUNKS][c + 1]
    for k in range(lo, hi):
        i = order[k]
        for a in range(3):
            kin[POS][i, a] = lkin[POS][k, a]
            kin[VEL][i, a] = lkin[VEL][k, a]
            kin[SPIN][i, a] = lkin[SPIN][k, a]
            loads[FORCE][i, a] = lloads[FORCE][k, a]
            loads[TORQUE][i, a] = lloads[TORQUE][k, a]
        if fluid:
            for a in range(3):
                terms[FLUID_IMPULSE][i, a] = lterms[FLUID_IMPULSE][k, a]
        for w in range(nw):
            for a in range(3):
                wall_hist[i, w, a] = lwall[k, w, a]
    lstart = lpairs[START]
    for q in range(lstart[lo], lstart[hi]):
        s = local_slot[q]
        for a in range(3):
            hist[s, a] = lhist[q, a]


@cpu_chunk
def cluster_chunk(c, n_sub, dt, pairs, kin, props, law, terms, hist, wall_hist, acc, loads,
                  stats, bounds, order, res, tally):
    """Chunk c of :func:`cluster_substeps`: ``n_sub`` sub-steps of the particles
    ``order[pairs[CHUNKS][c] .. pairs[CHUNKS][c + 1] - 1]`` (its clusters), each the pair pass
    over its owners then the Euler pass over them; its tally over the sub-steps into
    ``tally[c]``."""
    lo = pairs[CHUNKS][c]
    hi = pairs[CHUNKS][c + 1]
    worst = 0.0
    bad = 0.0
    outside = 0.0
    crossed = 0.0
    overlap = 0.0
    for _ in range(n_sub):
        pair_chunk(c, pairs, kin, props, law, hist, hist, dt, acc, stats)
        euler_subset_chunk(c, lo, hi, order, kin, props, law, terms, wall_hist, wall_hist, dt,
                           acc, loads, stats, bounds, kin, res)
        worst = max(worst, res[c, 0])
        if res[c, 1] >= 0:
            bad = 1.0
        if res[c, 2] >= 0:
            outside = 1.0
        if res[c, 3] > 0:
            crossed = 1.0
        overlap = max(overlap, stats[c, STAT_MAX_OVERLAP])
    tally[c, 0] = worst
    tally[c, 1] = bad
    tally[c, 2] = outside
    tally[c, 3] = crossed
    tally[c, 4] = overlap


@cpu_step_launcher
def cluster_substeps(n_sub, dt, pairs, kin, props, law, terms, hist, wall_hist, loads, bounds,
                     lpairs, lkin, lprops, lterms, lhist, lwall, lacc, lloads, lbounds, gmap,
                     stats, res, tally, total):
    """``n_sub`` symplectic Euler sub-steps of dt [s] of the active set in one parallel region
    (module docstring). ``pairs`` is the list record with the active mask in
    ``pairs[ACTIVE]``; the ``l*`` records are the gathered copies (the layouts of the global
    ones; ``lpairs[CHUNKS]`` the cuts of :func:`cluster_partition`, ``lpairs[START]`` its
    ``local_start``, every row active), ``lacc`` their accumulator (zero on entry, zero on
    exit), ``gmap`` = (order, position, local slot, 0 .. m - 1) (:data:`GATHER_ORDER` ..).
    Each chunk gathers its clusters, steps them ``n_sub`` times, writes them back. In place,
    as :func:`~grainflow.backends.cpu.launchers.multirate_substeps` (no wall moves); writes
    into ``total`` (length 5) the largest squared displacement from the list reference
    [m^2], the non-finite, outside and watch-plane flags (any sub-step) and the largest
    overlap / diameter of any sub-step; ``stats[c]`` holds chunk c's last sub-step (their
    sum: the last sub-step's). ``res`` (nchunks, 4) and ``tally`` (nchunks, 5) are
    per-chunk scratch."""
    nchunks = lpairs[CHUNKS].shape[0] - 1
    for c in prange(nchunks):
        gather_chunk(np.int64(c), pairs, kin, props, terms, hist, wall_hist, bounds, lpairs,
                     lkin, lprops, lterms, lhist, lwall, lbounds, gmap)
        cluster_chunk(np.int64(c), n_sub, dt, lpairs, lkin, lprops, law, lterms, lhist, lwall,
                      lacc, lloads, stats, lbounds, gmap[GATHER_INDEX], res, tally)
        scatter_chunk(np.int64(c), kin, terms, hist, wall_hist, loads, lpairs, lkin, lterms,
                      lhist, lwall, lloads, gmap)
    for k in range(5):
        total[k] = 0.0
    for c in range(nchunks):
        for k in range(5):
            total[k] = max(total[k], tally[c, k])
