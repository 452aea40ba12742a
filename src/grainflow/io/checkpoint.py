"""HDF5 checkpoints from which a run continues bitwise identically.

A checkpoint holds everything the next step reads: every particle field the schema declares
``checkpointed`` (in memory order), ``n`` and ``next_id``; the neighbour list *completely*
(partners, counts, springs, reference positions, ids at build, chunk bounds, capacity, skin,
counters, valid flag), because the order of the pairs in the list fixes the order in which
forces are summed; the plane-wall positions; time, step and force-evaluation counters, the last
dt [s], the cached default dt [s], the fixed dt [s]; the thread count; the state of
:attr:`Simulation.rng`; the last per-chunk statistics; and the text of the case file.

Bitwise identity holds when the restarted run uses the **same number of threads** (the list is
cut into one chunk per thread, and chunk sums are added in chunk order). With another thread
count :func:`restore_checkpoint` warns (:class:`CheckpointWarning`), re-cuts the chunks for the
new count and continues: the physics is the same, the last bits of the sums are not.

Writes are atomic: the file is written to ``path + ".tmp"``, fsynced, renamed over ``path`` and
the directory fsynced, so a run killed while writing leaves the previous checkpoint intact.
Reading validates the file and raises :class:`CheckpointError` with a message that names the
file and the problem (missing, not HDF5, truncated or corrupted, missing data, other format or
grainflow version, materials/walls/domain that do not match the simulation).

Layout (format version 1)::

    /                 attrs: format_version, grainflow_version, complete, scalars (below)
    /particles/<name> one dataset per checkpointed schema field, shape (n, ...)
    /neighbors/...    partners, images, count, history, x_ref, ids_at_build, chunk_bounds
                      (+ attrs)
    /walls/points     (n_walls, 3) current wall points [m]
    /walls/normals    (n_walls, 3) unit normals (checked on restore)
    /last_stats       (chunks, N_STATS) statistics of the last step (absent before any step)
    /integrator/...   only when ``sim.integrator`` (the adaptive scheme) is set: attr "state"
                      (JSON scalars: next trial dt, counters, velocity scale, flags) and the
                      arrays of :meth:`AdaptiveIntegrator.checkpoint_state` (the reused start
                      force, the previous input springs), so that it too continues bitwise
    /case_text        the case file text (variable-length UTF-8 string)

A checkpoint without ``/integrator`` restored into a simulation with an adaptive integrator
(e.g. one written by a fixed-step run) starts the integrator afresh (first trial step
``sim.dt``, start force recomputed); one with ``/integrator`` restored into a fixed-step
simulation ignores it.
"""

from __future__ import annotations

import json
import math
import os
import warnings

import h5py
import numpy as np

from ..geometry.walls import WALL_ROW
from ..neighbors.verlet import image_shifts

FORMAT_VERSION = 1

_NL_ARRAYS = ("partners", "images", "count", "history", "x_ref", "ids_at_build",
              "chunk_bounds")


class CheckpointError(Exception):
    """A checkpoint cannot be read or does not fit the simulation; the message says why."""


class CheckpointWarning(UserWarning):
    """A checkpoint was restored, but the continuation will not be bitwise identical."""


def _version() -> str:
    from .. import __version__
    return __version__


def _major_minor(v: str) -> tuple[str, str]:
    parts = str(v).split(".")
    return (parts[0], parts[1] if len(parts) > 1 else "0")


def _opt(value) -> float:
    return math.nan if value is None else float(value)


def _unopt(value) -> float | None:
    value = float(value)
    return None if math.isnan(value) else value


def _put(group, name: str, data) -> None:
    data = np.ascontiguousarray(data)
    if data.size:   # Fletcher-32 checksums (need chunked storage, so non-empty data) detect bit rot
        group.create_dataset(name, data=data, fletcher32=True)
    else:
        group.create_dataset(name, data=data)


