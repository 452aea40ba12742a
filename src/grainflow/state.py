"""Per-particle state: one declared field schema, and the structure-of-arrays built from it.

Every per-particle quantity is declared once as a :class:`FieldSpec` (name, dtype, per-particle
shape, default, and whether it is reordered, checkpointed and sent with MPI ghosts). Storage,
permutation (spatial reordering), checkpoints and, later, MPI packing are all derived from the
schema, so a module that needs a field registers it instead of editing this file.
(Pattern after waLBerla mesa_pd's generated particle storage.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class FieldSpec:
    """Declaration of one per-particle field.

    ``shape`` is the per-particle shape; an entry may be a string naming a dimension that is
    resolved when the storage is built (e.g. ``("n_walls", 3)`` for wall contact history).
    """

    name: str
    dtype: type
    shape: tuple = ()
    default: float = 0.0
    reordered: bool = True
    checkpointed: bool = True
    ghost: bool = False
    unit: str = ""
    doc: str = ""

    def resolved_shape(self, dims: dict[str, int]) -> tuple[int, ...]:
        out = []
        for s in self.shape:
            if isinstance(s, str):
                if s not in dims:
                    raise KeyError(f"field '{self.name}' needs dimension '{s}', not given")
                out.append(int(dims[s]))
            else:
                out.append(int(s))
        return tuple(out)


@dataclass
class FieldSchema:
    """An ordered set of field declarations."""

    fields: dict[str, FieldSpec] = field(default_factory=dict)

    def register(self, spec: FieldSpec) -> None:
        old = self.fields.get(spec.name)
        if old is not None and old != spec:
            raise ValueError(f"field '{spec.name}' registered twice with different declarations")
        self.fields[spec.name] = spec

    def __iter__(self):
        return iter(self.fields.values())

    def __contains__(self, name: str) -> bool:
        return name in self.fields


def core_schema() -> FieldSchema:
    """The fields every DEM particle has."""
    s = FieldSchema()
    for spec in (
        FieldSpec("id", np.int64, (), -1, ghost=True, doc="persistent particle id"),
        FieldSpec("type", np.int32, (), 0, ghost=True, doc="material index"),
        FieldSpec("x", np.float64, (3,), 0.0, ghost=True, unit="m", doc="centre position"),
        FieldSpec("v", np.float64, (3,), 0.0, ghost=True, unit="m/s", doc="velocity"),
        FieldSpec("omega", np.float64, (3,), 0.0, ghost=True, unit="rad/s", doc="angular velocity"),
        FieldSpec("radius", np.float64, (), 0.0, ghost=True, unit="m", doc="radius"),
        FieldSpec("mass", np.float64, (), 0.0, ghost=True, unit="kg", doc="mass"),
        FieldSpec("inertia", np.float64, (), 0.0, unit="kg m^2", doc="moment of inertia (solid sphere, 2/5 m R^2)"),
        FieldSpec("force", np.float64, (3,), 0.0, checkpointed=False, unit="N",
                  doc="total force of the last force evaluation (contacts + gravity)"),
        FieldSpec("torque", np.float64, (3,), 0.0, checkpointed=False, unit="N m",
                  doc="total torque of the last force evaluation"),
    ):
        s.register(spec)
    return s


class ParticleState:
    """Structure-of-arrays particle storage built from a :class:`FieldSchema`.

    Arrays are attributes named after their fields (``state.x``, ``state.v``...). Persistent ids
    never change; ``index_of_id`` maps an id to the current array index (-1 if absent).
    """

    def __init__(self, schema: FieldSchema, n: int, dims: dict[str, int] | None = None):
        self.schema = schema
        self.dims = dict(dims or {})
        self.n = int(n)
        self.arrays: dict[str, np.ndarray] = {}
        for spec in schema:
            shape = (self.n,) + spec.resolved_shape(self.dims)
            self.arrays[spec.name] = np.full(shape, spec.default, dtype=spec.dtype)
        self.arrays["id"][:] = np.arange(self.n, dtype=np.int64)
        self.next_id = self.n
        self._index_of_id: np.ndarray | None = None

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in arrays:
            return arrays[name]
        raise AttributeError(name)

    # -- ids ----------------------------------------------------------------------------------
    @property
    def index_of_id(self) -> np.ndarray:
        """Array ``a`` with ``a[pid] = index`` of the particle with persistent id ``pid`` (-1: absent)."""
        if self._index_of_id is None:
            ids = self.arrays["id"]
            size = int(ids.max()) + 1 if self.n else 0
            m = np.full(max(size, self.next_id), -1, dtype=np.int64)
            m[ids] = np.arange(self.n, dtype=np.int64)
            self._index_of_id = m
        return self._index_of_id

    # -- permutation ---------------------------------------------------------------------------
    def permute(self, perm: np.ndarray) -> None:
        """Reorder every field declared ``reordered``: new index k holds old particle ``perm[k]``."""
        perm = np.asarray(perm, dtype=np.int64)
        if perm.shape != (self.n,) or (self.n and (perm.min() < 0 or perm.max() >= self.n
                                                   or np.bincount(perm).max() != 1)):
            raise ValueError("permute: 'perm' must be a permutation of range(n)")
        for spec in self.schema:
            if spec.reordered:
                self.arrays[spec.name] = np.ascontiguousarray(self.arrays[spec.name][perm])
        self._index_of_id = None

    def keep(self, mask: np.ndarray) -> None:
        """Remove particles where ``mask`` is False (ids of the others are unchanged)."""
        mask = np.asarray(mask, dtype=bool)
        for spec in self.schema:
            self.arrays[spec.name] = np.ascontiguousarray(self.arrays[spec.name][mask])
        self.n = int(mask.sum())
        self._index_of_id = None

    def append(self, values: dict[str, np.ndarray], count: int) -> np.ndarray:
        """Add ``count`` particles; fields missing from ``values`` get their defaults. Returns new ids."""
        new_ids = np.arange(self.next_id, self.next_id + count, dtype=np.int64)
        for spec in self.schema:
            shape = (count,) + spec.resolved_shape(self.dims)
            block = np.full(shape, spec.default, dtype=spec.dtype)
            if spec.name == "id":
                block[:] = new_ids
            elif spec.name in values:
                block[...] = values[spec.name]
            self.arrays[spec.name] = np.ascontiguousarray(
                np.concatenate([self.arrays[spec.name], block]))
        unknown = set(values) - set(self.schema.fields)
        if unknown:
            raise KeyError(f"append: unknown fields {sorted(unknown)}")
        self.n += count
        self.next_id += count
        self._index_of_id = None
        return new_ids

    def checkpoint_fields(self) -> dict[str, np.ndarray]:
        return {s.name: self.arrays[s.name] for s in self.schema if s.checkpointed}

    # -- checkpoint ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """``n``, ``next_id`` and every ``checkpointed`` field (arrays of n rows)."""
        d = {"n": int(self.n), "next_id": int(self.next_id)}
        for name, arr in self.checkpoint_fields().items():
            d[name] = arr[: self.n]
        return d

    def check_state_dict(self, d: dict, where: str = "particles") -> str | None:
        """Why ``d`` cannot be loaded (a missing or misshapen field, a non-finite position,
        velocity, radius or mass, a non-positive radius or mass); None if it can."""
        for key in ("n", "next_id"):
            if key not in d:
                return f"missing '{where}/{key}'"
        n = int(d["n"])
        for spec in self.schema:
            if not spec.checkpointed:
                continue
            if spec.name not in d:
                return f"missing dataset '{where}/{spec.name}'"
            arr = np.asarray(d[spec.name])
            shape = (n,) + spec.resolved_shape(self.dims)
            if arr.shape != shape:
                return f"'{where}/{spec.name}' has shape {arr.shape}, expected {shape}"
            if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                k = int(np.argmax(~np.isfinite(arr).reshape(n, -1).all(axis=1)))
                return (f"'{where}/{spec.name}' holds a non-finite value (particle index {k}): "
                        f"the state it stores is not a valid one")
        for name in ("radius", "mass", "inertia"):
            if name in d and n and not np.all(np.asarray(d[name]) > 0):
                return f"'{where}/{name}' must be > 0 for every particle"
        if n and int(np.asarray(d["id"]).max()) >= int(d["next_id"]):
            return f"'{where}/id' holds ids at or above next_id = {int(d['next_id'])}"
        return None

    def load_state_dict(self, d: dict) -> None:
        """Replace the particles by those of ``d`` (checked by :meth:`check_state_dict`);
        fields that are not checkpointed get their defaults."""
        n = int(d["n"])
        for spec in self.schema:
            if spec.checkpointed:
                self.arrays[spec.name] = np.ascontiguousarray(d[spec.name], dtype=spec.dtype)
            else:
                shape = (n,) + spec.resolved_shape(self.dims)
                self.arrays[spec.name] = np.full(shape, spec.default, dtype=spec.dtype)
        self.n = n
        self.next_id = int(d["next_id"])
        self._index_of_id = None

    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays.values())

    def map_fields(self, fn: Callable[[np.ndarray], np.ndarray]) -> None:
        for k in list(self.arrays):
            self.arrays[k] = fn(self.arrays[k])
