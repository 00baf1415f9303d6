"""What the tests share besides fixtures: the bundled sample logs, the preset layouts, a simulated
dyad, the root relaxation of a group, and running `ifdt` in-process. Test modules import these
by name (``from helpers import ...``); the fixtures are in conftest.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from typer.testing import CliRunner, Result

from ifdt_cli.cli import app
from ifdt_cli.layout import load_layout

#: the first line of a child process that the tests send Ctrl-C: a shell's background job starts
#: with SIGINT ignored, which `ifdt` keeps as it keeps nohup's, so the child takes it back first
CTRL_C_TAKEN = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
#: `ifdt` in a child process (``python -c CLI_CHILD ARGS``) that Ctrl-C reaches
CLI_CHILD = CTRL_C_TAKEN + "from ifdt_cli.cli import main; main()"
#: the bundled sample logs (MCAP and CSV) with their sidecar layouts
SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
TRIPOD = load_layout("tripod-120")
DYAD = load_layout("dyad-120-60-120-60")


def simulated_dyad(samples: int, rate_hz: float = 1000.0, seed: int = 3) -> np.ndarray:
    """Object-frame forces (samples, 4, 3) [N] of a simulated dyad of 10 kg on DYAD (its
    contact_positions [m]), the samples without a reading dropped. At 100 Hz consecutive samples
    differ enough that a few percent of them need a tree."""
    from ifdt_cli.align import align_streams
    from ifdt_cli.simulate import simulate_trial

    trial = simulate_trial(DYAD, duration_s=samples / rate_hz + 0.05, rate_hz=rate_hz, mass_kg=10.0,
                           period_s=2.0, seed=seed)
    forces = DYAD.to_object_frame(align_streams(trial.streams, DYAD.pad_ids).readings)
    return forces[np.all(np.isfinite(forces), axis=(1, 2))][:samples]


def root_and_open(group, follows: np.ndarray | None = None):
    """The root relaxation of a group (solvers.problem.Group), its candidates z and bounds (copies,
    for certify_open to update) and the samples it leaves open (gap above CERTIFIED_GAP)."""
    from ifdt_cli.solvers.problem import CERTIFIED_GAP, relative_gap
    from ifdt_cli.solvers.relaxation import shor_bound

    root = shor_bound(group.blocks, group.forces, follows=follows)
    z, bound = root.candidate.copy(), root.upper_bound.copy()
    return root, z, bound, np.flatnonzero(relative_gap(bound, np.sum(z**2, axis=1)) > CERTIFIED_GAP)


def invoke(*args: object) -> Result:
    """Run `ifdt` in-process with these arguments (each passed through str()); the result keeps
    stdout and stderr apart (``.stdout``, ``.stderr``; ``.output`` has both)."""
    return CliRunner().invoke(app, [str(a) for a in args])
