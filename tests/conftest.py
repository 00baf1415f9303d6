"""The tests' fixtures: the preset layouts, scratch copies of the sample logs, and the solver's
kernels loaded once first. Shared helpers and constants are in helpers.py."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from helpers import DYAD, SAMPLES, TRIPOD
from ifdt_cli.layout import Layout


@pytest.fixture(scope="session", autouse=True)
def compiled_solver() -> None:
    """Compile (or load) the numba kernels once, first, with their stepping variants: on a cold
    cache the CLI would otherwise print its first-run notice inside whichever test happens to
    run first, and the first stream would spend its time limit compiling."""
    from ifdt_cli.solvers.compiled import ENTRIES, prepare
    from ifdt_cli.solvers.engine import SolverState

    prepare(tuple(ENTRIES))
    SolverState.warm_up()


@pytest.fixture(scope="session")
def tripod() -> Layout:
    return TRIPOD


@pytest.fixture(scope="session")
def dyad() -> Layout:
    return DYAD


@pytest.fixture(scope="module")
def sample_copies(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample logs with their sidecars in a scratch folder (results are written beside them)."""
    folder = tmp_path_factory.mktemp("samples")
    for path in SAMPLES.iterdir():
        if path.suffix in (".mcap", ".csv", ".yaml"):
            shutil.copy(path, folder / path.name)
    return folder
