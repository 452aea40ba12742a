"""Contact laws and per-pair physics: pure functions of scalars, no arrays, no loops, no I/O.

Every law reduces to the coefficients of a spring-dashpot pair at the current overlap,
``(k_n, eta_n, k_t, eta_t)``, which :func:`grainflow.physics.spring_dashpot.contact_force`
turns into a force and an updated tangential spring. See ARCHITECTURE.md, "adding a contact law".
"""
