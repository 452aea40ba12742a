"""Step-size controller of the adaptive particle integrator (DESIGN.md idea 1; issue 4).

The embedded pair (symplectic Euler predictor, trapezoidal/Heun corrector) gives a local
error estimate e that scales as dt^2 (the predictor is first order, so its local error is
O(dt^2)). The elementary controller (Hairer, Norsett & Wanner, *Solving ODEs I*, 2nd ed.,
section II.4, eq. 4.13, with order q = 1 of the lower-order member):

    dt_new = clip( clip(safety * dt * (tol / e)^(1/(q+1)),  shrink * dt,  growth * dt),
                   dt_min, dt_max )

with q + 1 = 2, i.e. the exponent 1/2. A step is rejected when e > reject_factor * tol and
redone from the saved state with dt_new (< dt); a step at dt_min is always accepted (it cannot
shrink further) and counted as ``forced``.

After a rejection the retry is sized with the exponent ``reject_exponent`` = 1 instead: in DEM
the usual cause of a rejection is a force discontinuity inside the step (the damping force
eta v_n of a linear spring-dashpot contact switches on at contact onset and off at
separation), across which the Heun/Euler difference is first order, e ~ |jump| dt / 2, not
dt^2. With the square-root law a rejected step at e = 4 tol would be retried at 0.45 dt and
accepted at e ~ 1.8 tol; the linear law retries at 0.225 dt and lands at e ~ 0.9 tol. For a
smooth error the linear law only over-shrinks the retried step (by (tol / e)^(1/2)), and the
next proposal, with the exponent 1/2 again, grows it back.

The controller is a plain object: it knows nothing of particles. The integrator supplies the
error, the current dt and the limits of the step (dt_max from free flight, dt_min from the
collision time; see :class:`grainflow.integrators.adaptive.AdaptiveIntegrator`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class StepController:
    """Elementary error-per-step controller for an embedded pair with error ~ dt^2.

    Parameters: ``tol`` [-] (target of the error estimate, which the integrator makes
    dimensionless by a velocity scale; default 3e-4, the integrator's DEFAULT_TOLERANCE), ``safety`` [-] (0.9), ``growth`` [-]
    (largest dt_new / dt in one step, 2.0), ``shrink`` [-] (smallest dt_new / dt, 0.2),
    ``reject_factor`` [-] (reject when e > reject_factor * tol, 2.0), ``exponent`` [-]
    (1/2: 1 / (order of the predictor + 1)), ``reject_exponent`` [-] (1: the exponent of the
    retry after a rejection, see the module docstring), ``enabled`` (False: dt is held fixed, every step
    is accepted; used to measure the order of the corrector at fixed dt).
    """

    tol: float = 3.0e-4
    safety: float = 0.9
    growth: float = 2.0
    shrink: float = 0.2
    reject_factor: float = 2.0
    exponent: float = 0.5
    reject_exponent: float = 1.0
    enabled: bool = True

    def __post_init__(self):
        if not (math.isfinite(self.tol) and self.tol > 0):
            raise ValueError(f"tol: must be > 0, got {self.tol}")
        if not 0 < self.safety <= 1:
            raise ValueError(f"safety: must be in (0, 1], got {self.safety}")
        if not self.growth >= 1:
            raise ValueError(f"growth: must be >= 1, got {self.growth}")
        if not 0 < self.shrink <= 1:
            raise ValueError(f"shrink: must be in (0, 1], got {self.shrink}")
        if not self.reject_factor >= 1:
            raise ValueError(f"reject_factor: must be >= 1, got {self.reject_factor}")
        if not self.exponent > 0:
            raise ValueError(f"exponent: must be > 0, got {self.exponent}")
        if not self.reject_exponent > 0:
            raise ValueError(f"reject_exponent: must be > 0, got {self.reject_exponent}")

    def propose(self, dt: float, error: float, dt_min: float, dt_max: float,
                rejected: bool = False) -> float:
        """Next step [s] after a step of ``dt`` [s] with error estimate ``error`` [-]
        (``rejected``: the retry of a rejected step, sized with ``reject_exponent``)."""
        if not self.enabled:
            return dt
        if not math.isfinite(error):
            factor = self.shrink
        elif error <= 0.0:
            factor = self.growth
        else:
            exponent = self.reject_exponent if rejected else self.exponent
            factor = self.safety * (self.tol / error) ** exponent
            factor = min(self.growth, max(self.shrink, factor))
        return min(dt_max, max(dt_min, dt * factor))

    def accept(self, dt: float, error: float, dt_min: float) -> bool:
        """True when the step of ``dt`` [s] with error ``error`` [-] is kept: e <=
        reject_factor * tol, or dt is already at dt_min (it cannot shrink), or control is off."""
        if not self.enabled:
            return True
        if math.isfinite(error) and error <= self.reject_factor * self.tol:
            return True
        return dt <= dt_min * (1.0 + 1e-12)
