"""Materials and per-type-pair contact tables built from physical inputs.

Particle-particle (pp) and particle-wall (pw) parameters are separate, as in MFiX (KN / KN_W,
DES_EN_INPUT / DES_EN_WALL_INPUT, MEW / MEW_W). Each table row follows
:mod:`grainflow.physics.pair_parameters`. The implied collision time of every pair is reported
(DESIGN.md practice 6) and sets the default time step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .physics.hertz_mindlin import hertz_collision_time, hertz_damping_factor
from .physics.lsd import lsd_collision_time, lsd_damping_factor
from .physics.pair_parameters import (
    MODEL_HERTZ_MINDLIN, MODEL_LSD, N_PARAMS, P_DAMP, P_E_STAR, P_ETAT_RATIO, P_G_STAR, P_KN,
    P_KT_RATIO, P_MU, P_MU_ROLL,
)


def _check(name: str, value: float, ok: bool, expected: str) -> None:
    if not ok:
        raise ValueError(f"{name}: must be {expected}, got {value!r}")


@dataclass(frozen=True)
class Material:
    """A solid material. density [kg/m^3]; youngs_modulus [Pa] and poisson_ratio [-] are needed
    only by the Hertz-Mindlin law."""

    name: str
    density: float
    youngs_modulus: float | None = None
    poisson_ratio: float | None = None

    def __post_init__(self):
        _check(f"materials.{self.name}.density", self.density,
               math.isfinite(self.density) and self.density > 0, "> 0 kg/m^3")
        if self.youngs_modulus is not None:
            _check(f"materials.{self.name}.youngs_modulus", self.youngs_modulus,
                   self.youngs_modulus > 0, "> 0 Pa")
        if self.poisson_ratio is not None:
            _check(f"materials.{self.name}.poisson_ratio", self.poisson_ratio,
                   -1.0 < self.poisson_ratio < 0.5, "in (-1, 0.5)")


@dataclass(frozen=True)
class LinearSpringDashpot:
    """LSD pair parameters: k_n [N/m], restitution e in (0, 1], friction mu >= 0,
    k_t/k_n (MFiX default 2/7), eta_t/eta_n (MFiX default 1/2), rolling friction mu_r >= 0."""

    k_n: float
    restitution: float
    friction: float = 0.0
    k_t_ratio: float = 2.0 / 7.0
    eta_t_ratio: float = 0.5
    rolling_friction: float = 0.0

    def __post_init__(self):
        _check("k_n", self.k_n, math.isfinite(self.k_n) and self.k_n > 0, "> 0 N/m")
        _check("restitution", self.restitution, 0.0 < self.restitution <= 1.0, "in (0, 1]")
        _check("friction", self.friction, self.friction >= 0.0, ">= 0")
        _check("k_t_ratio", self.k_t_ratio, self.k_t_ratio >= 0.0, ">= 0")
        _check("eta_t_ratio", self.eta_t_ratio, self.eta_t_ratio >= 0.0, ">= 0")
        _check("rolling_friction", self.rolling_friction, self.rolling_friction >= 0.0, ">= 0")

    model = MODEL_LSD


@dataclass(frozen=True)
class HertzMindlin:
    """Hertz-Mindlin pair parameters: restitution e in (0, 1], friction mu >= 0, rolling
    friction mu_r >= 0. Stiffness comes from the materials' E [Pa] and nu [-]."""

    restitution: float
    friction: float = 0.0
    rolling_friction: float = 0.0

    def __post_init__(self):
        _check("restitution", self.restitution, 0.0 < self.restitution <= 1.0, "in (0, 1]")
        _check("friction", self.friction, self.friction >= 0.0, ">= 0")
        _check("rolling_friction", self.rolling_friction, self.rolling_friction >= 0.0, ">= 0")

    model = MODEL_HERTZ_MINDLIN


def effective_youngs_modulus(a: Material, b: Material) -> float:
    """E* = [(1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b]^-1 [Pa] (VALIDATION.md section 3)."""
    for m in (a, b):
        if m.youngs_modulus is None or m.poisson_ratio is None:
            raise ValueError(f"materials.{m.name}: the Hertz-Mindlin law needs youngs_modulus "
                             f"and poisson_ratio")
    return 1.0 / ((1 - a.poisson_ratio ** 2) / a.youngs_modulus
                  + (1 - b.poisson_ratio ** 2) / b.youngs_modulus)


def effective_shear_modulus(a: Material, b: Material) -> float:
    """G* = [2(2 - nu_a)(1 + nu_a)/E_a + 2(2 - nu_b)(1 + nu_b)/E_b]^-1 [Pa]
    (Di Renzo & Di Maio 2004, Chem. Eng. Sci. 59)."""
    return 1.0 / (2 * (2 - a.poisson_ratio) * (1 + a.poisson_ratio) / a.youngs_modulus
                  + 2 * (2 - b.poisson_ratio) * (1 + b.poisson_ratio) / b.youngs_modulus)


PairParameters = LinearSpringDashpot | HertzMindlin


