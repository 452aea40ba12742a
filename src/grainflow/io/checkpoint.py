"""HDF5 checkpoints from which a run continues bitwise identically.

A checkpoint serialises :meth:`Simulation.state_dict` and nothing else: every object that holds
state (particles, neighbour list, walls, run-time components, the integrator) gives its own
``state_dict()`` of JSON-able values and NumPy arrays, and this module writes the nested dict
as HDF5 groups (a dict that holds arrays), datasets (arrays, Fletcher-32 checksummed) and JSON
attributes (everything else), plus the format and grainflow versions and the case text.
Restoring reads the whole file, then :meth:`Simulation.load_state_dict` checks all of it
(materials, walls, domain, shapes, non-finite values) before it changes anything.

Bitwise identity holds when the restarted run uses the **same number of threads** (the list is
cut into one chunk per thread, and chunk sums are added in chunk order). With another thread
count :func:`restore_checkpoint` warns (:class:`CheckpointWarning`), re-cuts the chunks for the
new count and continues: the physics is the same, the last bits of the sums are not.

Writes are atomic: the file is written to ``path + ".tmp"``, fsynced, renamed over ``path`` and
the directory fsynced, so a run killed while writing leaves the previous checkpoint intact.
Reading raises :class:`CheckpointError` with a message that names the file and the problem
(missing, not HDF5, truncated or corrupted, missing data, other format or grainflow version,
materials/walls/domain that do not match the simulation, a state with non-finite values).

Layout (format version 2)::

    /                 attrs: format_version, grainflow_version, complete
    /run              attrs: time, step count, counters, dt settings, threads, rng state,
                      materials, walls, domain, mass balance (JSON)
    /particles/<name> one dataset per checkpointed schema field, shape (n, ...); attrs n, next_id
    /neighbors/...    partners, images, count, history, x_ref, ids_at_build, chunk_bounds
                      (+ attrs capacity, skin, counters, valid); packed by owner (pairs and
                      springs (m,) and (m, 3)); a file written with padded rows (n, capacity)
                      before the packed layout is packed on load
    /walls/           points, normals, rows of the analytic walls
    /components       attr: the run-time components' states (JSON)
    /last_stats       statistics of the last step (absent before any step)
    /integrator/...   attr scheme and scalars; the adaptive scheme's arrays (the reused start
                      force, the previous input springs)
    /case_text        the case file text (variable-length UTF-8 string)

A checkpoint of one scheme restored into a simulation with another starts that integrator
afresh.
"""

from __future__ import annotations

import json
import os
import warnings

import h5py
import numpy as np

FORMAT_VERSION = 2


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


def _holds_arrays(value) -> bool:
    if isinstance(value, np.ndarray):
        return True
    if isinstance(value, dict):
        return any(_holds_arrays(v) for v in value.values())
    return False


def _write_dict(group, d: dict) -> None:
    """Nested dict -> groups (dicts holding arrays), datasets (arrays), JSON attributes."""
    for key, value in d.items():
        if isinstance(value, np.ndarray):
            _put(group, key, value)
        elif isinstance(value, dict) and _holds_arrays(value):
            _write_dict(group.create_group(key), value)
        else:
            group.attrs[key] = json.dumps(value)


def _read_dict(group) -> dict:
    """Inverse of :func:`_write_dict`."""
    out = {}
    for key, value in group.attrs.items():
        out[key] = json.loads(value)
    for key, obj in group.items():
        out[key] = _read_dict(obj) if isinstance(obj, h5py.Group) else obj[()]
    return out


def _write_contents(f: h5py.File, sim, case_text: str) -> None:
    f.attrs["format_version"] = FORMAT_VERSION
    f.attrs["grainflow_version"] = _version()
    f.attrs["complete"] = 0
    d = sim.state_dict()
    for key, value in d.items():
        if isinstance(value, np.ndarray):
            _put(f, key, value)
        else:
            _write_dict(f.create_group(key), value)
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
def _load(path: str) -> dict:
    """Read and check the envelope; return the state dict (validated by the Simulation)."""
    with h5py.File(path, "r") as f:
        if "format_version" not in f.attrs:
            raise CheckpointError(f"checkpoint '{path}': missing attribute 'format_version'; "
                                  f"the file was not written by grainflow")
        fmt = int(f.attrs["format_version"])
        if fmt != FORMAT_VERSION:
            raise CheckpointError(f"checkpoint '{path}' has format version {fmt}; this "
                                  f"grainflow reads format version {FORMAT_VERSION}")
        gv = f.attrs.get("grainflow_version", None)
        gv = gv.decode() if isinstance(gv, bytes) else gv
        if gv is None or _major_minor(gv) != _major_minor(_version()):
            raise CheckpointError(f"checkpoint '{path}' was written by grainflow {gv}; this is "
                                  f"grainflow {_version()} (major.minor must match)")
        if int(f.attrs.get("complete", 0)) != 1:
            raise CheckpointError(f"checkpoint '{path}' is incomplete (its write did not finish)")
        d = {}
        for key, obj in f.items():
            if key == "case_text":
                continue
            d[key] = _read_dict(obj) if isinstance(obj, h5py.Group) else obj[()]
        return d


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


def _read(group, name: str, where: str, path: str) -> np.ndarray:
    if name not in group:
        raise CheckpointError(f"checkpoint '{path}': missing dataset '{where}{name}'; the file "
                              f"is incomplete or was not written by grainflow")
    obj = group[name]
    if not isinstance(obj, h5py.Dataset):
        raise CheckpointError(f"checkpoint '{path}': '{where}{name}' is not a dataset")
    return obj[()]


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
        data = _load(path)
    except CheckpointError:
        raise
    except Exception as exc:  # noqa: BLE001 - h5py raises OSError, KeyError, ValueError...
        raise CheckpointError(f"checkpoint '{path}' is truncated or corrupted ({exc})") from None
    extra = sorted(set(data.get("particles", {})) - {"n", "next_id"}
                   - {s.name for s in sim.state.schema if s.checkpointed})
    try:
        notes = sim.load_state_dict(data)
    except ValueError as exc:
        raise CheckpointError(f"checkpoint '{path}': {exc}") from None
    if extra:
        warnings.warn(f"checkpoint '{path}': particle fields {extra} are not in this "
                      f"simulation's schema and are ignored", CheckpointWarning, stacklevel=2)
    for note in notes:
        warnings.warn(f"checkpoint '{path}': {note}", CheckpointWarning, stacklevel=2)
