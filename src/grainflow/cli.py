"""The ``grainflow`` command line (typer + rich).

``grainflow run [CASE.toml]`` runs a case file (none: the built-in settling bed) with a
progress bar and ends with a one-screen summary; ``grainflow validate [NAME ...]`` runs the
validation cases (binary, hertz, oblique, hcs, hopper, muller) and writes a report; ``grainflow schema`` prints
the case-file JSON Schema; ``grainflow info`` reports versions and the available accelerators.

Exit codes: 0 done (also when stopped by ``--max-wall``, after writing a checkpoint), 1 the run
failed (unphysical state, output not writable; for ``validate``: a case failed), 2 bad input
(case file, checkpoint, options, unknown validation case or scheme), 130 interrupted by Ctrl-C
(after writing a checkpoint).
"""

from __future__ import annotations

import json
import math
import re
import signal
import threading
import time
import warnings
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_show_locals=False,
                  help="grainflow: discrete element (DEM) simulations of granular flows.")

console = Console(highlight=False)
err_console = Console(stderr=True, highlight=False)

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
PROGRESS_EVERY_STEPS = 50
CHECKPOINT_NAME = "checkpoint.h5"


def _error(message: str) -> None:
    """Print an error in red, no markup interpretation (messages contain [units])."""
    for k, line in enumerate(str(message).splitlines() or [""]):
        err_console.print(Text(("error: " if k == 0 else "       ") + line, style="bold red"),
                          soft_wrap=True)


def _warn(message: str) -> None:
    for k, line in enumerate(str(message).splitlines()):
        err_console.print(Text(("warning: " if k == 0 else "         ") + line, style="yellow"),
                          soft_wrap=True)


def parse_duration(text: str) -> float:
    """Seconds of a wall-clock duration such as '90', '90s', '15m', '2h', '1h30m' [s]."""
    t = text.strip().lower()
    try:
        value = float(t)
    except ValueError:
        m = re.fullmatch(r"(?:(\d+(?:\.\d*)?)h)?\s*(?:(\d+(?:\.\d*)?)m(?:in)?)?\s*"
                         r"(?:(\d+(?:\.\d*)?)s)?", t)
        if not t or m is None or not any(m.groups()):
            raise ValueError(f"--max-wall: expected a duration such as 90s, 15m, 2h or 1h30m, "
                             f"got '{text}'") from None
        h, mi, s = (float(g) if g else 0.0 for g in m.groups())
        value = 3600 * h + 60 * mi + s
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"--max-wall: must be > 0, got '{text}'")
    return value


class _StopFlag:
    """Set by SIGINT (first Ctrl-C): the loop stops between steps and writes a checkpoint.
    A second Ctrl-C raises KeyboardInterrupt at once."""

    def __init__(self):
        self.reason: str | None = None
        self._previous = None

    def _handler(self, signum, frame):
        if self.reason == "interrupt":
            raise KeyboardInterrupt
        self.reason = "interrupt"

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


