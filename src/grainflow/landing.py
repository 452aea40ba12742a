"""The one round-off tolerance on times: a run lands on a time, a hook acts at it, a wall's
motion starts at it, within :func:`landing_tolerance` of it.

Times are sums of many steps, so a target is reached only to round-off: 1e-12 relative
beyond 1 s (about 4500 ulp of a double), 1e-12 s below it. Every place that asks "is t
reached?" uses this one function, so the particles' landing (``Simulation.advance_to``), the
fluid coupling's steps, the hooks' schedules and the case scripts agree on it (an absolute
1e-12 s in one place and a relative one in another once asked for a sliver fluid step of
1e-11 s at t = 33 s: docs/validation/muller/README.md).
"""


def landing_tolerance(t: float) -> float:
    """Round-off tolerance [s] at time ``t`` [s]: 1e-12 max(1, |t|)."""
    return 1e-12 * max(1.0, abs(t))
