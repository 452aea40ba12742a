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
    sim.run(steps=20)
    assert sim.step_count == 20 and sim.state.n > 0
