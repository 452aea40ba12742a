"""Validation report of ``grainflow validate``: ``validation.md`` (Markdown, with the metric
tables and embedded plots), PNG plots and ``validation.json`` (the same object that
``grainflow validate --json`` prints).

The writer only uses what the results hold: a case that was not run, or whose curves are missing,
simply gets no plot, and a plot that fails is noted in the report instead of failing it.
"""

from __future__ import annotations

import json
import math
import os
import platform
from datetime import datetime
from pathlib import Path

import numpy as np

from .metrics import CaseResult, Metric

REPORT_NAME = "validation.md"
JSON_NAME = "validation.json"


# -- the JSON object ---------------------------------------------------------------------------
def _jsonable(obj):
    """Plain-JSON copy of ``obj``: numpy scalars/arrays to Python, non-finite floats to None
    (strict JSON has no NaN/Infinity)."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def results_dict(results: dict[str, CaseResult]) -> dict:
    """``{"cases": {name: CaseResult.as_dict()}, "passed": bool}``, JSON-ready (non-finite
    numbers become null). ``passed`` is true only when at least one case ran and all passed."""
    cases = {name: _jsonable(res.as_dict()) for name, res in results.items()}
    return {"cases": cases,
            "passed": bool(results) and all(res.passed for res in results.values())}


def results_json(results: dict[str, CaseResult]) -> str:
    """:func:`results_dict` as strict JSON text (one object)."""
    return json.dumps(results_dict(results), indent=2, allow_nan=False)


# -- formatting helpers ------------------------------------------------------------------------
def _num(x: float, unit: str = "") -> str:
    try:
        value = float(x)
    except (TypeError, ValueError):
        return str(x)
    text = f"{value:.6g}" if math.isfinite(value) else str(value)
    return f"{text} {unit}" if unit else text


def _cell(text) -> str:
    """Text safe inside a Markdown table cell (metric names contain '|')."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _metric_row(m: Metric) -> str:
    verdict = "**PASS**" if m.passed else "**FAIL**"
    name = m.name + (f" ({m.note})" if m.note else "")
    return (f"| {_cell(name)} | {_num(m.value, m.unit)} | {_num(m.reference, m.unit)} | "
            f"{_num(m.error, m.unit)} | {_num(m.tolerance, m.unit)} | {verdict} |")


def _machine() -> str:
    return (f"{platform.node() or '?'}; processor {platform.processor() or '?'} "
            f"({platform.machine() or '?'}); {os.cpu_count()} CPUs; "
            f"{platform.system()} {platform.release()}; Python {platform.python_version()}")


def _version() -> str:
    try:
        from .. import __version__
        return __version__
    except ImportError:  # pragma: no cover
        return "unknown"


def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(os.fspath(path), format="png")
    return path


def _positive(y) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    return np.where(np.isfinite(y) & (y > 0), y, np.nan)


# -- plots (each returns the PNG paths written; none when its curves are missing) ---------------
def plot_binary(res: CaseResult, out_dir: Path) -> list[Path]:
    """binary_convergence.png: |e' - e| [-] and |t_c' - t_c| [s] against tcoll_ratio, log-log,
    one line per case key ("pp e=0.5", ...), with a slope -1 guide (first order in dt)."""
    conv = res.curves.get("convergence")
    if not conv:
        return []
    fig = _figure((12, 5))
    axes = fig.subplots(1, 2)
    panels = [("restitution_error", "|e' - e| [-]", "restitution error"),
              ("contact_time_error", "|t_c' - t_c| [s]", "contact-time error")]
    for ax, (field, ylabel, title) in zip(axes, panels):
        anchor = None
        for key, c in conv.items():
            ratios = np.asarray(c.get("ratios", []), dtype=float)
            errs = _positive(c.get(field, []))
            if ratios.size == 0 or ratios.size != errs.size or not np.any(np.isfinite(errs)):
                continue
            style = "-o" if key.startswith("pp") else "--s"
            order = c.get("order")
            label = key + (f" (order {order:.2f})" if field == "restitution_error"
                           and isinstance(order, (int, float)) and math.isfinite(order)
                           else "")
            ax.plot(ratios, errs, style, ms=4, label=label)
            first = np.flatnonzero(np.isfinite(errs))[0]
            if anchor is None or errs[first] > anchor[1]:
                anchor = (ratios[first], errs[first], ratios)
        if anchor is not None:
            r0, e0, ratios = anchor
            guide = np.array([ratios.min(), ratios.max()], dtype=float)
            ax.plot(guide, e0 * r0 / guide, "k:", lw=1.5, label="slope -1 (first order)")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.legend(fontsize="x-small", loc="best")
        else:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel("tcoll_ratio = t_c / dt")
        ax.set_ylabel(ylabel)
        ax.set_title(f"binary LSD collision: {title}")
        ax.grid(True, which="both", alpha=0.3)
    return [_save(fig, out_dir / "binary_convergence.png")]


