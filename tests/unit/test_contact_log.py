"""The cooling-gas benchmark's error metric (benchmarks/contact_log.py): the exact two-body
outcome it compares each contact with, the contacts it logs, and that logging does not
change the trajectory it measures."""

import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks"))

import contact_log as C  # noqa: E402

import grainflow as gf  # noqa: E402
from grainflow.cases import analytic  # noqa: E402

D, K, E, RHO = 1.0e-3, 1.0e4, 0.8, 2500.0
M_EFF = 0.5 * RHO * math.pi / 6.0 * D ** 3


def _law(e=E):
    eta = float(analytic.lsd_damping_from_restitution(K, M_EFF, e))
    return eta, float(analytic.lsd_collision_time(K, M_EFF, eta))


def _head_on_event(speed=1.0):
    ev = np.zeros((1, 13))
    ev[0, 0:3] = [1.001 * D, 0.0, 0.0]
    ev[0, 3:6] = [-speed, 0.0, 0.0]
    ev[0, 6:9] = [1.001 * D, 0.0, 0.0]
    ev[0, 9:12] = [E * speed, 0.0, 0.0]
    ev[0, 12] = 1.0
    return ev


def test_exact_outcome_of_a_head_on_contact_is_the_laws_restitution():
    # LSD with the tensile end allowed: e exactly (analytic.lsd_restitution); RK4 at t_c/500
    # and the partial last step leave ~1e-7
    eta, t_c = _law()
    e_scheme, e_exact = C.collision_restitutions(_head_on_event(), D, K, eta, M_EFF, t_c)
    assert abs(e_exact[0] - E) < 1e-6
    assert abs(e_scheme[0] - E) < 1e-12


def test_exact_outcome_twin_a_wrong_damping_fails():
    eta, t_c = _law()
    _, e_exact = C.collision_restitutions(_head_on_event(), D, K, 1.02 * eta, M_EFF, t_c)
    assert not abs(e_exact[0] - E) < 1e-6


def _pair(ratio, offset):
    law = gf.LinearSpringDashpot(k_n=K, restitution=E, friction=0.0)
    sim = gf.Simulation(gf.Domain((0.0,) * 3, (0.02,) * 3, (True,) * 3),
                        [gf.Material("g", RHO)], gf.ContactModel(law, law), tcoll_ratio=ratio,
                        threads=1, ordering=None)
    sim.add_particles([[0.0093, 0.01, 0.01], [0.0107, 0.01 + offset, 0.01]], 0.5 * D,
                      velocities=[[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]])
    return sim


def _logged_pair(ratio, offset):
    sim = _pair(ratio, offset)
    log = C.ContactLog(sim)
    C.record_fixed_runs(sim.backend, log)
    log()
    sim.advance_to(0.0008, should_stop=log)          # contact at 0.4 ms, lasting t_c = 25 us
    return sim, log.contacts()


@pytest.mark.parametrize("offset", [0.0, 0.4 * D])
def test_one_contact_is_logged_with_the_outcome_the_run_produced(offset):
    sim, ev = _logged_pair(50, offset)
    assert ev.shape == (1, 13) and ev[0, 12] == 1.0            # one isolated contact
    eta, t_c = _law()
    e_scheme, e_exact = C.collision_restitutions(ev, D, K, eta, M_EFF, t_c)
    # the outcome from the run's end state (free flight after the contact): the relative
    # velocity along the normal where the separating line crossed the contact distance
    r = (sim.state.x[1] - sim.state.x[0])[None, :]
    v = (sim.state.v[1] - sim.state.v[0])[None, :]
    t2 = C._crossing(r, v, D, False)
    n = (r + v * t2[:, None])[0] / D
    u_in = np.array([-1.0, 0.0, 0.0])
    t1 = C._crossing(np.array([[0.0014, offset, 0.0]]), u_in[None, :], D, True)
    n_in = (np.array([0.0014, offset, 0.0]) + u_in * t1[0]) / D
    expect = float(v[0] @ n) / -float(u_in @ n_in)
    assert abs(e_scheme[0] - expect) < 1e-9
    # a first-order scheme at t_c / 50: within 1 % of the exact outcome, not exact
    assert 1e-6 < abs(e_scheme[0] - e_exact[0]) < 1e-2


def test_logged_error_falls_with_the_step_twin_of_the_outcome_test():
    eta, t_c = _law()
    errs = []
    for ratio in (10, 100):
        _, ev = _logged_pair(ratio, 0.4 * D)
        e_s, e_x = C.collision_restitutions(ev, D, K, eta, M_EFF, t_c)
        errs.append(abs(e_s[0] - e_x[0]))
    assert errs[1] < 0.3 * errs[0]


def test_logging_a_multirate_run_leaves_its_trajectory_bitwise():
    from hcs_protocol import initial_state, one_run
    state = initial_state(150, 1, 0.04, threads=1)
    samples = np.array([2e-4, 4e-4])
    a = one_run(150, state, 1, 0.04, "multirate", 50, samples, log=True,
                threads=1)
    b = one_run(150, state, 1, 0.04, "multirate", 50, samples, threads=1)
    assert a["contacts"].shape[0] > 0 and math.isfinite(a["active_fraction"])  # coarse steps
    order_a, order_b = np.argsort(a["end_id"]), np.argsort(b["end_id"])
    assert np.array_equal(a["end_x"][order_a], b["end_x"][order_b])
