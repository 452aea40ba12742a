"""``grainflow validate``: case registry, report writer (Markdown, PNG, JSON) and the CLI.

Only the fast cases (binary, hertz; ~5 s after Numba compilation) are run for real; the failing
paths use fabricated results.
"""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from grainflow.cases import registry
from grainflow.cases.metrics import CaseResult
from grainflow.cases.report import results_dict, write_report
from grainflow.cli import app

runner = CliRunner()
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
METRIC_KEYS = {"value", "reference", "error", "tolerance", "unit", "passed", "note"}


def _is_png(path):
    return path.is_file() and path.read_bytes()[:8] == PNG_MAGIC


def failing_case(quick=True, perturb=0.0, scheme="euler"):
    res = CaseResult("fake")
    res.add("good_quantity", 1.0, 1.0, 0.1, "m")
    res.add("bad_quantity", 2.0, 1.0, 0.1, "s")
    return res


def passing_case(quick=True, perturb=0.0, scheme="euler"):
    res = CaseResult("ok")
    res.add("fine", 1.0, 1.0, 0.1)
    return res


def broken_case(quick=True, perturb=0.0, scheme="euler"):
    raise RuntimeError("the case blew up")


# -- registry ----------------------------------------------------------------------------------
def test_registry_order_and_checks():
    assert list(registry.CASES) == ["binary", "hertz", "oblique", "hcs", "hopper", "muller"]
    assert registry.check_names(None) == ["binary", "hertz", "oblique", "hcs", "hopper",
                                          "muller"]
    assert registry.check_names(["hertz", "binary", "hertz"]) == ["hertz", "binary"]
    with pytest.raises(ValueError, match="valid: binary, hertz, oblique, hcs, hopper, muller"):
        registry.run_cases(["binary", "nope"])
    with pytest.raises(ValueError, match="supported: euler, euler-free, multirate, adaptive"):
        registry.run_cases(["hertz"], scheme="rk4")


def test_run_cases_catch(monkeypatch):
    monkeypatch.setattr(registry, "CASES", {"ok": passing_case, "broken": broken_case})
    with pytest.raises(RuntimeError):
        registry.run_cases(["broken"])
    seen = []
    out = registry.run_cases(None, catch=True, on_start=seen.append)
    assert seen == ["ok", "broken"] and list(out) == ["ok", "broken"]
    assert out["ok"].passed and not out["broken"].passed
    assert "blew up" in out["broken"].info["error"]
    assert out["ok"].info["wall_time_s"] >= 0.0


# -- report writer -----------------------------------------------------------------------------
def test_report_with_a_failing_case(tmp_path):
    fake = failing_case()
    fake.add("max |x - 1|", 0.5, 0.0, 0.1)
    results = {"fake": fake, "ok": passing_case()}
    files = write_report(results, tmp_path / "rep", quick=True, command="grainflow validate fake")
    md = (tmp_path / "rep" / "validation.md").read_text()
    assert files[0].name == "validation.md"
    assert "FAIL" in md and "PASS" in md
    assert "`grainflow validate fake`" in md and "grainflow 0.1" in md
    assert "| max \\|x - 1\\| | 0.5 | 0 | 0.5 | 0.1 | **FAIL** |" in md  # '|' escaped
    assert "| metric | value | reference | error | tolerance | result |" in md
    data = json.loads((tmp_path / "rep" / "validation.json").read_text())
    assert data == results_dict(results)
    assert data["passed"] is False and data["cases"]["ok"]["passed"] is True
    assert data["cases"]["fake"]["metrics"]["good_quantity"]["passed"] is True
    assert not list((tmp_path / "rep").glob("*.png"))        # no curves: no plots


def test_report_plots_from_fabricated_curves(tmp_path):
    hcs = CaseResult("hcs")
    t = np.linspace(0.0, 3.0, 31)
    haff = 1.0 / (1.0 + t) ** 2
    hcs.curves["phi=0.1 e=0.8"] = {"t_over_tau": t.tolist(), "T_over_T0": (haff * 1.01).tolist(),
                                   "haff": haff.tolist()}
    hcs.add("max |T/T_Haff - 1|", 0.01, 0.0, 0.03)
    oblique = CaseResult("oblique")
    oblique.curves["measured"] = [(th, 0.8, 300.0, th * 0.8) for th in (5.0, 45.0, 85.0)]
    oblique.add("theta=45 vt_ratio", 0.8, 0.816, 0.015)
    binary = CaseResult("binary")
    binary.curves["convergence"] = {
        "pp e=0.5": {"ratios": [10, 20], "restitution_error": [1e-2, 5e-3],
                     "contact_time_error": [1e-7, 5e-8], "order": 1.0},
        "pp e=1.0": {"ratios": [10, 20], "restitution_error": [0.0, 0.0],   # exact: no log point
                     "contact_time_error": [1e-9, 1e-10], "order": float("nan")}}
    binary.add("x", float("nan"), 1.0, 0.1)                     # non-finite: fails, JSON null
    write_report({"binary": binary, "oblique": oblique, "hcs": hcs}, tmp_path, quick=False,
                 command="grainflow validate --full")
    for name in ("binary_convergence.png", "oblique_impact.png", "hcs_cooling.png"):
        assert _is_png(tmp_path / name)
        assert f"]({name})" in (tmp_path / "validation.md").read_text()
    data = json.loads((tmp_path / "validation.json").read_text())
    assert data["cases"]["binary"]["metrics"]["x"]["value"] is None
    assert data["cases"]["binary"]["passed"] is False and data["cases"]["hcs"]["passed"] is True


