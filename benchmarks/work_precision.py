"""Equal-error cost comparison of time-stepping schemes (issue 14's protocol), used by
``benchmarks/adaptive.py``.

Each scheme is run over its parameter (fixed Euler over tcoll_ratio, the adaptive scheme over
tolerances, ...) and gives points (error, cost). A scheme's cost at a target error epsilon* is
read from a monotone fit: log cost is fitted as a non-increasing function of log error by
isotonic regression (pool-adjacent-violators), then interpolated linearly in log-log at
epsilon*; outside the range of its errors the cost is not extrapolated ("resolved" False).
"""

from __future__ import annotations

import math

import numpy as np


def isotonic_decreasing(y: np.ndarray) -> np.ndarray:
    """Least-squares non-increasing fit of ``y`` (pool adjacent violators; Barlow et al.,
    *Statistical inference under order restrictions*, 1972)."""
    blocks = []                     # [mean, weight]
    for v in map(float, y):
        blocks.append([v, 1.0])
        while len(blocks) > 1 and blocks[-2][0] < blocks[-1][0]:
            m2, w2 = blocks.pop()
            m1, w1 = blocks.pop()
            blocks.append([(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2])
    out = []
    for m, w in blocks:
        out.extend([m] * int(w))
    return np.array(out)


def cost_at(points, target: float, key: str) -> tuple[float | None, bool]:
    """(cost [key] at error ``target`` from the isotonic log-log fit of ``points`` (dicts with
    'error' and ``key``), whether ``target`` lies within the points' error range). Points with
    zero error are left out (no logarithm)."""
    pts = sorted((p["error"], p[key]) for p in points if p["error"] > 0 and p[key] > 0)
    if not pts or not target > 0:
        return None, False
    le = np.log([p[0] for p in pts])
    lc = isotonic_decreasing(np.log([p[1] for p in pts]))
    lt = math.log(target)
    if lt < le[0] or lt > le[-1]:
        return None, False
    return float(math.exp(np.interp(lt, le, lc))), True


def cheapest_at_most(points, target: float, key: str) -> dict | None:
    """The cheapest point (by ``key``) whose error is at most ``target``."""
    ok = [p for p in points if p["error"] <= target]
    return min(ok, key=lambda p: p[key]) if ok else None


def compare(baseline, schemes: dict, target: float) -> dict:
    """Speed-ups at ``target`` of each scheme in ``schemes`` (name -> points) over
    ``baseline`` (points), in wall time and in force evaluations: cost from the fits where
    the target is resolved, and the cheapest run at least as accurate as the target (a
    measured point, no fit)."""
    out = {}
    base_wall, base_ok = cost_at(baseline, target, "wall")
    base_evals, _ = cost_at(baseline, target, "evals")
    for name, pts in schemes.items():
        wall, ok = cost_at(pts, target, "wall")
        evals, _ = cost_at(pts, target, "evals")
        best = cheapest_at_most(pts, target, "wall")
        base_best = cheapest_at_most(baseline, target, "wall")
        out[name] = {
            "resolved": bool(ok and base_ok),
            "speedup_wall_at_eps": base_wall / wall if (wall and base_wall) else None,
            "speedup_evals_at_eps": base_evals / evals if (evals and base_evals) else None,
            "speedup_wall_cheapest_as_accurate": (base_best["wall"] / best["wall"]
                                                  if (best and base_best) else None),
            "speedup_evals_cheapest_as_accurate": (base_best["evals"] / max(best["evals"], 1)
                                                   if (best and base_best) else None),
            "cheapest_as_accurate": best.get("param") if best else None,
        }
    return out
