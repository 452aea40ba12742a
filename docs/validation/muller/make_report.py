"""The Müller bubbling bed report (issue 13): run the case (full mode: 18 s, averaging the last
15 s; ``--quick``: 1.5 s) or reload a saved run, and write ``<out>/muller_<mode>.json`` (the
metrics and the series), ``<out>/muller_<mode>.pkl`` (the raw measurement) and the plots
``<out>/muller_<mode>_profiles.png`` and ``<out>/muller_<mode>_pressure.png``.

    python docs/validation/muller/make_report.py [--quick] [--threads 2] [--filter-width 0.0024]
    python docs/validation/muller/make_report.py --load docs/validation/muller/muller_full.pkl

While it runs, the measurement so far is kept in ``<out>/muller_<mode>_partial.pkl`` at the
end of every 0.5 s block (removed when the run completes), so a run that fails or is
stopped loses at most one block: ``--load`` evaluates that file.
"""

from __future__ import annotations

import argparse
import json
import pickle
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--filter-width", type=float, default=0.0)
    ap.add_argument("--out", default=str(Path(__file__).parent))
    ap.add_argument("--load", default=None)
    ap.add_argument("--t-end", type=float, default=None,
                    help="[s] end of the run (default the mode's: 18 full, 1.5 quick); the "
                         "window still starts at the mode's averaging start")
    args = ap.parse_args()
    from grainflow.cases import muller
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mode = "quick" if args.quick else "full"
    tag = mode + (f"_filter{args.filter_width * 1e3:g}mm" if args.filter_width else "")
    if args.t_end is not None:
        tag += f"_{args.t_end:g}s"
    if args.load:
        with open(args.load, "rb") as fh:
            data = pickle.load(fh)
        tag = Path(args.load).stem.replace("muller_", "")
    else:
        started = time.time()
        partial = out / f"muller_{tag}_partial.pkl"

        def keep(snapshot):
            snapshot["wall_time_s"] = time.time() - started
            save(snapshot, partial)

        try:
            data = muller.measure(quick=args.quick, threads=args.threads,
                                  filter_width=args.filter_width, t_end=args.t_end,
                                  on_block=keep)
        except Exception as err:
            kept = (f"what was measured up to the last whole {muller.BLOCK:g} s block is in "
                    f"{partial} (evaluate it with --load)" if partial.exists()
                    else "no block was complete")
            raise SystemExit(f"the run failed ({type(err).__name__}: {err}); {kept}") from err
        data["wall_time_s"] = time.time() - started
        save(data, out / f"muller_{tag}.pkl")
        partial.unlink(missing_ok=True)
    res = muller.evaluate(data)
    report = {"passed": res.passed, "metrics": {m.name: m.as_dict() for m in res.metrics},
              "info": res.info, "curves": res.curves,
              "wall_time_s": data.get("wall_time_s"),
              "complete": data.get("complete", True), "measured_to_s": data.get("time"),
              "command": "python docs/validation/muller/make_report.py"
                         + (" --quick" if args.quick else "")
                         + (f" --filter-width {args.filter_width:g}" if args.filter_width else "")
                         + (f" --t-end {args.t_end:g}" if args.t_end is not None else "")}
    if not data.get("complete", True):
        print(f"a partial run, measured to t = {data['time']:.4g} s of "
              f"{data['mode']['t_end']:g}: the metrics of the whole window (its halves "
              f"above all) cover only what was measured; window_halves below are exact")
    if data.get("blocks"):
        # the halves of every window of whole 15 s (the issue's) and of the whole run
        per = round(15.0 / muller.BLOCK)
        total = max(data["blocks"]) + 1
        windows = [(a, a + per) for a in range(0, total - per + 1, per)]
        if total % 2 == 0 and (0, total) not in windows:
            windows.append((0, total))
        report["window_halves"] = {}
        report["windows"] = {}
        for a, b in windows:
            void_gap, vel_gap = muller.block_halves_gaps(data, a, b)
            t0 = data["mode"]["average_from"] + a * muller.BLOCK
            t1 = data["mode"]["average_from"] + b * muller.BLOCK
            label = f"{t0:g}-{t1:g} s"
            report["window_halves"][label] = {"void_fraction": void_gap,
                                              "velocity_m_per_s": vel_gap}
            print(f"window {label}: halves differ by {void_gap:.4f} (void fraction, "
                  f"gate 0.02) and {vel_gap:.4f} m/s (velocity, gate 0.015)")
            # every metric of the window, as if the run had averaged over it alone
            sub = muller.evaluate(muller.window_data(data, a, b))
            report["windows"][label] = {"passed": sub.passed, "metrics": {
                m.name: m.as_dict() for m in sub.metrics}}
            print(f"window {label}: {'PASS' if sub.passed else 'FAIL'} ("
                  + ", ".join(f"{m.name} {m.value:.4g}" for m in sub.failures()) + ")")
    (out / f"muller_{tag}.json").write_text(json.dumps(report, indent=1, default=float))
    plot(data, res, out, tag)
    for m in res.metrics:
        print(f"{'PASS' if m.passed else 'FAIL'}  {m.name}: {m.value:.4g} (reference "
              f"{m.reference:.4g} +- {m.tolerance:.3g} {m.unit})")


def save(data: dict, path: Path) -> None:
    """Pickle ``data`` to ``path`` through a temporary file, so an interrupted write never
    leaves a half-written file in place of the last good one."""
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(data, fh)
    tmp.replace(path)


def plot(data, res, out: Path, tag: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from grainflow.cases import muller
    from grainflow.cases.reference_data import muller_void_fraction
    s = data["samples"]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    wa = muller.weight_per_area()
    ax.plot(s["t"], (s["dp"] - muller.GAS_DENSITY * muller.GRAVITY * muller.HEIGHT) / wa,
            lw=0.8)
    ax.axhspan(*muller.PRESSURE_RANGE, color="0.9", label="gate [0.95, 1.08]")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("dp / (W/A)")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(out / f"muller_{tag}_pressure.png", dpi=120)
    plt.close(fig)
    if not res.curves:
        return
    x = np.array(res.curves["x_m"]) * 1e3
    ref = muller.muller_profiles()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, key, label in ((axes[0], "void_16.4", "void fraction, 16.4 mm"),
                           (axes[1], "void_31.2", "void fraction, 31.2 mm"),
                           (axes[2], "velocity_19.9", "vertical particle velocity [m/s], 19.9 mm")):
        ax.plot(x, res.curves[key], "k-", label="grainflow")
        xr, yr = ref[key]
        ax.plot(np.asarray(xr) * 1e3, yr, "o", mfc="none", label="Müller et al. (MRI)")
        if key.startswith("void"):
            sec = muller_void_fraction(float(key.split("_")[1]), source="sim")
            ax.plot(sec["x_from_left_wall_m"] * 1e3, sec["void_fraction"], "x", color="0.5",
                    label="presumed Müller DEM (secondary)")
        ax.set_xlabel("x [mm]")
        ax.set_title(label, fontsize=9)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / f"muller_{tag}_profiles.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