def plot_oblique(res: CaseResult, out_dir: Path) -> list[Path]:
    """oblique_impact.png: v_t'/v_t [-], |omega'| [rad/s] and rebound angle [deg] against the
    incidence angle [deg from the normal]: measured points, the MFiX DEM05 LSD particle-wall
    (AUTOTEST) and reference-CSV curves, Kharaz et al. (2001) experiment and the rigid-body
    theory (mu = 0.092, e = 1)."""
    rows = res.curves.get("measured")
    if not rows:
        return []
    from . import analytic
    from .oblique import DIAMETER, FRICTION, SPEED
    from .reference_data import (oblique_kharaz_experiment, oblique_mfix_lsd_particle_wall,
                                 oblique_mfix_lsd_reference)

    meas = np.asarray(rows, dtype=float).reshape(len(rows), -1)
    theta = np.linspace(0.5, 89.5, 300)
    rb = analytic.oblique_rigid_body(np.radians(theta), FRICTION, 1.0)
    rigid = {"vt": rb["vt_ratio"],
             "omega": rb["omega_times_R_over_v"] * SPEED / (0.5 * DIAMETER),
             "angle": np.degrees(rb["rebound_angle_rad"])}
    refs = []
    for label, loader, style in [("MFiX DEM05 LSD particle-wall (AUTOTEST)",
                                  oblique_mfix_lsd_particle_wall, "b-"),
                                 ("MFiX DEM05 LSD reference CSV", oblique_mfix_lsd_reference,
                                  "g--")]:
        try:
            d = loader()
            refs.append((label, style, d["impact_angle_deg"],
                         {"vt": d["tangential_restitution"],
                          "omega": d["angular_velocity_rad_per_s"],
                          "angle": d["rebound_angle_centre_deg"]}))
        except (OSError, KeyError, ValueError):
            pass
    try:
        exp = oblique_kharaz_experiment()
        experiment = {q: (list(exp[k].values())[0], list(exp[k].values())[1])
                      for q, k in [("vt", "tangential_restitution"),
                                   ("omega", "angular_velocity"), ("angle", "rebound_angle")]}
    except (OSError, KeyError, ValueError, IndexError):
        experiment = {}
    fig = _figure((15, 4.8))
    axes = fig.subplots(1, 3)
    panels = [("vt", 1, "v_t' / v_t [-]"), ("omega", 2, "|omega'| [rad/s]"),
              ("angle", 3, "rebound angle of the centre [deg]")]
    for ax, (q, col, ylabel) in zip(axes, panels):
        ax.plot(theta, rigid[q], "k-", lw=1, label="rigid-body theory")
        for label, style, a, cols in refs:
            ax.plot(a, cols[q], style, lw=1.2, label=label)
        if q in experiment:
            ax.plot(*experiment[q], "^", color="tab:orange", mfc="none",
                    label="Kharaz et al. (2001) experiment")
        ax.plot(meas[:, 0], meas[:, col], "ro", ms=5, label="grainflow")
        ax.set_xlabel("incidence angle from the normal [deg]")
        ax.set_ylabel(ylabel)
        ax.set_xlim(0, 90)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize="x-small", loc="best")
    fig.suptitle("oblique impact on a wall (5 mm alumina, 3.9 m/s, mu = 0.092, e = 1)")
    return [_save(fig, out_dir / "oblique_impact.png")]


