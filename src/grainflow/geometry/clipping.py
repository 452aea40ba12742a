"""Plane sections of the domain box (geometry of the walls' drawn surfaces)."""

from __future__ import annotations

import numpy as np


def plane_box_polygon(point, normal, lo, hi, tol: float = 1e-12) -> np.ndarray:
    """Vertices [m] (k, 3), in order around the polygon, of the plane through ``point`` with
    ``normal`` cut by the box [lo, hi]; (0, 3) when the plane misses the box."""
    p0 = np.asarray(point, float)
    nrm = np.asarray(normal, float)
    nrm = nrm / np.linalg.norm(nrm)
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    scale = float(np.linalg.norm(hi - lo))
    corners = np.array([[(hi if (c >> a) & 1 else lo)[a] for a in range(3)] for c in range(8)])
    dist = (corners - p0) @ nrm
    eps = tol * scale
    pts = []
    for c in range(8):
        for a in range(3):
            d = c | (1 << a)
            if d == c:
                continue
            da, db = dist[c], dist[d]
            if abs(da) <= eps:
                pts.append(corners[c])
            if abs(db) <= eps:
                pts.append(corners[d])
            if (da < -eps and db > eps) or (da > eps and db < -eps):
                s = da / (da - db)
                pts.append(corners[c] + s * (corners[d] - corners[c]))
    if not pts:
        return np.zeros((0, 3))
    pts = np.array(pts)
    pts = pts - np.outer((pts - p0) @ nrm, nrm)     # exactly onto the plane
    uniq = []
    for p in pts:
        if not any(np.linalg.norm(p - q) <= 1e-9 * scale for q in uniq):
            uniq.append(p)
    pts = np.array(uniq)
    if pts.shape[0] < 3:
        return np.zeros((0, 3))
    centre = pts.mean(axis=0)
    e1 = np.cross(nrm, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.5:
        e1 = np.cross(nrm, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(nrm, e1)
    ang = np.arctan2((pts - centre) @ e2, (pts - centre) @ e1)
    return pts[np.argsort(ang)]
