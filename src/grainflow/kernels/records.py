"""The records a backend passes to its kernels: a few tuples of arrays instead of 18-26
positional arrays per launcher.

A record groups arrays that travel together; a new per-particle field joins the record that
needs it (and the bodies that read it), not every launcher call. Records are plain tuples read
with the named index constants below (``kin[POS][i, 0]``): Numba compiles them into plain
structs, and a CUDA backend can build the same records from device arrays, so the bodies are
unchanged across backends. (Named tuples would read better, but Numba 0.68 silently drops
writes through a named tuple's arrays inside ``prange`` loops: measured, see
tests/unit/test_backend.py.)

- kinematics (POS x [m], VEL v [m/s], SPIN omega [rad/s]): the state a force evaluation is
  done at (the committed state or an integrator's trial state);
- properties (RADIUS [m], MASS [kg], INERTIA [kg m^2], TYPE): per-particle constants;
- contact law (MODEL id, PP table, PW table): the pair parameter tables of
  :mod:`grainflow.materials`;
- pair list (CHUNKS bounds, PARTNERS, IMAGES, START, SHIFTS [m], ACTIVE, VARIANT, OWNERS):
  the half neighbour list of the CPU backend, packed by owner (owner i's pairs are the slots
  START[i] .. START[i+1]-1), cut into chunks balanced by pair count, the particles whose
  pairs an evaluation covers (:data:`EVERY_PARTICLE`, or a multirate scheme's active mask),
  the compile-time variant of the pair body (:data:`LINEAR_SLIDING` or :data:`ANY_LAW`: in
  this record, which only the pair passes take, so the particle passes compile once per
  law) and the owners a pass visits (:data:`EVERY_OWNER`, or the active indices);
- loads (FORCE [N], TORQUE [N m]): where a particle pass writes the total loads;
- pair-load accumulator (ACC_BUFFER, ACC_BLOCKS, ACC_SHIFT): the per-chunk contact loads a
  pair pass adds into ``buffer[c]`` ((chunks, n, 6): force [N], torque [N m] per particle)
  and, per chunk, a bit mask ``blocks[c]`` (int64) of the blocks of rows it added into (bit
  k: rows ``k << shift`` .. ``((k + 1) << shift) - 1``, with ``shift[0]`` from
  :func:`block_shift`); every row of a block whose bit is clear is zero. The particle pass
  that consumes the loads reads and clears the rows of the set blocks, so a pair pass needs
  no zeroing sweep (see ``launchers.pair_forces``);
- bounds (LO [m], HI [m], PERIODIC, XREF [m], PLANES): what the post-step scan checks against;
  PLANES (k, 7) are the watch planes of the hooks (:class:`grainflow.simulation.Hook`): unit
  normal, a point [m] and a margin [m] each, a centre with (x - point) . normal > -margin
  is flagged;
- the Heun corrector's reduced scan (C_*): what every backend's corrector returns.
"""

import numpy as np
from numba.extending import overload

POS, VEL, SPIN = 0, 1, 2
RADIUS, MASS, INERTIA, TYPE = 0, 1, 2, 3
MODEL, PP, PW = 0, 1, 2
LINEAR_SLIDING = np.zeros(0)
"""``pairs[VARIANT]`` when every pair row is the linear spring-dashpot without rolling resistance:
the pair pass is compiled without the law dispatch and the rolling torque. The variant is an
empty array whose number of dimensions (1 here, 2 for :data:`ANY_LAW`) names it: Numba
compiles a launcher per argument type, knows ``ndim`` when it compiles, and folds the branch on
it away (a tuple, whose length would do the same, cannot be passed into a parallel region).
1.13x faster pair pass on the 1e4 bed (docs/benchmarks.md, "Eleventh session")."""
ANY_LAW = np.zeros((0, 0))
"""``pairs[VARIANT]`` otherwise: the law read from ``law[MODEL]``, rolling where mu_roll > 0."""
CHUNKS, PARTNERS, IMAGES, START, SHIFTS, ACTIVE, VARIANT, OWNERS = 0, 1, 2, 3, 4, 5, 6, 7
LIST_GEOMETRY = 5
"""``pairs[:LIST_GEOMETRY]`` (CHUNKS .. SHIFTS): the list's geometry, the record the scans
take (``free_flight_scan``, ``mark_active``): they read no law, so they compile once whatever
the pair body's variant."""
EVERY_PARTICLE = np.zeros((0, 0), dtype=np.int8)
"""``pairs[ACTIVE]`` of a force evaluation over every particle (the default). A multirate
sub-step passes instead a 1-D int8 mask (n,) of the active particles: the pair pass then skips
every pair with an inactive end (:func:`inactive`). As with the law's variant, the number of
dimensions names the case when Numba compiles, so the default pair pass carries no test."""


def inactive(active, i):
    """True when particle i is inactive in the mask ``active`` (1-D int8, 0 = inactive);
    always False for :data:`EVERY_PARTICLE`. Compiled per type (the overload below), so the
    test exists only in the pair pass of a multirate sub-step."""
    return active.ndim == 1 and active[i] == 0


@overload(inactive, inline="always")
def _inactive_overload(active, i):
    if active.ndim == 1:
        return lambda active, i: active[i] == 0
    return lambda active, i: False


EVERY_OWNER = np.zeros((0, 0), dtype=np.int64)
"""``pairs[OWNERS]`` of a pass over every owner of the list (the default): ``pairs[CHUNKS]``
holds each chunk's range of owner indices. A multirate sub-step passes instead the sorted
int64 indices of its active particles (1-D), and ``pairs[CHUNKS]`` the positions in them
where each chunk's owner range starts: the pair pass then visits the active owners only,
chunk by chunk as the full list cuts them, so its sums are those of a pass over every owner
that skips the inactive ones (the same order, bitwise)."""


def owner_at(owners, k):
    """The k-th owner of a pair pass: k itself for :data:`EVERY_OWNER`, else ``owners[k]``
    (as ``np.uint64``). Compiled per type (the overload below), like :func:`inactive`."""
    return np.uint64(k) if owners.ndim != 1 else np.uint64(owners[k])


@overload(owner_at, inline="always")
def _owner_at_overload(owners, k):
    if owners.ndim == 1:
        return lambda owners, k: np.uint64(owners[k])
    return lambda owners, k: k
FORCE, TORQUE = 0, 1
ACC_BUFFER, ACC_BLOCKS, ACC_SHIFT = 0, 1, 2
ACC_MAX_BLOCKS = 63
LO, HI, PERIODIC, XREF, PLANES = 0, 1, 2, 3, 4
C_ERR, C_VMAX2, C_VSUM2, C_DISP2, C_BAD, C_OUT, C_OVERLAP = range(7)
"""Columns of the Heun corrector's reduced scan (what ``heun_correct`` returns): largest error
[m/s], largest and summed |v'|^2 [m^2/s^2], largest squared displacement [m^2], non-finite
flag, outside-the-box flag, largest overlap / diameter."""


def kinematics(x, v, omega) -> tuple:
    return (x, v, omega)


def block_shift(n: int) -> int:
    """The smallest shift that cuts n rows into at most :data:`ACC_MAX_BLOCKS` blocks of
    ``1 << shift`` rows (the pair-load accumulator's block masks: bits 0 .. 62 of an int64)."""
    shift = 0
    while max(n - 1, 0) >> shift >= ACC_MAX_BLOCKS:
        shift += 1
    return shift


def loads(force, torque) -> tuple:
    return (force, torque)