def _fsync_dir(directory: str) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_contents(f: h5py.File, sim, case_text: str) -> None:
    st = sim.state
    nl = sim.neighbors
    f.attrs["format_version"] = FORMAT_VERSION
    f.attrs["grainflow_version"] = _version()
    f.attrs["complete"] = 0
    f.attrs["n"] = int(st.n)
    f.attrs["next_id"] = int(st.next_id)
    f.attrs["time"] = float(sim.time)
    f.attrs["step_count"] = int(sim.step_count)
    f.attrs["force_evaluations"] = int(sim.force_evaluations)
    f.attrs["last_dt"] = _opt(sim._last_dt)
    f.attrs["dt_cache"] = _opt(getattr(sim, "_dt_cache", None))
    f.attrs["fixed_dt"] = _opt(sim.fixed_dt)
    f.attrs["threads"] = int(sim.threads)
    f.attrs["rng_state"] = json.dumps(sim.rng.bit_generator.state)
    f.attrs["materials"] = json.dumps([m.name for m in sim.materials])
    f.attrs["n_walls"] = len(sim.walls)
    f.attrs["balance"] = json.dumps({"added_count": int(sim.added_count),
                                     "added_mass": float(sim.added_mass),
                                     "removed_count": int(sim.removed_count),
                                     "removed_mass": float(sim.removed_mass)})
    f.create_dataset("components", data=json.dumps({name: obj.state_dict() for name, obj
                                                    in sim.components.items()}),
                     dtype=h5py.string_dtype("utf-8"))
    f.attrs["domain"] = json.dumps({"lo": list(map(float, sim.domain.lo)),
                                    "hi": list(map(float, sim.domain.hi)),
                                    "periodic": list(map(bool, sim.domain.periodic))})

    g = f.create_group("particles")
    for name, arr in st.checkpoint_fields().items():
        _put(g, name, arr[: st.n])

    g = f.create_group("neighbors")
    used = nl.slots_in_use()          # slots beyond a row's count are undefined: written as 0
    for name in _NL_ARRAYS:
        arr = getattr(nl, name)
        if name in ("partners", "images", "history"):
            mask = used if arr.ndim == 2 else used[:, :, None]
            arr = np.where(mask, arr, 0).astype(arr.dtype)
        _put(g, name, arr)
    g.attrs["capacity"] = int(nl.capacity)
    g.attrs["skin"] = float(nl.skin)
    g.attrs["rebuilds"] = int(nl.rebuilds)
    g.attrs["overflows"] = int(nl.overflows)
    g.attrs["valid"] = bool(nl.valid)

    g = f.create_group("walls")
    _put(g, "points", np.array([w.point for w in sim.walls], dtype=np.float64).reshape(-1, 3))
    _put(g, "normals", np.array([w.normal for w in sim.walls], dtype=np.float64).reshape(-1, 3))
    _put(g, "rows", np.asarray(sim.wall_rows, dtype=np.float64).reshape(-1, WALL_ROW))

    last = sim._last_stats
    if last is not None:
        _put(f, "last_stats", np.asarray(last, dtype=np.float64))
    integ = getattr(sim, "integrator", None)
    if integ is not None and hasattr(integ, "checkpoint_state"):
        scalars, arrays = integ.checkpoint_state()
        g = f.create_group("integrator")
        g.attrs["state"] = json.dumps(scalars)
        for name, arr in arrays.items():
            _put(g, name, np.asarray(arr, dtype=np.float64))
    f.create_dataset("case_text", data=str(case_text), dtype=h5py.string_dtype("utf-8"))
    f.attrs["complete"] = 1


def write_checkpoint(path, sim, case_text: str = "") -> None:
    """Write the full run state of ``sim`` to the HDF5 file ``path`` (atomically: a partial
    file never replaces a complete one). ``case_text`` is stored verbatim for provenance."""
    path = os.fspath(path)
    tmp = path + ".tmp"
    try:
        with h5py.File(tmp, "w") as f:
            _write_contents(f, sim, case_text)
            f.flush()
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(os.path.dirname(os.path.abspath(path)))


# -- reading ---------------------------------------------------------------------------------
def _read(group, name: str, where: str, path: str) -> np.ndarray:
    if name not in group:
        raise CheckpointError(f"checkpoint '{path}': missing dataset '{where}{name}'; the file "
                              f"is incomplete or was not written by grainflow")
    obj = group[name]
    if not isinstance(obj, h5py.Dataset):
        raise CheckpointError(f"checkpoint '{path}': '{where}{name}' is not a dataset")
    return obj[()]


def _attr(obj, name: str, path: str, where: str = "/"):
    if name not in obj.attrs:
        raise CheckpointError(f"checkpoint '{path}': missing attribute '{name}' on '{where}'; "
                              f"the file is incomplete or was not written by grainflow")
    return obj.attrs[name]


