"""Fixed-step Heun against fixed-step symplectic Euler on the elastic oblique impact (DEM05).

    python benchmarks/oblique_heun_vs_euler.py [--theta 5] [--json]

Why the adaptive scheme's default tolerance is 3e-4: on an undamped contact (e = 1, the MFiX
DEM05 set-up of cases/oblique.py, a sphere sticking on the wall at small angles) symplectic
Euler is superconvergent (second order in the rebound quantities, with a small constant), while
the trapezoidal corrector, also second order, has a larger error constant. Prints, for
tcoll_ratio 20, 50, 100, 200 and for the adaptive scheme at tol 1e-3, 3e-4, 1e-4, the error
of the tangential rebound velocity and of the spin (in units of the impact speed, R |w| for
the spin) against Heun at t_c / 20000, and the force evaluations of the impact.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))

import adaptive as bench  # noqa: E402


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--theta", type=float, default=5.0, help="incidence angle [deg]")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    ref = bench.oblique_wall("heun_fixed", 20000, theta=a.theta)

    def err(o):
        return {"vt_error": abs(o["vt"] - ref["vt"]) / o["scale"],
                "spin_error": abs(o["w"] - ref["w"]) * o["radius"] / o["scale"],
                "evals": o["evals"]}

    rows = []
    for q in (20, 50, 100, 200):
        rows.append({"scheme": "heun fixed", "param": q, **err(bench.oblique_wall("heun_fixed", q,
                                                                                  theta=a.theta))})
        rows.append({"scheme": "euler fixed", "param": q, **err(bench.oblique_wall("fixed", q,
                                                                                   theta=a.theta))})
    for tol in (1e-3, 3e-4, 1e-4):
        rows.append({"scheme": "adaptive", "param": tol,
                     **err(bench.oblique_wall("adaptive", tol, theta=a.theta))})
    out = {"theta_deg": a.theta, "rows": rows}
    if a.json:
        print(json.dumps(out))
    else:
        print(f"theta = {a.theta} deg (errors / impact speed; reference Heun at t_c/20000)")
        for r in rows:
            print(f"  {r['scheme']:12s} {r['param']:>8g}  v_t {r['vt_error']:.2e}  "
                  f"spin {r['spin_error']:.2e}  evaluations {r['evals']}")
    return out


if __name__ == "__main__":
    main()
