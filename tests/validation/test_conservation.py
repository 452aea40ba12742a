"""Energy and momentum conservation (issue 2, validation 5).

Elastic (e = 1, mu = 0) periodic gas: |E(t) - E(0)| / E(0) < 1e-4 over 1e4 steps, E = kinetic +
rotational + elastic spring energy. Frictional periodic gas (mu = 0.3, e = 0.9, polydisperse):
|P(t) - P(0)| <= 1e-12 sum_i m_i |v_i| at every sampled step (pair forces are applied as exact
opposites, so only round-off remains)."""

import numpy as np
import pytest

import grainflow as gf
from grainflow.geometry.fill import gaussian_velocities, random_fill


def periodic_gas(n, phi, restitution, friction, seed=3, polydisperse=False):
    d = 1e-3
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.4e-3, 0.6e-3, n) if polydisperse else np.full(n, 0.5 * d)
    length = (np.sum(4 / 3 * np.pi * r ** 3) / phi) ** (1 / 3)
    params = gf.LinearSpringDashpot(k_n=1e4, restitution=restitution, friction=friction)
    sim = gf.Simulation(gf.Domain((0, 0, 0), (length,) * 3, (True,) * 3),
                        [gf.Material("grain", 2500.0)], gf.ContactModel(params), threads=2)
    x = random_fill((0, 0, 0), (length,) * 3, r, periodic=(True,) * 3, seed=seed)
    sim.add_particles(x, r, velocities=gaussian_velocities(n, 1.0, seed=seed + 1))
    return sim


def total_energy(sim):
    d = sim.diagnostics()
    return d["kinetic_energy"] + d["rotational_energy"] + d["elastic_energy"]


def energy_drift(sim, steps=10000):
    sim.step()
    e0 = total_energy(sim)
    sim.run(steps=steps)
    return abs(total_energy(sim) - e0) / e0


@pytest.fixture(scope="module")
def elastic_drift():
    return energy_drift(periodic_gas(1000, 0.05, 1.0, 0.0))


def test_elastic_gas_conserves_energy(elastic_drift):
    assert elastic_drift < 1e-4


def test_twin_dissipative_gas_fails_the_energy_check():
    # e = 0.98 instead of 1: the same check must see the loss
    assert energy_drift(periodic_gas(1000, 0.05, 0.98, 0.0), steps=10000) >= 1e-4


def momentum_errors(sim, steps, every):
    """Relative momentum error every ``every`` steps (masses read at each sample: the default
    reordering permutes particle memory)."""
    def momentum():
        return (sim.state.mass[:, None] * sim.state.v).sum(0)
    p0 = momentum()
    errors = []
    for _ in range(steps // every):
        sim.run(steps=every)
        scale = float(np.sum(sim.state.mass * np.linalg.norm(sim.state.v, axis=1)))
        errors.append(float(np.abs(momentum() - p0).max() / scale))
    assert sim.reorderer is not None and sim.reorderer.reorders > 0     # the permuted case
    return errors


def test_frictional_gas_conserves_momentum():
    sim = periodic_gas(2000, 0.3, 0.9, 0.3, polydisperse=True)
    errors = momentum_errors(sim, 2000, 50)
    assert sim.diagnostics()["contacts"] > 0
    assert max(errors) <= 1e-12, max(errors)


def test_twin_momentum_check_sees_an_external_force():
    # a gravity of 1e-6 m/s^2 in a periodic box breaks momentum conservation: must be caught
    sim = periodic_gas(2000, 0.3, 0.9, 0.3, polydisperse=True)
    sim.gravity[:] = (0.0, 0.0, -1e-6)
    assert max(momentum_errors(sim, 500, 50)) > 1e-12
