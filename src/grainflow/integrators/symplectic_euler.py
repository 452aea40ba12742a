"""Symplectic (semi-implicit) Euler, the MFiX DEM default (Garg et al. 2012, eq. 2.13):

    v^{n+1} = v^n + (F^n / m) dt,    x^{n+1} = x^n + v^{n+1} dt,
    w^{n+1} = w^n + (T^n / I) dt

with F^n including gravity (m g). First order globally; its error on a collision is measured
in tests/validation/test_binary_lsd.py.
"""

from numba import prange

from ..jit import body, cpu_launcher


@body
def euler_particle(i, x, v, omega, force, torque, mass, inertia, dt):
    """Advance particle i by one symplectic Euler step of dt [s], in place."""
    inv_m = 1.0 / mass[i]
    inv_i = 1.0 / inertia[i]
    for a in range(3):
        v[i, a] += force[i, a] * inv_m * dt
        x[i, a] += v[i, a] * dt
        omega[i, a] += torque[i, a] * inv_i * dt


@cpu_launcher
def euler_step(n, x, v, omega, force, torque, mass, inertia, dt):
    """CPU launcher of :func:`euler_particle` over all particles."""
    for i in prange(n):
        euler_particle(i, x, v, omega, force, torque, mass, inertia, dt)
