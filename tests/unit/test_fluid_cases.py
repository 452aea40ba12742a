"""Case files with a [fluid] table (issue 13): a coupled run from the command line with its
fluid frames, monitors and a restart that ends bitwise like the uninterrupted run; the bad
inputs of the issue, each refused with a message that names the key."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from grainflow.cli import app
from grainflow.io.case_loader import CaseError, build_simulation, load_case_text
from grainflow.io.fluid_vtk import read_vti
from grainflow.io.vtk_output import read_pvd

runner = CliRunner()

BED = """
gravity = [0.0, -9.81, 0.0]

[domain]
lo = [0.0, 0.0, 0.0]
hi = [0.012, 0.024, 0.006]
periodic = [false, false, true]

[materials.glass]
density = 1000.0

[contacts.particle_particle]
k_n = 110.0
restitution = 0.95
friction = 0.1

[box_walls]

[[particles]]
kind = "random"
count = 150
radius = 0.0006
seed = 2
region = { lo = [0.0, 0.0, 0.0], hi = [0.012, 0.008, 0.006] }

[time]
end_time = 0.02
tcoll_ratio = 20

[fluid]
cells = [4, 8, 2]
drag = "gidaspow"
boundaries = [
  { face = "y-", type = "inflow", velocity = [0.0, 0.6, 0.0], ramp = [[0.0, 0.3], [0.02, 0.6]] },
  { face = "y+", type = "outlet", pressure = 0.0 } ]
