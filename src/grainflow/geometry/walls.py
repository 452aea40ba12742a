"""Rigid analytic walls with their own contact history: infinite planes and surfaces of
revolution (finite cylinder, cone / frustum, flat disk or annulus), any orientation.

Every wall is one kernel row of :data:`WALL_ROW` numbers (see :func:`WallKind`); the contact
bodies are in :mod:`grainflow.kernels.pair_body`. A wall may move rigidly with a prescribed
velocity [m/s] (a piston, a gate that slides open): its reference point advances each step.

Surfaces of revolution are described by one straight segment in the meridional (t, rho) plane,
t the coordinate along the unit axis from ``point`` and rho the distance from the axis, swept
round the axis: (t0, r0) -> (t1, r1). A cylinder has r0 = r1, a cone/frustum r0 != r1 (a full
cone when one radius is 0), a disk or annulus t0 = t1. The side that holds the particles (the
"inner" side) is to the left of the segment direction, i.e. along (r1 - r0, -(t1 - t0)):
towards the axis for a cylinder, above a disk whose segment runs outwards; it decides which
rim joints are concave. The surface is a thin shell, solid from both sides (particles leaving
an orifice may pass under the plate or outside the funnel): where the particle's closest point
is in the segment interior the contact is the plane-like contact with the tangent plane;
beyond either end it is an edge contact with the rim circle (an orifice edge). Rims shared with another wall of the
same axis where the two surfaces meet concavely (a cone under a cylinder, a silo bottom plate
inside a cylinder) are not edges: :func:`mark_joined_rims` switches them off so a particle in
the corner feels only the two faces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .clipping import plane_box_polygon

WALL_ROW = 16
"""Kernel layout of one wall row: point[3] [m], normal or axis[3], velocity[3] [m/s],
material index, kind, t0 [m], r0 [m], t1 [m], r1 [m], rim flags (bit 0: rim at (t0, r0) is an
edge, bit 1: rim at (t1, r1) is an edge)."""

# named columns of a wall row (vectors start at the given column and take three)
COL_POINT = 0
COL_DIRECTION = 3
COL_VELOCITY = 6
COL_MATERIAL = 9
COL_KIND = 10
COL_T0 = 11
COL_R0 = 12
COL_T1 = 13
COL_R1 = 14
COL_RIM_FLAGS = 15

KIND_PLANE = 0
KIND_REVOLVED = 1


def _unit(vec, what: str) -> tuple[float, float, float]:
    n = np.asarray(vec, dtype=float)
    norm = float(np.linalg.norm(n)) if n.shape == (3,) else 0.0
    if n.shape != (3,) or not norm > 0 or not np.isfinite(norm):
        raise ValueError(f"wall {what} must be a non-zero 3-vector, got {vec}")
    return tuple(float(c) for c in n / norm)


def _row(point, direction, velocity, material_index: int, kind: int) -> np.ndarray:
    """The part of a kernel row every wall kind shares (see :data:`WALL_ROW`)."""
    r = np.zeros(WALL_ROW)
    r[COL_POINT:COL_POINT + 3] = point
    r[COL_DIRECTION:COL_DIRECTION + 3] = direction
    r[COL_VELOCITY:COL_VELOCITY + 3] = velocity
    r[COL_MATERIAL] = material_index
    r[COL_KIND] = kind
    return r


@dataclass
class PlaneWall:
    """Plane through ``point`` [m] with ``normal`` pointing into the domain (normalised here).
    ``velocity`` [m/s] moves the wall rigidly from ``motion_start`` [s] on (the point advances
    each step); ``material`` names a wall material of the contact model."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    material: str = "wall"
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = ""
    motion_start: float = 0.0
    """Time [s] from which the wall moves with ``velocity`` (before it, it is at rest)."""

    def __post_init__(self):
        self.normal = _unit(self.normal, "normal")
        self.point = tuple(float(p) for p in self.point)
        self.velocity = tuple(float(u) for u in self.velocity)

    def row(self, material_index: int) -> np.ndarray:
        return _row(self.point, self.normal, self.velocity, material_index, KIND_PLANE)

    def overlap(self, x: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """Overlap [m] of spheres at ``x`` (n, 3) with the wall (<= 0: not touching)."""
        return radius - (np.asarray(x) - np.asarray(self.point)) @ np.asarray(self.normal)

    def surface(self, lo, hi) -> tuple[np.ndarray, np.ndarray]:
        """Triangles (points (k, 3) [m], triangles (m, 3)) of the plane clipped to [lo, hi]."""
        poly = plane_box_polygon(self.point, self.normal, lo, hi)
        tris = [[0, j, j + 1] for j in range(1, poly.shape[0] - 1)]
        return poly, np.array(tris, dtype=np.int64).reshape(-1, 3)


@dataclass
class RevolvedWall:
    """A straight segment (t0, r0) -> (t1, r1) [m] of the meridional plane swept round the axis
    through ``point`` [m] along ``axis`` (normalised here); see the module docstring for the
    geometry and the inner side. Build it with :meth:`cylinder`, :meth:`cone` or :meth:`disk`.
    ``shape`` is the label used in messages and output."""

    point: tuple[float, float, float]
    axis: tuple[float, float, float]
    t0: float
    r0: float
    t1: float
    r1: float
    material: str = "wall"
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = ""
    shape: str = "revolved"
    rim_edges: tuple[bool, bool] = (True, True)
    motion_start: float = 0.0
    """Time [s] from which the wall moves with ``velocity`` (before it, it is at rest)."""

    def __post_init__(self):
        self.axis = _unit(self.axis, "axis")
        self.point = tuple(float(p) for p in self.point)
        self.velocity = tuple(float(u) for u in self.velocity)
        for key in ("t0", "r0", "t1", "r1"):
            val = float(getattr(self, key))
            if not math.isfinite(val):
                raise ValueError(f"{self.shape} wall: {key} must be finite, got {val}")
            setattr(self, key, val)
        if self.r0 < 0 or self.r1 < 0:
            raise ValueError(f"{self.shape} wall: radii must be >= 0 m, got {self.r0}, {self.r1}")
        if math.hypot(self.t1 - self.t0, self.r1 - self.r0) <= 0:
            raise ValueError(f"{self.shape} wall: zero-size surface")

    @property
    def normal(self) -> tuple[float, float, float]:
        """The axis (kept under the plane walls' name for checkpoints and output)."""
        return self.axis

    # -- constructors ---------------------------------------------------------------------
    @classmethod
    def cylinder(cls, base, axis, radius: float, length: float, **kw) -> "RevolvedWall":
        """Inner surface of a finite cylinder of ``radius`` [m] from ``base`` [m] to
        base + length * axis."""
        if not (radius > 0 and length > 0):
            raise ValueError(f"cylinder wall: radius and length must be > 0 m, got {radius}, "
                             f"{length}")
        return cls(base, axis, 0.0, radius, length, radius, shape="cylinder", **kw)

    @classmethod
    def cone(cls, base, axis, radius_base: float, radius_top: float, length: float,
             **kw) -> "RevolvedWall":
        """Inner surface of a cone or frustum: radius ``radius_base`` [m] at ``base``,
        ``radius_top`` at base + length * axis (either may be 0: a full cone; any apex angle)."""
        if not length > 0:
            raise ValueError(f"cone wall: length must be > 0 m, got {length}")
        if radius_base == radius_top:
            raise ValueError("cone wall: radius_base == radius_top is a cylinder; use one")
        return cls(base, axis, 0.0, radius_base, length, radius_top, shape="cone", **kw)

    @classmethod
    def disk(cls, center, normal, outer_radius: float, inner_radius: float = 0.0,
             **kw) -> "RevolvedWall":
        """Flat disk of ``outer_radius`` [m] at ``center`` facing ``normal`` (the particles'
        side), with a central hole of ``inner_radius`` (an annulus: a silo bottom with an
        orifice whose rim is an edge contact)."""
        if not 0 <= inner_radius < outer_radius:
            raise ValueError(f"disk wall: need 0 <= inner_radius < outer_radius, got "
                             f"{inner_radius}, {outer_radius}")
        return cls(center, normal, 0.0, inner_radius, 0.0, outer_radius, shape="disk", **kw)

    # -- kernel row and geometry -------------------------------------------------------------
    def row(self, material_index: int) -> np.ndarray:
        r = _row(self.point, self.axis, self.velocity, material_index, KIND_REVOLVED)
        r[COL_T0:COL_R1 + 1] = (self.t0, self.r0, self.t1, self.r1)
        r[COL_RIM_FLAGS] = (1 if self.rim_edges[0] else 0) + (2 if self.rim_edges[1] else 0)
        return r

    def overlap(self, x: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """Overlap [m] of spheres at ``x`` (n, 3) with the surface (<= 0: not touching);
        the numpy twin of the kernel body ``revolved_wall_contact``."""
        d = np.asarray(x, float) - np.asarray(self.point)
        u = np.asarray(self.axis)
        t = d @ u
        rho = np.sqrt(np.maximum((d * d).sum(1) - t * t, 0.0))
        st, sr = self.t1 - self.t0, self.r1 - self.r0
        length2 = st * st + sr * sr
        s = ((t - self.t0) * st + (rho - self.r0) * sr) / length2
        sc = np.clip(s, 0.0, 1.0)
        gt = t - (self.t0 + sc * st)
        gr = rho - (self.r0 + sc * sr)
        length = math.sqrt(length2)
        face = np.abs(sr * gt - st * gr) / length
        rim = np.sqrt(gt * gt + gr * gr)
        out = np.where((s >= 0) & (s <= 1), radius - face, radius - rim)
        out = np.where((s < 0) & (not self.rim_edges[0]), -np.inf, out)
        return np.where((s > 1) & (not self.rim_edges[1]), -np.inf, out)

    def rims(self):
        """The two rim circles as (centre [m], radius [m]) at (t0, r0) and (t1, r1)."""
        p, u = np.asarray(self.point), np.asarray(self.axis)
        return [(p + self.t0 * u, self.r0), (p + self.t1 * u, self.r1)]

    def surface(self, lo=None, hi=None, segments: int = 48) -> tuple[np.ndarray, np.ndarray]:
        """Triangles (points (k, 3) [m], triangles (m, 3)) approximating the surface."""
        p, u = np.asarray(self.point), np.asarray(self.axis)
        e1 = np.cross(u, [1.0, 0.0, 0.0])
        if np.linalg.norm(e1) < 0.5:
            e1 = np.cross(u, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        ang = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
        ring = np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2
        pts = np.concatenate([p + self.t0 * u + self.r0 * ring, p + self.t1 * u + self.r1 * ring])
        tris = []
        for k in range(segments):
            a, b = k, (k + 1) % segments
            tris += [[a, b, segments + b], [a, segments + b, segments + a]]
        return pts, np.array(tris, dtype=np.int64)


def mark_joined_rims(walls, tol: float = 1e-9) -> None:
    """Set the rim flags of every revolved wall: a rim is an edge unless it coincides with a
    rim of another revolved wall on the same axis line where the two surfaces meet concavely
    or flat (seen from the particles' side), so that the neighbouring face covers it (a gate
    disk filling an orifice, a cone under a cylinder). ``tol`` is relative to the walls'
    size. Re-evaluated every step while a revolved wall moves."""
    rev = [w for w in walls if isinstance(w, RevolvedWall)]
    for w in rev:
        w.rim_edges = (True, True)
    scale = max([max(abs(w.t1 - w.t0), w.r0, w.r1) for w in rev] + [1e-300])
    for a in rev:
        flags = list(a.rim_edges)
        for end in (0, 1):
            ca, ra = a.rims()[end]
            for b in rev:
                if b is a or abs(abs(np.dot(a.axis, b.axis)) - 1.0) > 1e-9:
                    continue
                for bend in (0, 1):
                    cb, rb = b.rims()[bend]
                    if np.linalg.norm(ca - cb) > tol * scale or abs(ra - rb) > tol * scale:
                        continue
                    # b's far end, in a's meridional coordinates, on a's inner side: concave
                    far_c, far_r = b.rims()[1 - bend]
                    far_t = float(np.dot(far_c - np.asarray(a.point), a.axis))
                    joint_t = (a.t0, a.t1)[end]
                    joint_r = (a.r0, a.r1)[end]
                    inner = ((a.r1 - a.r0) * (far_t - joint_t)
                             - (a.t1 - a.t0) * (far_r - joint_r))
                    if inner > -tol * scale * scale:     # concave or flat: not an edge
                        flags[end] = False
        a.rim_edges = tuple(flags)


def box_walls(lo, hi, axes=(0, 1, 2), material: str = "wall") -> list[PlaneWall]:
    """The planes bounding the box [lo, hi] [m] on the given axes, normals pointing inwards."""
    walls = []
    for a in axes:
        n = [0.0, 0.0, 0.0]
        n[a] = 1.0
        walls.append(PlaneWall(tuple(lo), tuple(n), material, name=f"{'xyz'[a]}-lo"))
        n = [0.0, 0.0, 0.0]
        n[a] = -1.0
        walls.append(PlaneWall(tuple(hi), tuple(n), material, name=f"{'xyz'[a]}-hi"))
    return walls
