"""The throughput benchmark case: a frictional homogeneous cooling box (issue 2, "Speed").

Fully periodic cube of monodisperse spheres, d = 1 mm, rho = 2500 kg/m^3, LSD k_n = 1e4 N/m,
e = 0.9, k_t = 2/7 k_n, eta_t = eta_n / 2, mu = 0.3, dt = t_c / 50, skin 0.1 d, random
non-overlapping positions at solid fraction phi, Gaussian velocities with 1 m/s rms speed and
zero net momentum. Throughput = N x steps / wall seconds of the time loop (set-up, including
Numba compilation and a warm-up of ``WARMUP_STEPS`` steps, excluded).
"""

from __future__ import annotations

import math
import resource
import time

import numpy as np

from ..geometry.domain import Domain
from ..geometry.fill import gaussian_velocities, random_fill
from ..materials import ContactModel, LinearSpringDashpot, Material
from ..simulation import Simulation

DIAMETER = 1.0e-3
DENSITY = 2500.0
WARMUP_STEPS = 10


def initial_state(n: int, phi: float, seed: int = 1) -> dict:
    """Positions [m], velocities [m/s], radius [m] and box edge [m] of the benchmark case."""
    length = (n * math.pi / 6.0 * DIAMETER ** 3 / phi) ** (1.0 / 3.0)
    x = random_fill((0.0,) * 3, (length,) * 3, np.full(n, 0.5 * DIAMETER),
                    periodic=(True, True, True), seed=seed, max_attempts=100000)
    v = gaussian_velocities(n, 1.0, seed=seed + 1)
    return {"x": x, "v": v, "radius": 0.5 * DIAMETER, "length": length}


def build(n: int, phi: float, threads: int | None = None, seed: int = 1,
          state: dict | None = None, ordering: str = "none") -> Simulation:
    """The benchmark Simulation (``state`` from :func:`initial_state`, made here if None);
    ``ordering``: spatial reordering (every 10 rebuilds), "none" for none, "default" for the
    Simulation's default (cell order)."""
    state = initial_state(n, phi, seed) if state is None else state
    length = state["length"]
    params = LinearSpringDashpot(k_n=1.0e4, restitution=0.9, friction=0.3)
    sim = Simulation(Domain((0.0,) * 3, (length,) * 3, (True, True, True)),
                     [Material("glass", DENSITY)], ContactModel(params), skin=0.1 * DIAMETER,
                     threads=threads, tcoll_ratio=50.0,
                     **({} if ordering == "default"
                        else {"ordering": None if ordering == "none" else ordering}))
    sim.add_particles(state["x"], state["radius"], velocities=state["v"])
    return sim


def peak_rss_mb() -> float:
    """Peak resident set size of this process [MB] (Linux ru_maxrss is in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure(n: int, phi: float, steps: int, threads: int | None = None, seed: int = 1,
            state: dict | None = None, ordering: str = "none") -> dict:
    """Run the benchmark; returns throughput [particle-steps/s] and what it was measured on."""
    t0 = time.perf_counter()
    sim = build(n, phi, threads, seed, state, ordering)
    sim.run(steps=WARMUP_STEPS)
    setup = time.perf_counter() - t0
    rebuilds0 = sim.neighbors.rebuilds
    t0 = time.perf_counter()
    sim.run(steps=steps)
    seconds = time.perf_counter() - t0
    engine_bytes = sim.engine_nbytes()
    return {
        "case": "hcs", "ordering": ordering, "n": n, "phi": phi, "steps": steps, "threads": sim.threads,
        "seconds": seconds, "particle_steps_per_s": n * steps / seconds,
        "neighbor_rebuilds": sim.neighbors.rebuilds - rebuilds0,
        "neighbor_capacity": sim.neighbors.capacity,
        "peak_rss_mb": peak_rss_mb(), "engine_bytes_per_particle": engine_bytes / n,
        "setup_seconds": setup, "dt": sim.dt, "contacts": sim.diagnostics()["contacts"],
    }