"""


def _write(tmp_path, text, extra=""):
    path = tmp_path / "bed.toml"
    path.write_text(text + extra)
    return path


def test_fluid_run_writes_frames_and_monitors_and_restarts_bitwise(tmp_path):
    case = _write(tmp_path, BED, "\n[fluid.averaging]\nstart = 0.01\n\n[output]\n"
                                 "fluid_vtk_every = 0.005\ncheckpoint_every = 0.01\n"
                                 "monitor_every = 0.002\n")
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    result = runner.invoke(app, ["run", str(case), "--out", str(whole), "--threads", "1", "-q"])
    assert result.exit_code == 0, result.output
    frames = read_pvd(str(whole / "vtk" / "fluid.pvd"))
    # a frame at the first fluid-step boundary at or after each 5 ms, and at the end
    times = [t for t, _ in frames]
    assert len(times) == 5 and times[0] == 0.0 and times[-1] == pytest.approx(0.02, abs=1e-12)
    for k, t in enumerate(times[1:4], start=1):
        assert 0.005 * k - 1e-12 <= t < 0.005 * k + 1e-3
    data = read_vti(str(whole / "vtk" / frames[-1][1]))
    assert data["eps"].shape == (64,) and data["velocity"].shape == (64, 3)
    assert np.all((data["eps"] > 0.2) & (data["eps"] <= 1.0))
    assert data["eps"].min() < 0.8                       # the bed is in the bottom cells
    header = (whole / "monitors.csv").read_text().splitlines()[0].split(",")
    for column in ("fluid_dt", "poisson_iterations", "bed_pressure_drop", "clipped_cells",
                   "gas_inflow_kg_s", "gas_outflow_kg_s"):
        assert column in header, column
    means = read_vti(str(whole / "vtk" / "fluid_mean.vti"))
    assert np.all((means["eps"] > 0.2) & (means["eps"] <= 1.0))
    assert not np.array_equal(means["eps"], data["eps"])         # a mean, not the last frame
    result = runner.invoke(app, ["run", str(case), "--out", str(parts), "--threads", "1", "-q",
                                 "--max-wall", "0.000001"])
    assert result.exit_code == 0, result.output
    with h5py.File(parts / "checkpoint.h5") as f:
        stopped = json.loads(f["run"].attrs["time"])
        assert 0 < stopped < 0.02 and "fluid" in f
    result = runner.invoke(app, ["run", str(case), "--out", str(parts), "--threads", "1", "-q",
                                 "--restart", str(parts / "checkpoint.h5")])
    assert result.exit_code == 0, result.output
    with h5py.File(whole / "checkpoint.h5") as a, h5py.File(parts / "checkpoint.h5") as b:
        assert a["run"].attrs["time"] == b["run"].attrs["time"]
        for name in ("x", "v", "fluid_impulse"):
            assert np.array_equal(a["particles"][name][()], b["particles"][name][()]), name
        for name in ("u", "p", "flux_y", "average_eps", "average_solids_momentum"):
            assert np.array_equal(a["fluid"][name][()], b["fluid"][name][()]), name


BAD = [
    ('drag = "gidaspow"', 'drag = "stokes"', "fluid.drag"),
    ('{ face = "y+", type = "outlet", pressure = 0.0 } ]',
     '{ face = "y+", type = "outlet", pressure = 0.0 }, { face = "z-", type = "free-slip" } ]',
     "fluid.boundaries[2].face"),
    ("[box_walls]", "[box_walls]\naxes = [\"x\"]", "needs a particle wall"),
    ("cells = [4, 8, 2]", "cells = [12, 24, 6]", "fluid.cells"),
    ("cells = [4, 8, 2]", "cells = [4, 8, 2]\nfilter_width = 0.01", "fluid.filter_width"),
    ('{ face = "y+", type = "outlet", pressure = 0.0 } ]', "]", "needs an outlet"),
    ('type = "outlet", pressure = 0.0', 'type = "no-slip", pressure = 0.0',
     "fluid.boundaries[1].pressure"),
    ("[box_walls]", '[[walls]]\ntype = "plane"\npoint = [0.0, 0.02, 0.0]\nnormal = [0.0, -1.0, '
     '0.0]\n\n[box_walls]', "ignore_internal_walls"),
    ("tcoll_ratio = 20", 'tcoll_ratio = 20\nscheme = "euler-free"', "time.scheme"),
]


@pytest.mark.parametrize("old, new, message", BAD, ids=[b[2] for b in BAD])
def test_bad_fluid_input_is_refused_naming_the_key(tmp_path, old, new, message):
    assert old in BED
    text = BED.replace(old, new)
    case = _write(tmp_path, text)
    result = runner.invoke(app, ["run", str(case), "--out", str(tmp_path / "o"), "-q"])
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split()), result.output
    assert "Traceback" not in result.output


def test_twin_the_good_case_is_accepted():
    sim = build_simulation(load_case_text(BED), threads=1)
    assert sim.fluid is not None and sim.state.n == 150
    inner = BED.replace("[box_walls]", '[[walls]]\ntype = "plane"\npoint = [0.0, 0.02, 0.0]\n'
                                       'normal = [0.0, -1.0, 0.0]\n\n[box_walls]')
    inner = inner.replace('drag = "gidaspow"', 'drag = "gidaspow"\nignore_internal_walls = true')
    assert len(build_simulation(load_case_text(inner), threads=1).walls) == 5   # 4 box + 1
    with pytest.raises(CaseError):
        build_simulation(load_case_text(BED.replace("[box_walls]", "[box_walls]\naxes = "
                                                                   "[\"x\"]")), threads=1)
    # the multirate scheme takes a gas (its flights under the frozen fluid force are exact)
    multirate = build_simulation(load_case_text(BED.replace(
        "tcoll_ratio = 20", 'tcoll_ratio = 20\nscheme = "multirate"\nsubsteps = 10')), threads=1)
    assert multirate.integrator.name == "multirate" and multirate.integrator.substeps == 10
    multirate.run(time=2e-3)
    assert multirate.time == pytest.approx(2e-3, abs=1e-12)


def test_fluid_frames_need_a_fluid(tmp_path):
    text = BED.split("[fluid]")[0] + "\n[output]\nfluid_vtk_every = 0.01\n"
    result = runner.invoke(app, ["run", str(_write(tmp_path, text)), "--out",
                                 str(tmp_path / "o"), "-q"])
    assert result.exit_code == 2 and "output.fluid_vtk_every" in result.output, result.output


def test_runtime_errors_of_the_coupling_name_the_cause():
    from grainflow.simulation import SimulationError
    text = BED.replace('drag = "gidaspow"', 'drag = "gidaspow"\neps_min = 0.8')
    sim = build_simulation(load_case_text(text), threads=1)
    with pytest.raises(SimulationError, match="below fluid.eps_min"):
        sim.run(time=1e-3)
    # twin of the clipping: the default eps_min runs
    build_simulation(load_case_text(BED), threads=1).run(time=1e-3)
    # a 20 um sphere relaxes to the gas in m / B = rho_p d^2 / (18 mu) = 1.2 ms (Stokes)
    import grainflow as gf
    from grainflow.fluid.coupling import FluidCoupling

    def speck(dt):
        sim = gf.Simulation(gf.Domain((0, 0, 0), (0.004,) * 3, (True, True, True)),
                            [gf.Material("p", 1000.0)], gf.ContactModel(
                                gf.LinearSpringDashpot(k_n=1.0, restitution=0.9,
                                                       friction=0.3)),
                            threads=1, dt=dt, ordering=None,
                            fluid=FluidCoupling(cells=[2, 2, 2], pressure_solver="direct"))
        sim.add_particles([[0.002, 0.002, 0.002]], 10e-6, velocities=[[0.1, 0, 0]])
        return sim
    with pytest.raises(SimulationError, match="dt B/m"):
        speck(2e-3).run(time=4e-3)
    speck(5e-4).run(time=1e-3)                     # twin: below the relaxation time it runs


def test_the_muller_case_takes_the_schemes_the_coupling_takes():
    """``grainflow validate muller --scheme NAME``: euler, multirate and adaptive (without a
    reused start force) are set up so the coupling accepts them; euler-free is refused
    before anything runs, naming the scheme. Twin: the generic adaptive set-up (reused start
    force) is refused by the coupling."""
    from grainflow.cases import muller
    from grainflow.cases.schemes import apply_scheme
    from grainflow.fluid.coupling import FluidCoupling
    sim = muller.simulation(threads=1)
    for scheme in muller.FLUID_SCHEMES:
        muller.apply_fluid_scheme(sim, scheme)
        FluidCoupling._check_scheme(sim.integrator)
    assert sim.integrator.reuse_force is False
    with pytest.raises(ValueError, match="euler-free"):
        muller.measure(scheme="euler-free")
    apply_scheme(sim, "adaptive")
    with pytest.raises(ValueError, match="reuse_force"):
        FluidCoupling._check_scheme(sim.integrator)


def _multirate_bed(path, nudge=0.0):
    """The fluid bed (walls, gravity, the fluid force) under the multirate scheme on one
    thread, its sub-steps through ``path`` (the backend's ``substeps_path``)."""
    sim = build_simulation(load_case_text(BED.replace(
        "tcoll_ratio = 20", 'tcoll_ratio = 20\nscheme = "multirate"\nsubsteps = 10')), threads=1)
    sim.backend.substeps_path = path
    sim.state.v[0, 1] += nudge
    paths = []
    substeps = sim.backend.multirate_substeps

    def counted(*args):
        out = substeps(*args)
        paths.append(sim.backend.last_substeps_path)
        return out
    sim.backend.multirate_substeps = counted
    sim.run(time=12e-3)              # (the floor's first contacts come at about 10 ms)
    assert paths and set(paths) == {path}
    st = sim.state
    order = np.argsort(st.id[: st.n])
    return {k: st.arrays[k][: st.n][order] for k in ("x", "v", "omega", "fluid_impulse",
                                                     "wall_history")}


def test_the_gathered_substeps_carry_walls_and_the_fluid():
    """The one-region sub-steps work on gathered copies of the active particles (their wall
    springs, wall reach masks and fluid force and impulse included): on one thread a
    multirate run of the fluid bed through them is the run through the two-region sub-steps,
    bitwise. Twin: a change of 1e-9 m/s in one initial velocity is seen."""
    a, b = _multirate_bed("clusters"), _multirate_bed("regions")
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert np.abs(a["wall_history"]).max() > 0.0 and np.abs(a["fluid_impulse"]).max() > 0.0
    c = _multirate_bed("clusters", nudge=1e-9)
    assert not np.array_equal(c["x"], b["x"])


def test_every_per_particle_slot_of_the_terms_record_is_gathered():
    """PER_PARTICLE_SLOTS lists exactly the slots of the particle-terms record that hold one
    row per particle (with walls and a fluid, every slot filled); the twin: a record from a
    system without walls or fluid has none of them filled."""
    from grainflow.forces.registry import PER_PARTICLE_SLOTS
    sim = build_simulation(load_case_text(BED), threads=1)
    record = sim.backend.terms_record(sim.system, sim.terms)
    rows = {k for k, a in enumerate(record) if a.ndim >= 1 and a.shape[0] == sim.state.n}
    assert rows == set(PER_PARTICLE_SLOTS)
    dry = build_simulation(load_case_text(BED.split("[fluid]")[0].replace("[box_walls]", "")),
                           threads=1)
    record = dry.backend.terms_record(dry.system, dry.terms)
    filled = {k for k, a in enumerate(record) if a.ndim >= 1 and a.shape[0] == dry.state.n}
    assert not filled & (set(PER_PARTICLE_SLOTS) - {2})
