"""The gas's force on the particles (CFD-DEM, issue 13) as a particle-stage force term.

Over one fluid step the coupling (:mod:`grainflow.fluid.coupling`) freezes, per particle, the
drag coefficient B_i = (beta/phi)_i V_i [kg/s] and the constant part
C_i = B_i u_g(x_i) - V_i grad p(x_i) [N] (gas velocity and pressure gradient interpolated at
the particle's position at the start of the step), so that the force at any state the
integrator evaluates is linear in the particle's velocity there:

    F_i = C_i - B_i v_i                                                 [N]

(model A of MFiX-DEM, Garg et al. 2012; MFIX-Exa's "drag force on a particle"). Every scheme
therefore sees the drag at its own trial velocity. While the coupling collects
(``collect[0] = 1``), each evaluation of a step of size dt also adds F_i dt to the particle's
``fluid_impulse`` [N s]: with the Euler scheme every evaluation is an accepted step, so the
field holds the impulse the particle received, which the coupling compares with what the
gas's implicit drag assumed (the momentum gap, returned to the gas the next step). An
evaluation with dt = 0 (a diagnostic force evaluation) adds nothing.
"""

from __future__ import annotations

import numpy as np

from ..jit import body
from ..kernels.records import VEL
from ..state import FieldSpec

FLUID_FIELDS = (
    FieldSpec("fluid_coefficient", np.float64, (), 0.0, unit="kg/s",
              doc="frozen drag coefficient B = (beta/phi) V of the current fluid step"),
    FieldSpec("fluid_force", np.float64, (3,), 0.0, unit="N",
              doc="frozen constant part C = B u_g(x) - V grad p(x) of the fluid force"),
    FieldSpec("fluid_impulse", np.float64, (3,), 0.0, unit="N s",
              doc="fluid impulse collected over the fluid step, less what the gas assumed"),
)


@body
def fluid_force(i, kin, coefficient, constant, impulse, collect, dt):
    """F_i = C_i - B_i v_i [N] (module docstring) at the evaluated velocity; adds F_i dt
    [N s] to ``impulse[i]`` while ``collect[0]`` is set."""
    v = kin[VEL]
    b = coefficient[i]
    fx = constant[i, 0] - b * v[i, 0]
    fy = constant[i, 1] - b * v[i, 1]
    fz = constant[i, 2] - b * v[i, 2]
    if collect[0] != 0.0:
        impulse[i, 0] += fx * dt
        impulse[i, 1] += fy * dt
        impulse[i, 2] += fz * dt
    return fx, fy, fz


class FluidForceTerm:
    """The fluid force of a coupled gas (module docstring). Registers
    :data:`FLUID_FIELDS` (reordered and checkpointed with the particles). ``collect``: the
    (1,) flag the coupling sets while the particles sub-step through a fluid step."""

    name = "fluid"
    stage = "particle"
    fields = FLUID_FIELDS

    def __init__(self):
        self.collect = np.zeros(1)

    def record(self, system) -> tuple:
        st = system.state
        return (st.fluid_coefficient, st.fluid_force, st.fluid_impulse, self.collect)

    def record_key(self, system) -> tuple:
        """Identities of the record's arrays (they change when the state is resized or
        permuted), for the backend's cached record."""
        return tuple(id(a) for a in self.record(system))