def plot_hcs(res: CaseResult, out_dir: Path) -> list[Path]:
    """hcs_cooling.png: T/T0 against t/tau (log-log), measured against Haff's law, and below it
    T/T_Haff - 1 with the tolerance band of the case's metric."""
    curves = {k: c for k, c in res.curves.items()
              if isinstance(c, dict) and {"t_over_tau", "T_over_T0", "haff"} <= set(c)}
    if not curves:
        return []
    tols = [m.tolerance for m in res.metrics if math.isfinite(m.tolerance)]
    fig = _figure((8, 8))
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    for k, (key, c) in enumerate(curves.items()):
        color = f"C{k}"
        t = np.asarray(c["t_over_tau"], dtype=float)
        temp = np.asarray(c["T_over_T0"], dtype=float)
        haff = np.asarray(c["haff"], dtype=float)
        ok = t > 0                                    # t = 0 has no place on a log axis
        top.plot(t[ok], _positive(temp[ok]), "o", color=color, ms=4, label=f"{key} grainflow")
        top.plot(t[ok], _positive(haff[ok]), "-", color=color, lw=1, label=f"{key} Haff")
        with np.errstate(divide="ignore", invalid="ignore"):
            bottom.plot(t[ok], temp[ok] / haff[ok] - 1.0, "o-", color=color, ms=3, lw=0.8,
                        label=key)
    if tols:
        tol = max(tols)
        bottom.axhspan(-tol, tol, color="0.85", zorder=0, label=f"tolerance +-{tol:g}")
    top.set_xscale("log")
    top.set_yscale("log")
    top.set_ylabel("T / T0 [-]")
    top.set_title("homogeneous cooling: T/T0 = 1/(1 + t/tau)^2 (Haff)")
    top.legend(fontsize="x-small", loc="best")
    bottom.set_xlabel("t / tau [-]")
    bottom.set_ylabel("T / T_Haff - 1 [-]")
    bottom.legend(fontsize="x-small", loc="best")
    for ax in (top, bottom):
        ax.grid(True, which="both", alpha=0.3)
    return [_save(fig, out_dir / "hcs_cooling.png")]


def plot_hopper(res: CaseResult, out_dir: Path) -> list[Path]:
    """hopper_discharge.png: discharged mass against time per orifice (left) and the
    Beverloo plot W^(2/5) against D0 with the correlation at C = 0.58, k = 1.4 (right)."""
    orifices = res.info.get("orifices")
    curves = {k: c for k, c in res.curves.items() if isinstance(c, dict) and "mass_kg" in c}
    if not orifices or not curves:
        return []
    fig = _figure((12, 5))
    left, right = fig.subplots(1, 2)
    window = res.info.get("window_tau")
    tau = res.info.get("tau_s", 1.0)
    for k, (key, c) in enumerate(curves.items()):
        left.plot(np.asarray(c["t_s"]) / tau, 1e3 * np.asarray(c["mass_kg"]), "-",
                  color=f"C{k}", label=key)
    if window:
        left.axvspan(window[0], window[1], color="0.9", zorder=0, label="fit window")
    left.set_xlabel("t / tau [-] (tau = sqrt(d / g))")
    left.set_ylabel("discharged mass [g]")
    left.legend(fontsize="x-small", loc="best")
    d0 = np.array([o["orifice_m"] for o in orifices]) * 1e3
    w = np.array([o["discharge_rate_kg_s"] for o in orifices])
    wb = np.array([o["beverloo_kg_s"] for o in orifices])
    right.plot(d0, w ** 0.4, "o", label="grainflow")
    grid = np.linspace(0.0, d0.max() * 1.1, 50)
    # the correlation is a straight line in W^(2/5): through the Beverloo points
    slope, intercept = np.polyfit(d0, wb ** 0.4, 1)
    right.plot(grid, np.maximum(slope * grid + intercept, 0.0), "-", color="k",
               label="Beverloo C = 0.58, k = 1.4")
    fit = np.polyfit(d0, w ** 0.4, 1)
    right.plot(grid, np.maximum(np.polyval(fit, grid), 0.0), "--", color="C0",
               label=f"fit: C = {res.info.get('fitted_C', float('nan')):.3f}, "
                     f"k = {res.info.get('fitted_k', float('nan')):.2f}")
    right.set_xlabel("orifice diameter D0 [mm]")
    right.set_ylabel("W^(2/5) [(kg/s)^(2/5)]")
    right.legend(fontsize="x-small", loc="best")
    for ax in (left, right):
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"silo discharge, {res.info.get('particles', '?')} spheres, rho_b = "
                 f"{res.info.get('bulk_density_kg_m3', float('nan')):.0f} kg/m^3 (measured)")
    return [_save(fig, out_dir / "hopper_discharge.png")]


PLOTTERS = {"binary": plot_binary, "oblique": plot_oblique, "hcs": plot_hcs,
            "hopper": plot_hopper}


