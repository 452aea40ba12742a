"""The Python examples in docs/user-guide.md run as written, and every example case file runs
in a shortened form."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def test_user_guide_python_examples_run():
    blocks = python_blocks(ROOT / "docs" / "user-guide.md")
    assert len(blocks) >= 2
    namespace: dict = {}
    for code in blocks:
        exec(compile(code, "user-guide.md", "exec"), namespace)
    assert namespace["sim"].time >= 2e-3
    assert namespace["d"]["contacts"] >= 0


@pytest.mark.parametrize("case", sorted((ROOT / "examples").glob("*.toml")), ids=lambda p: p.name)
def test_example_case_runs_shortened(case, tmp_path):
    from grainflow.io.case_loader import build_simulation, load_case

    sim = build_simulation(load_case(case))
    if sim.fluid is not None:                  # a fluid step spans many particle steps
        sim.run(time=20 * sim.dt)
        assert sim.step_count >= 20 and sim.fluid.steps >= 1 and sim.state.n > 0
        return
    sim.run(steps=20)
    assert sim.step_count == 20 and sim.state.n > 0


def test_case_file_ordering_and_adaptive_scheme_take_effect(tmp_path):
    """[ordering] installs the reordering hook and scheme = "adaptive" the adaptive integrator;
    the twin (defaults) has the Euler scheme and the default cell reordering."""
    from grainflow.io.case_loader import build_simulation, load_case_text

    base = (ROOT / "examples" / "settling_bed.toml").read_text()
    text = base.replace('scheme = "euler"', 'scheme = "adaptive"\ntolerance = 1e-3')
    text = text.replace('tcoll_ratio = 50                     # dt = t_c / 50', '')
    text += '\n[ordering]\nmethod = "morton"\nevery = 1\n'
    sim = build_simulation(load_case_text(text, name="adaptive+morton"))
    assert sim.integrator.name == "adaptive" and sim.reorderer.policy.method == "morton"
    sim.run(steps=30)
    d = sim.diagnostics()
    assert d["steps_accepted"] == 30 and sim.reorderer.reorders >= 1
    plain = build_simulation(load_case_text(base, name="plain"))
    assert plain.integrator.name == "euler" and plain.reorderer.policy.method == "cell"