def _row(params: PairParameters, a: Material, b: Material) -> np.ndarray:
    row = np.zeros(N_PARAMS)
    row[P_MU] = params.friction
    row[P_MU_ROLL] = params.rolling_friction
    if isinstance(params, LinearSpringDashpot):
        row[P_KN] = params.k_n
        row[P_DAMP] = lsd_damping_factor(params.restitution)
        row[P_KT_RATIO] = params.k_t_ratio
        row[P_ETAT_RATIO] = params.eta_t_ratio
    else:
        row[P_E_STAR] = effective_youngs_modulus(a, b)
        row[P_G_STAR] = effective_shear_modulus(a, b)
        row[P_DAMP] = hertz_damping_factor(params.restitution)
    return row


@dataclass
class ContactModel:
    """Which law, and its parameters for every particle-particle and particle-wall pair.

    ``particle_particle`` and ``particle_wall`` are the defaults; ``pairs`` overrides a pair of
    material names, ``walls`` a (particle material, wall material) pair. All entries must use
    the same law. ``wall_materials`` are the materials walls may be made of (Hertz needs E, nu);
    walls default to the built-in material "wall" (rigid for LSD; steel-like E for Hertz).
    """

    particle_particle: PairParameters
    particle_wall: PairParameters | None = None
    pairs: dict[tuple[str, str], PairParameters] = field(default_factory=dict)
    walls: dict[tuple[str, str], PairParameters] = field(default_factory=dict)
    wall_materials: list[Material] = field(default_factory=list)

    def __post_init__(self):
        if self.particle_wall is None:
            self.particle_wall = self.particle_particle
        models = {p.model for p in [self.particle_particle, self.particle_wall,
                                    *self.pairs.values(), *self.walls.values()]}
        if len(models) != 1:
            raise ValueError("contacts: every pair must use the same contact law")
        self.model = models.pop()
        if not any(m.name == "wall" for m in self.wall_materials):
            self.wall_materials = [*self.wall_materials,
                                   Material("wall", 7800.0, 2.0e11, 0.3)]

    def wall_material_index(self, name: str) -> int:
        for k, m in enumerate(self.wall_materials):
            if m.name == name:
                return k
        known = ", ".join(m.name for m in self.wall_materials)
        raise ValueError(f"wall material '{name}' is not defined (known: {known})")

    def tables(self, materials: list[Material]) -> tuple[np.ndarray, np.ndarray]:
        """(pp [nt, nt, N_PARAMS], pw [nt, n_wall_materials, N_PARAMS]) for the particle
        materials in type order."""
        nt = len(materials)
        pp = np.zeros((nt, nt, N_PARAMS))
        for i, a in enumerate(materials):
            for j, b in enumerate(materials):
                p = self.pairs.get((a.name, b.name), self.pairs.get((b.name, a.name),
                                                                    self.particle_particle))
                pp[i, j] = _row(p, a, b)
        pw = np.zeros((nt, len(self.wall_materials), N_PARAMS))
        for i, a in enumerate(materials):
            for w, b in enumerate(self.wall_materials):
                p = self.walls.get((a.name, b.name), self.particle_wall)
                pw[i, w] = _row(p, a, b)
        return pp, pw

    def collision_times(self, materials: list[Material], min_mass: np.ndarray,
                        min_radius: np.ndarray, impact_speed: float,
                        with_walls: bool, tables: tuple | None = None) -> dict[str, float]:
        """Collision time [s] of every pair, using each type's smallest particle (shortest t_c).

        LSD: t_c = pi / omega_d (exact). Hertz: the elastic t_c at ``impact_speed`` [m/s].
        Keys are "a-b" for pp pairs and "a-wall:w" for pw pairs. ``tables``: (pp, pw) of
        :meth:`tables` for these materials, where the caller holds them.
        """
        out: dict[str, float] = {}
        pp, pw = self.tables(materials) if tables is None else tables
        nt = len(materials)
        for i in range(nt):
            for j in range(i, nt):
                if min_mass[i] <= 0 or min_mass[j] <= 0:
                    continue
                m_eff = min_mass[i] * min_mass[j] / (min_mass[i] + min_mass[j])
                r_eff = min_radius[i] * min_radius[j] / (min_radius[i] + min_radius[j])
                out[f"{materials[i].name}-{materials[j].name}"] = self._tc(
                    pp[i, j], m_eff, r_eff, impact_speed,
                    self.pairs.get((materials[i].name, materials[j].name),
                                   self.pairs.get((materials[j].name, materials[i].name),
                                                  self.particle_particle)))
            if with_walls and min_mass[i] > 0:
                for w, wm in enumerate(self.wall_materials):
                    p = self.walls.get((materials[i].name, wm.name), self.particle_wall)
                    out[f"{materials[i].name}-wall:{wm.name}"] = self._tc(
                        pw[i, w], min_mass[i], min_radius[i], impact_speed, p)
        return out

    @staticmethod
    def _tc(row, m_eff, r_eff, impact_speed, params) -> float:
        if isinstance(params, LinearSpringDashpot):
            return lsd_collision_time(params.k_n, m_eff, params.restitution)
        return hertz_collision_time(m_eff, r_eff, row[P_E_STAR], impact_speed)