def _load(path: str, sim) -> dict:
    """Read and validate everything; touch nothing in ``sim``."""
    out: dict = {}
    with h5py.File(path, "r") as f:
        fmt = _attr(f, "format_version", path)
        if int(fmt) != FORMAT_VERSION:
            raise CheckpointError(f"checkpoint '{path}' has format version {int(fmt)}; this "
                                  f"grainflow reads format version {FORMAT_VERSION}")
        gv = f.attrs.get("grainflow_version", None)
        gv = gv.decode() if isinstance(gv, bytes) else gv
        if gv is None or _major_minor(gv) != _major_minor(_version()):
            raise CheckpointError(f"checkpoint '{path}' was written by grainflow {gv}; this is "
                                  f"grainflow {_version()} (major.minor must match)")
        if int(_attr(f, "complete", path)) != 1:
            raise CheckpointError(f"checkpoint '{path}' is incomplete (its write did not finish)")

        names = json.loads(_attr(f, "materials", path))
        mine = [m.name for m in sim.materials]
        if names != mine:
            raise CheckpointError(f"checkpoint '{path}' has materials {names}, the simulation "
                                  f"has {mine}: restore into a simulation built from the same case")
        nw = int(_attr(f, "n_walls", path))
        if nw != len(sim.walls):
            raise CheckpointError(f"checkpoint '{path}' has {nw} plane walls, the simulation has "
                                  f"{len(sim.walls)}")
        dom = json.loads(_attr(f, "domain", path))
        d = sim.domain
        if (dom["lo"] != list(map(float, d.lo)) or dom["hi"] != list(map(float, d.hi))
                or dom["periodic"] != list(map(bool, d.periodic))):
            raise CheckpointError(f"checkpoint '{path}' has domain {dom}, the simulation has "
                                  f"lo={d.lo}, hi={d.hi}, periodic={d.periodic}")

        n = int(_attr(f, "n", path))
        out["n"] = n
        out["next_id"] = int(_attr(f, "next_id", path))
        for key in ("time", "last_dt", "dt_cache", "fixed_dt"):
            out[key] = float(_attr(f, key, path))
        for key in ("step_count", "force_evaluations", "threads"):
            out[key] = int(_attr(f, key, path))
        out["rng_state"] = json.loads(_attr(f, "rng_state", path))
        out["balance"] = json.loads(f.attrs["balance"]) if "balance" in f.attrs else None
        comp = f["components"][()] if "components" in f else b"{}"
        out["components"] = json.loads(comp.decode() if isinstance(comp, bytes) else comp)

        if "particles" not in f:
            raise CheckpointError(f"checkpoint '{path}': missing group '/particles'")
        gp = f["particles"]
        fields = {}
        st = sim.state
        for spec in st.schema:
            if not spec.checkpointed:
                continue
            arr = _read(gp, spec.name, "/particles/", path)
            shape = (n,) + spec.resolved_shape(st.dims)
            if arr.shape != shape:
                raise CheckpointError(f"checkpoint '{path}': '/particles/{spec.name}' has shape "
                                      f"{arr.shape}, expected {shape}")
            fields[spec.name] = np.ascontiguousarray(arr, dtype=spec.dtype)
        extra = sorted(set(gp.keys()) - {s.name for s in st.schema if s.checkpointed})
        if extra:
            warnings.warn(f"checkpoint '{path}': particle fields {extra} are not in this "
                          f"simulation's schema and are ignored", CheckpointWarning, stacklevel=3)
        out["fields"] = fields

        if "neighbors" not in f:
            raise CheckpointError(f"checkpoint '{path}': missing group '/neighbors'")
        gn = f["neighbors"]
        nl = {name: _read(gn, name, "/neighbors/", path) for name in _NL_ARRAYS}
        for key in ("capacity", "rebuilds", "overflows"):
            nl[key] = int(_attr(gn, key, path, "/neighbors"))
        nl["skin"] = float(_attr(gn, "skin", path, "/neighbors"))
        nl["valid"] = bool(_attr(gn, "valid", path, "/neighbors"))
        m = nl["partners"].shape[0]
        if (nl["partners"].ndim != 2 or nl["partners"].shape[1] != nl["capacity"]
                or nl["images"].shape != nl["partners"].shape
                or nl["history"].shape != (m, nl["capacity"], 3) or nl["count"].shape != (m,)
                or nl["x_ref"].shape != (m, 3) or nl["ids_at_build"].shape != (m,)):
            raise CheckpointError(f"checkpoint '{path}': the neighbour-list arrays have "
                                  f"inconsistent shapes")
        if nl["valid"] and (m != n or (n and int(nl["count"].max()) > nl["capacity"])):
            raise CheckpointError(f"checkpoint '{path}': the neighbour list does not match the "
                                  f"{n} particles")
        out["neighbors"] = nl

        if "walls" not in f:
            raise CheckpointError(f"checkpoint '{path}': missing group '/walls'")
        points = _read(f["walls"], "points", "/walls/", path).reshape(-1, 3)
        normals = _read(f["walls"], "normals", "/walls/", path).reshape(-1, 3)
        if points.shape[0] != nw or normals.shape[0] != nw:
            raise CheckpointError(f"checkpoint '{path}': '/walls' does not hold {nw} walls")
        for k, w in enumerate(sim.walls):
            if not np.allclose(normals[k], w.normal, rtol=0, atol=1e-12):
                raise CheckpointError(
                    f"checkpoint '{path}': wall {k} ({w.name or 'unnamed'}) has normal "
                    f"{tuple(normals[k])} in the checkpoint, {w.normal} in the simulation")
        out["wall_points"] = points
        out["last_stats"] = f["last_stats"][()] if "last_stats" in f else None
        out["integrator"] = None
        integ = getattr(sim, "integrator", None)
        if "integrator" in f and integ is not None and hasattr(integ, "checkpoint_state"):
            gi = f["integrator"]
            scalars = json.loads(_attr(gi, "state", path, "/integrator"))
            arrays = {name: np.ascontiguousarray(gi[name][()], dtype=np.float64)
                      for name in gi.keys()}
            why = integ.check_checkpoint_state(scalars, arrays, n, nl["history"].shape)
            if why is not None:
                raise CheckpointError(f"checkpoint '{path}': {why}")
            out["integrator"] = (scalars, arrays)
        ct = _read(f, "case_text", "/", path)
        out["case_text"] = ct.decode() if isinstance(ct, bytes) else str(ct)
    return out


