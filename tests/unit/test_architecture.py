"""The recipes of ARCHITECTURE.md still name real edit sites (a contact law, a wall kind, a
force term), and the layering holds: the kernel bodies and force terms import nothing above
them. Each check has a twin that must fail on a wrong name."""

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src" / "grainflow"

RECIPES = {
    "contact law": [("grainflow.kernels.pair_body", "law_coefficients"),
                    ("grainflow.kernels.pair_body", "elastic_energy"),
                    ("grainflow.physics.pair_parameters", "MODEL_HERTZ_MINDLIN"),
                    ("grainflow.physics.spring_dashpot", "contact_force"),
                    ("grainflow.materials", "LinearSpringDashpot")],
    "wall kind": [("grainflow.geometry.walls", "KIND_REVOLVED"),
                  ("grainflow.geometry.walls", "COL_KIND"),
                  ("grainflow.geometry.walls", "WALL_ROW"),
                  ("grainflow.kernels.pair_body", "any_wall_contact"),
                  ("grainflow.kernels.pair_body", "wall_contact")],
    "force term": [("grainflow.forces.registry", "TERM_SLOTS"),
                   ("grainflow.forces.registry", "add_particle_terms"),
                   ("grainflow.forces.registry", "_EMPTY"),
                   ("grainflow.forces", "terms_for"),
                   ("grainflow.forces.gravity", "GravityTerm")],
}


def _exists(module: str, name: str) -> bool:
    return hasattr(importlib.import_module(module), name)


@pytest.mark.parametrize("recipe", sorted(RECIPES))
def test_recipe_edit_sites_exist_and_are_documented(recipe):
    text = (ROOT / "ARCHITECTURE.md").read_text()
    assert f"## How to add a {recipe}" in text
    for module, name in RECIPES[recipe]:
        assert _exists(module, name), f"{module}.{name}"
        assert name in text or module.rsplit(".", 1)[-1] in text, name
    assert not _exists("grainflow.forces.registry", "add_particle_terms_renamed")     # twin


def test_every_registered_term_fills_its_slot():
    from grainflow.forces import registry
    assert list(registry.TERM_SLOTS) == list(registry._EMPTY)
    assert list(registry.SLOTS_OF) == list(registry.TERM_SLOTS)
    slots = [k for name in registry.TERM_SLOTS for k in registry.SLOTS_OF[name]]
    assert slots == list(range(len(slots)))
    assert [registry.GRAVITY, registry.WALL_ROWS, registry.WALL_REACH,
            registry.FLUID_COEFFICIENT, registry.FLUID_FORCE, registry.FLUID_IMPULSE,
            registry.FLUID_COLLECT] == slots


LOWER = {"physics", "kernels", "forces"}
UPPER = {"simulation", "integrators", "io", "cases", "cli", "ordering"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level > 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_bodies_and_terms_do_not_import_upper_layers():
    bad = []
    for layer in LOWER:
        for path in (SRC / layer).glob("*.py"):
            hit = _imports(path) & (UPPER | {"backends"})
            if hit:
                bad.append((path.name, hit))
    assert not bad, bad
    assert _imports(SRC / "simulation.py") & {"backends"}     # twin: an upper layer does


STEP_LAUNCHERS = ("pair_forces", "particle_forces", "euler_pass", "heun_predict",
                  "heun_correct", "scan_state", "free_flight_scan", "ballistic_pass",
                  "mark_active", "euler_pass_subset")


def _compiled_without_refcounting(dispatcher) -> bool:
    return dispatcher.targetoptions.get("_nrt") is False


def test_every_per_step_launcher_runs_without_reference_counting():
    # with Numba's reference counting on, the particle pass was 2.3x slower (docs/benchmarks.md):
    # every per-step launcher of the CPU backend must be a cpu_step_launcher
    from numba.core.dispatcher import Dispatcher

    from grainflow.backends.cpu import launchers
    found = {name for name, obj in vars(launchers).items()
             if isinstance(obj, Dispatcher) and obj.targetoptions.get("parallel")}
    assert found == set(STEP_LAUNCHERS)
    for name in STEP_LAUNCHERS:
        assert _compiled_without_refcounting(getattr(launchers, name)), name
    # the compiled run of steps that calls them (jit.cpu_step_sequence: serial, no refcounts)
    assert _compiled_without_refcounting(launchers.euler_steps)
    assert not launchers.euler_steps.targetoptions.get("parallel")
    # the multirate sub-steps in one region (cluster_launchers) and their chunk
    from grainflow.backends.cpu import cluster_launchers
    assert cluster_launchers.cluster_substeps.targetoptions.get("parallel")
    for fn in (cluster_launchers.cluster_substeps, cluster_launchers.cluster_chunk):
        assert _compiled_without_refcounting(fn), fn


def test_twin_a_plain_cpu_launcher_is_seen_as_reference_counted():
    from grainflow.neighbors import verlet
    assert not _compiled_without_refcounting(verlet._pack_rows)
