"""Constant-torque rolling resistance (model A of Ai, Chen, Rotter & Ooi 2011, Powder Technol. 206).

M_r = -mu_r R* |F_n| w_rel / |w_rel|, with w_rel = omega_i - omega_j the relative angular
velocity [rad/s] and R* the effective radius [m]. Applied to i; the partner receives -M_r.
"""

import math

from ..jit import body


@body
def rolling_torque(wx, wy, wz, mu_roll, r_eff, fn_mag):
    """Rolling-resistance torque on i [N m] for relative angular velocity (wx, wy, wz) [rad/s]."""
    w = math.sqrt(wx * wx + wy * wy + wz * wz)
    if mu_roll <= 0.0 or w <= 0.0:
        return 0.0, 0.0, 0.0
    s = -mu_roll * r_eff * fn_mag / w
    return s * wx, s * wy, s * wz
