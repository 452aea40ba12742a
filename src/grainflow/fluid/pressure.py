"""The pressure Poisson solve of the MAC projection (issue 13): div(sigma grad phi) = b on the
cell-centred fluid grid, with face coefficients sigma (eps^2 dt / (eps rho + dt S_p) in the
projection) and, per box face, zero flux (walls, inflow), a fixed value (an outlet's pressure)
or wrap-around (periodic axes).

The 7-point operator L is assembled once per solve as a scipy.sparse matrix: a face between
cells p and q of spacing h couples them with sigma_f / h^2; a fixed-value face at distance h/2
from its cell adds 2 sigma_f / h^2 to that cell's diagonal and moves the value to the right-
hand side (ghost value 2 phi_b - phi_c). The solvers work on -L, symmetric positive
semi-definite; with no fixed-value face it is singular (phi is fixed up to a constant), and the
first cell is pinned to 0 (b must then sum to zero; the mean is removed from it).

Solvers, behind one class (:class:`PressureSolver`, ``fluid.pressure_solver``):
- ``"amg"`` (default): conjugate gradients preconditioned by a Ruge-Stuben algebraic multigrid
  hierarchy (pyamg), rebuilt every ``rebuild_every`` solves or when the iterations have doubled
  since it was built (measured in issue 13: 5 ms reused against 14.5 ms rebuilt on the Muller
  grid, 0.5-0.9 s against 1.0-1.5 s at 1e5 cells);
- ``"direct"`` (SuperLU; small grids, tests);
- ``"cg"`` (Jacobi-preconditioned conjugate gradients).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

SOLVERS = ("amg", "direct", "cg")
WALL, VALUE = "wall", "value"


def assemble(sigma, h, periodic, faces):
    """(M, boundary, pinned): M = -L, the operator of the module docstring, as a CSR matrix of
    n = nx ny nz rows (cell (i, j, k) is row i + nx (j + ny k)); ``boundary`` (n,), per cell
    the sum over its fixed-value faces of c_b phi_b (so M phi = -b + boundary); ``pinned``:
    True when no face has a fixed value (M is then singular).

    ``sigma``: three face arrays, (nx+1, ny, nz), (nx, ny+1, nz), (nx, ny, nz+1) [any units];
    ``h`` (3,) [m]; ``periodic`` (3,); ``faces``: dict of (axis, side) -> (kind, value) with
    side 0 (lo) or 1 (hi), kind WALL or VALUE (unlisted non-periodic faces are walls)."""
    shape = tuple(int(s) for s in np.asarray(sigma[0]).shape)
    shape = (shape[0] - 1, shape[1], shape[2])
    n = shape[0] * shape[1] * shape[2]
    index = np.arange(n).reshape(shape, order="F")
    rows, cols, vals = [], [], []
    diag = np.zeros(n)
    boundary = np.zeros(n)        # sum over fixed-value faces of c_b phi_b
    for axis in range(3):
        s = np.asarray(sigma[axis], dtype=np.float64)
        m = shape[axis]
        inv_h2 = 1.0 / float(h[axis]) ** 2
        take = lambda a, lo, hi: np.take(a, np.arange(lo, hi), axis=axis)
        # interior faces 1 .. m-1 couple cells f-1 and f
        c = take(s, 1, m).ravel(order="F") * inv_h2
        p = take(index, 0, m - 1).ravel(order="F")
        q = take(index, 1, m).ravel(order="F")
        if periodic[axis]:
            c = np.concatenate([c, take(s, 0, 1).ravel(order="F") * inv_h2])
            p = np.concatenate([p, take(index, m - 1, m).ravel(order="F")])
            q = np.concatenate([q, take(index, 0, 1).ravel(order="F")])
        rows += [p, q]
        cols += [q, p]
        vals += [-c, -c]
        np.add.at(diag, p, c)
        np.add.at(diag, q, c)
        if periodic[axis]:
            continue
        for side, (face, cell) in enumerate(((0, 0), (m, m - 1))):
            kind, value = faces.get((axis, side), (WALL, 0.0))
            if kind == WALL:
                continue
            if kind != VALUE:
                raise ValueError(f"pressure face {(axis, side)}: kind {kind!r}, expected "
                                 f"{WALL!r} or {VALUE!r}")
            cb = 2.0 * take(s, face, face + 1).ravel(order="F") * inv_h2
            cells = take(index, cell, cell + 1).ravel(order="F")
            np.add.at(diag, cells, cb)
            np.add.at(boundary, cells, cb * float(value))
    rows.append(np.arange(n))
    cols.append(np.arange(n))
    vals.append(diag)
    matrix = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                   np.concatenate(cols))), shape=(n, n))
    pinned = not any(kind == VALUE for kind, _ in faces.values())
    return matrix, boundary, pinned


def _pin_first(matrix):
    """``matrix`` with the first unknown pinned (row and column 0 of the identity): the
    singular operator of a box without a fixed-value face made definite."""
    matrix = matrix.tocsr(copy=True)
    keep = sp.diags(np.r_[0.0, np.ones(matrix.shape[0] - 1)])
    pin = sp.csr_matrix(([1.0], ([0], [0])), shape=matrix.shape)
    return (keep @ matrix @ keep + pin).tocsr()


class PressureSolver:
    """Solves div(sigma grad phi) = b (module docstring) with ``kind`` in :data:`SOLVERS`,
    relative tolerance ``rtol`` (iterative solvers), AMG hierarchy rebuilt every
    ``rebuild_every`` solves. ``iterations`` and ``rebuilds`` count the work done."""

    def __init__(self, kind: str = "amg", rtol: float = 1e-8, rebuild_every: int = 20):
        if kind not in SOLVERS:
            raise ValueError(f"fluid.pressure_solver: expected one of {', '.join(SOLVERS)}, "
                             f"got {kind!r}")
        if not (rtol > 0.0 and rtol < 1.0):
            raise ValueError(f"fluid.solver_rtol: expected 0 < rtol < 1, got {rtol!r}")
        self.kind, self.rtol, self.rebuild_every = kind, float(rtol), int(rebuild_every)
        self.iterations = 0
        self.rebuilds = 0
        self._hierarchy = None
        self._since_build = 0
        self._iterations_at_build = 0
        self.timings = dict.fromkeys(("setup", "hierarchy", "total"), 0.0)
        """Wall time [s]: assembly (setup), AMG hierarchy builds, and all of the solves."""
        self._current = None          # (sigma, shape) of the latest solve
        self._built_from = None       # the same, of the solve the hierarchy was built for

    def solve(self, sigma, b, h, periodic, faces, guess=None) -> np.ndarray:
        """phi (nx, ny, nz) for face coefficients ``sigma`` and right-hand side ``b``
        (nx, ny, nz); see :func:`assemble` for ``h``, ``periodic``, ``faces``. ``guess``
        (nx, ny, nz): the iterative solvers' start (the previous step's pressure: a few
        iterations instead of ten; the stopping test is relative to ``b`` either way)."""
        started = time.perf_counter()
        b = np.asarray(b, dtype=np.float64)
        matrix, boundary, pinned = assemble(sigma, h, periodic, faces)
        self._current = ([np.array(s, dtype=np.float64) for s in sigma], b.shape)
        rhs = -b.ravel(order="F") + boundary
        if pinned:
            rhs = rhs - rhs.mean()
            matrix = _pin_first(matrix)
            rhs[0] = 0.0
        x0 = None
        if guess is not None:
            x0 = np.asarray(guess, dtype=np.float64).ravel(order="F").copy()
            if pinned:
                x0 -= x0[0]
        self.timings["setup"] += time.perf_counter() - started
        phi = self._solve(matrix, rhs, x0)
        self.timings["total"] += time.perf_counter() - started
        return phi.reshape(b.shape, order="F")

    def _solve(self, matrix, rhs, x0=None):
        if self.kind == "direct":
            return spla.spsolve(matrix.tocsc(), rhs)
        count = [0]

        def counted(_):
            count[0] += 1
        if self.kind == "cg":
            jacobi = sp.diags(1.0 / matrix.diagonal())
            phi, info = spla.cg(matrix, rhs, x0=x0, rtol=self.rtol, M=jacobi,
                                callback=counted, maxiter=10 * matrix.shape[0])
        else:
            if (self._hierarchy is None or self._since_build >= self.rebuild_every
                    or self._hierarchy[1] != matrix.shape):
                self._build(matrix)
            phi, info = spla.cg(matrix, rhs, x0=x0, rtol=self.rtol, M=self._hierarchy[0],
                                callback=counted, maxiter=1000)
            self._since_build += 1
            if self._iterations_at_build and count[0] > 2 * self._iterations_at_build:
                self._hierarchy = None                  # iterations doubled: rebuild next
            elif self._since_build == 1:
                self._iterations_at_build = count[0]
        self.iterations += count[0]
        if info != 0:
            raise RuntimeError(f"pressure solve ({self.kind}) did not converge to rtol "
                               f"{self.rtol:g} (info {info})")
        return phi

    def _build(self, matrix) -> None:
        import pyamg
        started = time.perf_counter()
        ml = pyamg.ruge_stuben_solver(matrix.tocsr())
        self.timings["hierarchy"] += time.perf_counter() - started
        self._hierarchy = (ml.aspreconditioner(cycle="V"), matrix.shape)
        self._built_from = self._current
        self._since_build = 0
        self._iterations_at_build = 0
        self.rebuilds += 1

    def state_dict(self) -> dict:
        """What the next solves depend on: the counters and, for ``"amg"``, the operator's
        inputs the hierarchy in use was built from (so a restart rebuilds the same
        hierarchy and its solves are bitwise those of the uninterrupted run)."""
        d = {"counters": np.array([self.iterations, self.rebuilds, self._since_build,
                                   self._iterations_at_build,
                                   0 if self._hierarchy is None else 1], dtype=np.int64)}
        if self._hierarchy is not None:
            sigma = self._built_from[0]
            d.update({"sigma_x": sigma[0], "sigma_y": sigma[1], "sigma_z": sigma[2]})
        return d

    def load_state_dict(self, d: dict, h, periodic, faces) -> None:
        (self.iterations, self.rebuilds, since, at_build,
         has) = (int(v) for v in np.asarray(d["counters"]))
        self._hierarchy = None
        if has and self.kind == "amg":
            sigma = [np.asarray(d[k], dtype=np.float64) for k in ("sigma_x", "sigma_y",
                                                                   "sigma_z")]
            shape = (sigma[1].shape[0], sigma[0].shape[1], sigma[0].shape[2])
            self._current = (sigma, shape)
            matrix, _, pinned = assemble(sigma, h, periodic, faces)
            if pinned:
                matrix = _pin_first(matrix)
            rebuilds = self.rebuilds
            self._build(matrix)
            self.rebuilds = rebuilds
        self._since_build, self._iterations_at_build = since, at_build
