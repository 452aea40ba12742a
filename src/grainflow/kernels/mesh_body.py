"""Per-particle contact with a triangle-mesh wall: closest features, the contact rule, history.

Closest point on a triangle: Ericson, *Real-Time Collision Detection* (2005), section 5.1.5,
returning also the feature (face interior, edge k, vertex k) the point lies on.

Contact rule (in the spirit of Hu et al. 2013 and Kremmer & Favier 2001: a contact on an
edge or a vertex is a contact only if it is not the boundary of a closer face). The
candidates are the triangles of the particle's grid cell whose closest point is nearer than
the radius:

- a face-interior contact is always accepted;
- an edge contact is accepted once per global edge, and only if no candidate triangle
  containing that edge gave a face contact, and none is nearer than this contact (by more
  than round-off); the nearer test makes the contact a local minimum of the distance on the
  surface, which rejects the spurious edge contacts a mesh finer than the contact patch
  would otherwise give;
- a vertex contact is accepted once per global vertex, and only if no candidate triangle
  containing the vertex gave a face contact, or an edge contact on an edge incident to the
  vertex, and none is nearer.

Closest points within 1e-12 (barycentric, relative) of an edge or a vertex are labelled with
that edge or vertex, so a sphere exactly over a shared edge sees one contact whatever the
rounding. Sliding on coplanar triangles therefore feels one continuous force, a convex edge or
vertex one contact, a concave crease one contact per face.

Tangential history: ``MESH_SLOTS`` slots per particle, each (key, hx, hy, hz) [-, m, m, m]
(key -1: empty); key = t for face t, nt + e for edge e, nt + ne + v for vertex v. An accepted
contact takes the spring of the slot with its key, else, if exactly one old slot has a
feature sharing a vertex with the contact's triangle and is no longer in contact, that slot's
spring (``wall_contact`` projects it onto the new tangent plane), else 0.
"""

import math

from ..jit import body
from .pair_body import wall_contact

MESH_SLOTS = 6
"""Tangential-history slots per particle and mesh [-]."""
FEATURE_FACE = 0
"""Feature codes: 0 face interior, 1 + k edge k (corner k to (k+1) % 3), 4 + k vertex k."""
FEATURE_EDGE = 1
FEATURE_VERTEX = 4
SNAP = 1e-12
"""Barycentric distance [-] below which a closest point is labelled with the edge/vertex."""
TIE = 1e-12
"""Relative distance difference [-] (of radius + |x|) treated as round-off in the rule."""

# columns of the integer scratch rows
C_TRI = 0
C_FEATURE = 1
C_KEY = 2
C_STATUS = 3      # 0 rejected, 1 accepted, 2 accepted and kept (one of the deepest slots)
C_SOURCE = 4      # input history slot whose spring is carried over (-1: none)
N_SCRATCH_INT = 5
N_SCRATCH_FLOAT = 4   # closest point x, y, z [m], distance [m]


