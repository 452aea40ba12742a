"""The time-integration schemes the validation cases can run with.

``euler``: the MFiX symplectic Euler step at dt = t_c / tcoll_ratio. ``euler-free``: the same
step inside contacts and one exact free-flight step between them
(:mod:`grainflow.integrators.free_flight`). ``multirate``: Euler sub-steps for the particles in
or near a contact, exact free flight for the others (:mod:`grainflow.integrators.multirate`),
at its default parameters. ``adaptive``: the embedded
Euler/Heun integrator (:mod:`grainflow.integrators.adaptive`) at its default tolerance, set as
``sim.integrator`` so that ``sim.step()`` / ``sim.run()`` take its steps.
"""

from __future__ import annotations

from ..integrators.adaptive import DEFAULT_TOLERANCE

SCHEMES = ("euler", "euler-free", "multirate", "adaptive")


def apply_scheme(sim, scheme: str, norm: str = "absolute"):
    """Configure ``sim`` for ``scheme``; returns the adaptive integrator or None (the fixed
    step of the other schemes is the Simulation's dt)."""
    if scheme not in SCHEMES:
        raise ValueError(f"scheme: expected one of {', '.join(SCHEMES)}, got {scheme!r}")
    if scheme == "euler":
        sim.integrator = None
        return None
    if scheme == "euler-free":
        from ..integrators.free_flight import EulerFreeIntegrator
        sim.integrator = EulerFreeIntegrator()
        return None
    if scheme == "multirate":
        from ..integrators.multirate import MultirateIntegrator
        sim.integrator = MultirateIntegrator()
        return None
    from ..integrators.adaptive import AdaptiveIntegrator
    sim.integrator = AdaptiveIntegrator(tol=DEFAULT_TOLERANCE, norm=norm)
    return sim.integrator