# -- the CLI -----------------------------------------------------------------------------------
def test_validate_binary_hertz_json(tmp_path):
    out = tmp_path / "report"
    result = runner.invoke(app, ["validate", "binary", "hertz", "--json", "--out", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)                      # stdout holds exactly one JSON object
    assert set(data) == {"cases", "passed"} and data["passed"] is True
    assert list(data["cases"]) == ["binary", "hertz"]
    for case in data["cases"].values():
        assert {"metrics", "passed"} <= set(case) and case["passed"] is True
        assert case["metrics"]
        for metric in case["metrics"].values():
            assert set(metric) == METRIC_KEYS and metric["passed"] is True
    assert "pp peak force" in data["cases"]["hertz"]["metrics"]
    assert "pp e=0.5 restitution (tcoll_ratio 200)" in data["cases"]["binary"]["metrics"]
    assert (out / "validation.md").is_file()
    md = (out / "validation.md").read_text()
    assert "PASS" in md and "FAIL" not in md and "## binary" in md and "## hertz" in md
    assert _is_png(out / "binary_convergence.png")
    assert json.loads((out / "validation.json").read_text()) == data
    assert "running binary" in result.stderr              # progress on stderr


def test_validate_unknown_case(tmp_path):
    result = runner.invoke(app, ["validate", "binary", "nope", "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert isinstance(result.exception, SystemExit)
    assert "unknown validation case 'nope'" in result.stderr
    assert "binary, hertz, oblique, hcs" in result.stderr
    assert "Traceback" not in result.output
    assert not (tmp_path / "validation.md").exists()      # nothing ran


def test_validate_bad_scheme(tmp_path):
    result = runner.invoke(app, ["validate", "hertz", "--scheme", "rk4", "--json",
                                 "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert "rk4" in result.stderr and "euler, euler-free, multirate, adaptive" in result.stderr
    assert "Traceback" not in result.output and result.stdout == ""


def test_validate_failing_case_exits_1(tmp_path, monkeypatch):
    monkeypatch.setattr(registry, "CASES", {"fake": failing_case, "ok": passing_case})
    result = runner.invoke(app, ["validate", "--json", "--out", str(tmp_path)])
    assert result.exit_code == 1, result.output
    data = json.loads(result.stdout)
    assert data["passed"] is False
    assert data["cases"]["fake"]["passed"] is False and data["cases"]["ok"]["passed"] is True
    assert "FAIL" in (tmp_path / "validation.md").read_text()
    # without --json the table goes to stdout: the failing metric, a count of the passing ones
    result = runner.invoke(app, ["validate", "fake", "--out", str(tmp_path)])
    assert result.exit_code == 1
    assert "FAIL" in result.stdout and "bad_quantity" in result.stdout
    assert "good_quantity" not in result.stdout and "1 of 2" in result.stdout
    verbose = runner.invoke(app, ["validate", "fake", "--verbose", "--out", str(tmp_path)])
    assert verbose.exit_code == 1 and "good_quantity" in verbose.stdout


def test_validate_case_that_raises_exits_1(tmp_path, monkeypatch):
    monkeypatch.setattr(registry, "CASES", {"broken": broken_case})
    result = runner.invoke(app, ["validate", "--json", "--out", str(tmp_path)])
    assert result.exit_code == 1
    data = json.loads(result.stdout)
    assert data["passed"] is False
    assert "blew up" in data["cases"]["broken"]["info"]["error"]


def test_validate_runs_cases_with_the_adaptive_scheme(tmp_path):
    """--scheme adaptive drives the adaptive integrator (its metrics are named after it) and
    the Hertz case passes with it; the twin, a 5 % wrong modulus, fails."""
    from grainflow.cases import binary, hertz

    assert hertz.run(scheme="adaptive").passed
    assert not hertz.run(scheme="adaptive", perturb=0.05).passed
    res = binary.run(scheme="adaptive")
    assert res.info["scheme"] == "adaptive"
    assert all("(adaptive)" in m.name for m in res.metrics) and len(res.metrics) == 16
