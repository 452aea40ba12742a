"""Case files: the bad-case corpus (messages and CLI exit codes), the built-in case, warnings,
the CLI commands, and the case-file documentation against the schema."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from grainflow.cli import app, parse_duration
from grainflow.io.case_loader import (CaseError, GrainflowWarning, build_simulation,
                                      load_builtin_case, load_case, load_case_text,
                                      physics_warnings)
from grainflow.io.case_schema import Case

HERE = Path(__file__).parent
BAD = sorted((HERE / "bad_cases").glob("*.toml"))
DOCS = HERE.parents[1] / "docs" / "case-files.md"
runner = CliRunner()

SMALL = """
[domain]
lo = [0.0, 0.0, 0.0]
hi = [0.01, 0.01, 0.01]
periodic = [true, true, false]

[materials.glass]
density = 2500.0

[contacts.particle_particle]
k_n = 1000.0
restitution = 0.9
friction = 0.3

[box_walls]

[[particles]]
kind = "lattice"
spacing = 0.0025
radius = 0.001

[time]
end_time = 0.01
"""


def _expected(path: Path) -> list[str]:
    return [line[len("# expect:"):].strip() for line in path.read_text().splitlines()
            if line.startswith("# expect:")]


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_corpus_is_large_enough():
    assert len(BAD) >= 30
    assert all(_expected(p) for p in BAD), "every bad case needs a '# expect:' line"


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_case_message(path):
    with pytest.raises(CaseError) as info:
        load_case(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}:"), msg
    for fragment in _expected(path):
        assert fragment in msg, f"expected {fragment!r} in:\n{msg}"


@pytest.mark.parametrize("path", BAD[::4], ids=[p.stem for p in BAD[::4]])
def test_bad_case_cli_exit_code(path, tmp_path):
    result = runner.invoke(app, ["run", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    for fragment in _expected(path):
        assert _flat(fragment) in _flat(result.output)
    assert not (tmp_path / "out").exists()


def test_perturbed_expectation_fails():
    """The corpus check can fail: a wrong fragment is not found in the message."""
    path = HERE / "bad_cases" / "restitution_above_one.toml"
    with pytest.raises(CaseError) as info:
        load_case(path)
    assert "got 1.3" in str(info.value)
    assert "got 1.4" not in str(info.value)


def test_missing_case_file(tmp_path):
    with pytest.raises(CaseError, match="case file not found"):
        load_case(tmp_path / "nope.toml")
    result = runner.invoke(app, ["run", str(tmp_path / "nope.toml")])
    assert result.exit_code == 2 and "Traceback" not in result.output


def test_several_errors_are_all_reported():
    text = SMALL.replace("restitution = 0.9", "restitution = 1.3").replace(
        "density = 2500.0", "density = -1.0")
    with pytest.raises(CaseError) as info:
        load_case_text(text, name="two.toml")
    assert len(info.value.issues) == 2


# -- good cases --------------------------------------------------------------------------------
def test_builtin_case_loads_and_builds():
    case = load_builtin_case()
    assert case.time.end_time > 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", GrainflowWarning)
        sim = build_simulation(case, threads=1)
    assert sim.state.n == case.particles[0].count
    assert sim.gravity[2] < 0
    assert len(sim.walls) == 2 and not sim.domain.periodic[2]
    assert np.all(sim.state.x[:, 2] > 0) and np.all(sim.state.x[:, 2] < case.domain.hi[2])
    sim.step()
    assert sim.step_count == 1


def test_example_case_loads():
    case = load_case(HERE.parents[1] / "examples" / "settling_bed.toml")
    assert case.particles


def test_small_case_builds_lattice():
    case = load_case_text(SMALL)
    sim = build_simulation(case, threads=1)
    # spacing 2.5 mm, radius 1 mm in 10 mm: 4 x 4 x 4
    assert sim.state.n == 64
    assert np.allclose(sim.state.radius, 1e-3)


def test_random_source_solid_fraction_and_distribution():
    text = SMALL.replace('kind = "lattice"\nspacing = 0.0025\nradius = 0.001',
                         'kind = "random"\nsolid_fraction = 0.2\nradius_min = 0.0004\n'
                         'radius_max = 0.0006\nseed = 3\nvelocity = [0.0, 0.0, -0.1]\n'
                         'velocity_rms = 0.05')
    sim = build_simulation(load_case_text(text), threads=1)
    st = sim.state
    phi = float(np.sum(4 / 3 * np.pi * st.radius ** 3)) / 1e-6
    assert abs(phi - 0.2) < 0.02
    assert st.radius.min() >= 4e-4 and st.radius.max() <= 6e-4
    assert abs(st.v[:, 2].mean() + 0.1) < 0.02
    assert 0.02 < np.sqrt(np.mean(np.sum((st.v - st.v.mean(0)) ** 2, axis=1))) < 0.08


def test_file_source_csv_and_npy(tmp_path):
    rows = np.array([[0.002, 0.002, 0.002, 0.001, 0.0, 0.0, -1.0],
                     [0.006, 0.006, 0.006, 0.001, 0.0, 0.0, 1.0]])
    np.savetxt(tmp_path / "p.csv", rows, delimiter=",", header="x,y,z,radius,vx,vy,vz",
               comments="")
    np.save(tmp_path / "p.npy", rows[:, :4])
    for name, vz in (("p.csv", -1.0), ("p.npy", 0.0)):
        text = SMALL.replace('kind = "lattice"\nspacing = 0.0025\nradius = 0.001',
                             f'kind = "file"\npath = "{name}"')
        case_path = tmp_path / "case.toml"
        case_path.write_text(text)
        sim = build_simulation(load_case(case_path), threads=1)
        assert sim.state.n == 2
        assert sim.state.v[0, 2] == vz


def test_file_source_bad_contents(tmp_path):
    (tmp_path / "p.csv").write_text("1,2,3\n4,5,6\n")
    text = SMALL.replace('kind = "lattice"\nspacing = 0.0025\nradius = 0.001',
                         'kind = "file"\npath = "p.csv"')
    (tmp_path / "case.toml").write_text(text)
    with pytest.raises(CaseError, match=r"particles\[0\]: .*x, y, z, radius"):
        build_simulation(load_case(tmp_path / "case.toml"), threads=1)


def test_pair_overrides_inherit_defaults():
    text = SMALL.replace("[box_walls]", '[[contacts.pairs]]\nmaterials = ["glass", "glass"]\n'
                                        'friction = 0.7\n\n[box_walls]')
    sim = build_simulation(load_case_text(text), threads=1)
    pair = sim.contacts.pairs[("glass", "glass")]
    assert pair.friction == 0.7 and pair.k_n == 1000.0 and pair.restitution == 0.9


def test_hertz_case_builds():
    text = SMALL.replace("[contacts.particle_particle]\nk_n = 1000.0\n",
                         '[contacts]\nmodel = "hertz_mindlin"\n\n[contacts.particle_particle]\n'
                         ).replace("density = 2500.0", "density = 2500.0\nyoungs_modulus = 7e10\n"
                                                       "poisson_ratio = 0.25")
    sim = build_simulation(load_case_text(text), threads=1)
    assert sim.contacts.model == sim.contacts.particle_particle.model
    assert type(sim.contacts.particle_particle).__name__ == "HertzMindlin"


# -- warnings -----------------------------------------------------------------------------------
def _messages(text: str) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", GrainflowWarning)
        build_simulation(load_case_text(text), threads=1)
    return [str(w.message) for w in caught if issubclass(w.category, GrainflowWarning)]


def test_no_warnings_for_a_sane_case():
    assert _messages(SMALL) == []


def test_warning_dt_above_tenth_of_collision_time():
    msgs = _messages(SMALL.replace("end_time = 0.01", "end_time = 0.01\ndt = 1e-4"))
    assert any("t_c / 10" in m and "time.dt" in m for m in msgs), msgs
    msgs = _messages(SMALL.replace("end_time = 0.01", "end_time = 0.01\ntcoll_ratio = 5"))
    assert any("tcoll_ratio" in m for m in msgs), msgs


def test_warning_small_skin():
    msgs = _messages(SMALL.replace("end_time = 0.01", "end_time = 0.01\nskin = 1e-5"))
    assert any("skin" in m and "5 %" in m for m in msgs), msgs


def test_warning_overlapping_particles():
    text = SMALL + """
