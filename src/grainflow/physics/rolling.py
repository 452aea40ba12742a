"""Constant-torque rolling resistance (model A of Ai, Chen, Rotter & Ooi 2011, Powder Technol.
206, 269-282), with a one-step limiter near zero relative spin.

Model A:

    M_r = -mu_r R* |F_n| w_rel / |w_rel|

with w_rel = omega_i - omega_j [rad/s] the relative angular velocity (the full vector, twisting
about n included, as in the original model), R* [m] the effective radius, |F_n| [N] the normal
force and mu_r [-] the rolling friction coefficient. It is applied to i; the partner receives
-M_r.

The limiter. The torque of model A has a constant magnitude, so an explicit step that starts
with |w_rel| small reverses the relative spin, and the next step reverses it back: near rest
the torque and w_rel flip sign every step (the shortcoming of model A near rest that Ai et al.
2011 discuss: it has no static state). Over one explicit step the rolling torque alone changes
the relative spin by dt M_r (1/I_i + 1/I_j) = dt M_r / I_eff, so its magnitude is capped at
the value that brings w_rel exactly to zero within the step and no further:

    |M_r| = min( mu_r R* |F_n| ,  |w_rel| I_eff / dt )                              [N m]

    I_eff = I_i I_j / (I_i + I_j)  (particle pair),   I_eff = I_i  (rigid wall)    [kg m^2]

with dt [s] the step. The contact bodies (:mod:`grainflow.kernels.pair_body`) take
I = (2/5) m R^2, the solid sphere that ``Simulation.add_particles`` sets in ``state.inertia``
(computed there from mass and radius, so their signatures need no inertia array). Away from
rest (|w_rel| > mu_r R* |F_n| dt / I_eff) the torque is model A unchanged; below that the
torque acts as a viscous damper of coefficient I_eff / dt that stops the relative spin in one
step. Commercial codes limit the constant-torque model in the same spirit (e.g. the optional
"moment limiter" of the constant-torque rolling resistance in Simcenter STAR-CCM+, a fraction
of the moment that negates the rotation within the next step; COMSOL's constant torque model
is also written with the step). The cap is per contact: a particle with several rolling
contacts near rest may still overshoot, by at most the sum of the caps of its contacts, but
the torque no longer flips at its full magnitude mu_r R* |F_n|. ``i_eff = inf`` (or
``dt <= 0``) gives model A without the limiter.
"""

import math

from ..jit import body


@body
def rolling_torque(wx, wy, wz, mu_roll, r_eff, fn_mag, i_eff, dt):
    """Rolling-resistance torque on i [N m].

    (wx, wy, wz) [rad/s]: w_rel = omega_i - omega_j; mu_roll [-]; r_eff = R* [m];
    fn_mag = |F_n| [N]; i_eff [kg m^2]: the pair's effective moment of inertia about the
    contact (I_i I_j / (I_i + I_j); a wall: I_i); dt [s]: the step.
    |M_r| = min(mu_roll r_eff fn_mag, |w_rel| i_eff / dt), opposite to w_rel.
    """
    if mu_roll <= 0.0:                  # off (the default): no square root per contact
        return 0.0, 0.0, 0.0
    w = math.sqrt(wx * wx + wy * wy + wz * wz)
    if w <= 0.0:
        return 0.0, 0.0, 0.0
    mag = mu_roll * r_eff * fn_mag
    if dt > 0.0:
        cap = w * i_eff / dt
        if cap < mag:
            mag = cap
    s = -mag / w
    return s * wx, s * wy, s * wz
