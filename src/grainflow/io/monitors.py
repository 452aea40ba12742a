"""Monitor time series: one CSV row of :meth:`Simulation.diagnostics` per call, and a plot.

Columns start with ``time`` [s] and ``dt`` [s], then ``kinetic_energy``, ``rotational_energy``
[J], ``granular_temperature`` [m^2/s^2], ``contacts``, ``max_overlap_ratio``,
``neighbor_rebuilds``, ``particles`` and then every other key of ``diagnostics()`` in its
order. Floats are written with ``repr`` (they read back exactly); each row is flushed, so a
killed run keeps every row written so far.
"""

from __future__ import annotations

import csv
import math
import os

import numpy as np

from ..landing import landing_tolerance

LEADING_COLUMNS = ("time", "dt", "kinetic_energy", "rotational_energy", "granular_temperature",
                   "contacts", "max_overlap_ratio", "neighbor_rebuilds", "particles")


def _fmt(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return repr(float(value))


class MonitorWriter:
    """Append one CSV row of ``sim.diagnostics()`` per :meth:`write` to ``path``.

    ``append=False`` (default) starts a new file. ``append=True`` (restart) keeps an existing
    file and its header; at the first write the rows at or after the new row's time (written by
    the interrupted run after its checkpoint) are dropped, so the series has no duplicates.
    Use as ``sim.add_hook(writer.write, every_steps=...)``.
    """

    def __init__(self, path, append: bool = False):
        self.path = os.fspath(path)
        self.append = bool(append)
        self.columns: list[str] | None = None
        self._fh = None
        self._first = True
        d = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(d, exist_ok=True)
        if not self.append and os.path.exists(self.path):
            os.remove(self.path)

    @staticmethod
    def _columns(diag: dict) -> list[str]:
        missing = [c for c in LEADING_COLUMNS if c not in diag]
        if missing:
            raise KeyError(f"monitors: diagnostics() lacks the columns {missing}")
        return list(LEADING_COLUMNS) + [k for k in diag if k not in LEADING_COLUMNS]

    def _open(self, row: dict) -> None:
        cols = self._columns(row)
        existing = self.append and os.path.exists(self.path) and os.path.getsize(self.path) > 0
        if existing:
            with open(self.path, newline="") as fh:
                rows = list(csv.reader(fh))
            header, body = rows[0], rows[1:]
            if header != cols:
                raise ValueError(f"monitors: '{self.path}' has columns {header}, this run writes "
                                 f"{cols}; write to a new file")
            t = float(row["time"])
            tol = landing_tolerance(t)
            keep = [r for r in body if r and float(r[0]) < t - tol]
            if len(keep) != len(body):   # rewrite without the rows past the restart time
                tmp = self.path + ".tmp"
                with open(tmp, "w", newline="") as fh:
                    w = csv.writer(fh)
                    w.writerow(header)
                    w.writerows(keep)
                    fh.flush()
                    os.fsync(fh.fileno())
                os.replace(tmp, self.path)
            self._fh = open(self.path, "a", newline="")
        else:
            self._fh = open(self.path, "w", newline="")
            csv.writer(self._fh).writerow(cols)
        self.columns = cols

    def write(self, sim) -> None:
        """Append the row of ``sim`` (time [s], dt [s] of the last step, diagnostics)."""
        row = dict(sim.diagnostics())
        row["time"] = float(sim.time)
        if "dt" not in row:
            row["dt"] = float(getattr(sim, "_last_dt", math.nan))
        if self._fh is None:
            if not self._first:
                raise ValueError(f"monitors: '{self.path}' is closed")
            self._open(row)
            self._first = False
        csv.writer(self._fh).writerow([_fmt(row.get(c, math.nan)) for c in self.columns])
        self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            try:
                os.fsync(self._fh.fileno())
            except OSError:
                pass
            self._fh.close()
            self._fh = None
        self._first = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_monitors(csv_path) -> dict[str, np.ndarray]:
    """The columns of a monitor CSV as float arrays, by name."""
    with open(os.fspath(csv_path), newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"monitors: '{csv_path}' is empty (no header)")
    header, body = rows[0], [r for r in rows[1:] if r]
    data = np.array([[float(v) for v in r] for r in body], dtype=float).reshape(-1, len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


def plot_monitors(csv_path, png_path) -> None:
    """Multi-panel PNG of a monitor CSV against time [s]: energies [J] (log scale), granular
    temperature [m^2/s^2], contacts, max overlap / diameter, dt [s]."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = read_monitors(csv_path)
    t = cols.get("time", np.zeros(0))
    fig = Figure(figsize=(8, 11), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(5, 1, sharex=True)

    def series(ax, names, ylabel, log=False):
        plotted = False
        for name in names:
            if name in cols and cols[name].size:
                y = cols[name]
                if log:
                    y = np.where(y > 0, y, np.nan)
                if np.any(np.isfinite(y)):
                    ax.plot(t, y, label=name.replace("_", " "))
                    plotted = True
        if log and plotted:
            ax.set_yscale("log")
        if plotted and len(names) > 1:
            ax.legend(loc="best", fontsize="small")
        if not plotted:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)

    series(axes[0], ["kinetic_energy", "rotational_energy", "elastic_energy"], "energy [J]",
           log=True)
    series(axes[1], ["granular_temperature"], "T [m$^2$/s$^2$]")
    series(axes[2], ["contacts", "wall_contacts"], "contacts")
    series(axes[3], ["max_overlap_ratio"], "max overlap / d")
    series(axes[4], ["dt"], "dt [s]")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(os.path.basename(os.fspath(csv_path)))
    fig.tight_layout()
    png_path = os.fspath(png_path)
    os.makedirs(os.path.dirname(os.path.abspath(png_path)), exist_ok=True)
    fig.savefig(png_path, format="png")
