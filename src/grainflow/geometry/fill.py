"""Particle sources: lattices and random non-overlapping fills of a box region."""

from __future__ import annotations

import math

import numpy as np

from ..jit import cpu_serial


def cubic_lattice(lo, hi, spacing: float, radius: float) -> np.ndarray:
    """Centres [m] of a simple cubic lattice of pitch ``spacing`` [m] whose spheres of
    ``radius`` [m] fit inside the box [lo, hi]."""
    lo = np.asarray(lo, float) + radius
    hi = np.asarray(hi, float) - radius
    if spacing < 2 * radius:
        raise ValueError(f"lattice spacing {spacing} m is below the diameter {2 * radius} m")
    axes = [np.arange(lo[a], hi[a] + 1e-12 * spacing, spacing) for a in range(3)]
    if any(len(ax) == 0 for ax in axes):
        return np.zeros((0, 3))
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([c.ravel() for c in g], axis=1)


@cpu_serial
def _rsa(lo, hi, radii, periodic, seed, max_attempts, gap):
    n = radii.shape[0]
    rmax = radii.max()
    cell = 2.0 * rmax + gap
    length = hi - lo
    nc = np.maximum(1, np.floor(length / cell)).astype(np.int64)
    size = length / nc
    head = np.full(nc[0] * nc[1] * nc[2], -1, dtype=np.int64)
    nxt = np.full(n, -1, dtype=np.int64)
    pos = np.zeros((n, 3))
    np.random.seed(seed)
    placed = 0
    for i in range(n):
        r = radii[i]
        ok = False
        for _ in range(max_attempts):
            p = np.empty(3)
            for a in range(3):
                margin = 0.0 if periodic[a] else r
                p[a] = lo[a] + margin + np.random.random() * (length[a] - 2.0 * margin)
            c = np.empty(3, dtype=np.int64)
            for a in range(3):
                c[a] = min(int((p[a] - lo[a]) / size[a]), nc[a] - 1)
            clash = False
            for s2 in range(-1, 2):
                for s1 in range(-1, 2):
                    for s0 in range(-1, 2):
                        q = np.array([c[0] + s0, c[1] + s1, c[2] + s2])
                        skip = False
                        for a in range(3):
                            if q[a] < 0 or q[a] >= nc[a]:
                                if periodic[a]:
                                    q[a] = q[a] % nc[a]
                                else:
                                    skip = True
                        if skip:
                            continue
                        j = head[(q[2] * nc[1] + q[1]) * nc[0] + q[0]]
                        while j >= 0:
                            d2 = 0.0
                            for a in range(3):
                                d = pos[j, a] - p[a]
                                if periodic[a]:
                                    d -= length[a] * math.floor(d / length[a] + 0.5)
                                d2 += d * d
                            reach = r + radii[j] + gap
                            if d2 < reach * reach:
                                clash = True
                                break
                            j = nxt[j]
                        if clash:
                            break
                    if clash:
                        break
                if clash:
                    break
            if not clash:
                ok = True
                break
        if not ok:
            return pos, placed
        pos[i] = p
        k = (c[2] * nc[1] + c[1]) * nc[0] + c[0]
        nxt[i] = head[k]
        head[k] = i
        placed += 1
    return pos, placed


def random_fill(lo, hi, radii: np.ndarray, periodic=(False, False, False), seed: int = 0,
                max_attempts: int = 10000, gap: float = 0.0) -> np.ndarray:
    """Random sequential addition of spheres with the given radii [m] into the box [lo, hi]
    without overlaps (minimum surface gap ``gap`` [m]); on non-periodic axes spheres stay
    inside the box. Practical up to a solid fraction of about 0.35 (RSA jams near 0.38).
    Largest spheres are placed first. Raises if a sphere cannot be placed."""
    radii = np.asarray(radii, dtype=np.float64)
    order = np.argsort(-radii, kind="stable")
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    pos, placed = _rsa(lo, hi, radii[order], np.asarray(periodic, dtype=np.bool_), int(seed),
                       int(max_attempts), float(gap))
    if placed < radii.shape[0]:
        phi = float(np.sum(4.0 / 3.0 * np.pi * radii ** 3) / np.prod(hi - lo))
        raise ValueError(
            f"random fill: placed only {placed} of {radii.shape[0]} particles after "
            f"{max_attempts} attempts each (target solid fraction {phi:.3f}); lower the "
            f"number of particles or use a lattice")
    out = np.empty_like(pos)
    out[order] = pos
    return out


def gaussian_velocities(n: int, rms_speed: float, seed: int = 0,
                        masses: np.ndarray | None = None) -> np.ndarray:
    """Random velocities [m/s] with zero total momentum, rescaled to an rms speed [m/s]
    (so the per-component rms is rms_speed / sqrt(3))."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    m = np.ones(n) if masses is None else np.asarray(masses, float)
    v -= (m[:, None] * v).sum(0) / m.sum()
    scale = rms_speed / math.sqrt(float(np.mean(np.sum(v * v, axis=1)))) if n > 1 else 0.0
    return v * scale