# -- extra tables ------------------------------------------------------------------------------
def _binary_table(res: CaseResult) -> list[str]:
    rows = res.curves.get("table")
    if not rows:
        return []
    lines = ["<details><summary>All binary collisions (measured against exact)</summary>", "",
             "| kind | e | tcoll_ratio | e' | e exact | t_c' [s] | t_c exact [s] |",
             "|---|---|---|---|---|---|---|"]
    for row in rows:
        try:
            kind, e, ratio, e_meas, e_exact, tc_meas, tc_exact = row
        except (TypeError, ValueError):
            continue
        lines.append(f"| {kind} | {_num(e)} | {_num(ratio)} | {_num(e_meas)} | "
                     f"{_num(e_exact)} | {_num(tc_meas)} | {_num(tc_exact)} |")
    return lines + ["", "</details>", ""]


def _oblique_table(res: CaseResult) -> list[str]:
    rows = res.curves.get("measured")
    if not rows:
        return []
    lines = ["<details><summary>Measured oblique impacts</summary>", "",
             "| theta [deg] | v_t'/v_t [-] | omega' [rad/s] | rebound angle [deg] |",
             "|---|---|---|---|"]
    for row in rows:
        try:
            th, vt, om, an = row[:4]
        except (TypeError, ValueError):
            continue
        lines.append(f"| {_num(th)} | {_num(vt)} | {_num(om)} | {_num(an)} |")
    return lines + ["", "</details>", ""]


TABLES = {"binary": _binary_table, "oblique": _oblique_table}


# -- the report --------------------------------------------------------------------------------
def write_report(results: dict[str, CaseResult], out_dir, quick: bool,
                 command: str) -> list[Path]:
    """Write ``out_dir/validation.md``, its PNG plots and ``out_dir/validation.json``.

    ``results`` maps case names to their results (any subset of the cases, in run order);
    ``quick`` says which mode ran; ``command`` is the command line recorded in the report.
    Returns the paths written (report, plots, JSON). Raises OSError when ``out_dir`` cannot be
    written; a plot that fails is recorded in the report instead.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    overall = bool(results) and all(r.passed for r in results.values())
    lines = [
        "# grainflow validation report", "",
        f"- **Result: {'PASS' if overall else 'FAIL'}**"
        f" ({sum(r.passed for r in results.values())} of {len(results)} cases passed)",
        f"- Command: `{command}`",
        f"- Mode: {'quick' if quick else 'full'}",
        f"- Date: {datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"- Machine: {_machine()}",
        f"- grainflow {_version()}",
        "",
        "Error = |value - reference| (absolute, in the unit of the value); a metric passes when "
        "error <= tolerance.", "",
        "| case | metrics passed | wall time [s] | result |", "|---|---|---|---|",
    ]
    for name, res in results.items():
        n_ok = sum(m.passed for m in res.metrics)
        wall = res.info.get("wall_time_s")
        lines.append(f"| [{name}](#{name}) | {n_ok} / {len(res.metrics)} | "
                     f"{f'{wall:.3g}' if isinstance(wall, (int, float)) else '-'} | "
                     f"{'PASS' if res.passed else '**FAIL**'} |")
    lines.append("")
    for name, res in results.items():
        lines += [f"## {name}", "", f"**{'PASS' if res.passed else 'FAIL'}**: "
                  f"{sum(m.passed for m in res.metrics)} of {len(res.metrics)} metrics passed.", ""]
        if "error" in res.info:
            lines += [f"The case raised an error: `{res.info['error']}`", ""]
        if res.metrics:
            lines += ["| metric | value | reference | error | tolerance | result |",
                      "|---|---|---|---|---|---|"]
            lines += [_metric_row(m) for m in res.metrics]
            lines.append("")
        elif "error" not in res.info:
            lines += ["No metrics were produced (counted as a failure).", ""]
        plotter = PLOTTERS.get(name)
        if plotter is not None:
            try:
                pngs = plotter(res, out)
            except Exception as exc:  # noqa: BLE001 - a failed plot must not fail the report
                pngs = []
                lines += [f"(plot failed: {type(exc).__name__}: {_cell(exc)})", ""]
            for png in pngs:
                written.append(png)
                lines += [f"![{name}]({png.name})", ""]
        table = TABLES.get(name)
        if table is not None:
            try:
                lines += table(res)
            except Exception:  # noqa: BLE001 - extra tables are optional
                pass
        info = {k: v for k, v in res.info.items() if k != "error"}
        if info:
            lines += ["Details:", ""]
            lines += [f"- {k}: `{json.dumps(_jsonable(v))}`" for k, v in info.items()]
            lines.append("")
    md = out / REPORT_NAME
    md.write_text("\n".join(lines), encoding="utf-8")
    js = out / JSON_NAME
    js.write_text(results_json(results) + "\n", encoding="utf-8")
    return [md, *written, js]