class _Runner:
    """Output writers, progress and the time loop of one ``grainflow run``."""

    def __init__(self, sim, case, out_dir: Path, quiet: bool, max_wall: float | None,
                 restarted: bool, case_label: str, case_arg: str):
        self.sim, self.case, self.out = sim, case, out_dir
        self.quiet, self.max_wall, self.restarted = quiet, max_wall, restarted
        self.case_label = case_label
        self.case_arg = case_arg
        self.files: list[Path] = []
        self.closers = []
        self.last_written: dict[str, float] = {}
        self.checkpoint_path = out_dir / CHECKPOINT_NAME
        self.monitor_path: Path | None = None

    # -- output ----------------------------------------------------------------------------
    def _every(self, name: str, fn, every: float) -> None:
        def hook(sim):
            fn(sim)
            self.last_written[name] = sim.time
        h = self.sim.add_hook(hook, every_time=every)
        h.next_time = self.sim.time + every

    def setup_output(self) -> None:
        sim, o = self.sim, self.case.output
        self.out.mkdir(parents=True, exist_ok=True)
        copy = self.out / "case.toml"
        copy.write_text(self.case.source_text, encoding="utf-8")
        self.files.append(copy)
        from .io.monitors import MonitorWriter
        self.monitor_path = self.out / "monitors.csv"
        mon = MonitorWriter(self.monitor_path, append=self.restarted)
        self.closers.append(mon.close)
        self.monitors = mon
        mon.write(sim)
        self.last_written["monitors"] = sim.time
        self._every("monitors", mon.write, o.monitor_every or self.case.time.end_time / 100)
        self.files.append(self.monitor_path)
        from .geometry.outlets import Outlet
        for comp in sim.components.values():
            if isinstance(comp, Outlet):
                path = self.out / f"outlet_{comp.name}.csv"
                comp.start_csv(str(path), append=self.restarted)
                self.files.append(path)
        self.vtk = None
        self.fluid_vtk = None
        if o.vtk_every is not None:
            from .io.vtk_output import VtkWriter
            self.vtk = VtkWriter(self.out / "vtk", sim, fields=o.vtk_fields,
                                 append=self.restarted)
            self.closers.append(self.vtk.close)
            self.vtk.write(sim)
            self.last_written["vtk"] = sim.time
            self._every("vtk", self.vtk.write, o.vtk_every)
            self.files.append(Path(self.vtk.pvd_path))
        if o.fluid_vtk_every is not None:
            from .io.fluid_vtk import FluidVtkWriter
            self.fluid_vtk = FluidVtkWriter(self.out / "vtk", sim, append=self.restarted)
            if not self.restarted or not self.fluid_vtk.entries:
                self.fluid_vtk.write(sim)
            self.last_written["fluid_vtk"] = sim.time
            self._every("fluid_vtk", self.fluid_vtk.write, o.fluid_vtk_every)
            self.files.append(Path(self.fluid_vtk.pvd_path))
        if o.checkpoint_every is not None:
            self._every("checkpoint", self.write_checkpoint, o.checkpoint_every)

    def write_checkpoint(self, sim=None) -> Path:
        from .io.checkpoint import write_checkpoint
        write_checkpoint(self.checkpoint_path, self.sim, self.case.source_text)
        if self.checkpoint_path not in self.files:
            self.files.append(self.checkpoint_path)
        return self.checkpoint_path

    def finish_output(self, completed: bool) -> None:
        """Final rows/frames at the last time, close the writers, plot the monitors."""
        t = self.sim.time
        if self.last_written.get("monitors") != t:
            self.monitors.write(self.sim)
        if completed and self.vtk is not None and self.last_written.get("vtk") != t:
            self.vtk.write(self.sim)
        if (completed and self.fluid_vtk is not None
                and self.last_written.get("fluid_vtk") != t):
            self.fluid_vtk.write(self.sim)
        if self.sim.fluid is not None and self.sim.fluid.means() is not None:
            from .io.fluid_vtk import write_means
            self.files.append(write_means(self.out / "vtk", self.sim))
        for close in self.closers:
            close()
        self.closers = []
        try:
            from .io.monitors import plot_monitors
            png = self.out / "monitors.png"
            plot_monitors(self.monitor_path, png)
            self.files.append(png)
        except Exception as exc:  # noqa: BLE001 - a failed plot must not fail the run
            _warn(f"could not plot the monitors ({exc})")

    # -- the loop --------------------------------------------------------------------------
    def execute(self) -> int:
        from rich.progress import (BarColumn, Progress, TaskProgressColumn, TextColumn,
                                   TimeElapsedColumn, TimeRemainingColumn)
        from .simulation import SimulationError

        sim = self.sim
        end = self.case.time.end_time
        t0, step0 = sim.time, sim.step_count
        progress = Progress(
            TextColumn("t = {task.fields[t]:.4g} / " + f"{end:.4g} s"), BarColumn(bar_width=16),
            TaskProgressColumn(), TimeElapsedColumn(), TextColumn("ETA"),
            TimeRemainingColumn(), TextColumn("{task.fields[rate]}"),
            console=console, disable=self.quiet, transient=False, refresh_per_second=4)
        task = progress.add_task("run", total=max(end - t0, 1e-300), t=t0, rate="")
        self.wall_start = time.perf_counter()
        deadline = None if self.max_wall is None else self.wall_start + self.max_wall
        n = sim.state.n

        def update(sim):
            wall = time.perf_counter() - self.wall_start
            steps = sim.step_count - step0
            rate = (f"{steps / wall:,.0f} steps/s {n * steps / wall:.3g} particle-steps/s"
                    if wall > 0 else "")
            progress.update(task, completed=sim.time - t0, t=sim.time, rate=rate)

        sim.add_hook(update, every_steps=PROGRESS_EVERY_STEPS)
        status, code = "completed", EXIT_OK
        stop = _StopFlag()
        try:
            with stop, progress:
                def should_stop() -> bool:
                    if not hasattr(self, "first_step_done"):
                        self.first_step_done = time.perf_counter()
                    if stop.reason is not None:
                        return True
                    if deadline is not None and time.perf_counter() > deadline:
                        stop.reason = "max_wall"
                        return True
                    return False
                sim.advance_to(end, should_stop=should_stop)
                update(sim)
        except SimulationError as exc:
            self.wall = time.perf_counter() - self.wall_start
            _error(f"the run failed: {exc}")
            self._close_quietly()
            return EXIT_FAILED
        except KeyboardInterrupt:
            _error("interrupted twice: stopped inside a step, no checkpoint written")
            self._close_quietly()
            return EXIT_INTERRUPTED
        self.wall = time.perf_counter() - self.wall_start
        self.step0, self.t0 = step0, t0
        if stop.reason is not None:
            path = self.write_checkpoint()
            self.finish_output(completed=False)
            why = ("interrupted (Ctrl-C)" if stop.reason == "interrupt"
                   else f"stopped at the wall-clock limit (--max-wall {self.max_wall:g} s)")
            status = f"{why} at t = {sim.time:.6g} s"
            code = EXIT_INTERRUPTED if stop.reason == "interrupt" else EXIT_OK
            err_console.print(Text(f"{why} at t = {sim.time:.6g} s; checkpoint written to "
                                   f"{path}\nresume with: grainflow run "
                                   f"{self.case_arg}--restart {path}", style="yellow"))
        else:
            if self.case.output.checkpoint_every is not None:
                self.write_checkpoint()
            self.finish_output(completed=True)
        if not self.quiet:
            self.summary(status)
        return code

    def _close_quietly(self) -> None:
        for close in self.closers:
            try:
                close()
            except Exception:  # noqa: BLE001
                pass
        self.closers = []

    def summary(self, status: str) -> None:
        sim = self.sim
        d = sim.diagnostics()
        steps = sim.step_count - self.step0
        table = Table(title="grainflow run", show_header=False, title_justify="left")
        table.add_column(style="bold")
        table.add_column()

        def row(key, value):
            table.add_row(Text(key), Text(str(value)))

        row("case", self.case_label + (f" ({self.case.description})"
                                       if self.case.description else ""))
        row("status", status)
        row("particles", f"{sim.state.n:,}")
        if sim.integrator.name != "adaptive":
            how = f"dt = {sim.dt:.4g} s"
        else:
            i = sim.integrator
            how = (f"adaptive, tol {i.controller.tol:g}, last dt = {i.last_dt:.4g} s, "
                   f"{i.rejected:,} rejected in all")
        row("steps", f"{steps:,} ({how})" + (f", {sim.step_count:,} in all"
                                             if self.step0 else ""))
        row("simulated time", f"{self.t0:.6g} -> {sim.time:.6g} s")
        row("wall time", f"{self.wall:.2f} s")
        first = getattr(self, "first_step_done", None)
        if steps > 1 and first is not None and self.wall_start + self.wall > first:
            rate = sim.state.n * (steps - 1) / (self.wall_start + self.wall - first)
            row("particle-steps/s", f"{rate:.3g} (after the first step, which includes JIT "
                                    f"compilation)")
        row("contacts", f"{d['contacts']:,} particle-particle, {d['wall_contacts']:,} wall")
        row("neighbour rebuilds", f"{d['neighbor_rebuilds']:,}")
        row("kinetic energy", f"{d['kinetic_energy']:.4g} J (rotational "
                              f"{d['rotational_energy']:.4g} J)")
        row("elastic energy", f"{d['elastic_energy']:.4g} J")
        row("gravity energy", f"{d['gravity_energy']:.4g} J (relative to the origin)")
        row("max overlap", f"{100 * d['max_overlap_ratio']:.3g} % of a diameter")
        row("output", "\n".join(str(p) for p in self.files))
        console.print(table)


