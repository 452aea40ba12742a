"""Per-particle body: the total force and torque on one particle after the pair pass.

Written once (scalar, allocation-free) for the CPU launchers, the fused Euler launcher and a
future GPU launcher.
"""

from ..jit import body
from .pair_body import any_wall_contact


@body
def total_force(i, x, v, omega, radius, mass, ptype, wall_table, model, walls, wall_hist_in,
                wall_hist_out, gravity, dt, pair_buffer):
    """Force [N] and torque [N m] on particle i: the per-thread pair buffers summed in chunk
    order, the walls (springs advanced into ``wall_hist_out``) and gravity m g.

    ``walls`` rows: :data:`grainflow.geometry.walls.WALL_ROW` (kind at entry 10). Returns
    (fx, fy, fz, tx, ty, tz, wall contacts, max wall overlap / diameter, wall spring energy [J]).
    """
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for b in range(pair_buffer.shape[0]):
        fx += pair_buffer[b, i, 0]
        fy += pair_buffer[b, i, 1]
        fz += pair_buffer[b, i, 2]
        tx += pair_buffer[b, i, 3]
        ty += pair_buffer[b, i, 4]
        tz += pair_buffer[b, i, 5]
    ti = ptype[i]
    contacts = 0
    max_ratio = 0.0
    energy = 0.0
    for w in range(walls.shape[0]):
        (delta, wfx, wfy, wfz, wtx, wty, wtz, hx, hy, hz,
         e) = any_wall_contact(i, x, v, omega, radius, mass,
                               wall_table[ti, int(walls[w, 9])], model, walls[w],
                               wall_hist_in[i, w, 0], wall_hist_in[i, w, 1],
                               wall_hist_in[i, w, 2], dt)
        wall_hist_out[i, w, 0] = hx
        wall_hist_out[i, w, 1] = hy
        wall_hist_out[i, w, 2] = hz
        if delta > 0.0:
            fx += wfx
            fy += wfy
            fz += wfz
            tx += wtx
            ty += wty
            tz += wtz
            contacts += 1
            ratio = delta / (2.0 * radius[i])
            if ratio > max_ratio:
                max_ratio = ratio
            energy += e
    m = mass[i]
    return (fx + m * gravity[0], fy + m * gravity[1], fz + m * gravity[2], tx, ty, tz,
            contacts, max_ratio, energy)


@body
def store_total_force(i, x, v, omega, radius, mass, ptype, wall_table, model, walls,
                      wall_hist_in, wall_hist_out, gravity, dt, pair_buffer, force, torque):
    """:func:`total_force` of particle i written into ``force[i]`` [N] and ``torque[i]``
    [N m]; returns (wall contacts, max wall overlap / diameter, wall spring energy [J])."""
    (fx, fy, fz, tx, ty, tz, nw, ratio,
     e) = total_force(i, x, v, omega, radius, mass, ptype, wall_table, model, walls,
                      wall_hist_in, wall_hist_out, gravity, dt, pair_buffer)
    force[i, 0] = fx
    force[i, 1] = fy
    force[i, 2] = fz
    torque[i, 0] = tx
    torque[i, 1] = ty
    torque[i, 2] = tz
    return nw, ratio, e
