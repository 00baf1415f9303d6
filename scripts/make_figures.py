"""Regenerate the figures in docs/ from the bundled sample logs (`make docs`).

- docs/decompose.png: one trial decomposed with IFDT (``ifdt decompose --plot``), by default
  sample_logs/dyad.mcap (the paper's Fig. 9 setting).
- docs/compare.png: vl, yn and ifdt on the same samples (``ifdt compare``), by default
  sample_logs/tripod_fast.mcap (the paper's Fig. 8a: Virtual Linkage spreads the manipulating
  force over all pads, and Yoshikawa-Nagai finds no solution at a few points of the circle).

If a preferred log is missing, the next existing one of sample_logs/ is used (and named); with
none at all the script stops with exit code 1 and says how to make them (`make samples`).

Usage: .venv/bin/python scripts/make_figures.py [--logs DIR] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from ifdt_cli.errors import IfdtError
from ifdt_cli.pipeline import (
    RunPlan,
    decompose_trial,
    load_trial,
    process_log,
    result_batches,
    results_frame,
)
from ifdt_cli.plots import plot_compare, plot_results

ROOT = Path(__file__).resolve().parent.parent
#: logs to try for each figure, preferred first
DECOMPOSE_LOGS = ("dyad.mcap", "tripod_fast.mcap", "tripod_slow_ros2.mcap", "dyad.csv", "tripod_long.csv")
COMPARE_LOGS = ("tripod_fast.mcap", "tripod_slow_ros2.mcap", "dyad.mcap", "tripod_long.csv", "dyad.csv")
COMPARE_METHODS = ["vl", "yn", "ifdt"]


def first_existing(folder: Path, names: tuple[str, ...]) -> Path | None:
    """The first of names that exists in folder; says so when it is not the preferred one."""
    for name in names:
        path = folder / name
        if path.exists():
            if name != names[0]:
                print(f"note: {folder / names[0]} is missing, using {path} instead", file=sys.stderr)
            return path
    return None


def make_decompose_figure(log: Path, output: Path) -> Path:
    """Decompose a log with IFDT into a temporary results file and plot it."""
    with tempfile.TemporaryDirectory() as folder:
        summary = process_log(log, RunPlan(method="ifdt"), Path(folder) / f"{log.stem}.ifdt.parquet")
        print(f"{log}: {summary.status_line()}")
        return plot_results(summary.output, output)


def make_compare_figure(log: Path, output: Path, methods: list[str]) -> Path:
    """Run each method on the same aligned samples of a log and plot them side by side."""
    trial = load_trial(log)
    results = [decompose_trial(trial, name) for name in methods]
    for result in results:
        counts = ", ".join(f"{n} {s}" for s, n in result.status_counts().items())
        print(f"{log} {result.method}: {counts}")
    frame = results_frame(result_batches(trial, results))
    return plot_compare(frame, output, methods=methods, layout=trial.layout, title=trial.source.name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=Path, default=ROOT / "sample_logs", help="folder of sample logs")
    parser.add_argument("--out", type=Path, default=ROOT / "docs", help="folder for the figures")
    args = parser.parse_args(argv)
    single = first_existing(args.logs, DECOMPOSE_LOGS)
    several = first_existing(args.logs, COMPARE_LOGS)
    if single is None or several is None:
        print(f"error: no sample logs in {args.logs} (looked for {', '.join(DECOMPOSE_LOGS)}). "
              "Fix: make them with `make samples`.", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        print(f"wrote {make_decompose_figure(single, args.out / 'decompose.png')}")
        print(f"wrote {make_compare_figure(several, args.out / 'compare.png', COMPARE_METHODS)}")
    except IfdtError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