# -- commands ------------------------------------------------------------------------------------
@app.command()
def run(
    case_file: Optional[Path] = typer.Argument(
        None, metavar="CASE.toml", show_default=False,
        help="Case file. None: the case stored in --restart's checkpoint, else the built-in "
             "settling bed."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output directory "
                                       "(overrides the case's output directory)."),
    threads: Optional[int] = typer.Option(None, "--threads", "-t", min=1,
                                          help="Numba threads (overrides the case)."),
    restart: Optional[Path] = typer.Option(None, "--restart", help="Continue from this "
                                           "checkpoint (.h5) up to the case's end_time."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar and no summary."),
    max_wall: Optional[str] = typer.Option(None, "--max-wall", help="Stop after this wall time "
                                           "(e.g. 90s, 15m, 2h, 1h30m), writing a checkpoint."),
) -> None:
    """Run a case: progress bar, output files, summary."""
    from .io.case_loader import (CaseError, GrainflowWarning, build_simulation, load_builtin_case,
                                 load_case, load_case_text)
    from .simulation import SimulationError

    try:
        wall_limit = parse_duration(max_wall) if max_wall is not None else None
    except ValueError as exc:
        _error(str(exc))
        raise typer.Exit(EXIT_BAD_INPUT)

    CheckpointError = _checkpoint_error_type()
    try:
        if case_file is not None:
            case = load_case(case_file)
            label = str(case_file)
        elif restart is not None:
            from .io.checkpoint import read_case_text
            case = load_case_text(read_case_text(restart), name=f"<case in {restart}>")
            label = f"(case stored in {restart})"
        else:
            case = load_builtin_case()
            label = "(built-in settling_bed)"
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", GrainflowWarning)
            sim = build_simulation(case, threads=threads, particles=restart is None)
            if restart is not None:
                from .io.checkpoint import restore_checkpoint
                restore_checkpoint(restart, sim)
        for w in caught:
            _warn(str(w.message))
    except (CaseError, CheckpointError) as exc:
        for issue in getattr(exc, "issues", [str(exc)]):
            _error(issue)
        raise typer.Exit(EXIT_BAD_INPUT)
    except (ValueError, OSError) as exc:
        _error(f"bad input: {exc}")
        raise typer.Exit(EXIT_BAD_INPUT)
    except SimulationError as exc:
        _error(f"the initial state is unusable: {exc}")
        raise typer.Exit(EXIT_FAILED)

    out_dir = Path(out) if out is not None else Path(case.output.directory)
    runner = _Runner(sim, case, out_dir, quiet, wall_limit, restart is not None, label,
                     f"{case_file} " if case_file is not None else "")
    try:
        runner.setup_output()
    except (OSError, ValueError) as exc:
        _error(f"cannot write the output to '{out_dir}': {exc}")
        raise typer.Exit(EXIT_FAILED)
    if not quiet:
        console.print(Text(f"grainflow: {sim.state.n:,} particles, dt = {sim.dt:.4g} s, "
                           f"{sim.threads} threads, output in {out_dir}/"))
    raise typer.Exit(runner.execute())


def _checkpoint_error_type():
    try:
        from .io.checkpoint import CheckpointError
        return CheckpointError
    except ImportError:  # pragma: no cover - the checkpoint module ships with grainflow
        class _Never(Exception):
            pass
        return _Never


@app.command()
def bench(
    case: str = typer.Argument("hcs", help="Benchmark case; 'hcs' (frictional cooling box)."),
    n: int = typer.Option(100_000, "--n", min=2, help="Number of particles."),
    phi: float = typer.Option(0.3, "--phi", min=1e-6, max=0.35,
                              help="Solid fraction (random fill works up to about 0.35)."),
    steps: int = typer.Option(1000, "--steps", min=1, help="Timed steps (after a warm-up)."),
    threads: Optional[int] = typer.Option(None, "--threads", "-t", min=1,
                                          help="Numba threads (default: all)."),
    seed: int = typer.Option(1, "--seed", help="Seed of the random fill and velocities."),
    ordering: str = typer.Option("none", "--ordering", help="Spatial reordering: none, cell, "
                                 "morton, morton-kdtree or auto (every 10 rebuilds)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Throughput benchmark: particle-steps per second of the time loop (set-up excluded)."""
    if case != "hcs":
        _error(f"bench: unknown case '{case}'; expected 'hcs'")
        raise typer.Exit(EXIT_BAD_INPUT)
    from .cases.throughput import measure

    try:
        result = measure(n, phi, steps, threads, seed, ordering=ordering)
    except ValueError as exc:
        _error(str(exc))
        raise typer.Exit(EXIT_BAD_INPUT)
    if as_json:
        typer.echo(json.dumps(result))
        return
    table = Table(title=f"grainflow bench hcs (N = {n:,}, phi = {phi})", title_justify="left")
    table.add_column("quantity", style="bold")
    table.add_column("value", justify="right")
    for key in ("particle_steps_per_s", "seconds", "steps", "threads", "neighbor_rebuilds",
                "peak_rss_mb", "engine_bytes_per_particle", "setup_seconds"):
        value = result[key]
        table.add_row(Text(key), Text(f"{value:.4g}" if isinstance(value, float) else str(value)))
    console.print(table)


def _validation_table(results, verbose: bool) -> Table:
    """One row per failing metric (all metrics with ``verbose``) and, per case, a row counting
    the passing ones that are not shown."""
    table = Table(title="grainflow validate", title_justify="left")
    for col, justify in [("case", "left"), ("metric", "left"), ("value", "right"),
                         ("reference", "right"), ("error", "right"), ("tolerance", "right"),
                         ("result", "center")]:
        table.add_column(col, justify=justify, overflow="fold",
                         min_width={"metric": 10, "result": 6}.get(col))

    def num(x: float, unit: str) -> str:
        return f"{x:.4g}" + (f" {unit}" if unit else "")

    for name, res in results.items():
        verdict = Text("PASS" if res.passed else "FAIL",
                       style="bold green" if res.passed else "bold red")
        shown = res.metrics if verbose else res.failures()
        if "error" in res.info:
            table.add_row(Text(name), Text(f"raised {res.info['error']}"), "", "", "", "",
                          Text("FAIL", style="bold red"))
        elif not res.metrics:
            table.add_row(Text(name), Text("no metrics produced"), "", "", "", "",
                          Text("FAIL", style="bold red"))
        for m in shown:
            table.add_row(Text(name), Text(m.name), Text(num(m.value, m.unit)),
                          Text(num(m.reference, m.unit)), Text(num(m.error, m.unit)),
                          Text(num(m.tolerance, m.unit)),
                          Text("PASS", style="green") if m.passed else Text("FAIL", style="red"))
        hidden = len(res.metrics) - len(shown)
        if hidden:
            table.add_row(Text(name), Text(f"{hidden} of {len(res.metrics)} metrics passed"
                                           if not verbose else ""), "", "", "", "", verdict)
        elif res.metrics:
            table.add_row(Text(name), Text(f"{sum(m.passed for m in res.metrics)} of "
                                           f"{len(res.metrics)} metrics passed"),
                          "", "", "", "", verdict)
        table.add_section()
    return table


@app.command()
def validate(
    names: Optional[list[str]] = typer.Argument(
        None, metavar="NAME", show_default=False,
        help="Validation cases to run: binary, hertz, oblique, hcs, hopper, muller (default: "
             "all; hcs, hopper and muller last)."),
    quick: bool = typer.Option(True, "--quick/--full", help="Quick mode (fewer angles and "
                               "cases, minutes) or full mode (all of them; hcs is long)."),
    as_json: bool = typer.Option(False, "--json", help="Print only one JSON object "
                                 "{\"cases\": {...}, \"passed\": bool} on stdout."),
    out: Path = typer.Option(Path("grainflow-validation"), "--out", "-o",
                             help="Directory for validation.md, validation.json and the plots."),
    scheme: str = typer.Option("euler", "--scheme", help="Time-integration scheme: 'euler' "
                               "(symplectic Euler, dt = t_c / 50), 'euler-free' (the same "
                               "inside contacts, exact free flight between them), "
                               "'multirate' (Euler sub-steps near contacts, free flight "
                               "elsewhere) or 'adaptive' (embedded Euler/Heun at its "
                               "default tolerance 3e-4)."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="List every metric, not only "
                                 "the failing ones."),
) -> None:
    """Run validation cases against analytic and reference solutions; write a report."""
    import shlex

    from .cases import registry
    from .cases.report import results_json, write_report

    try:
        selected = registry.check_names(names)
        registry.check_scheme(scheme)
    except ValueError as exc:
        _error(str(exc))
        raise typer.Exit(EXIT_BAD_INPUT)
    mode = "quick" if quick else "full"
    command = shlex.join(["grainflow", "validate", *selected, f"--{mode}", "--out", str(out),
                          "--scheme", scheme] + (["--json"] if as_json else [])
                         + (["--verbose"] if verbose else []))

    def on_start(name: str) -> None:
        err_console.print(Text(f"running {name} ({mode}) ...", style="dim"))

    def on_done(name: str, res) -> None:
        ok = res.passed
        n_ok = sum(m.passed for m in res.metrics)
        err_console.print(Text.assemble(
            (f"{name}: ", "bold"), ("PASS" if ok else "FAIL", "bold green" if ok else "bold red"),
            f" ({n_ok} of {len(res.metrics)} metrics passed, "
            f"{res.info.get('wall_time_s', float('nan')):.1f} s)"))

    results = registry.run_cases(selected, quick=quick, scheme=scheme, on_start=on_start,
                                 on_done=on_done, catch=True)
    passed = bool(results) and all(r.passed for r in results.values())
    code = EXIT_OK if passed else EXIT_FAILED
    (err_console if as_json else console).print(_validation_table(results, verbose))
    try:
        files = write_report(results, out, quick=quick, command=command)
        err_console.print(Text(f"report: {files[0]}"))
    except OSError as exc:
        _error(f"cannot write the report to '{out}': {exc}")
        code = EXIT_FAILED
    if as_json:
        typer.echo(results_json(results))
    if not passed:
        failed = [n for n, r in results.items() if not r.passed]
        _error(f"validation failed: {', '.join(failed)}")
    raise typer.Exit(code)


@app.command()
def schema() -> None:
    """Print the JSON Schema of the case file."""
    from .io.case_schema import Case
    typer.echo(json.dumps(Case.model_json_schema(), indent=2))


def _threading_layer_text() -> str:
    """The layer grainflow's runtime selects (a tiny parallel launch starts it), and how."""
    import os

    import numpy as np

    from . import runtime
    from .backends.cpu.launchers import scan_state
    from .geometry.domain import Domain
    box = Domain((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))    # read-only arrays, as the runs pass them
    scan_state(np.zeros((1, 3)), np.zeros((1, 3)), 1, box.lo_array, box.hi_array,
               box.periodic_array, 1, np.zeros((1, 2), dtype=np.int64))
    how = ("forced by GRAINFLOW_THREADING_LAYER" if os.environ.get("GRAINFLOW_THREADING_LAYER")
           else "chosen by the user's NUMBA_THREADING_LAYER" if
           os.environ.get("NUMBA_THREADING_LAYER") else
           f"grainflow's priority {', '.join(runtime.DEFAULT_LAYER_PRIORITY)}")
    return f"{runtime.threading_layer()} ({how}; worker count chosen per run)"


@app.command()
def info() -> None:
    """Versions, threads, and whether CUDA and MPI are available."""
    import platform
    import sys

    import numba
    import numpy

    from . import __version__

    try:
        from numba import cuda
        cuda_ok = bool(cuda.is_available())
        cuda_text = "available" if cuda_ok else "not available"
        if cuda_ok:
            cuda_text += f" ({cuda.get_current_device().name.decode()})"
    except Exception as exc:  # noqa: BLE001 - numba.cuda may fail in many ways
        cuda_text = f"not available ({type(exc).__name__})"
    try:
        from mpi4py import MPI
        mpi_text = f"available ({MPI.Get_library_version().splitlines()[0].strip()})"
    except Exception:  # noqa: BLE001
        mpi_text = "not available (mpi4py not installed or no MPI library)"
    table = Table(show_header=False, title="grainflow info", title_justify="left")
    table.add_column(style="bold")
    table.add_column()
    for k, v in [("grainflow", __version__),
                 ("Python", f"{platform.python_version()} ({sys.executable})"),
                 ("NumPy", numpy.__version__), ("Numba", numba.__version__),
                 ("threads", f"{numba.get_num_threads()} (of {numba.config.NUMBA_NUM_THREADS})"),
                 ("threading layer", _threading_layer_text()),
                 ("CUDA", cuda_text), ("MPI", mpi_text)]:
        table.add_row(Text(k), Text(v))
    console.print(table)


if __name__ == "__main__":  # pragma: no cover
    app()
