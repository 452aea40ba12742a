"""How much of the hopper a free-flight or multirate scheme could leave out (issue 14's hopper
goal: >= 3x against the cheapest passing fixed step).

    python benchmarks/hopper_activity.py [--orifice 8] [--tau 15] [--json PATH]

The validation silo (grainflow.cases.hopper, quick size: 24 d silo, about 7,500 spheres settled
to 16 d, seed 1) discharges through one orifice with the fixed Euler step t_c / 50. Every
tau, the backend's active-set marking (the multirate scheme's own, ``mark_active``) is applied
to the state: with no horizon and no gap it marks the particles that touch a neighbour or a
wall now (a surface of revolution within reach always counts: its onset is not predicted);
with the multirate defaults (coarse step 25 dt, gap (1 + 0.25) 2 v_max dt_C) the particles a
coarse step would sub-step. With a fraction f of the particles active, no scheme that resolves
every contact at the same step can save more than 1 / f of the particle updates; euler-free
saves nothing while any contact exists (it needs the whole system contact-free). The fraction
of particles in a pair contact (from the positions, walls left out) is the floor that a better
wall prediction could reach.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from grainflow.cases import hopper as hp
from grainflow.integrators.multirate import MultirateIntegrator


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--orifice", type=float, default=8.0, help="D0 / d")
    ap.add_argument("--tau", type=float, default=15.0, help="discharge time / tau")
    ap.add_argument("--json", default=None, help="write the result here")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    bed = hp.settle(hp.QUICK["silo_d"], hp.QUICK["fill_d"], seed=1)
    settle_s = time.perf_counter() - t0
    substeps = MultirateIntegrator().substeps
    margin = MultirateIntegrator().margin
    rows = []

    def probe(sim):
        st = sim.state
        n = st.n
        if n == 0:
            return
        sim.ensure_neighbors()
        be, system = sim.backend, sim.system
        touching = int(be.mark_active(system, sim.terms, 0.0, 0.0)[:n].sum())
        coarse = substeps * sim.dt
        vmax = float(np.sqrt((st.v[:n] ** 2).sum(1).max()))
        gap = (1.0 + margin) * 2.0 * vmax * coarse
        # the scheme's own active set: the colliding core closed over the gap
        core = be.mark_active(system, sim.terms, coarse, 0.0)
        active = int(np.count_nonzero(be.grow_active(system, core, coarse, gap)[0][:n]))
        # pair contacts alone (no wall), from the positions: the floor a better wall onset
        # prediction could reach
        from scipy.spatial import cKDTree
        x, r = st.x[:n], st.radius[:n]
        pairs = cKDTree(x).query_pairs(2.0 * float(r.max()), output_type="ndarray")
        d = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
        hit = pairs[d < r[pairs[:, 0]] + r[pairs[:, 1]]]
        in_pair = np.zeros(n, bool)
        in_pair[hit.ravel()] = True
        rows.append({"t_tau": sim.time / hp.TAU, "n": n, "touching": touching / n,
                     "pair_contact": float(in_pair.mean()),
                     "active": active / n, "contacts": sim.diagnostics().get("contacts")})

    t1 = time.perf_counter()
    run = hp.discharge(bed, hp.QUICK["silo_d"], a.orifice, a.tau, sample_every=1.0,
                       on_sample=probe)
    out = {"command": " ".join(["python", "benchmarks/hopper_activity.py"] + (argv or sys.argv[1:])),
           "particles": bed["n"], "orifice_over_d": a.orifice, "discharge_tau": a.tau,
           "settle_s": settle_s, "discharge_s": time.perf_counter() - t1,
           "removed": run["removed_count"], "samples": rows,
           "touching_mean": float(np.mean([r["touching"] for r in rows])),
           "touching_min": float(np.min([r["touching"] for r in rows])),
           "active_mean": float(np.mean([r["active"] for r in rows])),
           "pair_contact_mean": float(np.mean([r["pair_contact"] for r in rows])),
           "pair_contact_min": float(np.min([r["pair_contact"] for r in rows])),
           "active_min": float(np.min([r["active"] for r in rows])),
           "load_before": os.getloadavg()[0]}
    out["update_bound_multirate"] = 1.0 / out["active_mean"]
    out["update_bound_touching"] = 1.0 / out["touching_mean"]
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    print(json.dumps({k: v for k, v in out.items() if k != "samples"}, indent=1))
    return out


if __name__ == "__main__":
    main()
