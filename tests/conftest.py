"""Shared pytest options: ``--full`` runs the long validation cases (reports), not only quick mode."""

import pytest


def pytest_addoption(parser):
    parser.addoption("--full", action="store_true", default=False,
                     help="run the full-mode validation cases (long)")
    parser.addoption("--muller", action="store_true", default=False,
                     help="run the Muller bubbling bed's quick validation (about 5 minutes; "
                          "CI runs it after the default tests)")
    parser.addoption("--validation", action="store_true", default=False,
                     help="run the quick validation cases that take minutes (the silo's "
                          "discharge against Beverloo, the cooling gas against Haff; about "
                          "3 minutes together; CI runs them after the default tests)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--full"):
        return
    marker = pytest.mark.skip(reason="full validation mode: run with --full")
    muller = pytest.mark.skip(reason="the CFD-DEM bubbling bed: run with --muller or --full")
    minutes = pytest.mark.skip(reason="a quick validation case of minutes: run with "
                                      "--validation or --full")
    for item in items:
        if "full" in item.keywords:
            item.add_marker(marker)
        if "muller" in item.keywords and not config.getoption("--muller"):
            item.add_marker(muller)
        if "validation_run" in item.keywords and not config.getoption("--validation"):
            item.add_marker(minutes)


@pytest.fixture(scope="session")
def full_mode(request) -> bool:
    return bool(request.config.getoption("--full"))


def pytest_generate_tests(metafunc):
    """``backend_name``: every backend this machine can run (grainflow.backends.BACKENDS; only
    the CPU today: a CUDA backend is compared with it per ROADMAP.md)."""
    if "backend_name" in metafunc.fixturenames:
        from grainflow.backends import BACKENDS
        metafunc.parametrize("backend_name", list(BACKENDS))


BACKGROUND = {"tests/validation/test_hcs.py": ("hcs", "hcs")}
"""Test file -> (name, grainflow.cases module) of the measurement started in the background
when the file is selected (tests/background.py): the cooling gas's single long run then
overlaps the unit tests."""


def pytest_collection_finish(session):
    import background
    # a file whose tests are all skipped (e.g. validation_run without --validation) starts none
    selected = {item.nodeid.split("::")[0] for item in session.items
                if not item.get_closest_marker("skip")}
    quick = not session.config.getoption("--full")
    for path, (name, module) in BACKGROUND.items():
        if path in selected:
            background.start(name, module, quick)
