"""Boundary conditions of the gas on the six faces of the domain box (issue 13).

Kinds (case-file ``fluid.boundaries``; an unlisted face of a non-periodic axis is a no-slip
wall, a periodic axis has no faces):

- ``"no-slip"``: no flow through the face, zero velocity on it;
- ``"free-slip"``: no flow through the face, zero shear on it;
- ``"inflow"``: a prescribed superficial velocity U = eps u [m/s] (``velocity``, three
  components; the normal one points into the domain), optionally ramped in time: ``ramp``,
  (time [s], speed [m/s]) points interpolated linearly and held beyond the ends, sets
  |U| with the direction of ``velocity`` (the last point's speed must be |velocity|);
- ``"outlet"``: a prescribed pressure [Pa] (``pressure``); velocity of zero normal
  gradient.

Ghost cells (two layers, for the limited upwind stencil and the viscous flux) hold, per
kind: -u (no-slip: the face value is 0), the tangential components of u and -u_n
(free-slip), 2 U / eps - u (inflow: the face value is the inflow's interstitial velocity),
u (outlet).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FACES = {"x-": (0, 0), "x+": (0, 1), "y-": (1, 0), "y+": (1, 1), "z-": (2, 0), "z+": (2, 1)}
"""Face name -> (axis, side): side 0 is the low face."""

KINDS = ("no-slip", "free-slip", "inflow", "outlet")


@dataclass(frozen=True)
class FaceCondition:
    """The condition on one face (module docstring). ``velocity`` [m/s] and ``ramp`` for an
    inflow, ``pressure`` [Pa] for an outlet."""

    face: str
    kind: str = "no-slip"
    velocity: tuple = (0.0, 0.0, 0.0)
    ramp: tuple = ()
    pressure: float = 0.0

    @property
    def axis(self) -> int:
        return FACES[self.face][0]

    @property
    def side(self) -> int:
        return FACES[self.face][1]

    def superficial_velocity(self, t: float) -> np.ndarray:
        """U [m/s] (3,) of an inflow at time ``t`` [s] (zero for other kinds)."""
        u = np.asarray(self.velocity, dtype=np.float64)
        if self.kind != "inflow":
            return np.zeros(3)
        if not self.ramp:
            return u.copy()
        times = [p[0] for p in self.ramp]
        speeds = [p[1] for p in self.ramp]
        speed = float(np.interp(t, times, speeds))
        return u * (speed / float(np.linalg.norm(u)))


def make_condition(entry: dict, where: str = "fluid.boundaries") -> FaceCondition:
    """A :class:`FaceCondition` from a case-file table; ValueError naming the key."""
    face = entry.get("face")
    if face not in FACES:
        raise ValueError(f"{where}: face {face!r}: expected one of {', '.join(FACES)}")
    kind = entry.get("type", "no-slip")
    if kind not in KINDS:
        raise ValueError(f"{where} ({face}).type: {kind!r}, expected one of {', '.join(KINDS)}")
    allowed = {"face", "type"} | ({"velocity", "ramp"} if kind == "inflow" else set()) \
        | ({"pressure"} if kind == "outlet" else set())
    extra = set(entry) - allowed
    if extra:
        raise ValueError(f"{where} ({face}): keys {sorted(extra)} do not apply to a "
                         f"{kind!r} face (it takes {sorted(allowed - {'face', 'type'}) or 'none'})")
    axis, side = FACES[face]
    if kind == "inflow":
        vel = entry.get("velocity")
        try:
            vel = tuple(float(c) for c in vel)
        except (TypeError, ValueError):
            vel = None
        if vel is None or len(vel) != 3 or not all(math.isfinite(c) for c in vel):
            raise ValueError(f"{where} ({face}).velocity: expected three finite numbers [m/s], "
                             f"got {entry.get('velocity')!r}")
        inward = vel[axis] if side == 0 else -vel[axis]
        if inward <= 0.0:
            raise ValueError(f"{where} ({face}).velocity: {list(vel)} has no component into "
                             f"the domain through {face} (expected the {'xyz'[axis]} "
                             f"component {'> 0' if side == 0 else '< 0'} m/s)")
        ramp = entry.get("ramp", ())
        try:
            ramp = tuple((float(a), float(b)) for a, b in ramp)
        except (TypeError, ValueError):
            raise ValueError(f"{where} ({face}).ramp: expected [[time, speed], ...] in "
                             f"[s, m/s], got {entry.get('ramp')!r}") from None
        if ramp:
            times = [p[0] for p in ramp]
            if any(b < a for a, b in zip(times, times[1:])) or \
                    not all(math.isfinite(a) and math.isfinite(b) and b >= 0 for a, b in ramp):
                raise ValueError(f"{where} ({face}).ramp: expected finite times in increasing "
                                 f"order and speeds >= 0 m/s, got {entry.get('ramp')!r}")
            speed = float(np.linalg.norm(vel))
            if abs(ramp[-1][1] - speed) > 1e-9 * speed:
                raise ValueError(f"{where} ({face}).ramp: its last speed {ramp[-1][1]} m/s "
                                 f"must be |velocity| = {speed:g} m/s (the ramp sets the "
                                 f"speed, velocity the direction and the final value)")
        return FaceCondition(face, kind, vel, ramp)
    if kind == "outlet":
        p = entry.get("pressure", 0.0)
        if not isinstance(p, (int, float)) or not math.isfinite(p):
            raise ValueError(f"{where} ({face}).pressure: expected a finite number [Pa], "
                             f"got {p!r}")
        return FaceCondition(face, kind, pressure=float(p))
    return FaceCondition(face, kind)


class Boundaries:
    """The conditions of all faces of a grid with ``periodic`` (3,) axes, from a list of
    :class:`FaceCondition` (or case-file tables). Raises ValueError for a face listed twice,
    a condition on a periodic axis, or a net inflow with no outlet."""

    def __init__(self, conditions, periodic):
        self.periodic = np.asarray(periodic, dtype=bool)
        self.faces: dict[tuple[int, int], FaceCondition] = {}
        for k, c in enumerate(conditions):
            if isinstance(c, dict):
                c = make_condition(c, f"fluid.boundaries[{k}]")
            key = (c.axis, c.side)
            if key in self.faces:
                raise ValueError(f"fluid.boundaries[{k}]: face {c.face!r} is listed twice")
            if self.periodic[c.axis]:
                raise ValueError(f"fluid.boundaries[{k}]: face {c.face!r} is on the periodic "
                                 f"{'xyz'[c.axis]} axis, which has no faces")
            self.faces[key] = c
        for name, (axis, side) in FACES.items():
            if not self.periodic[axis] and (axis, side) not in self.faces:
                self.faces[(axis, side)] = FaceCondition(name)
        kinds = [c.kind for c in self.faces.values()]
        if "inflow" in kinds and "outlet" not in kinds:
            raise ValueError("fluid.boundaries: an inflow face needs an outlet face (an "
                             "incompressible gas cannot enter a closed box)")

    def condition(self, axis: int, side: int) -> FaceCondition | None:
        """The condition of a face (None on a periodic axis)."""
        return self.faces.get((axis, side))

    def pressure_faces(self) -> dict:
        """The faces of the pressure solve (:func:`grainflow.fluid.pressure.assemble`): an
        outlet fixes the value, every other face has zero flux."""
        from .pressure import VALUE, WALL
        return {key: ((VALUE, c.pressure) if c.kind == "outlet" else (WALL, 0.0))
                for key, c in self.faces.items()}

    def normal_flux(self, axis: int, side: int, t: float) -> float:
        """The prescribed superficial velocity through a face along +axis [m/s] (inflow;
        0 for walls)."""
        c = self.faces[(axis, side)]
        return float(c.superficial_velocity(t)[axis]) if c.kind == "inflow" else 0.0

    def padded(self, u: np.ndarray, eps: np.ndarray, axis: int, t: float) -> np.ndarray:
        """Cell velocities ``u`` (nx, ny, nz, 3) [m/s] with two ghost layers on each side of
        ``axis`` (module docstring); ``eps`` (nx, ny, nz) gives an inflow's interstitial
        velocity."""
        m = u.shape[axis]
        if self.periodic[axis]:
            idx = np.arange(-2, m + 2) % m
            return np.take(u, idx, axis=axis)
        out = np.take(u, np.concatenate([[1, 0], np.arange(m), [m - 1, m - 2]]), axis=axis)
        if m == 1:
            out = np.take(u, np.zeros(5, dtype=int), axis=axis)
        for side in (0, 1):
            c = self.faces[(axis, side)]
            ghosts = (slice(0, 2) if side == 0 else slice(m + 2, m + 4))
            sl = [slice(None)] * 4
            sl[axis] = ghosts
            sl = tuple(sl)
            g = out[sl]
            if c.kind == "no-slip":
                out[sl] = -g
            elif c.kind == "free-slip":
                g = g.copy()
                g[..., axis] = -g[..., axis]
                out[sl] = g
            elif c.kind == "inflow":
                cell = 0 if side == 0 else m - 1
                e = np.take(eps, [cell], axis=axis)[..., None]
                out[sl] = 2.0 * c.superficial_velocity(t) / e - g
        return out
