"""What the tests share: the bundled sample logs, the preset layouts, and running `ifdt`.

Test modules import the constants and :func:`invoke` from here (``from conftest import ...``)
and use the fixtures by name, so each is defined once.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner, Result

from ifdt_cli.cli import app
from ifdt_cli.layout import Layout, load_layout

#: the bundled sample logs (MCAP and CSV) with their sidecar layouts
SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
TRIPOD = load_layout("tripod-120")
DYAD = load_layout("dyad-120-60-120-60")


def invoke(*args: object) -> Result:
    """Run `ifdt` in-process with these arguments (each passed through str()); the result keeps
    stdout and stderr apart (``.stdout``, ``.stderr``; ``.output`` has both)."""
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="session", autouse=True)
def compiled_solver() -> None:
    """Compile (or load) the numba kernels once, first: on a cold cache the CLI would otherwise
    print its first-run notice inside whichever test happens to run first."""
    from ifdt_cli.solvers.bnb import warm_up

    warm_up()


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