@body
def closest_point_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point [m] of triangle (a, b, c) to p, and its feature code (Ericson 5.1.5).

    Returns (qx, qy, qz, feature): FEATURE_FACE, FEATURE_EDGE + k (k = 0: ab, 1: bc, 2: ca)
    or FEATURE_VERTEX + k (k = 0: a, 1: b, 2: c).
    """
    abx = bx - ax
    aby = by - ay
    abz = bz - az
    acx = cx - ax
    acy = cy - ay
    acz = cz - az
    apx = px - ax
    apy = py - ay
    apz = pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, FEATURE_VERTEX
    bpx = px - bx
    bpy = py - by
    bpz = pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, FEATURE_VERTEX + 1
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        s = d1 / (d1 - d3)
        return ax + s * abx, ay + s * aby, az + s * abz, _edge_or_end(s, 0)
    cpx = px - cx
    cpy = py - cy
    cpz = pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, FEATURE_VERTEX + 2
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        s = d2 / (d2 - d6)                       # from a towards c: edge 2 runs c -> a
        return ax + s * acx, ay + s * acy, az + s * acz, _edge_or_end(1.0 - s, 2)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        s = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return (bx + s * (cx - bx), by + s * (cy - by), bz + s * (cz - bz),
                _edge_or_end(s, 1))
    inv = 1.0 / (va + vb + vc)
    v = vb * inv
    w = vc * inv
    u = 1.0 - v - w
    qx = ax + abx * v + acx * w
    qy = ay + aby * v + acy * w
    qz = az + abz * v + acz * w
    # snap the label (not the point) to an edge or vertex within round-off of it
    small_u = u <= SNAP
    small_v = v <= SNAP
    small_w = w <= SNAP
    if small_u and small_v:
        return qx, qy, qz, FEATURE_VERTEX + 2
    if small_u and small_w:
        return qx, qy, qz, FEATURE_VERTEX + 1
    if small_v and small_w:
        return qx, qy, qz, FEATURE_VERTEX
    if small_w:
        return qx, qy, qz, FEATURE_EDGE
    if small_u:
        return qx, qy, qz, FEATURE_EDGE + 1
    if small_v:
        return qx, qy, qz, FEATURE_EDGE + 2
    return qx, qy, qz, FEATURE_FACE


@body
def _edge_or_end(s, k):
    """Feature code of a point at parameter s in [0, 1] along edge k (corner k -> k+1)."""
    if s <= SNAP:
        return FEATURE_VERTEX + k
    if s >= 1.0 - SNAP:
        return FEATURE_VERTEX + (k + 1) % 3
    return FEATURE_EDGE + k


@body
def mesh_cell(px, py, pz, grid_origin, grid_cell, grid_shape):
    """Flat index of the grid cell holding point p [m], or -1 outside the grid."""
    f0 = (px - grid_origin[0]) / grid_cell
    f1 = (py - grid_origin[1]) / grid_cell
    f2 = (pz - grid_origin[2]) / grid_cell
    # floor(f) in [0, shape) iff 0 <= f < shape; NaN fails the test; int() floors f >= 0
    if not (0.0 <= f0 < grid_shape[0] and 0.0 <= f1 < grid_shape[1]
            and 0.0 <= f2 < grid_shape[2]):
        return -1
    return (int(f2) * grid_shape[1] + int(f1)) * grid_shape[0] + int(f0)


@body
def _has(t, col0, gid, tri_features):
    """Whether triangle t lists global id gid among tri_features[t, col0:col0 + 3]."""
    return (tri_features[t, col0] == gid or tri_features[t, col0 + 1] == gid
            or tri_features[t, col0 + 2] == gid)


@body
def _feature_touches(key, t, nt, ne, tri_features, edge_vertices):
    """Whether the feature with history key ``key`` shares a vertex with triangle t."""
    if key < nt:
        return (_has(t, 3, tri_features[key, 3], tri_features)
                or _has(t, 3, tri_features[key, 4], tri_features)
                or _has(t, 3, tri_features[key, 5], tri_features))
    if key < nt + ne:
        e = key - nt
        return (_has(t, 3, edge_vertices[e, 0], tri_features)
                or _has(t, 3, edge_vertices[e, 1], tri_features))
    return _has(t, 3, key - nt - ne, tri_features)


@body
def _accept(a, m, cand_i, cand_f, tri_features, edge_vertices, tie):
    """The contact rule for candidate a among the m candidates in contact (module doc)."""
    code = cand_i[a, C_FEATURE]
    if code == FEATURE_FACE:
        return True
    key = cand_i[a, C_KEY]
    gid = tri_features[cand_i[a, C_TRI], code - 1]
    d = cand_f[a, 3]
    is_edge = code < FEATURE_VERTEX
    for b in range(m):
        if b < a and cand_i[b, C_KEY] == key:
            return False                          # once per global feature
        tb = cand_i[b, C_TRI]
        if not _has(tb, 0 if is_edge else 3, gid, tri_features):
            continue
        cb = cand_i[b, C_FEATURE]
        if cb == FEATURE_FACE or cand_f[b, 3] < d - tie:
            return False
        if not is_edge and FEATURE_EDGE <= cb < FEATURE_VERTEX:
            e = tri_features[tb, cb - 1]
            if edge_vertices[e, 0] == gid or edge_vertices[e, 1] == gid:
                return False
    return True


@body
def mesh_particle(i, x, v, omega, radius, mass, params, model, ux, uy, uz, tri_xyz,
                  tri_features, edge_vertices, grid_origin, grid_cell, grid_shape,
                  cell_start, cell_triangles, hist_in, hist_out, dt, cand_i, cand_f):
    """Contact of particle i with one mesh wall moving at (ux, uy, uz) [m/s].

    ``params`` is the wall-table row; ``cand_i`` (>= max_per_cell, N_SCRATCH_INT) int64 and
    ``cand_f`` (>= max_per_cell, N_SCRATCH_FLOAT) float64 are scratch rows. Writes
    ``hist_out[i]`` (all MESH_SLOTS slots) from ``hist_in[i]``. Returns (fx, fy, fz, tx, ty,
    tz, contacts, max overlap / diameter, elastic energy [J], slot overflow) for i.
    """
    for s in range(MESH_SLOTS):
        hist_out[i, s, 0] = -1.0
        hist_out[i, s, 1] = 0.0
        hist_out[i, s, 2] = 0.0
        hist_out[i, s, 3] = 0.0
    px = x[i, 0]
    py = x[i, 1]
    pz = x[i, 2]
    r = radius[i]
    c = mesh_cell(px, py, pz, grid_origin, grid_cell, grid_shape)
    if c < 0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, 0.0, 0
    nt = tri_xyz.shape[0]
    ne = edge_vertices.shape[0]
    # 1. candidates in contact
    m = 0
    for k in range(cell_start[c], cell_start[c + 1]):
        t = cell_triangles[k]
        qx, qy, qz, code = closest_point_triangle(
            px, py, pz, tri_xyz[t, 0, 0], tri_xyz[t, 0, 1], tri_xyz[t, 0, 2],
            tri_xyz[t, 1, 0], tri_xyz[t, 1, 1], tri_xyz[t, 1, 2],
            tri_xyz[t, 2, 0], tri_xyz[t, 2, 1], tri_xyz[t, 2, 2])
        dx = qx - px
        dy = qy - py
        dz = qz - pz
        d2 = dx * dx + dy * dy + dz * dz
        if d2 >= r * r:
            continue
        cand_i[m, C_TRI] = t
        cand_i[m, C_FEATURE] = code
        if code == FEATURE_FACE:
            cand_i[m, C_KEY] = t
        elif code < FEATURE_VERTEX:
            cand_i[m, C_KEY] = nt + tri_features[t, code - 1]
        else:
            cand_i[m, C_KEY] = nt + ne + tri_features[t, code - 1]
        cand_i[m, C_STATUS] = 0
        cand_i[m, C_SOURCE] = -1
        cand_f[m, 0] = qx
        cand_f[m, 1] = qy
        cand_f[m, 2] = qz
        cand_f[m, 3] = math.sqrt(d2)
        m += 1
    if m == 0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, 0.0, 0
    # 2. the contact rule
    tie = TIE * (r + max(abs(px), abs(py), abs(pz)))
    accepted = 0
    for a in range(m):
        if _accept(a, m, cand_i, cand_f, tri_features, edge_vertices, tie):
            cand_i[a, C_STATUS] = 1
            accepted += 1
    # 3. keep the deepest MESH_SLOTS (ties: lower candidate index)
    kept = 0
    while kept < MESH_SLOTS and kept < accepted:
        best = -1
        for a in range(m):
            if cand_i[a, C_STATUS] == 1 and (best < 0 or cand_f[a, 3] < cand_f[best, 3]):
                best = a
        cand_i[best, C_STATUS] = 2
        kept += 1
    # 4. history: same key, else the one adjacent old feature no longer in contact
    claimed = 0
    for a in range(m):
        if cand_i[a, C_STATUS] == 2:
            for s in range(MESH_SLOTS):
                if hist_in[i, s, 0] >= 0.0 and int(hist_in[i, s, 0]) == cand_i[a, C_KEY]:
                    cand_i[a, C_SOURCE] = s
                    claimed |= 1 << s
                    break
    for a in range(m):
        if cand_i[a, C_STATUS] != 2 or cand_i[a, C_SOURCE] >= 0:
            continue
        found = -1
        count = 0
        for s in range(MESH_SLOTS):
            if hist_in[i, s, 0] < 0.0 or (claimed >> s) & 1:
                continue
            old = int(hist_in[i, s, 0])
            in_contact = False
            for b in range(m):
                if cand_i[b, C_STATUS] > 0 and cand_i[b, C_KEY] == old:
                    in_contact = True
            if not in_contact and _feature_touches(old, cand_i[a, C_TRI], nt, ne,
                                                   tri_features, edge_vertices):
                found = s
                count += 1
        if count == 1:
            cand_i[a, C_SOURCE] = found
            claimed |= 1 << found
    # 5. forces
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    energy = 0.0
    max_ratio = 0.0
    slot = 0
    for a in range(m):
        if cand_i[a, C_STATUS] != 2:
            continue
        d = cand_f[a, 3]
        if d > 0.0:
            nx = (cand_f[a, 0] - px) / d
            ny = (cand_f[a, 1] - py) / d
            nz = (cand_f[a, 2] - pz) / d
        else:                                   # centre on the surface: use the face normal
            nx, ny, nz = _face_normal(tri_xyz, cand_i[a, C_TRI])
        src = cand_i[a, C_SOURCE]
        hx = 0.0
        hy = 0.0
        hz = 0.0
        if src >= 0:
            hx = hist_in[i, src, 1]
            hy = hist_in[i, src, 2]
            hz = hist_in[i, src, 3]
        delta = r - d
        (cfx, cfy, cfz, ctx, cty, ctz, hx, hy, hz,
         e) = wall_contact(i, nx, ny, nz, delta, ux, uy, uz, v, omega, radius, mass, params,
                           model, hx, hy, hz, dt)
        fx += cfx
        fy += cfy
        fz += cfz
        tx += ctx
        ty += cty
        tz += ctz
        energy += e
        ratio = delta / (2.0 * r)
        if ratio > max_ratio:
            max_ratio = ratio
        hist_out[i, slot, 0] = float(cand_i[a, C_KEY])
        hist_out[i, slot, 1] = hx
        hist_out[i, slot, 2] = hy
        hist_out[i, slot, 3] = hz
        slot += 1
    return fx, fy, fz, tx, ty, tz, kept, max_ratio, energy, accepted - kept


@body
def _face_normal(tri_xyz, t):
    """Unit normal (b - a) x (c - a) / |.| of triangle t, negated (the right-hand-rule side is
    taken as the particle's side)."""
    abx = tri_xyz[t, 1, 0] - tri_xyz[t, 0, 0]
    aby = tri_xyz[t, 1, 1] - tri_xyz[t, 0, 1]
    abz = tri_xyz[t, 1, 2] - tri_xyz[t, 0, 2]
    acx = tri_xyz[t, 2, 0] - tri_xyz[t, 0, 0]
    acy = tri_xyz[t, 2, 1] - tri_xyz[t, 0, 1]
    acz = tri_xyz[t, 2, 2] - tri_xyz[t, 0, 2]
    nx = aby * acz - abz * acy
    ny = abz * acx - abx * acz
    nz = abx * acy - aby * acx
    inv = -1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    return nx * inv, ny * inv, nz * inv