[[particles]]
kind = "lattice"
spacing = 0.0025
radius = 0.001
region = { lo = [0.0005, 0.0, 0.0], hi = [0.01, 0.01, 0.01] }
"""
    msgs = _messages(text)
    assert any("overlap" in m and "pairs" in m for m in msgs), msgs


def test_overlap_check_sees_periodic_images():
    """Two spheres touching only across the periodic x boundary are found."""
    text = SMALL.replace('kind = "lattice"\nspacing = 0.0025\nradius = 0.001',
                         'kind = "file"\npath = "p.npy"')
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        np.save(Path(d) / "p.npy", np.array([[0.0002, 0.005, 0.005, 0.001],
                                             [0.0098, 0.005, 0.005, 0.001]]))
        case = load_case_text(text, base_dir=d)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", GrainflowWarning)
            sim = build_simulation(case, threads=1)
    assert any("overlap" in str(w.message) for w in caught)
    # and not across the non-periodic z axis
    sim.state.x[:] = [[0.005, 0.005, 0.0012], [0.005, 0.005, 0.0088]]
    assert not any("pairs" in m for m in physics_warnings(sim))


def test_warning_wall_overlap():
    text = SMALL.replace("[box_walls]", "[box_walls]\n\n[[walls]]\ntype = \"plane\"\n"
                                        "point = [0.0, 0.0, 0.0015]\nnormal = [0.0, 0.0, 1.0]\n")
    msgs = _messages(text)
    assert any("overlap wall" in m for m in msgs), msgs


# -- the command line -------------------------------------------------------------------------
def test_schema_command_prints_json():
    result = runner.invoke(app, ["schema"])
    assert result.exit_code == 0
    schema = json.loads(result.stdout)
    assert schema["title"] == "Case" and "particles" in schema["properties"]


def test_info_command():
    result = runner.invoke(app, ["info"])
    assert result.exit_code == 0, result.output
    for word in ("grainflow", "Python", "NumPy", "Numba", "CUDA", "MPI", "threading layer"):
        assert word in result.output
    assert "tbb (grainflow" not in result.output      # grainflow's priority never starts TBB


def test_parse_duration():
    assert parse_duration("2h") == 7200
    assert parse_duration("1h30m") == 5400
    assert parse_duration("90s") == 90 == parse_duration("90")
    for bad in ("", "abc", "-5", "0"):
        with pytest.raises(ValueError):
            parse_duration(bad)


def test_bad_max_wall_is_bad_input():
    result = runner.invoke(app, ["run", "--max-wall", "soon"])
    assert result.exit_code == 2 and "Traceback" not in result.output


def _tiny_case(tmp_path, extra: str = "") -> Path:
    text = SMALL.replace("end_time = 0.01", "end_time = 2e-4") + extra
    p = tmp_path / "tiny.toml"
    p.write_text(text)
    return p


def test_run_writes_output(tmp_path):
    case = _tiny_case(tmp_path, "\n[output]\nmonitor_every = 1e-4\ncheckpoint_every = 1e-4\n")
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(case), "--out", str(out), "--threads", "1"])
    assert result.exit_code == 0, result.output
    assert (out / "case.toml").read_text() == case.read_text()
    assert (out / "monitors.csv").exists() and (out / "checkpoint.h5").exists()
    assert "particle-steps/s" in result.output


def test_max_wall_writes_checkpoint_and_exits_0(tmp_path):
    case = _tiny_case(tmp_path)
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(case), "--out", str(out), "--threads", "1",
                                 "--max-wall", "0.000001", "--quiet"])
    assert result.exit_code == 0, result.output
    assert (out / "checkpoint.h5").exists()
    assert "--restart" in result.output
    # and the run continues from it to the end
    result = runner.invoke(app, ["run", str(case), "--out", str(out), "--threads", "1",
                                 "--restart", str(out / "checkpoint.h5")])
    assert result.exit_code == 0, result.output
    assert "completed" in result.output


def test_ctrl_c_writes_checkpoint_and_exits_130(tmp_path, monkeypatch):
    import os
    import signal

    from grainflow import Simulation
    case = _tiny_case(tmp_path)
    out = tmp_path / "out"
    real_commit = Simulation._commit
    sent = []

    def commit(self, *args, **kw):          # every step, or run of steps in one call, commits
        real_commit(self, *args, **kw)
        if self.step_count >= 3 and not sent:
            sent.append(self.step_count)
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(Simulation, "_commit", commit)
    result = runner.invoke(app, ["run", str(case), "--out", str(out), "--threads", "1", "-q"])
    assert result.exit_code == 130, result.output
    assert (out / "checkpoint.h5").exists()
    assert "interrupted" in result.output


def test_bad_checkpoint_is_bad_input(tmp_path):
    case = _tiny_case(tmp_path)
    (tmp_path / "junk.h5").write_text("not hdf5")
    result = runner.invoke(app, ["run", str(case), "--restart", str(tmp_path / "junk.h5"),
                                 "--out", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output


def test_failed_run_exits_1(tmp_path):
    """A dt far above the collision time blows the run up: exit code 1, no traceback."""
    case = _tiny_case(tmp_path).read_text().replace(
        "end_time = 2e-4", "end_time = 0.05\ndt = 5e-3").replace(
        'kind = "lattice"', 'kind = "lattice"\nvelocity_rms = 1.0')
    p = tmp_path / "boom.toml"
    p.write_text(case)
    result = runner.invoke(app, ["run", str(p), "--out", str(tmp_path / "out"), "-q",
                                 "--threads", "1"])
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output and "failed" in result.output


# -- documentation -------------------------------------------------------------------------------
def _schema_field_names() -> set[str]:
    schema = Case.model_json_schema()
    names = set(schema["properties"])
    for definition in schema["$defs"].values():
        names |= set(definition.get("properties", {}))
    return names


def test_docs_name_every_schema_field():
    text = DOCS.read_text()
    missing = sorted(n for n in _schema_field_names()
                     if not re.search(rf"`{re.escape(n)}`", text))
    assert not missing, f"docs/case-files.md lacks {missing}; run python docs/gen_case_docs.py"


def test_docs_are_generated_from_the_current_schema():
    import importlib.util
    spec = importlib.util.spec_from_file_location("gen_case_docs",
                                                  DOCS.parent / "gen_case_docs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.render() == DOCS.read_text(), "run python docs/gen_case_docs.py"


def test_adaptive_run_restarted_from_a_checkpoint_ends_bitwise_like_an_uninterrupted_one(tmp_path):
    import json

    import h5py
    import numpy as np
    case = _tiny_case(tmp_path, '\n[output]\ncheckpoint_every = 1e-4\nmonitor_every = 5e-5\n')
    case.write_text(case.read_text().replace("end_time = 2e-4", 'end_time = 2e-4\nscheme = "adaptive"'))
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    result = runner.invoke(app, ["run", str(case), "--out", str(whole), "--threads", "1", "-q"])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["run", str(case), "--out", str(parts), "--threads", "1", "-q",
                                 "--max-wall", "0.000001"])
    assert result.exit_code == 0, result.output
    with h5py.File(parts / "checkpoint.h5") as f:
        assert "integrator" in f and json.loads(f["run"].attrs["time"]) < 2e-4  # stopped early
    result = runner.invoke(app, ["run", str(case), "--out", str(parts), "--threads", "1", "-q",
                                 "--restart", str(parts / "checkpoint.h5")])
    assert result.exit_code == 0, result.output
    header = (whole / "monitors.csv").read_text().splitlines()[0].split(",")
    for column in ("adaptive_dt", "adaptive_error", "steps_accepted", "steps_rejected",
                   "integrator_force_evaluations"):
        assert column in header, column
    with h5py.File(whole / "checkpoint.h5") as a, h5py.File(parts / "checkpoint.h5") as b:
        for key in ("time", "step_count"):
            assert a["run"].attrs[key] == b["run"].attrs[key], key
        for name in ("x", "v", "omega"):
            assert np.array_equal(a["particles"][name][()], b["particles"][name][()]), name
