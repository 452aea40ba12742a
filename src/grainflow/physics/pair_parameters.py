"""Layout of one row of a pair-parameter table (type i, type j) -> parameters.

Tables are float64 arrays ``table[type_i, type_j, P_*]`` built by :mod:`grainflow.materials`
from physical inputs; kernels read them by these indices.
"""

MODEL_LSD = 0
"""Linear spring-dashpot (Cundall & Strack 1979; MFiX default)."""
MODEL_HERTZ_MINDLIN = 1
"""Hertz normal, Mindlin-Deresiewicz (no-slip) tangential, Tsuji-type damping (LIGGGHTS form)."""

P_KN = 0
"""LSD normal stiffness k_n [N/m]."""
P_DAMP = 1
"""Dimensionless damping factor: LSD alpha with eta_n = alpha sqrt(m_eff k_n);
Hertz-Mindlin beta = ln(e) / sqrt(ln^2 e + pi^2)."""
P_KT_RATIO = 2
"""LSD tangential to normal stiffness ratio k_t / k_n [-]."""
P_ETAT_RATIO = 3
"""LSD tangential to normal damping ratio eta_t / eta_n [-]."""
P_MU = 4
"""Coulomb sliding friction coefficient [-]."""
P_MU_ROLL = 5
"""Rolling friction coefficient of the constant-torque model [-] (0 = off)."""
P_E_STAR = 6
"""Hertz effective Young's modulus E* [Pa]."""
P_G_STAR = 7
"""Mindlin effective shear modulus G* [Pa]."""
N_PARAMS = 8