def read_case_text(path) -> str:
    """The case file text stored in checkpoint ``path`` (raises :class:`CheckpointError`)."""
    path = os.fspath(path)
    _check_file(path)
    try:
        with h5py.File(path, "r") as f:
            ct = _read(f, "case_text", "/", path)
    except CheckpointError:
        raise
    except Exception as exc:  # noqa: BLE001 - h5py raises OSError, KeyError, ValueError...
        raise CheckpointError(f"checkpoint '{path}' is truncated or corrupted ({exc})") from None
    return ct.decode() if isinstance(ct, bytes) else str(ct)


def _check_file(path: str) -> None:
    if not os.path.exists(path):
        raise CheckpointError(f"checkpoint '{path}' does not exist")
    if not os.path.isfile(path):
        raise CheckpointError(f"checkpoint '{path}' is not a file")
    try:
        ok = h5py.is_hdf5(path)
    except Exception:  # noqa: BLE001
        ok = False
    if not ok:
        raise CheckpointError(f"checkpoint '{path}' is not an HDF5 file (or its header is "
                              f"corrupted)")


def restore_checkpoint(path, sim) -> None:
    """Replace the run state of ``sim`` by the one in checkpoint ``path``.

    ``sim`` must be built from the same case (same materials, walls, domain and contact model);
    its particles, if any, are replaced. Nothing in ``sim`` changes unless the whole file reads
    and validates. The neighbour list is restored as it was, so the next step rebuilds only if
    the uninterrupted run would have. The dt settings (fixed dt, cached default dt) of the
    checkpoint are restored too; a different fixed dt in ``sim`` is reported by a
    :class:`CheckpointWarning`, as is a different thread count (the continuation is then not
    bitwise identical). Add ``every_time`` hooks after restoring (they start at ``sim.time``).
    Raises :class:`CheckpointError` when the file cannot be used.
    """
    path = os.fspath(path)
    _check_file(path)
    try:
        data = _load(path, sim)
    except CheckpointError:
        raise
    except Exception as exc:  # noqa: BLE001 - h5py raises OSError, KeyError, ValueError...
        raise CheckpointError(f"checkpoint '{path}' is truncated or corrupted ({exc})") from None

    # rng first: the only step that can still fail (another bit generator type)
    try:
        sim.rng.bit_generator.state = data["rng_state"]
    except (TypeError, ValueError, KeyError) as exc:
        raise CheckpointError(f"checkpoint '{path}': its random generator state does not fit "
                              f"this simulation's generator ({exc})") from None

    st = sim.state
    n = data["n"]
    for spec in st.schema:
        if spec.checkpointed:
            st.arrays[spec.name] = data["fields"][spec.name]
        else:
            shape = (n,) + spec.resolved_shape(st.dims)
            st.arrays[spec.name] = np.full(shape, spec.default, dtype=spec.dtype)
    st.n = n
    st.next_id = data["next_id"]
    st._index_of_id = None
    sim._resize_scratch()

    nl = sim.neighbors
    d = data["neighbors"]
    nl.partners = np.ascontiguousarray(d["partners"], dtype=np.int32)
    nl.images = np.ascontiguousarray(d["images"], dtype=np.int8)
    nl.shifts = image_shifts(sim.domain.length)
    nl.count = np.ascontiguousarray(d["count"], dtype=np.int32)
    nl.history = np.ascontiguousarray(d["history"], dtype=np.float64)
    nl.history_next = np.zeros_like(nl.history)
    nl.x_ref = np.ascontiguousarray(d["x_ref"], dtype=np.float64)
    nl.ids_at_build = np.ascontiguousarray(d["ids_at_build"], dtype=np.int64)
    nl.chunk_bounds = np.ascontiguousarray(d["chunk_bounds"], dtype=np.int64)
    nl.capacity = d["capacity"]
    nl.skin = d["skin"]
    nl.rebuilds = d["rebuilds"]
    nl.overflows = d["overflows"]
    nl.valid = d["valid"]
    if data["threads"] != sim.threads:
        warnings.warn(
            f"checkpoint '{path}' was written with {data['threads']} threads, this run uses "
            f"{sim.threads}: the continuation is physically the same but not bitwise identical "
            f"to the uninterrupted run (set threads={data['threads']} for that)",
            CheckpointWarning, stacklevel=2)
        from ..neighbors.verlet import _balanced_bounds
        nl.chunk_bounds = _balanced_bounds(nl.count, sim.threads)
    elif nl.chunk_bounds.shape[0] != sim.threads + 1:
        from ..neighbors.verlet import _balanced_bounds
        nl.chunk_bounds = _balanced_bounds(nl.count, sim.threads)

    for k, w in enumerate(sim.walls):
        w.point = tuple(float(p) for p in data["wall_points"][k])
        sim.wall_rows[k, 0:3] = data["wall_points"][k]

    sim.time = data["time"]
    sim.step_count = data["step_count"]
    sim.sync_wall_velocities()       # moving walls' kernel velocities and rim flags at t
    if data["balance"] is not None:
        for key, value in data["balance"].items():
            setattr(sim, key, value)
    else:
        sim.added_count, sim.added_mass = sim.state.n, float(sim.state.mass.sum())
        sim.removed_count, sim.removed_mass = 0, 0.0
    for name, obj in sim.components.items():
        if name not in data["components"]:
            raise CheckpointError(f"checkpoint '{path}' has no state for '{name}' (it holds "
                                  f"{sorted(data['components']) or 'none'}): it was written by "
                                  f"a case without it")
        obj.load_state_dict(data["components"][name])
    sim.force_evaluations = data["force_evaluations"]
    sim._last_dt = _unopt(data["last_dt"])
    fixed = _unopt(data["fixed_dt"])
    if fixed != sim.fixed_dt:
        warnings.warn(f"checkpoint '{path}' has fixed dt {fixed} s, the simulation {sim.fixed_dt}"
                      f" s: the checkpoint's value is used", CheckpointWarning, stacklevel=2)
    sim.fixed_dt = fixed
    sim._dt_cache = _unopt(data["dt_cache"])
    sim._last_stats = (None if data["last_stats"] is None
                       else np.asarray(data["last_stats"], dtype=np.float64))
    integ = getattr(sim, "integrator", None)
    if integ is not None and hasattr(integ, "checkpoint_state"):
        if data["integrator"] is not None:       # last: it keys on the restored arrays
            integ.restore_checkpoint_state(*data["integrator"])
        else:
            integ.restore_checkpoint_state_fresh()
