"""A 1,000,000-particle hopper on one machine: memory per particle, particle-steps per second,
and the discharge time extrapolated from a measured window (issue 6).

    python benchmarks/hopper_million.py [--n 1000000] [--steps 200] [--orifice 15] [--json]

The silo of grainflow.cases.hopper scaled up: d = 2 mm spheres (radii +-5 %), silo diameter
``--silo`` d (default 100 d), a flat bottom with an orifice of ``--orifice`` d (open from the
start), filled with ``--n`` spheres in a packed state: a 20 d x 20 d periodic bed settled under
gravity (about 5,000 spheres, 20 tau) is tiled side by side and stacked in layers, cut to the
silo; the same LSD contacts (t_c = tau / 20, dt = t_c / 50). The time loop is
measured over ``--steps`` steps after a short warm-up (JIT, first neighbour build); memory is
the engine's arrays (particle state, neighbour list with history, per-thread buffers) per
particle, and the process's peak resident set size. The discharge time is extrapolated from
Beverloo's rate (C = 0.58, k = 1.4, bulk solid fraction 0.60 as measured in the validation
case) at the measured throughput, stated as an extrapolation.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import time

import numpy as np

from grainflow.cases import hopper as hp
from grainflow.geometry.outlets import Outlet


TILE_D = 20.0      # periodic tile side / d
TILE_FILL_D = 20.0  # lattice height of the tile before settling / d


def settled_tile(seed: int = 1):
    """A bed settled under gravity in a periodic TILE_D x TILE_D box on a plane floor (radii
    d/2 +-5 %, the validation case's contacts): positions (n, 3) [m] and radii [m], its side
    [m] and its height [m] (top of the highest sphere)."""
    import grainflow as gf
    d = hp.DIAMETER
    side = TILE_D * d
    dom = gf.Domain((0, 0, 0), (side, side, (TILE_FILL_D + 4) * d), (True, True, False))
    sim = gf.Simulation(dom, [gf.Material("glass", hp.DENSITY)], hp.contact_model(),
                        gravity=(0, 0, -hp.GRAVITY), walls=gf.box_walls(dom.lo, dom.hi, (2,)))
    r_max = 0.525 * d
    pitch = side / math.floor(side / (2 * r_max * 1.02))
    ax = np.arange(0.5 * pitch, side, pitch)
    az = np.arange(r_max, TILE_FILL_D * d, pitch)
    g = np.stack(np.meshgrid(ax, ax, az, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    sim.add_particles(g, rng.uniform(0.475, 0.525, g.shape[0]) * d,
                      velocities=rng.normal(0.0, 0.05 * math.sqrt(hp.GRAVITY * d), g.shape))
    sim.run(time=20 * hp.TAU)
    x = sim.state.x.copy()
    sim.domain.wrap(x)
    r = sim.state.radius.copy()
    return np.column_stack([x, r]), side, float((x[:, 2] + r).max())


def tile_silo(tile, side, height, silo_d, n):
    """Copies of the periodic tile side by side (seamless: the tile is periodic in x and y) and
    stacked in layers 0.1 d apart (no overlaps), cut to the silo cylinder, until n spheres."""
    d = hp.DIAMETER
    radius = 0.5 * silo_d * d
    k = int(math.ceil(2 * radius / side))
    base = np.concatenate([tile[:, :3] + [i * side - radius, j * side - radius, 0.0]
                           for i in range(k) for j in range(k)])
    rad = np.tile(tile[:, 3], k * k)
    keep = np.hypot(base[:, 0], base[:, 1]) + rad <= radius
    layer_x, layer_r = base[keep], rad[keep]
    layers = int(math.ceil(n / layer_x.shape[0]))
    x = np.concatenate([layer_x + [0.0, 0.0, m * (height + 0.1 * d)] for m in range(layers)])
    r = np.tile(layer_r, layers)
    order = np.argsort(x[:, 2], kind="stable")[:n]
    return x[order], r[order]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--silo", type=float, default=100.0, help="silo diameter / d")
    ap.add_argument("--orifice", type=float, default=15.0, help="orifice diameter / d")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    d = hp.DIAMETER
    tile, tile_len, tile_h = settled_tile()
    x, radii = tile_silo(tile, tile_len, tile_h, a.silo, a.n)
    height_d = float(x[:, 2].max()) / d + 1.0
    t0 = time.perf_counter()
    sim = hp._simulation(a.silo, height_d + 2, a.orifice, a.threads, hp.contact_model())
    sim.add_particles(x, radii)
    Outlet("orifice", point=(0, 0, -3 * d), normal=(0, 0, -1)).attach(sim)
    sim.run(steps=a.warmup)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim.run(steps=a.steps)
    seconds = time.perf_counter() - t0
    n = sim.state.n
    engine = sim.engine_nbytes()
    pps = n * a.steps / seconds
    # extrapolated discharge: Beverloo at the validation case's bulk density
    rho_b = 0.60 * hp.DENSITY
    w = hp.beverloo(rho_b, a.orifice * d, d)
    mass = float(sim.state.mass.sum())
    t_discharge = mass / w                                     # [s] simulated
    steps_discharge = t_discharge / sim.dt
    wall_discharge = steps_discharge * seconds / a.steps       # at the measured step time
    out = {"particles": n, "silo_over_d": a.silo, "orifice_over_d": a.orifice,
           "fill_height_over_d": height_d, "threads": sim.threads, "steps": a.steps,
           "seconds": seconds, "seconds_per_step": seconds / a.steps,
           "particle_steps_per_s": pps, "dt_s": sim.dt,
           "neighbor_rebuilds": sim.neighbors.rebuilds, "contacts": sim.diagnostics()["contacts"],
           "engine_bytes_per_particle": engine / n,
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
           "setup_seconds": setup,
           "extrapolated": {"beverloo_rate_kg_s": w, "discharge_time_s": t_discharge,
                            "steps": steps_discharge, "wall_hours": wall_discharge / 3600.0}}
    print(json.dumps(out) if a.json else json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
